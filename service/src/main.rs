//! The `service` command: `run` (the node), `replay` (a recording fed back through the
//! controller), `demo` (the whole system on loopback with a report), `print-config`, `bench` (the control cycle without the network), `bench-latency`
//! (end to end over zenoh on loopback), `eval` (the experiments in simulation), `keygen` and
//! `doctor` (plan keys; checking a deployment), and the site tools `router` and `relay`.
//! Built with `--no-default-features --features node` (the deployment build) it has `run`,
//! `replay`, `print-config`, `keygen`, `doctor` and `router` only.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

use service::config::{ServiceConfig, DEFAULT_TOML};

#[derive(Parser)]
#[command(
    name = "service",
    version,
    about = "Skill-based shared-control service"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the service: a zenoh node with the control loop (Ctrl-C or SIGTERM stops it cleanly).
    Run {
        /// TOML configuration, merged over the defaults (`print-config` shows them all).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Record every input and output to this MCAP file (overrides `recording`).
        #[arg(long)]
        record: Option<PathBuf>,
        /// Serve the live Foxglove view on ADDR: PORT (on loopback) or HOST:PORT (overrides
        /// `foxglove`). View it from elsewhere through `ssh -L 8765:127.0.0.1:8765 HOST`.
        #[arg(long, value_name = "ADDR")]
        foxglove: Option<String>,
    },
    #[cfg(feature = "tools")]
    /// The whole system on loopback for about 40 s: the service, the robot bridge against the
    /// simulated LWR, a simulated operator (wave, then cycloid) and a moving edge; writes the
    /// recording, an HTML/SVG report and metrics.json.
    Demo(service::demo::DemoArgs),
    /// Print the configuration that would run (defaults merged with --config), as TOML.
    PrintConfig {
        #[arg(long)]
        config: Option<PathBuf>,
    },
    #[cfg(feature = "tools")]
    /// Measure end-to-end latency on loopback: operator publish -> bridge receipt of the first
    /// plan that used the sample, p50/p99 per loop rate.
    BenchLatency {
        /// Print the figures as one JSON object on the last line.
        #[arg(long)]
        json: bool,
        /// Loop rates (Hz), comma separated.
        #[arg(long, value_delimiter = ',', default_value = "50,500")]
        rates: Vec<f64>,
        /// Streaming time per rate (s).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// What starts the cycles, comma separated: `samples` (a cycle per fresh sample),
        /// `timer` (fixed rate); each is measured at each rate.
        #[arg(long, value_delimiter = ',', default_value = "samples,timer")]
        triggers: Vec<String>,
    },
    #[cfg(feature = "tools")]
    /// Time the full control cycle on synthetic operator data (estimation, identification,
    /// optimisation with a boundary and a moving edge, IK of the horizon).
    Bench {
        /// Print the figures as one JSON object on the last line.
        #[arg(long)]
        json: bool,
        /// Control cycles to run.
        #[arg(long, default_value_t = 3000)]
        cycles: usize,
        /// Loop rate (Hz).
        #[arg(long, default_value_t = 50.0)]
        rate: f64,
        /// The simulated operator's sample rate (Hz, at least the loop rate; default the
        /// loop rate).
        #[arg(long)]
        sample_rate: Option<f64>,
        /// Simulated operator seed.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Skills estimated every cycle: line, wave, cycloid, then twins of them (up to 12).
        #[arg(long, default_value_t = 3)]
        skills: usize,
        /// Put the two learned skills (figure8, zigzag, from a simulated expert) after the
        /// built-ins, before the twins.
        #[arg(long)]
        learned: bool,
        /// The shared plans' timing law: underlying (the paper's) or path (constant speed
        /// along the pattern); default the configuration's (`underlying`).
        #[arg(long, value_enum)]
        velocity_profile: Option<ProfileArg>,
        /// A service configuration file layered over the defaults, as `service run --config`:
        /// the cycles run with its `[mpc]` settings (the skills come from --skills).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run the cycles back to back instead of one per period (faster, but each waits for
        /// the previous cycle's background search, which real time leaves a period to finish).
        #[arg(long)]
        unpaced: bool,
        /// A keep-out zone in the operator's way, as `service demo --keep-out`: a polygon's
        /// vertices x1,y1,x2,y2,... in board coordinates (m), kept 10 mm away from.
        #[arg(long, value_delimiter = ',', value_name = "X1,Y1,X2,Y2,...")]
        keep_out: Vec<f64>,
    },
    #[cfg(feature = "tools")]
    /// Skills as data: `skill learn` fits a periodic skill to a recorded demonstration.
    #[command(subcommand)]
    Skill(SkillCommand),
    #[cfg(feature = "tools")]
    /// Reproduce the paper's experiments (IV-B to IV-E) and a latency sweep in simulation.
    Eval(service::eval::EvalArgs),
    #[cfg(feature = "tools")]
    /// Relay TCP connections with delay, jitter and loss (a bad long link, for tests);
    /// SIGUSR1 cuts the link, SIGUSR2 restores it.
    Relay(service::relay::RelayArgs),
    /// A zenoh router for a site (router mode; endpoints from the zenoh file or the flags).
    Router(service::router::RouterArgs),
    /// Write a plan signing key pair into DIR: the private key for the service's
    /// `security.plan_signing_key`, the public key for every bridge's `--plan-key`.
    Keygen {
        /// Directory (created if missing; existing keys are never overwritten).
        #[arg(default_value_os_t = service::security::default_key_dir())]
        dir: PathBuf,
    },
    /// Feed a recording back through the controller: report the first divergence from the
    /// recorded plans and status, or "identical". With --config, a what-if run: the recorded
    /// configuration with FILE layered over it, and a summary of what changed. Exit 0 when
    /// identical (or with --config), 1 on a divergence, 2 on an error.
    Replay {
        /// The MCAP recording (`service run --record`, `service demo`).
        session: PathBuf,
        /// A partial TOML layered over the recorded configuration.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Check a deployment: print the effective zenoh session (mode, listeners, connections,
    /// TLS, access control, overrides), the plan signing and warnings; exit 2 if `run` would
    /// not start.
    Doctor {
        /// The configuration `run --config` would use.
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

#[cfg(feature = "tools")]
#[derive(Subcommand)]
enum SkillCommand {
    /// Learn a periodic skill from a demonstration (.csv of joystick samples or a .mcap
    /// recording) and write it as a skill file for `skills = ["file:…"]`.
    Learn(service::learn::LearnArgs),
}

fn load_config(path: Option<&PathBuf>) -> Result<ServiceConfig, String> {
    let text = match path {
        Some(p) => {
            std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?
        }
        None => DEFAULT_TOML.to_owned(),
    };
    let origin = path.map_or("the default configuration".to_owned(), |p| {
        p.display().to_string()
    });
    ServiceConfig::from_toml(&text).map_err(|e| format!("{origin}: {e}"))
}

fn init_logs() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).try_init();
}

