//! The demo's measures, from its MCAP recording read back (and the nodes' own reports).
//!
//! Time axis: session time `τ = t − t_op`, `t_op` the operator stream's start, estimated from
//! the recorded samples as `min_k (stamp_k − (seq_k − 1)/R)` (sample `seq` is due at
//! `(seq − 1)/R` unless the stream skipped a grid point, which only makes the term larger). The
//! tracker's scenario time is found the same way. Every node stamps with the same machine
//! clock, so stamps of different nodes compare directly.
//!
//! - **Executed trajectory**: every recorded `JointState.q_measured` through the one LWR model
//!   (`control_core::lwr::LwrModel::fk`) into board coordinates of the tracked board frame.
//! - **Direct control**: the board path the operator's raw commands draw if the robot followed
//!   them exactly — `x ← x + h_k (τ_{k+1} − τ_k)` over the recorded samples, from the
//!   configured start point (where the service's plans, and the arm, start).
//! - **Violations** of the executed trajectory against the true world (the tracker's scenario
//!   at its own time): outside the tracker's board, or closer to the moving edge than its
//!   margin, by more than `simulation::experiments::metrics::VIOLATION_TOL`; counted in
//!   service cycles (a cycle violates when any robot sample in it does), as `service eval` does
//!   (`Safety::of`).
//! - **Switch and identification**: the service's statuses as a `SessionTrace` (fields the
//!   demo does not measure are zero), the truth from the operator script's command switch
//!   times; `recognised_at` gives the time from which every shared cycle chooses the cycloid,
//!   reported relative to the scheduled switch; `settled_identification` with the estimation
//!   window `t_w` excludes the first `t_w` after each true switch and after each entry into
//!   shared control (the window then holds one skill's data only) — the same rule as
//!   `service eval`.
//!
//! Contract: pure given the recording's bytes; a recording that lacks what the measures need
//! is an error naming what is missing.

use std::collections::BTreeMap;
use std::path::Path;

use control_core::constraints::{Environment, Obstacle};
use control_core::lwr::LwrModel;
use control_core::mpc::{Assist, Mode};
use control_core::optimize::PlanStatus;
use operator_client::script::ScriptConfig;
use operator_client::stream::TrackerOptions;
use operator_client::tracker::TrackerScene;
use proto::keys::{RobotKeys, Stream};
use proto::v1;
use proto::Message;
use robot_bridge::fri::State;
use robot_bridge::node::NodeReport;
use robot_bridge::plan::PlanRejection;
use robot_bridge::sim::Transition;
use serde::Serialize;
use simulation::experiments::metrics::{
    recognised_at, settled_identification, Safety, VIOLATION_TOL,
};
use simulation::experiments::{CycleRecord, Delays, SessionTrace};
use simulation::operator_model::SimOperator;

use super::progress::mode_name;
use crate::bench::Percentiles;
use crate::config::ServiceConfig;
use crate::node::rejected_topic;

/// Joints still moving less than this (rad) over [`REST_WINDOW_S`] count as at rest.
const REST_TOLERANCE_RAD: f64 = 1e-4;
/// The end of the recording looked at for rest (s).
const REST_WINDOW_S: f64 = 0.25;
/// Time after a return to command mode in which the arm rejoins the plan (s).
const RECOVERY_S: f64 = 1.0;

/// The messages of a demo recording, decoded, in recording order.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// Messages per channel topic.
    pub channels: BTreeMap<String, u64>,
    pub statuses: Vec<v1::ControllerStatus>,
    pub plans: u64,
    pub joint_states: Vec<v1::JointState>,
    pub joystick: Vec<v1::JoystickSample>,
    pub obstacles: Vec<v1::ObstacleUpdate>,
    pub board_poses: u64,
    pub rejected: Vec<v1::RejectedInput>,
}

fn decode<M: Message + Default>(topic: &str, data: &[u8]) -> Result<M, String> {
    M::decode(data).map_err(|e| format!("recording: a message on {topic} does not decode: {e}"))
}

