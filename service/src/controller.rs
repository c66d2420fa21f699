//! The service's control logic without the network: inputs with receive times in, a joint plan
//! and a status out, every cycle.
//!
//! The problem (method §6): the operator's samples are stamped in the operator's clock and
//! arrive after a delay; the plan is executed by a robot with its own clock after a further
//! delay. With the clock offsets `o_op`, `o_r` (peer − service) and one-way delays `d_op`, `d_r`
//! estimated from echoes ([`PeerClock`]), a sample stamped `τ` by the operator happened at
//!
//! ```text
//! t = τ − o_op                       (service clock)
//! ```
//!
//! and the plan, a function of absolute service time starting at the newest sample's `t_c`,
//! must reach at least
//!
//! ```text
//! t_c + lead,    lead = d_op + compute + d_r + one cycle
//! ```
//!
//! since the robot executes the plan at its own time `t_r` mapped to `t_r − o_r`, and keeps
//! executing it until the next plan arrives. `d_r` here is not the median delay but the slowest
//! plan arrival of the last few seconds ([`ArrivalWindow`]): each new plan starts (continuing the
//! previous one) only when it has surely reached the robot, so a jittery or lossy link makes
//! the robot react later, never jump between plans. Obstacles carry their stamp in the service clock
//! and a velocity; the core extrapolates them to each plan point's time. Without echoes from the
//! operator the offset comes from receipt times (`ReceiptClock`: every sample is put at
//! or before its receipt, the delay reads 0 and the status says so with `operator.samples = 0`).
//!
//! Contract: [`Controller::ingest`] decodes and validates one payload (never panics; every
//! refusal is counted by reason, `<stream>/<why>`); [`Controller::step`] runs one cycle at time
//! `now` (service clock) and returns the plan and the status to publish. Everything that varies
//! is an argument: the time, the compute-time estimate the plan's lead is made with (the shell
//! keeps it, [`ComputeEstimate`], from the durations the cycles report), and the publication
//! clock that stamps the headers; a monotonic clock is read only to report stage durations. So a
//! recording of the inputs and these arguments replays to the same plans ([`crate::replay`]). Holds: no/stale joystick input or deadman released (the core decides from
//! the sample ages and flags), and — once a tracker has been seen — stale board pose or
//! obstacles (`limits.tracker_timeout_s`); and a bridge that reports it does not command the arm
//! ("robot not commanding"; the plans restart from the measured joints when it does again, see
//! [`robot`]). Until a tracker reports, the configured board pose and
//! bounds serve. One operator holds control at a time, under a lease (see [`lease`]): the shell
//! reports liveliness with [`Controller::operator_joined`] / [`Controller::operator_left`] and
//! publishes [`Controller::take_notices`], the refusals that tell a sender why.

mod inputs;
pub(crate) mod laps;
pub mod lease;
mod operator;
mod robot;
mod status;
#[cfg(all(test, feature = "tools"))]
mod tests;
mod tracker;

use std::collections::BTreeMap;
use std::time::Instant;

use control_core::estimate::Sample;
use control_core::ik::{BoardFrame, IkSolver};
use control_core::joint_plan::JointPlanner;
use control_core::lwr::LwrModel;
use control_core::mpc::{HoldReason, Mode, MpcController, MpcInput, MpcOutput};
use proto::keys::Stream;
use proto::v1;

use crate::config::{ConfigError, ServiceConfig};
use crate::latency::{EchoRejection, PeerClock, PeerEstimate};
pub use inputs::{intersect, ObstacleSet};
use inputs::{SentStamps, SequenceTracker};
use laps::Laps;
pub use lease::RefusalNotice;
use lease::{sender_of, Departures, Notices};
use operator::Operator;
use robot::Robot;
pub use status::{mode_name, status_json};
use tracker::Tracker;

/// Sender id of the service in every header.
pub const SENDER: &str = "service";
/// The streams [`Controller::ingest`] takes in (every other stream is refused as
/// `not_an_input`).
pub const INPUTS: [Stream; 4] = [
    Stream::Joystick,
    Stream::Obstacles,
    Stream::BoardPose,
    Stream::JointState,
];
/// The `why` of a refusal the shell makes before the controller sees an input, its queue being
/// full (`<stream>/queue_full`, counted with [`Controller::count_rejection`]).
pub const QUEUE_FULL: &str = "queue_full";
/// The `why` of an input the shell refuses on its length alone (`<stream>/too_large`, see
/// [`crate::config::InputLimits::max_message_bytes`]).
pub const TOO_LARGE: &str = "too_large";
/// The `why` of a payload the controller cannot decode as its stream's message
/// (`<stream>/decode`): refused having changed nothing but the counts.
pub const DECODE: &str = "decode";
/// Most refusal reasons counted apart ([`Controller::count_rejection`]), well above the number
/// the service itself gives.
pub const MAX_REASONS: usize = 64;
/// What the refusals beyond [`MAX_REASONS`] distinct reasons count as.
pub const OTHER_REASONS: &str = "other";
/// Own messages remembered for checking echoes.
const SENT_HISTORY: usize = 4096;
/// Receipt-time samples in the fallback clock's window.
const RECEIPT_WINDOW: usize = 256;
/// Weight of the newest cycle in the smoothed compute time.
const COMPUTE_SMOOTHING: f64 = 0.1;

