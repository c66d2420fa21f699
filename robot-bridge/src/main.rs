//! The `robot-bridge` command: joint plans from zenoh to a KUKA LWR over FRI 1.x
//! (`--fri ADDR:PORT`), or to the built-in simulated controller over loopback UDP (`--sim`).
//! Only plans signed by the service's key (`--plan-key`) are executed; `--check` prints what
//! the bridge would do (session, listeners, TLS, access control, plan signing) and exits.
//! Its settings are data (`robot_bridge::config`): the defaults, then `--config FILE`, then the
//! flags; `print-config` prints the result.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{ArgGroup, Parser, Subcommand};
use proto::keys::RobotKeys;
use proto::net::{NetArgs, NetConfig, ResolvedNet, ATTACHED_DEFAULTS};
use proto::signing::{choose_key, load_key, KeyChoice, PlanKey};
use robot_bridge::config::{BridgeSettings, Control, SettingsError};
use robot_bridge::fri::KrlRequest;
use robot_bridge::link::SimFaults;
use robot_bridge::node::{FriTarget, NodeOptions};

#[derive(Parser, Debug)]
#[command(
    name = "robot-bridge",
    version,
    about = "Joint plans to KUKA LWR commands over FRI 1.x, with a safety layer",
    group(ArgGroup::new("link").args(["fri", "sim"]))
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Sub>,
    /// TOML configuration over the defaults (`robot-bridge print-config` prints them all); the
    /// flags below override it.
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Act as the FRI remote on this local address (the controller sends its measurements here),
    /// e.g. 0.0.0.0:49938. One of --fri and --sim is needed to run.
    #[arg(long, value_name = "ADDR:PORT")]
    fri: Option<SocketAddr>,
    /// The controller's (KRC's) IP address: FRI datagrams from any other host are dropped
    /// (`fri/foreign_source`) [config: fri.controller; default: the source of the measurements
    /// while the link is up].
    #[arg(long, value_name = "IP")]
    fri_controller: Option<std::net::IpAddr>,
    /// Drive the built-in simulated LWR controller over loopback UDP instead of a robot.
    #[arg(long)]
    sim: bool,
    /// Robot id, the second chunk of every key [config: robot_id].
    #[arg(long)]
    robot_id: Option<String>,
    #[command(flatten)]
    net: NetArgs,
    /// The service's public plan key (SPKI PEM; repeatable during a key rotation) [config:
    /// plan_keys]. Required when deployed (a zenoh file, or endpoints beyond loopback); on
    /// loopback the default is the per-user development key (`proto::signing::dev_key_path`).
    #[arg(long, value_name = "FILE")]
    plan_key: Vec<PathBuf>,
    /// Print the effective session (mode, listeners, connections, TLS, access control) and
    /// the plan signing, then exit: 0 if the bridge would start, 2 if not.
    #[arg(long)]
    check: bool,
    /// Cycle time (ms) of the simulated controller, and the nominal cycle until the controller
    /// reports its own; in [1, 100] [config: fri.cycle_ms].
    #[arg(long)]
    cycle_ms: Option<f64>,
    /// How to ask the KRL program for command mode: `int:INDEX:REQUEST:IDLE` (intData[INDEX])
    /// or `bool:BIT` (boolData bit) [config: fri.krl].
    #[arg(long)]
    krl: Option<KrlRequest>,
    /// Control strategy the commands are for [config: fri.control].
    #[arg(long, value_enum)]
    control: Option<Control>,
    /// Cycles from a measurement to the controller reaching the answered target [config:
    /// fri.lead_cycles].
    #[arg(long)]
    lead_cycles: Option<f64>,
    /// Margin kept inside the joint position limits (deg) [config: safety.position_margin_rad].
    #[arg(long)]
    margin_deg: Option<f64>,
    /// Silence (ms) after which the FRI link counts as lost [config: fri.link_timeout_ms].
    #[arg(long)]
    link_timeout_ms: Option<f64>,
    /// Publish JointState every this many FRI cycles [config: node.state_every].
    #[arg(long)]
    state_every: Option<u32>,
    /// Period (ms) of the bridge status [config: node.status_period_ms].
    #[arg(long)]
    status_period_ms: Option<u64>,
    /// Run the FRI thread (and the simulated controller, one higher, on the same CPU) under
    /// SCHED_FIFO with this priority and lock the process's memory (1-99; needs CAP_SYS_NICE
    /// and CAP_IPC_LOCK, e.g. root). Recommended at a 2 ms cycle [config: node.rt_priority].
    #[arg(long, value_name = "1-99")]
    rt_priority: Option<i32>,
    /// With `--sim`: on SIGUSR1 the simulated controller ignores the bridge's answers for this
    /// long (ms), which forces it to fall back to monitor mode (fault drills, the soak)
    /// [config: sim.blackout_ms].
    #[arg(long)]
    sim_blackout_ms: Option<f64>,
    /// Stop gracefully after this many seconds (demos, tests); default: run until signalled.
    #[arg(long)]
    duration_s: Option<f64>,
}