impl Recording {
    /// Reads the MCAP file at `path` (the streams of robot `keys`).
    pub fn read(path: &Path, keys: &RobotKeys) -> Result<Self, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("reading {}: {e}", path.display()))?;
        Self::parse(&bytes, keys).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Decodes an MCAP recording.
    pub fn parse(bytes: &[u8], keys: &RobotKeys) -> Result<Self, String> {
        let key = |s: Stream| keys.stream(s);
        let (status, plan, state, joystick, obstacles, pose, rejected) = (
            key(Stream::Status),
            key(Stream::JointPlan),
            key(Stream::JointState),
            key(Stream::Joystick),
            key(Stream::Obstacles),
            key(Stream::BoardPose),
            rejected_topic(keys),
        );
        let mut rec = Recording::default();
        let stream =
            mcap::MessageStream::new(bytes).map_err(|e| format!("not an MCAP file: {e}"))?;
        for message in stream {
            let m = message.map_err(|e| format!("damaged MCAP: {e}"))?;
            let topic = m.channel.topic.as_str();
            *rec.channels.entry(topic.to_owned()).or_default() += 1;
            let data = &m.data[..];
            if topic == status {
                rec.statuses.push(decode(topic, data)?);
            } else if topic == plan {
                rec.plans += 1;
            } else if topic == state {
                rec.joint_states.push(decode(topic, data)?);
            } else if topic == joystick {
                rec.joystick.push(decode(topic, data)?);
            } else if topic == obstacles {
                rec.obstacles.push(decode(topic, data)?);
            } else if topic == pose {
                rec.board_poses += 1;
            } else if topic == rejected {
                rec.rejected.push(decode(topic, data)?);
            }
        }
        Ok(rec)
    }
}

/// What the measures need to know about the session besides the recording.
#[derive(Clone, Debug)]
pub struct Context {
    /// The service's skills, in its order.
    pub skills: Vec<String>,
    pub assist: Assist,
    /// The world: the tracker's board, board frame and moving edge.
    pub scene: TrackerScene,
    /// Where the plans (and the arm) start, board coordinates.
    pub start: [f64; 2],
    /// Identification settling time: the estimation window `t_w` (s).
    pub settle_s: f64,
    /// Scheduled switch times of the script (session time, s).
    pub switches: Vec<f64>,
    /// When the operator's commands switch (scheduled switch + reaction lag), session time.
    pub command_switches: Vec<f64>,
    /// The skill meant in each segment of the script.
    pub script_skills: Vec<String>,
    pub operator_rate_hz: f64,
    pub tracker_rate_hz: f64,
}

impl Context {
    pub fn new(
        cfg: &ServiceConfig,
        scene: &TrackerScene,
        script: &ScriptConfig,
    ) -> Result<Self, String> {
        let operator_script = script.operator_script().map_err(|e| e.to_string())?;
        let t0 = operator_script.session_start();
        let operator = SimOperator::new(operator_script.clone()).map_err(|e| e.to_string())?;
        Ok(Self {
            skills: cfg
                .skill_set()
                .map_err(|e| e.to_string())?
                .iter()
                .map(|s| s.name().to_owned())
                .collect(),
            assist: cfg.assist,
            scene: scene.clone(),
            start: cfg.board.start,
            settle_s: cfg.mpc.estimation.window,
            switches: operator_script.segments[1..]
                .iter()
                .map(|s| s.start_s - t0)
                .collect(),
            command_switches: operator
                .command_switch_times()
                .iter()
                .map(|t| t - t0)
                .collect(),
            script_skills: operator_script
                .segments
                .iter()
                .map(|s| s.skill.name().to_owned())
                .collect(),
            operator_rate_hz: script.rate_hz,
            tracker_rate_hz: TrackerOptions::default().rate_hz,
        })
    }

    /// The skill the operator's commands mean at session time `t` (index into `skills`).
    fn truth(&self, t: f64) -> Option<usize> {
        let segment = self.command_switches.iter().filter(|&&s| s <= t).count();
        let name = self.script_skills.get(segment)?;
        self.skills.iter().position(|s| s == name)
    }
}

/// The bridge's and the simulated controller's counters at the end of the run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct BridgeFigures {
    /// Plans the bridge accepted, refused (its validation) and dropped (inbox full).
    pub plans_accepted: u64,
    pub plans_rejected: u64,
    /// The refused plans by reason (`joint_plan/…`; only reasons that occurred).
    pub plans_rejected_by_reason: BTreeMap<String, u64>,
    pub plans_dropped: u64,
    /// FRI answers the bridge sent.
    pub answers: u64,
    pub answer_latency_mean_us: f64,
    pub answer_latency_max_us: f64,
    /// Datagrams the bridge's codec dropped.
    pub datagrams_dropped: u64,
    /// Controller cycles of the simulated LWR.
    pub sim_cycles: u64,
    pub sim_answers_in_time: u64,
    /// Answers that came after their cycle's deadline or reflected an older measurement.
    pub sim_answers_late: u64,
    /// Cycles without an answer in time (the controller's `miss_counter`).
    pub sim_answers_missed: u64,
    pub sim_answers_stray: u64,
    pub sim_datagrams_rejected: u64,
    /// Forced fallbacks of the controller to monitor mode, and each one's session time (s)
    /// and fault.
    pub fallbacks_to_monitor: u64,
    pub fallbacks: Vec<FallbackFigure>,
    /// FRI state and bridge activity after the bridge stopped.
    pub final_fri_state: String,
    pub final_activity: String,
    /// The bridge left command mode at the end (the controller reports monitor mode).
    pub left_command_mode: bool,
}

