//! `service demo`: the whole system in one process, on loopback, for about 40 s, then a report.
//!
//! What runs, each node with its own zenoh session on an explicit free loopback endpoint
//! (`proto::net::free_tcp_endpoint`, so a demo never meets a running service; multicast off):
//!
//! - the service ([`ServiceNode`]) on the embedded default configuration (`config/default.toml`)
//!   with only its listen endpoint changed, recording to `DIR/session.mcap`;
//! - the robot bridge (`robot_bridge::node::run`, the binary's defaults [`NodeOptions::new`])
//!   against the simulated LWR controller over FRI/UDP; the simulated arm starts at rest over
//!   the configured start point (the IK of `board.start`), as an operator would place it;
//! - the stand-in tracker (`operator_client::stream::stream_tracker`, the standard scenario's
//!   board and moving edge);
//! - the simulated operator (`operator_client::stream::stream_commands` on the scripted source
//!   of `operator_client::script`: wave, cycloid from `switch_s`, novice, `seed`).
//!
//! The session: start the service and the bridge, wait until the service hears the bridge's
//! plan echoes, start the tracker, then the operator; a progress line on stderr while the
//! operator streams; when the script ends the service holds (stale joystick), and once the
//! robot is at rest the tracker stops, the bridge brakes and leaves command mode, and the
//! service closes the recording. [`analysis`] then reads the recording back and measures;
//! [`report`] writes the figures, `report.html` and `metrics.json`.
//!
//! Contract: [`run`] returns the report or an error message (nothing panics on bad input); every
//! node it started is stopped before it returns, error or not.

mod analysis;
mod live;
mod progress;
mod report;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use control_core::constraints::{ObstacleKind, Polygon};
use control_core::ik::IkSolver;
use control_core::lwr::LwrModel;
use operator_client::script::{ScriptConfig, ScriptSource};
use operator_client::stream::StreamReport;
use operator_client::tracker::TrackerScene;
use proto::keys::RobotKeys;
use proto::net::{free_tcp_endpoint, NetConfig};
use robot_bridge::config::BridgeSettings;
use robot_bridge::node::{FriTarget, NodeOptions, NodeReport};
use tokio::sync::oneshot;

use crate::config::{ServiceConfig, DEFAULT_TOML};
use crate::node::{RunSummary, ServiceNode};
pub use analysis::{BridgeFigures, DemoMetrics, Recording};
pub use progress::ProgressMode;

/// How long to wait for a node to appear (generous: a loaded 2-core machine).
const COME_UP: Duration = Duration::from_secs(20);
/// Longest wait for the robot to come to rest after the operator stops.
const SETTLE: Duration = Duration::from_secs(6);
/// How long the demo waits for the simulated controller's command mode before the operator
/// starts anyway (`live::await_command_mode`).
const COMMAND_WAIT: Duration = Duration::from_secs(10);
/// File names in the output directory.
pub const RECORDING_FILE: &str = "session.mcap";
pub const REPORT_FILE: &str = "report.html";
pub const METRICS_FILE: &str = "metrics.json";

/// Settings of a demo run.
#[derive(Clone, Debug)]
pub struct DemoSettings {
    /// Directory for the recording, the report and `metrics.json`.
    pub out: PathBuf,
    /// Length of the operator's session (s).
    pub duration_s: f64,
    /// Seed of the simulated operator.
    pub seed: u64,
    /// When the operator switches from the wave to the cycloid (s of the session).
    pub switch_s: f64,
    /// The progress line on stderr.
    pub progress: ProgressMode,
    /// Real-time priority of the bridge's FRI thread and the simulated controller (the
    /// bridge's `--rt-priority`; none by default, as there).
    pub rt_priority: Option<i32>,
    /// Keep-out zones the tracker reports next to the edge (board coordinates).
    pub keep_out: Vec<Polygon>,
    /// Serve the live Foxglove view here (`--foxglove`, as `service run`'s).
    pub foxglove: Option<String>,
    /// A partial service configuration (TOML text) layered over the defaults (`--config`).
    pub config_layer: Option<String>,
    /// The skills the simulated operator performs in turn (`--skills`); demonstration patterns
    /// among them (`figure8`, `zigzag`) are learned first from a simulated expert and added
    /// to the service's skills.
    pub skills: Vec<String>,
}

impl Default for DemoSettings {
    /// The paper's IV-B session (the operator script's defaults): 40 s, seed 1, switch at 20 s.
    fn default() -> Self {
        let script = ScriptConfig::default();
        Self {
            out: PathBuf::from("demo-out"),
            duration_s: script.duration_s.unwrap_or(40.0),
            seed: script.seed,
            switch_s: script.switch_s,
            progress: ProgressMode::Auto,
            rt_priority: None,
            keep_out: Vec::new(),
            foxglove: None,
            config_layer: None,
            skills: script.skills,
        }
    }
}

