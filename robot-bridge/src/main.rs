//! The `robot-bridge` command: joint plans from zenoh to a KUKA LWR over FRI 1.x
//! (`--fri ADDR:PORT`), or to the built-in simulated controller over loopback UDP (`--sim`).
//! Only plans signed by the service's key (`--plan-key`) are executed; `--check` prints what
//! the bridge would do (session, listeners, TLS, access control, plan signing) and exits.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{ArgGroup, Parser, ValueEnum};
use proto::keys::RobotKeys;
use proto::net::{NetArgs, ResolvedNet, ATTACHED_DEFAULTS};
use proto::signing::{choose_key, load_key, KeyChoice, PlanKey};
use robot_bridge::bridge::BridgeConfig;
use robot_bridge::fri::{CmdFlags, KrlRequest};
use robot_bridge::link::SimFaults;
use robot_bridge::node::{FriTarget, NodeOptions, DEFAULT_STATE_EVERY, DEFAULT_STATUS_PERIOD_MS};
use robot_bridge::safety::SafetyConfig;
use robot_bridge::sim::SimConfig;

#[derive(Parser, Debug)]
#[command(
    name = "robot-bridge",
    version,
    about = "Joint plans to KUKA LWR commands over FRI 1.x, with a safety layer",
    group(ArgGroup::new("link").required(true).args(["fri", "sim"]))
)]
struct Cli {
    /// Act as the FRI remote on this local address (the controller sends its measurements here),
    /// e.g. 0.0.0.0:49938.
    #[arg(long, value_name = "ADDR:PORT")]
    fri: Option<SocketAddr>,
    /// The controller's (KRC's) IP address: FRI datagrams from any other host are dropped
    /// (`fri/foreign_source`). Default: the source of the measurements while the link is up.
    #[arg(long, value_name = "IP", requires = "fri")]
    fri_controller: Option<std::net::IpAddr>,
    /// Drive the built-in simulated LWR controller over loopback UDP instead of a robot.
    #[arg(long)]
    sim: bool,
    /// Robot id (the second chunk of every key).
    #[arg(long, default_value = "lwr")]
    robot_id: String,
    #[command(flatten)]
    net: NetArgs,
    /// The service's public plan key (SPKI PEM; repeatable during a key rotation). Required
    /// when deployed (a zenoh file, or endpoints beyond loopback); on loopback the default is
    /// the per-user development key (`proto::signing::dev_key_path`).
    #[arg(long, value_name = "FILE")]
    plan_key: Vec<PathBuf>,
    /// Print the effective session (mode, listeners, connections, TLS, access control) and
    /// the plan signing, then exit: 0 if the bridge would start, 2 if not.
    #[arg(long)]
    check: bool,
    /// Cycle time (ms) of the simulated controller, and the nominal cycle until the controller
    /// reports its own; in [1, 100].
    #[arg(long, default_value_t = 1e3 * SimConfig::default().cycle_time)]
    cycle_ms: f64,
    /// How to ask the KRL program for command mode: `int:INDEX:REQUEST:IDLE` (intData[INDEX])
    /// or `bool:BIT` (boolData bit). Default: the bridge's (intData[1], 1 to request, 0 idle).
    #[arg(long, value_parser = parse_krl)]
    krl: Option<KrlRequest>,
    /// Control strategy the commands are for. Default: the bridge's (position).
    #[arg(long, value_enum)]
    control: Option<Control>,
    /// Cycles from a measurement to the controller reaching the answered target.
    #[arg(long, default_value_t = BridgeConfig::default().lead_cycles)]
    lead_cycles: f64,
    /// Margin kept inside the joint position limits (deg). Default: the bridge's (0.5°).
    #[arg(long)]
    margin_deg: Option<f64>,
    /// Silence (ms) after which the FRI link counts as lost.
    #[arg(long, default_value_t = 1e3 * BridgeConfig::default().link_timeout_s)]
    link_timeout_ms: f64,
    /// Publish JointState every this many FRI cycles.
    #[arg(long, default_value_t = DEFAULT_STATE_EVERY)]
    state_every: u32,
    /// Period (ms) of the bridge status.
    #[arg(long, default_value_t = DEFAULT_STATUS_PERIOD_MS)]
    status_period_ms: u64,
    /// Run the FRI thread (and the simulated controller, one higher, on the same CPU) under
    /// SCHED_FIFO with this priority and lock the process's memory (1-99; needs CAP_SYS_NICE
    /// and CAP_IPC_LOCK, e.g. root). Recommended at a 2 ms cycle.
    #[arg(long, value_name = "1-99")]
    rt_priority: Option<i32>,
    /// With `--sim`: on SIGUSR1 the simulated controller ignores the bridge's answers for this
    /// long (ms), which forces it to fall back to monitor mode (fault drills, the soak).
    #[arg(long, default_value_t = 300.0, value_parser = blackout_ms)]
    sim_blackout_ms: f64,
    /// Stop gracefully after this many seconds (demos, tests); default: run until signalled.
    #[arg(long)]
    duration_s: Option<f64>,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Control {
    Position,
    JointImpedance,
}

fn parse_krl(s: &str) -> Result<KrlRequest, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let bad = || format!("`{s}`: expected int:INDEX:REQUEST:IDLE or bool:BIT (indices 0-15)");
    match parts.as_slice() {
        ["int", i, r, d] => {
            let (i, r, d) = (
                i.parse().map_err(|_| bad())?,
                r.parse().map_err(|_| bad())?,
                d.parse().map_err(|_| bad())?,
            );
            KrlRequest::int(i, r, d).ok_or_else(bad)
        }
        ["bool", b] => KrlRequest::bool(b.parse().map_err(|_| bad())?).ok_or_else(bad),
        _ => Err(bad()),
    }
}