impl BridgeFigures {
    pub fn of(r: &NodeReport) -> Self {
        let s = &r.link.status;
        let mut f = Self {
            plans_accepted: s.plan_counters.accepted,
            plans_rejected: s.plan_counters.total_rejected(),
            plans_rejected_by_reason: PlanRejection::ALL
                .iter()
                .map(|&why| (why.reason().to_owned(), s.plan_counters.rejected(why)))
                .filter(|(_, n)| *n > 0)
                .collect(),
            plans_dropped: r.plans_dropped_full,
            answers: s.counters.answers,
            answer_latency_mean_us: 1e6 * r.link.latency.mean_s,
            answer_latency_max_us: 1e6 * r.link.latency.max_s,
            datagrams_dropped: s.counters.total_dropped(),
            final_fri_state: format!("{:?}", s.fri_state),
            final_activity: format!("{:?}", s.activity),
            left_command_mode: s.fri_state != State::Command,
            ..Self::default()
        };
        if let Some(sim) = &r.sim {
            let c = &sim.snapshot.counters;
            f.sim_cycles = sim.snapshot.cycles;
            f.sim_answers_in_time = c.in_time;
            f.sim_answers_late = c.late;
            f.sim_answers_missed = u64::from(sim.snapshot.stats.miss_counter);
            f.sim_answers_stray = c.stray;
            f.sim_datagrams_rejected = c.rejected;
            f.fallbacks_to_monitor = c.faults;
            let transitions = &sim.snapshot.transitions;
            f.fallbacks = transitions
                .iter()
                .enumerate()
                .filter_map(|(i, (wall, t))| match t {
                    Transition::Fallback(fault) => Some(FallbackFigure {
                        wall_s: *wall,
                        resumed_wall_s: transitions[i + 1..]
                            .iter()
                            .find(|(_, t)| *t == Transition::EnteredCommand)
                            .map(|(w, _)| *w),
                        fault: format!("{fault:?}"),
                        ..FallbackFigure::default()
                    }),
                    _ => None,
                })
                .collect();
        }
        f
    }
}

/// One forced fallback of the simulated controller to monitor mode.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FallbackFigure {
    /// Session time (s) of the fallback, and of the return to command mode.
    pub at_s: f64,
    pub resumed_at_s: Option<f64>,
    #[serde(skip)]
    pub wall_s: f64,
    #[serde(skip)]
    pub resumed_wall_s: Option<f64>,
    pub fault: String,
}

/// Facts of the run that are not in the recording.
#[derive(Clone, Debug)]
pub struct RunFacts {
    pub cycles: u64,
    pub overruns: u64,
    pub inputs_accepted: u64,
    pub recorded: u64,
    pub samples_sent: u64,
    pub stream_s: f64,
    pub tracker_ticks: u64,
    pub wall_s: f64,
    pub bridge: BridgeFigures,
}

/// Constraint outcome of the executed trajectory.
#[derive(Clone, Debug, Serialize)]
pub struct Violations {
    /// Service cycles in which a robot sample left the board or came closer to the edge than
    /// its margin (by more than `tolerance_m`), over the whole recording from the tracker's
    /// start.
    pub violating_cycles: usize,
    /// Cycles that had robot samples (from the tracker's start on).
    pub cycles_checked: usize,
    /// Robot samples checked, and those violating.
    pub samples: usize,
    pub violating_samples: usize,
    /// Robot samples taken outside command mode (fallbacks, start, stop).
    pub samples_not_commanding: usize,
    /// Of those, the cycles of the operator's session, and of these the ones outside every FRI
    /// fallback and its recovery (from the fallback to `recovery_s` after the return to
    /// command mode; during a fallback the controller holds the arm still and the edge moves
    /// over it): what the control system let through while the link worked.
    pub violating_cycles_session: usize,
    pub violating_cycles_outside_fallbacks: usize,
    /// Cycles after the operator stopped (the hold and the stop).
    pub violating_cycles_after_session: usize,
    pub recovery_s: f64,
    /// Deepest violation (m).
    pub max_depth_m: f64,
    /// Smallest signed distance to the moving edge (m; the margin not subtracted).
    pub min_edge_clearance_m: Option<f64>,
    /// The margin the robot must keep from the edge (m).
    pub edge_margin_m: f64,
    /// Smallest distance inside the board (m; negative: off it).
    pub min_board_clearance_m: Option<f64>,
    pub tolerance_m: f64,
    /// The same check on the direct-control path: operator samples that violate.
    pub direct_control_violating_samples: usize,
    pub direct_control_samples: usize,
}