impl DemoSettings {
    fn validate(&self) -> Result<(), String> {
        if !(self.duration_s.is_finite() && self.duration_s >= 2.0 && self.duration_s <= 600.0) {
            return Err(format!(
                "--duration {} s must be in [2, 600]",
                self.duration_s
            ));
        }
        if !(self.switch_s.is_finite() && self.switch_s > 0.0) {
            return Err(format!("--switch-s {} s must be positive", self.switch_s));
        }
        if let Some(p) = self.rt_priority {
            if !(1..=99).contains(&p) {
                return Err(format!("--rt-priority {p} is outside 1-99"));
            }
        }
        for zone in &self.keep_out {
            zone.validate().map_err(|e| format!("--keep-out: {e}"))?;
        }
        Ok(())
    }

    /// The simulated operator's script.
    pub fn script(&self) -> ScriptConfig {
        ScriptConfig {
            skills: self.skills.clone(),
            switch_s: self.switch_s,
            seed: self.seed,
            duration_s: Some(self.duration_s),
            ..ScriptConfig::default()
        }
    }
}

/// Arguments of `service demo`.
#[derive(Clone, Debug, clap::Args)]
pub struct DemoArgs {
    /// Directory for session.mcap, report.html, the SVG figures and metrics.json.
    #[arg(long, default_value_os_t = DemoSettings::default().out)]
    pub out: PathBuf,
    /// Length of the operator's session (s).
    #[arg(long, default_value_t = DemoSettings::default().duration_s)]
    pub duration: f64,
    /// Seed of the simulated operator.
    #[arg(long, default_value_t = DemoSettings::default().seed)]
    pub seed: u64,
    /// When the operator switches from the wave to the cycloid (s).
    #[arg(long, default_value_t = DemoSettings::default().switch_s)]
    pub switch_s: f64,
    /// Run the bridge's FRI thread and the simulated controller under SCHED_FIFO with this
    /// priority (1-99; needs CAP_SYS_NICE, a refusal is logged). On a loaded machine it keeps
    /// the 2 ms FRI cycle from falling back to monitor mode.
    #[arg(long, value_name = "1-99")]
    pub rt_priority: Option<i32>,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
    /// A keep-out zone the tracker reports: a polygon's vertices x1,y1,x2,y2,... in board
    /// coordinates (m), kept 10 mm away from, e.g. `0.05,-0.05,0.15,-0.05,0.15,0.05,0.05,0.05`.
    #[arg(long, value_delimiter = ',', value_name = "X1,Y1,X2,Y2,...")]
    pub keep_out: Vec<f64>,
    /// Serve the live Foxglove view on ADDR while the demo runs: PORT (on loopback) or
    /// HOST:PORT, as `service run --foxglove`.
    #[arg(long, value_name = "ADDR")]
    pub foxglove: Option<String>,
    /// A service configuration file layered over the defaults: it need only hold what it
    /// changes, e.g. `[cycle]\ntrigger = "timer"` (the network, recording and live-view keys
    /// are the demo's own).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The skills the simulated operator performs in turn, switching every --switch-s:
    /// built-in, or the demonstration patterns figure8 and zigzag, which the demo first learns
    /// from a simulated expert (skill files in --out) and adds to the service's skills.
    #[arg(long, value_delimiter = ',', default_value = "wave,cycloid")]
    pub skills: Vec<String>,
}

/// Distance the demo (and `service bench --keep-out`) keeps from a keep-out zone (m).
pub(crate) const KEEP_OUT_MARGIN_M: f64 = 0.01;

/// The keep-out zone of a `--keep-out X1,Y1,X2,Y2,...` flag (`service demo`, `service bench`):
/// one polygon, kept [`KEEP_OUT_MARGIN_M`] away from; none for an empty list.
pub fn keep_out_flag(xy: &[f64]) -> Result<Vec<Polygon>, String> {
    operator_client::tracker::keep_out_zones(xy, None, KEEP_OUT_MARGIN_M)
}

/// What a run produced.
#[derive(Clone, Debug)]
pub struct DemoReport {
    pub metrics: DemoMetrics,
    /// The HTML report.
    pub report: PathBuf,
    /// Every file written, the recording first.
    pub files: Vec<PathBuf>,
    /// The one-line summary.
    pub summary: String,
}