/// The shell's estimate of a cycle's compute time (s): an exponential average, weight
/// `COMPUTE_SMOOTHING` on the newest, of the durations [`Cycle::compute_s`] reports. Kept outside
/// the controller because it is a measurement of this machine, not a function of the inputs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ComputeEstimate(f64);

impl ComputeEstimate {
    /// The estimate (s); 0 before the first cycle.
    pub fn seconds(self) -> f64 {
        self.0
    }

    /// Takes in one cycle's measured compute time (s); a non-finite or negative one is ignored.
    pub fn observe(&mut self, measured_s: f64) {
        if measured_s.is_finite() && measured_s >= 0.0 {
            self.0 += COMPUTE_SMOOTHING * (measured_s - self.0);
        }
    }
}

/// What became of one input.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Accepted; the sender's stamp (its clock).
    Accepted { stamp_s: f64 },
    /// Refused; the reason as counted (`joystick/stale`).
    Rejected { reason: String },
}

/// One cycle's messages.
#[derive(Clone, Debug)]
pub struct Cycle {
    pub plan: v1::JointPlan,
    pub status: v1::ControllerStatus,
    /// How long the computation took (s, monotonic clock; a report, for [`ComputeEstimate`]).
    pub compute_s: f64,
}

/// The control logic of `service run`.
pub struct Controller {
    cfg: ServiceConfig,
    period: f64,
    mpc: MpcController,
    planner: JointPlanner,
    default_frame: BoardFrame,
    skill_names: Vec<String>,
    /// The lease holder (its lease may have timed out: see [`Controller::operator_in_control`]).
    operator: Option<Operator>,
    departures: Departures,
    notices: Notices,
    joystick_seq: SequenceTracker,
    tracker: Tracker,
    robot: Robot,
    rejections: BTreeMap<String, u64>,
    sent_status: SentStamps,
    sent_plans: SentStamps,
    plan_seq: u64,
    status_seq: u64,
    window: Vec<Sample>,
}

/// How far from the standoff plane and the board a tool may be for the arm to count as at work
/// on the board when commanding restarts (m; see [`Controller::restart_from`]).
pub const ON_BOARD_TOLERANCE_M: f64 = 0.02;