/// A latency distribution (ms).
#[derive(Clone, Debug, Default, Serialize)]
pub struct LatencyFigures {
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    pub samples: usize,
}

/// Everything in `metrics.json`. Field names are the JSON keys.
#[derive(Clone, Debug, Serialize)]
pub struct DemoMetrics {
    /// Length of the operator's stream (s) and of the whole run (s).
    pub duration_s: f64,
    pub wall_s: f64,
    /// Service cycles, and cycles skipped because one ran over its period.
    pub cycles: u64,
    pub overruns: u64,
    pub plans_published: u64,
    /// Plans the bridge took from the network (accepted + refused by its validation).
    pub plans_received_by_bridge: u64,
    pub plans_accepted_by_bridge: u64,
    pub plans_rejected_by_bridge: u64,
    /// Plans dropped because the bridge's inbox was full.
    pub plans_dropped_by_bridge: u64,
    pub joystick_samples_sent: u64,
    pub tracker_ticks: u64,
    pub inputs_accepted: u64,
    /// Inputs the service refused, by reason, and in total.
    pub rejected_inputs: BTreeMap<String, u64>,
    pub rejected_inputs_total: u64,
    /// Share of the session's cycles per mode.
    pub mode_shares: BTreeMap<String, f64>,
    /// The scheduled wave → cycloid switch (session time, s), and whether it fell in the session.
    pub switch_at_s: Option<f64>,
    /// When the operator's commands switch (the switch plus the operator's reaction lag).
    pub switch_commands_at_s: Option<f64>,
    pub switch_recognised: bool,
    /// From when on every shared cycle chose the cycloid (session time, s).
    pub switch_recognised_at_s: Option<f64>,
    /// `switch_recognised_at_s − switch_at_s`.
    pub switch_delay_s: Option<f64>,
    /// Share of settled shared cycles whose chosen skill is the script's (module docs).
    pub ident_accuracy: Option<f64>,
    pub ident_cycles: usize,
    pub ident_settle_s: f64,
    pub violations: Violations,
    /// Whole service cycle (status stage times) over the session (µs).
    pub cycle_us_p50: f64,
    pub cycle_us_p99: f64,
    pub cycle_us_max: f64,
    /// Plan stamp → bridge receipt (from the bridge's plan echoes; one machine clock).
    pub plan_latency: LatencyFigures,
    /// The service's own one-way delay estimates at the end (`PeerLatency`, ms).
    pub robot_delay_ms: Option<f64>,
    pub operator_delay_ms: Option<f64>,
    pub bridge: BridgeFigures,
    /// The arm moved less than 1e-4 rad in every joint over the recording's last 0.25 s.
    pub robot_at_rest_at_end: bool,
    /// At rest, in hold, and out of command mode.
    pub robot_stopped_at_end: bool,
    pub final_mode: String,
    /// Messages the service recorded, and per channel as read back.
    pub recorded_messages: u64,
    pub channels: BTreeMap<String, u64>,
}

/// The curves of the figures.
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// Robot board points over the session.
    pub executed: Vec<[f64; 2]>,
    /// The direct-control path.
    pub direct: Vec<[f64; 2]>,
    /// Closest approach of the robot to the edge: tracker time and the robot's point.
    pub closest: Option<(f64, [f64; 2])>,
    /// Per skill, `(τ, probability)` of the shared cycles.
    pub posterior: Vec<(String, Vec<[f64; 2]>)>,
    /// `(τ, µs)` of the whole cycle, and `(τ of the plan, ms)` of plan → bridge latency.
    pub cycle_us: Vec<[f64; 2]>,
    pub plan_latency_ms: Vec<[f64; 2]>,
    /// `(τ, signed distance to the edge)` of the robot samples.
    pub edge_clearance: Vec<[f64; 2]>,
    pub session_end_s: f64,
}

fn stamp(h: &Option<v1::Header>) -> Option<(f64, u64)> {
    h.as_ref()
        .filter(|h| h.stamp_s.is_finite())
        .map(|h| (h.stamp_s, h.seq))
}