#[derive(Subcommand, Debug)]
enum Sub {
    /// Print the configuration that would run (the defaults, then --config FILE, then the
    /// flags given before the subcommand) as TOML, and exit.
    PrintConfig,
}

/// The settings in force: the defaults, the file, then the flags; checked.
fn settings(cli: &Cli) -> Result<BridgeSettings, String> {
    let mut s = match &cli.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            BridgeSettings::from_toml(&text).map_err(|e| format!("{}: {e}", path.display()))?
        }
        None => BridgeSettings::default(),
    };
    let flags = cli.net.net_config();
    s.net = NetConfig {
        mode: flags.mode.or(s.net.mode),
        listen: flags.listen.or(s.net.listen),
        connect: flags.connect.or(s.net.connect),
        multicast_scouting: flags.multicast_scouting.or(s.net.multicast_scouting),
        zenoh_config_file: flags.zenoh_config_file.or(s.net.zenoh_config_file),
    };
    if let Some(id) = &cli.robot_id {
        s.robot_id.clone_from(id);
    }
    if !cli.plan_key.is_empty() {
        s.plan_keys = cli
            .plan_key
            .iter()
            .map(|p| p.display().to_string())
            .collect();
    }
    let f = &mut s.fri;
    f.cycle_ms = cli.cycle_ms.unwrap_or(f.cycle_ms);
    f.lead_cycles = cli.lead_cycles.unwrap_or(f.lead_cycles);
    f.link_timeout_ms = cli.link_timeout_ms.unwrap_or(f.link_timeout_ms);
    f.controller = cli.fri_controller.or(f.controller);
    f.control = cli.control.unwrap_or(f.control);
    if let Some(krl) = &cli.krl {
        f.krl = krl.to_string();
    }
    if let Some(m) = cli.margin_deg {
        s.safety.position_margin_rad = m.to_radians();
    }
    let n = &mut s.node;
    n.state_every = cli.state_every.unwrap_or(n.state_every);
    n.status_period_ms = cli.status_period_ms.unwrap_or(n.status_period_ms);
    n.rt_priority = cli.rt_priority.or(n.rt_priority);
    s.sim.blackout_ms = cli.sim_blackout_ms.unwrap_or(s.sim.blackout_ms);
    let origin = if cli.config.is_some() {
        "configuration (file and flags)"
    } else {
        "configuration (flags)"
    };
    s.validate().map_err(|e| match e {
        SettingsError::Field { field, message } => {
            let flag = FLAGS
                .iter()
                .find(|(f, _)| *f == field)
                .map_or(String::new(), |(_, flag)| format!(" ({flag})"));
            format!("{origin}: field `{field}`{flag}: {message}")
        }
        e => format!("{origin}: {e}"),
    })?;
    Ok(s)
}