fn blackout_ms(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (1.0..=60_000.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}`: expected a time in [1, 60000] ms")),
    }
}

/// With the simulated controller, a blackout of its answers on every SIGUSR1 (never returns).
async fn forced_fallbacks(faults: SimFaults, blackout: Duration) {
    #[cfg(unix)]
    if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::user_defined1())
    {
        while s.recv().await.is_some() {
            tracing::warn!(
                "SIGUSR1: the simulated controller ignores answers for {} ms (a forced fallback)",
                blackout.as_millis()
            );
            faults.blackout(blackout);
        }
    }
    let _ = (faults, blackout);
    std::future::pending::<()>().await
}

/// The node's options, with the trusted plan keys already loaded ([`plan_keys`]).
fn options(cli: &Cli, plan_keys: Vec<PlanKey>) -> Result<NodeOptions, String> {
    let robot = RobotKeys::new(&cli.robot_id).map_err(|e| e.to_string())?;
    if !(1.0..=100.0).contains(&cli.cycle_ms) {
        return Err(format!("--cycle-ms {} is outside [1, 100]", cli.cycle_ms));
    }
    if cli.state_every == 0 || cli.status_period_ms == 0 {
        return Err("--state-every and --status-period-ms must be positive".into());
    }
    if let Some(p) = cli.rt_priority {
        if !(1..=99).contains(&p) {
            return Err(format!("--rt-priority {p} is outside 1-99"));
        }
    }
    if let Some(d) = cli.duration_s {
        if !(d.is_finite() && d > 0.0) {
            return Err(format!("--duration-s {d} must be positive"));
        }
    }
    let cycle_time = cli.cycle_ms / 1000.0;
    let defaults = BridgeConfig::default();
    let core = BridgeConfig {
        krl: cli.krl.unwrap_or(defaults.krl),
        cmd_flags: match cli.control {
            None => defaults.cmd_flags,
            Some(Control::Position) => CmdFlags::JOINT_POSITION,
            Some(Control::JointImpedance) => CmdFlags::JOINT_IMPEDANCE,
        },
        safety: SafetyConfig {
            position_margin: cli
                .margin_deg
                .map_or(defaults.safety.position_margin, f64::to_radians),
            cycle_time,
            ..defaults.safety
        },
        lead_cycles: cli.lead_cycles,
        link_timeout_s: cli.link_timeout_ms / 1000.0,
        controller: cli.fri_controller,
        ..defaults
    };
    core.validate()
        .map_err(|e| format!("bridge configuration: {e}"))?;
    let target = match (cli.fri, cli.sim) {
        (Some(addr), false) => FriTarget::Robot(addr),
        (None, true) => {
            let sim = SimConfig {
                cycle_time,
                answer_deadline: cycle_time,
                krl_request: core.krl,
                ..SimConfig::default()
            };
            sim.validate()
                .map_err(|e| format!("simulated controller: {e}"))?;
            FriTarget::Sim(Box::new(sim))
        }
        _ => return Err("give exactly one of --fri ADDR:PORT and --sim".into()),
    };
    let net = cli.net.net_config();
    Ok(NodeOptions {
        core,
        state_every: cli.state_every,
        status_period: Duration::from_millis(cli.status_period_ms),
        rt_priority: cli.rt_priority,
        ..NodeOptions::new(robot, net, target, plan_keys)
    })
}

/// The trusted plan keys (`proto::signing::choose_key`'s rule) and where they came from.
fn plan_keys(cli: &Cli, net: &ResolvedNet) -> Result<(Vec<KeyChoice>, Vec<PlanKey>), String> {
    let choices = if cli.plan_key.is_empty() {
        vec![choose_key(None, net, "--plan-key FILE").map_err(|e| e.to_string())?]
    } else {
        cli.plan_key
            .iter()
            .map(|p| KeyChoice::File(p.clone()))
            .collect()
    };
    let keys = choices
        .iter()
        .map(|c| load_key(c).map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    Ok((choices, keys))
}

/// `--check`: what the bridge would do, one fact a line.
fn check(cli: &Cli) -> ExitCode {
    let resolved = match cli.net.net_config().resolve(&ATTACHED_DEFAULTS) {
        Ok((_, r)) => r,
        Err(e) => {
            println!("session       REFUSED: {e}");
            return ExitCode::from(2);
        }
    };
    for line in resolved.report() {
        println!("{line}");
    }
    let keys = match plan_keys(cli, &resolved) {
        Ok((choices, keys)) => {
            for (c, k) in choices.iter().zip(&keys) {
                println!("plan signing  on: trusts key {} ({c})", k.fingerprint());
            }
            Some(keys)
        }
        Err(e) => {
            println!("plan signing  REFUSED: {e}");
            None
        }
    };
    // The other options are checked whatever the keys did (each refusal said once).
    let options_ok = match options(cli, keys.clone().unwrap_or_default()) {
        Ok(_) => true,
        Err(e) => {
            println!("options       REFUSED: {e}");
            false
        }
    };
    ResolvedNet::verdict(keys.is_some() && options_ok)
}

/// The session resolved (`proto::net`), then the trusted plan keys, then the options.
fn startup(cli: &Cli) -> Result<NodeOptions, String> {
    let (_, resolved) = cli
        .net
        .net_config()
        .resolve(&ATTACHED_DEFAULTS)
        .map_err(|e| e.to_string())?;
    let (_, keys) = plan_keys(cli, &resolved)?;
    options(cli, keys)
}

async fn shutdown_signal(duration: Option<f64>) {
    let timer = async {
        match duration {
            Some(d) => tokio::time::sleep(Duration::from_secs_f64(d)).await,
            None => std::future::pending().await,
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = timer => {}
        _ = term => {}
        _ = tokio::signal::ctrl_c() => {}
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.check {
        return check(&cli);
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "robot_bridge=info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let options = match startup(&cli) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let faults = options.sim_faults.clone();
    let blackout = Duration::from_secs_f64(cli.sim_blackout_ms * 1e-3);
    let sim = cli.sim;
    let result = runtime.block_on(async move {
        if sim {
            tokio::spawn(forced_fallbacks(faults, blackout));
        }
        robot_bridge::node::run(options, shutdown_signal(cli.duration_s)).await
    });
    match result {
        Ok(report) => {
            let s = &report.link.status;
            let l = &report.link.latency;
            eprintln!(
                "answers {} (dropped datagrams {}), answer latency mean {:.0} µs max {:.0} µs, \
                 plans accepted {} rejected {} dropped {}",
                s.counters.answers,
                s.counters.total_dropped(),
                l.mean_s * 1e6,
                l.max_s * 1e6,
                s.plan_counters.accepted,
                s.plan_counters.total_rejected(),
                report.plans_dropped_full
            );
            if let Some(sim) = &report.sim {
                let st = &sim.snapshot.stats;
                eprintln!(
                    "simulated controller: cycles {}, misses {}, faults {}",
                    sim.snapshot.cycles, st.miss_counter, sim.snapshot.counters.faults
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