/// `min_k (stamp_k − (seq_k − 1)/rate)`: when the stream's first sample was due.
fn stream_start(stamps: impl Iterator<Item = (f64, u64)>, rate: f64) -> Option<f64> {
    stamps
        .map(|(t, seq)| t - seq.saturating_sub(1) as f64 / rate)
        .reduce(f64::min)
}

fn core_mode(mode: i32) -> Mode {
    match v1::Mode::try_from(mode) {
        Ok(v1::Mode::Direct) => Mode::Direct,
        Ok(v1::Mode::Shared) => Mode::Shared,
        Ok(v1::Mode::MinimalIntervention) => Mode::MinimalIntervention,
        _ => Mode::Hold,
    }
}

fn board_clearance(env: &Environment, x: [f64; 2]) -> Option<f64> {
    env.board.map(|b| {
        (x[0] - b.min[0])
            .min(b.max[0] - x[0])
            .min(x[1] - b.min[1])
            .min(b.max[1] - x[1])
    })
}

/// The world's verdict on a board point at tracker time `tau`: violation, edge and board
/// clearance.
fn judge(scene: &TrackerScene, x: [f64; 2], tau: f64) -> (f64, Option<f64>, Option<f64>) {
    let mut env = Environment {
        board: Some(scene.bounds),
        ..scene.scenario.environment(tau)
    };
    env.obstacles
        .extend(scene.keep_out.iter().cloned().map(Obstacle::from));
    let edge = env
        .edges()
        .map(|e| e.signed_distance(x, tau).0)
        .reduce(f64::min);
    (
        env.position_violation(x, tau),
        edge,
        board_clearance(&env, x),
    )
}

fn min_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

fn percentiles_ms(mut v: Vec<f64>) -> LatencyFigures {
    let p = Percentiles::of(&mut v);
    LatencyFigures {
        p50_ms: p.p50,
        p99_ms: p.p99,
        max_ms: p.max,
        samples: p.n,
    }
}