/// `service demo`: runs, prints the report's path and the summary; non-zero exit on error.
pub fn main(args: DemoArgs) -> ExitCode {
    let config_layer = match &args.config {
        None => None,
        Some(path) => match std::fs::read_to_string(path) {
            Ok(text) => Some(text),
            Err(e) => {
                eprintln!("error: cannot read {}: {e}", path.display());
                return ExitCode::from(2);
            }
        },
    };
    let settings = DemoSettings {
        config_layer,
        skills: args.skills,
        out: args.out,
        duration_s: args.duration,
        seed: args.seed,
        switch_s: args.switch_s,
        rt_priority: args.rt_priority,
        foxglove: args.foxglove,
        keep_out: match keep_out_flag(&args.keep_out) {
            Ok(zones) => zones,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        },
        progress: if args.quiet {
            ProgressMode::Off
        } else {
            ProgressMode::Auto
        },
    };
    // The nodes' own logs would scribble over the progress line: warnings only, unless RUST_LOG
    // (and not zenoh's notice that a peer with no one to connect to stopped scouting early).
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new("warn,zenoh::net::runtime::orchestrator=error")
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
    let runtime = match crate::async_runtime(true) {
        Ok(rt) => rt,
        Err(code) => return code,
    };
    match runtime.block_on(run(&settings)) {
        Ok(report) => {
            println!("report: {}", report.report.display());
            println!("{}", report.summary);
            if let Some(hint) = analysis::timing_hint(
                &report.metrics.bridge,
                &report.metrics.mode_shares,
                settings.rt_priority,
            ) {
                eprintln!("{hint}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The simulated arm's start: the IK of the configured start point (seeded with the preferred
/// posture), so the executed path begins where the service's plans begin.
fn start_posture(cfg: &ServiceConfig) -> Result<[f64; 7], String> {
    let frame = cfg.board.frame().map_err(|e| e.to_string())?;
    let target = frame
        .tool_target(cfg.board.start, cfg.board.standoff)
        .map_err(|e| e.to_string())?;
    let solver = IkSolver::new(LwrModel::default(), cfg.ik).map_err(|e| e.to_string())?;
    solver
        .solve(&target, &cfg.ik.preferred_posture)
        .map(|s| s.q)
        .map_err(|e| format!("no joint posture for the start point: {e}"))
}

/// The service, its configuration and what the other nodes need to join it.
struct Plant {
    cfg: ServiceConfig,
    keys: RobotKeys,
    endpoint: String,
    scene: TrackerScene,
}

/// What the live part of the session leaves behind.
struct Session {
    stream: StreamReport,
    tracker_ticks: u64,
}

/// Learns each demonstration pattern in `skills` from a simulated expert, writes its skill file
/// into `out` and adds it to the service's skills (as `file:` entries, like a user would).
fn learn_demonstrated(
    cfg: &mut ServiceConfig,
    skills: &[String],
    out: &Path,
) -> Result<(), String> {
    // A pattern the configuration already knows (by skill name, from any file) is kept.
    let known: Vec<String> = cfg
        .skill_set()
        .map_err(|e| e.to_string())?
        .iter()
        .map(|s| s.name().to_owned())
        .collect();
    for name in skills {
        if !simulation::demonstrations::NAMES.contains(&name.as_str()) || known.contains(name) {
            continue;
        }
        let file = simulation::demonstrations::learned(name).map_err(|e| e.to_string())?;
        let path = out.join(format!("{name}.toml"));
        std::fs::write(&path, file.to_toml())
            .map_err(|e| format!("writing {}: {e}", path.display()))?;
        cfg.skills.push(format!("file:{}", path.display()));
    }
    cfg.skill_set().map_err(|e| e.to_string())?;
    Ok(())
}

/// Runs the demo into `settings.out` (see the module docs).
pub async fn run(settings: &DemoSettings) -> Result<DemoReport, String> {
    settings.validate()?;
    let script = settings.script();
    // Refuse a bad script before anything starts.
    ScriptSource::new(&script).map_err(|e| format!("operator script: {e}"))?;
    std::fs::create_dir_all(&settings.out)
        .map_err(|e| format!("creating {}: {e}", settings.out.display()))?;
    let recording = settings.out.join(RECORDING_FILE);

    let endpoint = free_tcp_endpoint().map_err(|e| format!("no free loopback port: {e}"))?;
    let mut cfg = match &settings.config_layer {
        None => ServiceConfig::from_toml(DEFAULT_TOML)
            .map_err(|e| format!("the embedded default configuration: {e}"))?,
        Some(layer) => ServiceConfig::from_toml_layers(DEFAULT_TOML, layer)
            .map_err(|e| format!("--config: {e}"))?,
    };
    learn_demonstrated(&mut cfg, &settings.skills, &settings.out)?;
    cfg.net.listen = Some(vec![endpoint.clone()]);
    cfg.net.connect = Some(Vec::new());
    cfg.recording = None;
    cfg.foxglove = settings.foxglove.clone();
    let keys = RobotKeys::new(&cfg.robot_id).map_err(|e| e.to_string())?;
    // The bridge binary's defaults (`robot-bridge print-config`), the arm over the start point.
    let mut bridge_settings = BridgeSettings::default();
    bridge_settings.sim.initial_q = start_posture(&cfg)?;
    let sim = bridge_settings
        .sim_config()
        .map_err(|e| format!("the simulated controller: {e}"))?;
    let bridge_options = NodeOptions {
        rt_priority: settings.rt_priority,
        ..NodeOptions::new(
            keys.clone(),
            NetConfig::connecting(&[&endpoint]),
            FriTarget::Sim(Box::new(sim)),
            // Loopback: the service signs with the development key (proto::signing).
            vec![proto::signing::dev_key().map_err(|e| e.to_string())?],
        )
    };
    let plant = Plant {
        cfg: cfg.clone(),
        keys,
        endpoint,
        scene: TrackerScene {
            keep_out: settings.keep_out.clone(),
            ..TrackerScene::default()
        },
    };

    let started = Instant::now();
    let node = ServiceNode::start(cfg, Some(recording.clone()))
        .await
        .map_err(|e| format!("the service did not start: {e}"))?;
    let (bridge_stop, bridge_stop_rx) = oneshot::channel::<()>();
    let bridge = tokio::spawn(robot_bridge::node::run(bridge_options, async move {
        let _ = bridge_stop_rx.await;
    }));

    let session = live::drive(&node, &bridge, &plant, settings).await;

    // Shut down in order whatever happened: the bridge brakes and leaves command mode while
    // the service still records, then the service closes the recording.
    let _ = bridge_stop.send(());
    let bridge_result = match bridge.await {
        Ok(Ok(report)) => Ok(report),
        Ok(Err(e)) => Err(format!("robot bridge: {e}")),
        Err(e) => Err(format!("robot bridge task: {e}")),
    };
    let service_result = node.shutdown().await;
    let bridge_report = match (&session, bridge_result) {
        // A bridge error is the better explanation of a failed session.
        (_, Err(e)) => return Err(e),
        (_, Ok(r)) => r,
    };
    let session = session?;
    let summary = service_result.map_err(|e| format!("service shutdown: {e}"))?;
    let wall_s = started.elapsed().as_secs_f64();

    finish(
        settings,
        &plant,
        &script,
        &recording,
        Facts {
            summary,
            bridge: bridge_report,
            session,
            wall_s,
        },
    )
}

/// Everything known about the run besides the recording.
struct Facts {
    summary: RunSummary,
    bridge: NodeReport,
    session: Session,
    wall_s: f64,
}

/// Reads the recording back, measures, writes the report.
fn finish(
    settings: &DemoSettings,
    plant: &Plant,
    script: &ScriptConfig,
    recording: &Path,
    facts: Facts,
) -> Result<DemoReport, String> {
    let rec = Recording::read(recording, &plant.keys)?;
    let context = analysis::Context::new(&plant.cfg, &plant.scene, script)?;
    let run = analysis::RunFacts {
        cycles: facts.summary.cycles,
        overruns: facts.summary.overruns,
        inputs_accepted: facts.summary.inputs_accepted,
        recorded: facts.summary.recorded,
        samples_sent: facts.session.stream.published,
        stream_s: facts.session.stream.elapsed_s,
        tracker_ticks: facts.session.tracker_ticks,
        wall_s: facts.wall_s,
        bridge: BridgeFigures::of(&facts.bridge),
    };
    let (metrics, series) = analysis::measure(&rec, &context, &run)?;
    let summary = analysis::summary_line(&metrics);
    let mut files = vec![recording.to_path_buf()];
    let report = report::write(
        &settings.out,
        &metrics,
        &series,
        &context,
        &summary,
        &mut files,
    )?;
    let json = serde_json::to_string_pretty(&metrics).map_err(|e| e.to_string())?;
    let path = settings.out.join(METRICS_FILE);
    std::fs::write(&path, json + "\n").map_err(|e| format!("writing {}: {e}", path.display()))?;
    files.push(path);
    Ok(DemoReport {
        metrics,
        report,
        files,
        summary,
    })
}