impl Controller {
    /// A controller at rest at the configured start point at time `now`.
    pub fn new(cfg: &ServiceConfig, now: f64) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let field = |field: &str, e: control_core::CoreError| ConfigError::Field {
            field: field.into(),
            message: e.to_string(),
        };
        let skills = cfg.skill_set()?;
        let skill_names = skills.iter().map(|s| s.name().to_owned()).collect();
        let mut mpc_cfg = cfg.mpc.clone();
        mpc_cfg.assist = cfg.assist;
        let mpc = MpcController::new(skills, mpc_cfg, cfg.board.start, now)
            .map_err(|e| field("mpc", e))?;
        let solver = IkSolver::new(LwrModel::default(), cfg.ik).map_err(|e| field("ik", e))?;
        let default_frame = cfg.board.frame()?;
        let planner = JointPlanner::new(
            solver,
            default_frame,
            cfg.board.standoff,
            cfg.ik.preferred_posture,
        );
        let restart = cfg.limits.max_past_s;
        let clock = || PeerClock::new(cfg.limits.echo_window, cfg.limits.max_echo_rtt_s);
        Ok(Self {
            period: 1.0 / cfg.rate_hz,
            mpc,
            planner,
            default_frame,
            skill_names,
            operator: None,
            departures: Departures::default(),
            notices: Notices::default(),
            joystick_seq: SequenceTracker::new(restart),
            tracker: Tracker::new(restart),
            robot: Robot::new(SequenceTracker::new(restart), clock()),
            rejections: BTreeMap::new(),
            sent_status: SentStamps::new(SENT_HISTORY),
            sent_plans: SentStamps::new(SENT_HISTORY),
            plan_seq: 0,
            status_seq: 0,
            window: Vec::new(),
            cfg: cfg.clone(),
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &ServiceConfig {
        &self.cfg
    }

    /// Counts `n` refusals for `reason`: the controller's own, and those made outside it (e.g. a
    /// full input queue, or a recording's when replayed). At most [`MAX_REASONS`] reasons are
    /// kept apart, since a replayed recording may name any; the rest count as
    /// [`OTHER_REASONS`]. Counts saturate.
    pub fn count_rejection(&mut self, reason: &str, n: u64) {
        if n == 0 {
            return;
        }
        let known = self.rejections.contains_key(reason);
        let key = if known || self.rejections.len() < MAX_REASONS {
            reason
        } else {
            OTHER_REASONS
        };
        let count = self.rejections.entry(key.to_owned()).or_default();
        *count = count.saturating_add(n);
    }

    /// Refusals so far, by reason.
    pub fn rejections(&self) -> &BTreeMap<String, u64> {
        &self.rejections
    }

    /// The operator clock estimate from echoes, if any.
    pub fn operator_estimate(&self) -> Option<PeerEstimate> {
        self.operator.as_ref().and_then(|o| o.clock.estimate())
    }

    /// The robot clock estimate from echoes, if any.
    pub fn robot_estimate(&self) -> Option<PeerEstimate> {
        self.robot.clock.estimate()
    }

    /// Decodes, validates and takes in one payload received on `stream` at `received` (service
    /// clock). Outputs of the service (plans, status) are not inputs and are refused.
    pub fn ingest(&mut self, stream: Stream, payload: &[u8], received: f64) -> Verdict {
        let result = match stream {
            Stream::Joystick => self.joystick(payload, received),
            Stream::Obstacles => self.obstacles(payload, received),
            Stream::BoardPose => self.board_pose(payload, received),
            Stream::JointState => self.joint_state(payload, received),
            _ => Err("not_an_input"),
        };
        match result {
            Ok(stamp_s) => Verdict::Accepted { stamp_s },
            Err(why) => {
                let reason = format!("{}/{why}", stream.chunk());
                self.count_rejection(&reason, 1);
                let detail = match (why, &self.operator) {
                    ("not_in_control", Some(op)) => format!("held by {}", op.id),
                    _ => String::new(),
                };
                self.notices.offer(RefusalNotice {
                    stream,
                    reason: reason.clone(),
                    sender: sender_of(stream, payload),
                    detail,
                    received_s: received,
                });
                Verdict::Rejected { reason }
            }
        }
    }

    /// Fills the estimation window with the operator's samples in our clock; the operator's
    /// clock offset and whether its deadman enables motion.
    fn fill_window(&mut self) -> (Option<f64>, bool) {
        let offset = self.operator.as_ref().and_then(Operator::offset);
        self.window.clear();
        let mut enabled = false;
        if let (Some(op), Some(offset)) = (&self.operator, offset) {
            self.window
                .extend(op.samples.iter().map(|&(stamp, h)| Sample {
                    t: stamp - offset,
                    h,
                }));
            enabled = op.deadman;
        }
        (offset, enabled)
    }

    /// The operator's link as the status reports it: from echoes, else the receipt clock's
    /// offset with no delay and no samples.
    fn operator_latency(&self, offset: Option<f64>) -> Option<PeerEstimate> {
        match (&self.operator, self.operator_estimate()) {
            (_, Some(e)) => Some(e),
            (Some(_), None) => offset.map(|o| PeerEstimate {
                clock_offset_s: o,
                delay_s: 0.0,
                samples: 0,
            }),
            _ => None,
        }
    }

    /// One control cycle at `now` (service clock), planning with the compute-time estimate
    /// `compute_s` (s). `clock` stamps the outgoing headers (it is read after the computation,
    /// just before publication).
    pub fn step(&mut self, now: f64, compute_s: f64, clock: &dyn Fn() -> f64) -> Cycle {
        let compute_s = if compute_s.is_finite() {
            compute_s.max(0.0)
        } else {
            0.0
        };
        let begin = Instant::now();
        let mut laps = Laps::start();
        let (offset, enabled) = self.fill_window();
        if let Some(q) = self.robot.take_restart() {
            self.restart_from(q, now);
        }
        let input_hold = self
            .tracker_hold(now)
            .or(self.robot.hold())
            .or(self.operator_conflict(now));
        let env = self.environment();
        let shell_hold = input_hold.or(env.is_none().then_some("empty board"));
        let env = env.unwrap_or_default();
        // The plan reaches the robot after this cycle's computation and the robot's delay; until
        // then the robot goes on with the previous plan, so the new one takes over from there.
        let robot_est = self.robot.clock.estimate();
        let robot_delay = self.robot_plan_delay(robot_est);
        let input = MpcInput {
            now,
            samples: &self.window,
            enabled,
            hold: shell_hold.is_some(),
            env: &env,
            commit_until: Some(now + compute_s + robot_delay),
        };
        let out: MpcOutput = match self.mpc.step(&input, &mut laps) {
            Ok(out) => out.clone(),
            Err(e) => {
                self.count_rejection("controller/step_error", 1);
                tracing::warn!("MPC step refused its input: {e}");
                self.mpc.last().clone()
            }
        };
        let ik_start = Instant::now();
        let ik_ok = self.planner.plan(&out.times, &out.positions).is_ok();
        let ik_us = ik_start.elapsed().as_secs_f64() * 1e6;
        let compute = begin.elapsed().as_secs_f64();

        let hold_reason = match (ik_ok, out.hold_reason) {
            (false, _) => "ik failed".to_owned(),
            (true, Some(HoldReason::External)) => shell_hold.unwrap_or("external").to_owned(),
            (true, Some(r)) if out.mode == Mode::Hold => r.as_str().to_owned(),
            _ => String::new(),
        };
        let op_latency = self.operator_latency(offset);
        let lead = op_latency.map_or(0.0, |e| e.delay_s) + compute_s + robot_delay + self.period;
        let lead_exceeds = lead > self.cfg.mpc.optimization.horizon;
        let in_control = self
            .operator_in_control(now)
            .map(str::to_owned)
            .unwrap_or_default();

        let stamp = clock();
        self.plan_seq += 1;
        self.status_seq += 1;
        let plan = status::joint_plan(status::PlanParts {
            seq: self.plan_seq,
            stamp,
            out: &out,
            joints: ik_ok.then(|| self.planner.last()),
            hold_at: self.planner.last().sample(now).map(|(q, _)| q),
            now,
            horizon: self.cfg.mpc.optimization.horizon,
            skill_names: &self.skill_names,
            robot_offset: robot_est.map_or(0.0, |e| e.clock_offset_s),
            lead_exceeds,
            joint_state_echo: self.robot.echo,
            operator_echo: self.operator.as_ref().and_then(|o| o.newest),
        });
        let status = status::controller_status(status::StatusParts {
            seq: self.status_seq,
            stamp,
            out: &out,
            ik_ok,
            skill_names: &self.skill_names,
            laps: &laps,
            ik_us,
            cycle_us: begin.elapsed().as_secs_f64() * 1e6,
            operator: op_latency,
            robot: robot_est,
            lead,
            lead_exceeds,
            rejections: &self.rejections,
            hold_reason,
            in_control,
        });
        self.sent_plans.push(self.plan_seq, stamp);
        self.sent_status.push(self.status_seq, stamp);
        Cycle {
            plan,
            status,
            compute_s: compute,
        }
    }

    /// Commanding (re)started with the arm at `q`: the plans start afresh from there instead of
    /// continuing the state the service planned while the arm did not follow.
    ///
    /// An arm at work on the board (its tool within [`ON_BOARD_TOLERANCE_M`] of the standoff
    /// plane and of the board) is planned from as it is: the IK seeded with `q`, the board plan
    /// at rest at the tool's board point. An arm elsewhere (a bridge started at its home
    /// posture) is not: its posture may be on another IK branch, one that runs into a joint
    /// limit within centimetres. It is planned from the preferred posture at the board point
    /// nearest the tool, which the bridge joins from afar.
    fn restart_from(&mut self, q: [f64; 7], now: f64) {
        let board = self
            .environment()
            .and_then(|env| env.board)
            .unwrap_or_else(|| self.cfg.board.bounds());
        let Ok(pose) = LwrModel::default().fk(&q) else {
            self.count_rejection("controller/restart_error", 1);
            return;
        };
        let (p, height) = self
            .planner
            .frame()
            .board_coordinates(&pose.translation.vector);
        let x = [0, 1].map(|i| p[i].clamp(board.min[i], board.max[i]));
        let off_board = (x[0] - p[0]).hypot(x[1] - p[1]);
        let on_board = (height - self.cfg.board.standoff).abs() <= ON_BOARD_TOLERANCE_M
            && off_board <= ON_BOARD_TOLERANCE_M;
        self.planner.reset(if on_board {
            q
        } else {
            self.cfg.ik.preferred_posture
        });
        let mut mpc_cfg = self.cfg.mpc.clone();
        mpc_cfg.assist = self.cfg.assist;
        match self
            .cfg
            .skill_set()
            .ok()
            .and_then(|skills| MpcController::new(skills, mpc_cfg, x, now).ok())
        {
            Some(mpc) => self.mpc = mpc,
            None => self.count_rejection("controller/restart_error", 1),
        }
    }

    /// The board frame in use (configured or tracked).
    pub fn board_frame(&self) -> &BoardFrame {
        self.planner.frame()
    }

    /// The configured board frame.
    pub fn default_board_frame(&self) -> &BoardFrame {
        &self.default_frame
    }
}

fn echo_reason(e: EchoRejection) -> &'static str {
    match e {
        EchoRejection::NonFinite => "echo_non_finite",
        EchoRejection::Acausal => "echo_acausal",
        EchoRejection::TooOld => "echo_too_old",
    }
}