/// Measures the session (see the module docs).
pub fn measure(
    rec: &Recording,
    ctx: &Context,
    run: &RunFacts,
) -> Result<(DemoMetrics, Series), String> {
    let t_op = stream_start(
        rec.joystick.iter().filter_map(|m| stamp(&m.header)),
        ctx.operator_rate_hz,
    )
    .ok_or("the recording holds no operator samples")?;
    let t_tracker = stream_start(
        rec.obstacles.iter().filter_map(|m| stamp(&m.header)),
        ctx.tracker_rate_hz,
    )
    .ok_or("the recording holds no obstacle updates")?;
    let end = rec
        .joystick
        .iter()
        .filter_map(|m| stamp(&m.header))
        .map(|(t, _)| t - t_op)
        .reduce(f64::max)
        .unwrap_or(0.0);
    let in_session = |t: f64| (-1e-9..=end + 1e-9).contains(&t);

    // Robot samples: session time, board point, FRI state.
    let model = LwrModel::default();
    let mut robot = Vec::with_capacity(rec.joint_states.len());
    for js in &rec.joint_states {
        let Some((t, _)) = stamp(&js.header) else {
            continue;
        };
        if js.q_measured.len() != control_core::lwr::N_JOINTS {
            continue;
        }
        let pose = model.fk(&js.q_measured).map_err(|e| e.to_string())?;
        let (x, _) = ctx.scene.frame.board_coordinates(&pose.translation.vector);
        let commanding = js.fri_state == u32::from(State::Command.to_wire());
        robot.push((t - t_op, x, &js.q_measured, commanding));
    }
    if robot.is_empty() {
        return Err("the recording holds no joint states with seven joints".into());
    }

    // The service's cycles as a session trace.
    let statuses: Vec<(f64, &v1::ControllerStatus)> = rec
        .statuses
        .iter()
        .filter_map(|s| stamp(&s.header).map(|(t, _)| (t - t_op, s)))
        .filter(|(t, _)| *t >= 0.0)
        .collect();
    if statuses.is_empty() {
        return Err("the recording holds no controller status in the session".into());
    }
    let mut cycles: Vec<CycleRecord> = statuses
        .iter()
        .map(|(t, s)| {
            let mode = core_mode(s.mode);
            let shared = mode == Mode::Shared;
            CycleRecord {
                t: *t,
                mode,
                status: if s.infeasible {
                    PlanStatus::Infeasible
                } else if s.constraints.iter().any(|c| c.active > 0) {
                    PlanStatus::Feasible
                } else {
                    PlanStatus::Unconstrained
                },
                chosen: shared
                    .then(|| ctx.skills.iter().position(|k| *k == s.chosen_skill))
                    .flatten(),
                truth: ctx.truth(*t),
                posterior: if shared {
                    ctx.skills
                        .iter()
                        .map(|k| {
                            s.skills
                                .iter()
                                .find(|p| p.skill == *k)
                                .map_or(0.0, |p| p.probability)
                        })
                        .collect()
                } else {
                    Vec::new()
                },
                command: [0.0; 2],
                intended_velocity: [0.0; 2],
                pausing: false,
                dc_position: [0.0; 2],
                intended_position: [0.0; 2],
                executed: [f64::NAN; 2],
                executed_velocity: [0.0; 2],
                plan_error: 0.0,
                plan_jump: 0.0,
                violation: 0.0,
                edge_clearance: None,
                board_clearance: None,
                sqp_iterations: 0,
                qp_solves: 0,
                estimation_iterations: 0,
                detail: Default::default(),
            }
        })
        .collect();

    // Robot samples against the true world, into their cycles.
    let mut series = Series {
        session_end_s: end,
        ..Series::default()
    };
    let (mut samples, mut violating_samples, mut monitor_samples) = (0, 0, 0);
    let mut checked = vec![false; cycles.len()];
    let mut closest: Option<(f64, f64, [f64; 2])> = None;
    for (t, x, _, commanding) in &robot {
        if in_session(*t) {
            series.executed.push(*x);
        }
        let tau = *t + t_op - t_tracker;
        let k = cycles.partition_point(|c| c.t <= *t);
        if tau < 0.0 || k == 0 {
            continue;
        }
        let (violation, edge, board) = judge(&ctx.scene, *x, tau);
        samples += 1;
        monitor_samples += usize::from(!commanding);
        violating_samples += usize::from(violation > VIOLATION_TOL);
        if let Some(d) = edge {
            series.edge_clearance.push([*t, d]);
            if closest.is_none_or(|(best, _, _)| d < best) {
                closest = Some((d, tau, *x));
            }
        }
        let c = &mut cycles[k - 1];
        checked[k - 1] = true;
        if c.executed[0].is_nan() {
            c.executed = *x;
        }
        c.violation = c.violation.max(violation);
        c.edge_clearance = min_opt(c.edge_clearance, edge);
        c.board_clearance = min_opt(c.board_clearance, board);
    }
    series.closest = closest.map(|(_, tau, x)| (tau, x));

    // Direct control: the operator's raw commands integrated from the start point.
    let mut x = ctx.start;
    let mut previous: Option<(f64, [f64; 2])> = None;
    let (mut dc_samples, mut dc_violating) = (0, 0);
    for m in &rec.joystick {
        let Some((t, _)) = stamp(&m.header) else {
            continue;
        };
        let h = crate::viz::direct_command(m);
        if let Some((t0, h0)) = previous {
            let dt = (t - t0).max(0.0);
            x = [x[0] + h0[0] * dt, x[1] + h0[1] * dt];
        }
        previous = Some((t, h));
        series.direct.push(x);
        let tau = t - t_tracker;
        if tau >= 0.0 {
            dc_samples += 1;
            dc_violating += usize::from(judge(&ctx.scene, x, tau).0 > VIOLATION_TOL);
        }
    }

    let trace = SessionTrace {
        label: "demo".into(),
        assist: ctx.assist,
        skills: ctx.skills.clone(),
        switch_times: ctx
            .command_switches
            .iter()
            .copied()
            .filter(|&s| s <= end)
            .collect(),
        delays: Delays::NONE,
        cycles,
    };
    let safety = Safety::of(&trace, 0.0);

    // Switch and identification.
    let switch_at = ctx.switches.first().copied().filter(|&s| s < end);
    let commands_at = trace.switch_times.first().copied();
    let cycloid = ctx.skills.iter().position(|s| s == "cycloid");
    let recognised = match (commands_at, cycloid) {
        (Some(c), Some(i)) => recognised_at(&trace, i, c),
        _ => None,
    };
    let (correct, counted) = settled_identification(&trace, ctx.settle_s);

    // Modes, cycle times and the posterior over the session.
    let session: Vec<&(f64, &v1::ControllerStatus)> =
        statuses.iter().filter(|(t, _)| in_session(*t)).collect();
    let mut mode_counts: BTreeMap<String, u64> = BTreeMap::new();
    for (_, s) in &session {
        *mode_counts.entry(mode_name(s.mode).to_owned()).or_default() += 1;
    }
    let n = session.len().max(1) as f64;
    let mode_shares = mode_counts
        .into_iter()
        .map(|(m, c)| (m, c as f64 / n))
        .collect();
    let mut cycle_us: Vec<f64> = session
        .iter()
        .filter_map(|(t, s)| s.times.map(|x| (*t, x.cycle_us)))
        .filter(|(_, us)| us.is_finite())
        .map(|(t, us)| {
            series.cycle_us.push([t, us]);
            us
        })
        .collect();
    let timing = Percentiles::of(&mut cycle_us);
    series.posterior = ctx
        .skills
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let pts = trace
                .cycles
                .iter()
                .filter(|c| c.mode == Mode::Shared && in_session(c.t))
                .map(|c| [c.t, c.posterior.get(i).copied().unwrap_or(f64::NAN)])
                .collect();
            (name.clone(), pts)
        })
        .collect();

    // Plan stamp → bridge receipt, once per echoed plan.
    let mut seen = std::collections::HashSet::new();
    let mut latency = Vec::new();
    for js in &rec.joint_states {
        if let Some(e) = &js.plan_echo {
            let d = e.received_s - e.origin_stamp_s;
            if d.is_finite() && seen.insert(e.origin_seq) {
                latency.push(1e3 * d);
                series
                    .plan_latency_ms
                    .push([e.origin_stamp_s - t_op, 1e3 * d]);
            }
        }
    }
    let delay_ms = |pick: fn(&v1::ControllerStatus) -> &Option<v1::PeerLatency>| {
        rec.statuses
            .iter()
            .rev()
            .find_map(|s| pick(s).filter(|l| l.samples > 0).map(|l| 1e3 * l.delay_s))
    };

    // The end: at rest, held, out of command mode.
    let last_t = robot.last().map_or(0.0, |r| r.0);
    let last_q = robot.last().map(|r| r.2.clone()).unwrap_or_default();
    let at_rest = robot
        .iter()
        .filter(|r| r.0 >= last_t - REST_WINDOW_S)
        .all(|r| {
            r.2.iter()
                .zip(&last_q)
                .all(|(a, b)| (a - b).abs() < REST_TOLERANCE_RAD)
        });
    let final_mode = rec
        .statuses
        .last()
        .map_or("none", |s| mode_name(s.mode))
        .to_owned();
    let rejected_inputs: BTreeMap<String, u64> = rec
        .statuses
        .last()
        .map(|s| {
            s.rejections
                .iter()
                .map(|r| (r.reason.clone(), r.count))
                .collect()
        })
        .unwrap_or_default();
    let mut b = run.bridge.clone();
    for f in &mut b.fallbacks {
        f.at_s = f.wall_s - t_op;
        f.resumed_at_s = f.resumed_wall_s.map(|w| w - t_op);
    }
    // Cycles of a fallback and its recovery: from the fallback until RECOVERY_S after the
    // return to command mode (the arm restarts from rest where the controller stopped it and
    // must rejoin the plan), or to the end.
    let in_recovery = |t: f64| {
        b.fallbacks
            .iter()
            .any(|f| t >= f.at_s - 1e-9 && f.resumed_at_s.is_none_or(|r| t <= r + RECOVERY_S))
    };
    let violating = |keep: &dyn Fn(f64) -> bool| {
        trace
            .cycles
            .iter()
            .filter(|c| c.violation > VIOLATION_TOL && keep(c.t))
            .count()
    };
    let violating_session = violating(&|t| in_session(t));
    let violating_outside = violating(&|t| in_session(t) && !in_recovery(t));
    let violating_after = violating(&|t| t > end + 1e-9);
    let left_command_mode = b.left_command_mode;
    let metrics = DemoMetrics {
        duration_s: run.stream_s,
        wall_s: run.wall_s,
        cycles: run.cycles,
        overruns: run.overruns,
        plans_published: rec.plans,
        plans_received_by_bridge: b.plans_accepted + b.plans_rejected,
        plans_accepted_by_bridge: b.plans_accepted,
        plans_rejected_by_bridge: b.plans_rejected,
        plans_dropped_by_bridge: b.plans_dropped,
        joystick_samples_sent: run.samples_sent,
        tracker_ticks: run.tracker_ticks,
        inputs_accepted: run.inputs_accepted,
        rejected_inputs_total: rejected_inputs.values().sum(),
        rejected_inputs,
        mode_shares,
        switch_at_s: switch_at,
        switch_commands_at_s: commands_at,
        switch_recognised: recognised.is_some(),
        switch_recognised_at_s: recognised,
        switch_delay_s: match (recognised, switch_at) {
            (Some(r), Some(s)) => Some(r - s),
            _ => None,
        },
        ident_accuracy: (counted > 0).then(|| correct as f64 / counted as f64),
        ident_cycles: counted,
        ident_settle_s: ctx.settle_s,
        violations: Violations {
            violating_cycles: safety.violating_cycles,
            cycles_checked: checked.iter().filter(|c| **c).count(),
            samples,
            violating_samples,
            violating_cycles_session: violating_session,
            violating_cycles_outside_fallbacks: violating_outside,
            violating_cycles_after_session: violating_after,
            recovery_s: RECOVERY_S,
            samples_not_commanding: monitor_samples,
            max_depth_m: safety.max_depth_m,
            min_edge_clearance_m: safety.min_edge_clearance_m,
            edge_margin_m: ctx.scene.scenario.edge_margin,
            min_board_clearance_m: safety.min_board_clearance_m,
            tolerance_m: VIOLATION_TOL,
            direct_control_violating_samples: dc_violating,
            direct_control_samples: dc_samples,
        },
        cycle_us_p50: timing.p50,
        cycle_us_p99: timing.p99,
        cycle_us_max: timing.max,
        plan_latency: percentiles_ms(latency),
        robot_delay_ms: delay_ms(|s| &s.robot),
        operator_delay_ms: delay_ms(|s| &s.operator),
        bridge: b,
        robot_at_rest_at_end: at_rest,
        robot_stopped_at_end: at_rest && left_command_mode && final_mode == "hold",
        final_mode,
        recorded_messages: run.recorded,
        channels: rec.channels.clone(),
    };
    Ok((metrics, series))
}