fn run(config: Option<PathBuf>, record: Option<PathBuf>, foxglove: Option<String>) -> ExitCode {
    let cfg = match load_config(config.as_ref()) {
        Ok(cfg) => ServiceConfig {
            foxglove: foxglove.or(cfg.foxglove.clone()),
            ..cfg
        },
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    init_logs();
    let rt = match service::async_runtime(true) {
        Ok(rt) => rt,
        Err(code) => return code,
    };
    rt.block_on(async move {
        let node = match service::node::ServiceNode::start(cfg, record).await {
            Ok(node) => node,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        };
        service::node::shutdown_signal().await;
        tracing::info!("shutting down");
        match node.shutdown().await {
            Ok(summary) => {
                tracing::info!(
                    cycles = summary.cycles,
                    overruns = summary.overruns,
                    accepted = summary.inputs_accepted,
                    rejected = summary.inputs_rejected,
                    recorded = summary.recorded,
                    "stopped"
                );
                if summary.unrecorded > 0 {
                    tracing::warn!(
                        unrecorded = summary.unrecorded,
                        "refused inputs left out of the recording (a flood: over a megabyte a \
                         second of refused payloads, or faster than the disk); counted in the \
                         status and the journal"
                    );
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error during shutdown: {e}");
                ExitCode::FAILURE
            }
        }
    })
}

fn replay(session: &std::path::Path, config: Option<&std::path::Path>, json: bool) -> ExitCode {
    let read = |p: &std::path::Path| {
        std::fs::read(p).map_err(|e| format!("cannot read {}: {e}", p.display()))
    };
    let inputs = read(session).and_then(|bytes| {
        let over = config
            .map(|c| read(c).map(|b| String::from_utf8_lossy(&b).into_owned()))
            .transpose()?;
        Ok((bytes, over))
    });
    let report = inputs.and_then(|(bytes, over)| {
        service::replay::replay(&bytes, over.as_deref())
            .map_err(|e| format!("{}: {e}", session.display()))
    });
    match report {
        Ok(report) => {
            if json {
                println!("{}", service::replay::to_json(&report));
            } else {
                print!("{}", service::replay::render(&report));
            }
            if report.identical() || config.is_some() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

#[cfg(feature = "tools")]
fn bench_latency(json: bool, rates: Vec<f64>, seconds: f64, triggers: Vec<String>) -> ExitCode {
    use service::config::Trigger;
    let mut modes = Vec::new();
    for t in &triggers {
        match t.as_str() {
            "samples" => modes.push(Trigger::Samples),
            "timer" => modes.push(Trigger::Timer),
            other => {
                eprintln!("error: --triggers takes `samples` and `timer`, got `{other}`");
                return ExitCode::from(2);
            }
        }
    }
    if rates.is_empty()
        || rates
            .iter()
            .any(|r| !(r.is_finite() && *r > 0.0 && *r <= 2000.0))
        || !(seconds.is_finite() && seconds > 0.0)
    {
        eprintln!("error: --rates must be in (0, 2000] Hz and --seconds positive");
        return ExitCode::from(2);
    }
    let rt = match service::async_runtime(true) {
        Ok(rt) => rt,
        Err(code) => return code,
    };
    let mut figures = Vec::new();
    for (rate, trigger) in rates
        .iter()
        .flat_map(|&r| modes.iter().map(move |&t| (r, t)))
    {
        match rt.block_on(service::latency_bench::measure(rate, trigger, seconds)) {
            Ok(f) => {
                println!(
                    "{:>6.0} Hz {:<7}: {} samples, {} matched, latency p50 {:.2} ms p99 {:.2} ms max {:.2} ms min {:.3} ms (plan hop min {:.3} ms; cycle p50 {:.2} ms p99 {:.2} ms, {} overruns, {:.0} % shared)",
                    f.rate_hz, format!("{trigger:?}").to_lowercase(), f.samples_sent, f.samples_matched,
                    f.e2e_ms_p50, f.e2e_ms_p99, f.e2e_ms_max, f.e2e_ms_min, f.transport_ms_min,
                    f.cycle_p50_ms, f.cycle_p99_ms, f.overruns, 100.0 * f.shared_fraction
                );
                let st = &f.stages;
                println!(
                    "{:>18}  stages p50 / p99 (ms, {} samples): sample hop {:.2} / {:.2}, service {:.2} / {:.2}, plan hop {:.2} / {:.2}",
                    "", st.n, st.sample_hop_ms[0], st.sample_hop_ms[1], st.service_ms[0],
                    st.service_ms[1], st.plan_hop_ms[0], st.plan_hop_ms[1]
                );
                figures.push(f);
            }
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    if json {
        println!("{}", serde_json::json!({ "end_to_end_latency": figures }));
    }
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            config,
            record,
            foxglove,
        } => run(config, record, foxglove),
        Command::Replay {
            session,
            config,
            json,
        } => replay(&session, config.as_deref(), json),
        Command::PrintConfig { config } => match load_config(config.as_ref()) {
            Ok(cfg) => {
                print!("{}", cfg.to_toml());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(2)
            }
        },
        #[cfg(feature = "tools")]
        Command::BenchLatency {
            json,
            rates,
            seconds,
            triggers,
        } => bench_latency(json, rates, seconds, triggers),
        #[cfg(feature = "tools")]
        Command::Eval(args) => service::eval::main(args),
        #[cfg(feature = "tools")]
        Command::Skill(SkillCommand::Learn(args)) => service::learn::main(args),
        #[cfg(feature = "tools")]
        Command::Relay(args) => service::relay::main(args),
        Command::Router(args) => {
            init_logs();
            service::router::main(args)
        }
        #[cfg(feature = "tools")]
        Command::Demo(args) => service::demo::main(args),
        Command::Keygen { dir } => service::security::keygen(&dir),
        Command::Doctor { config } => service::security::doctor(load_config(config.as_ref())),
        #[cfg(feature = "tools")]
        Command::Bench {
            json,
            cycles,
            rate,
            sample_rate,
            seed,
            skills,
            learned,
            velocity_profile,
            config,
            unpaced,
            keep_out,
        } => {
            let keep_out = match service::demo::keep_out_flag(&keep_out) {
                Ok(zones) => zones,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            // Without --config, the core's defaults, as before there was a flag.
            let mut mpc = match config {
                None => control_core::mpc::MpcConfig::default(),
                Some(path) => match load_config(Some(&path)) {
                    Ok(c) => c.mpc,
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(2);
                    }
                },
            };
            if let Some(p) = velocity_profile {
                mpc.velocity_profile = p.into();
            }
            bench(
                json,
                service::bench::BenchSettings {
                    cycles,
                    rate_hz: rate,
                    sample_rate_hz: sample_rate,
                    seed,
                    skills,
                    learned,
                    mpc,
                    paced: !unpaced,
                    keep_out,
                },
            )
        }
    }
}

/// `--velocity-profile`.
#[cfg(feature = "tools")]
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum ProfileArg {
    Underlying,
    Path,
}

#[cfg(feature = "tools")]
impl From<ProfileArg> for control_core::profile::VelocityProfile {
    fn from(p: ProfileArg) -> Self {
        match p {
            ProfileArg::Underlying => Self::Underlying,
            ProfileArg::Path => Self::Path,
        }
    }
}

#[cfg(feature = "tools")]
fn bench(json: bool, settings: service::bench::BenchSettings) -> ExitCode {
    let (cycles, rate) = (settings.cycles, settings.rate_hz);
    if cycles == 0 || !(rate.is_finite() && rate > 0.0 && rate <= 10_000.0) {
        eprintln!("error: --cycles must be positive and --rate in (0, 10000] Hz");
        return ExitCode::from(2);
    }
    if let Some(r) = settings.sample_rate_hz {
        if !(r.is_finite() && r >= rate && r <= 10_000.0) {
            eprintln!("error: --sample-rate must be in [--rate, 10000] Hz, got {r}");
            return ExitCode::from(2);
        }
    }
    if let Err(e) = service::bench::skill_set(settings.skills, settings.learned) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    match service::bench::run(&settings) {
        Ok(report) => {
            println!("{}", service::bench::describe(&report));
            let signing = match service::security::signing_cost(cycles.min(3000)) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            };
            println!(
                "  plan signing ({} B plan)  sign p50 {:.1} µs p99 {:.1} µs, verify p50 {:.1} µs p99 {:.1} µs",
                signing.plan_bytes, signing.sign_us_p50, signing.sign_us_p99,
                signing.verify_us_p50, signing.verify_us_p99
            );
            if json {
                let mut value = serde_json::to_value(&report).unwrap_or_default();
                value["signing"] = serde_json::to_value(&signing).unwrap_or_default();
                println!("{value}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