/// The flag that sets each field, for the error messages.
const FLAGS: [(&str, &str); 10] = [
    ("robot_id", "--robot-id"),
    ("fri.cycle_ms", "--cycle-ms"),
    ("fri.krl", "--krl"),
    ("fri.lead_cycles", "--lead-cycles"),
    ("fri.link_timeout_ms", "--link-timeout-ms"),
    ("fri.controller", "--fri-controller"),
    ("safety.position_margin_rad", "--margin-deg"),
    ("node", "--state-every, --status-period-ms"),
    ("node.rt_priority", "--rt-priority"),
    ("sim.blackout_ms", "--sim-blackout-ms"),
];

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
fn options(cli: &Cli, s: &BridgeSettings, plan_keys: Vec<PlanKey>) -> Result<NodeOptions, String> {
    let robot = RobotKeys::new(&s.robot_id).map_err(|e| e.to_string())?;
    if let Some(d) = cli.duration_s {
        if !(d.is_finite() && d > 0.0) {
            return Err(format!("--duration-s {d} must be positive"));
        }
    }
    if cli.fri_controller.is_some() && cli.fri.is_none() {
        return Err("--fri-controller needs --fri ADDR:PORT".into());
    }
    let core = s.bridge_config().map_err(|e| e.to_string())?;
    let target = match (cli.fri, cli.sim) {
        (Some(addr), false) => FriTarget::Robot(addr),
        (None, true) => FriTarget::Sim(Box::new(s.sim_config().map_err(|e| e.to_string())?)),
        _ => return Err("give exactly one of --fri ADDR:PORT and --sim".into()),
    };
    Ok(NodeOptions {
        core,
        state_every: s.node.state_every,
        status_period: Duration::from_millis(s.node.status_period_ms),
        rt_priority: s.node.rt_priority,
        ..NodeOptions::new(robot, s.net.clone(), target, plan_keys)
    })
}

/// The trusted plan keys (`proto::signing::choose_key`'s rule) and where they came from.
fn plan_keys(
    s: &BridgeSettings,
    net: &ResolvedNet,
) -> Result<(Vec<KeyChoice>, Vec<PlanKey>), String> {
    let choices = if s.plan_keys.is_empty() {
        vec![choose_key(None, net, "--plan-key FILE").map_err(|e| e.to_string())?]
    } else {
        s.plan_keys
            .iter()
            .map(|p| KeyChoice::File(PathBuf::from(p)))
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
    let s = match settings(cli) {
        Ok(s) => s,
        Err(e) => return ResolvedNet::refused("options", e),
    };
    let resolved = match s.net.check(&ATTACHED_DEFAULTS) {
        Ok(r) => r,
        Err(code) => return code,
    };
    let keys = match plan_keys(&s, &resolved) {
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
    let options_ok = match options(cli, &s, keys.clone().unwrap_or_default()) {
        Ok(_) => true,
        Err(e) => {
            println!("options       REFUSED: {e}");
            false
        }
    };
    ResolvedNet::verdict(keys.is_some() && options_ok)
}

/// The session resolved (`proto::net`), then the trusted plan keys, then the options.
fn startup(cli: &Cli) -> Result<(NodeOptions, BridgeSettings), String> {
    let s = settings(cli)?;
    let (_, resolved) = s
        .net
        .resolve(&ATTACHED_DEFAULTS)
        .map_err(|e| e.to_string())?;
    let (_, keys) = plan_keys(&s, &resolved)?;
    Ok((options(cli, &s, keys)?, s))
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
    if let Some(Sub::PrintConfig) = cli.command {
        return match settings(&cli) {
            Ok(s) => {
                print!("{}", s.to_toml());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(2)
            }
        };
    }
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
    let (options, settings) = match startup(&cli) {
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
    let blackout = Duration::from_secs_f64(settings.sim.blackout_ms / 1e3);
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