/// The one-line summary.
pub fn summary_line(m: &DemoMetrics) -> String {
    let pct = |x: Option<f64>| x.map_or("-".to_owned(), |v| format!("{:.0} %", 100.0 * v));
    let switch = match (m.switch_at_s, m.switch_delay_s) {
        (None, _) => "no switch in the session".to_owned(),
        (Some(_), Some(d)) => format!("switch recognised {d:.2} s after it"),
        (Some(_), None) => "switch NOT recognised".to_owned(),
    };
    format!(
        "demo {:.1} s: {} cycles, {} plans published, {} received by the bridge; shared {}; {}; \
         identification {}; violating cycles: {} in the session, {} of them outside FRI fallbacks \
         ({} fallbacks to monitor), {} after it; min edge clearance {}; cycle p50 {:.2} ms p99 {:.2} ms; plan latency p50 {:.2} ms p99 {:.2} ms; {} inputs rejected; robot {}",
        m.duration_s,
        m.cycles,
        m.plans_published,
        m.plans_received_by_bridge,
        pct(m.mode_shares.get("shared").copied()),
        switch,
        pct(m.ident_accuracy),
        m.violations.violating_cycles_session,
        m.violations.violating_cycles_outside_fallbacks,
        m.bridge.fallbacks_to_monitor,
        m.violations.violating_cycles_after_session,
        m.violations
            .min_edge_clearance_m
            .map_or("-".to_owned(), |d| format!("{:.1} mm", 1e3 * d)),
        m.cycle_us_p50 / 1e3,
        m.cycle_us_p99 / 1e3,
        m.plan_latency.p50_ms,
        m.plan_latency.p99_ms,
        m.rejected_inputs_total,
        if m.robot_stopped_at_end {
            "stopped"
        } else {
            "NOT stopped"
        }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stream_start_ignores_skipped_grid_points() {
        // seq 1..=4 at 50 Hz from t = 10, the third sample skipped a grid point (late).
        let stamps = [(10.0005, 1), (10.0204, 2), (10.0603, 3), (10.0802, 4)];
        let t0 = stream_start(stamps.into_iter(), 50.0).unwrap();
        assert!((t0 - 10.0004).abs() < 1e-9, "{t0}");
    }

    #[test]
    fn the_world_judges_the_board_and_the_edge() {
        let scene = TrackerScene::default();
        // Centre of the board, edge far left: fine.
        let (v, edge, board) = judge(&scene, [0.0, 0.0], 0.0);
        assert_eq!(v, 0.0);
        assert!(edge.unwrap() > 0.1 && board.unwrap() > 0.1);
        // Off the board on the right.
        let (v, _, board) = judge(&scene, [0.4, 0.0], 0.0);
        assert!(v > 0.1 && board.unwrap() < 0.0);
        // Left of the edge (behind it) at the start of its sweep.
        let x0 = scene.scenario.edge_sweep.0;
        let (v, edge, _) = judge(&scene, [x0 - 0.02, 0.0], 0.0);
        assert!(v > 0.02 && edge.unwrap() < 0.0);
    }
}
