//! What the bridge node publishes, as pure functions of the core's state: the `JointState`
//! (with the plan echo and the measured tool's board point), the `BridgeStatus`, the
//! `RejectedInput` of a refused plan; and the checks and bounds on the node's other inputs (the
//! tracker's `BoardPose`, the rate of published refusals).
//!
//! Board point: `x = board_coordinates(FK(q_measured))` — the one LWR model
//! ([`control_core::lwr::LwrModel`], the same the service's IK uses) and the board frame
//! ([`control_core::ik::BoardFrame`]) of the newest valid `BoardPose`, else the demo board
//! ([`BoardFrame::demo`]).
//!
//! Contract: no clock (stamps are arguments), never panics on any input.

use control_core::ik::BoardFrame;
use control_core::lwr::LwrModel;
use proto::v1;
use proto::Message;

use crate::bridge::{Activity, BridgeStatus, IdleReason, DROP_KINDS};
use crate::fri::FriErrorKind;
use crate::link::{LatencyStats, SimSnapshot};
use crate::plan::PlanRejection;

/// Refused payloads up to this size are published whole; larger ones by size only.
pub const MAX_REJECTED_PAYLOAD: usize = 64 * 1024;
/// Longest `origin_sender` passed on (characters).
const MAX_SENDER_CHARS: usize = 64;

/// Counts the node keeps besides the core's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NodeCounters {
    /// Plans dropped because the FRI thread's inbox was full.
    pub plans_dropped_full: u64,
    /// Plans refused on arrival, before the FRI thread (by the plan gate, `plan::PlanGate`), by
    /// [`PlanRejection`] (`as usize`); counted with the core's.
    pub plans_refused_on_arrival: [u64; PlanRejection::ALL.len()],
    /// Refusals not published (beyond the rate bound, or a full queue).
    pub rejections_not_published: u64,
    pub board_poses_accepted: u64,
    pub board_poses_rejected: u64,
}

/// The reason of a datagram dropped for its source (`FriCounters.dropped`).
pub const FOREIGN_SOURCE: &str = "fri/foreign_source";

/// The reason string of a codec error kind (as in `FriCounters.dropped`).
pub fn drop_reason(kind: FriErrorKind) -> &'static str {
    match kind {
        FriErrorKind::WrongSize => "fri/wrong_size",
        FriErrorKind::WrongDatagramId => "fri/wrong_datagram_id",
        FriErrorKind::WrongPacketSize => "fri/wrong_packet_size",
        FriErrorKind::UnknownEnum => "fri/unknown_enum",
        FriErrorKind::NonFinite => "fri/non_finite",
    }
}

/// The board point of joint positions `q` (`None` if they are not seven finite values).
pub fn board_point(model: &LwrModel, frame: &BoardFrame, q: &[f64]) -> Option<v1::Vec2> {
    let pose = model.fk(q).ok()?;
    let ([x, y], _height) = frame.board_coordinates(&pose.translation.vector);
    (x.is_finite() && y.is_finite()).then_some(v1::Vec2 { x, y })
}

/// The `JointState` of a core status; `board` as [`board_point`] of the measured joints, left
/// out before the first measurement.
pub fn joint_state(
    s: &BridgeStatus,
    header: v1::Header,
    model: &LwrModel,
    frame: &BoardFrame,
) -> v1::JointState {
    v1::JointState {
        header: Some(header),
        q_measured: s.q_measured.to_vec(),
        q_commanded: s.q_commanded.to_vec(),
        fri_state: u32::from(s.fri_state.to_wire()),
        fri_quality: u32::from(s.quality.to_wire()),
        plan_echo: s.plan_echo.map(|e| v1::ClockEcho {
            origin_stamp_s: e.origin_stamp_s,
            received_s: e.received_s,
            origin_seq: e.origin_seq,
        }),
        board: (s.counters.measurements > 0)
            .then(|| board_point(model, frame, &s.q_measured))
            .flatten(),
        controller_time_s: s.controller_time_s,
        commanding: Some(s.commanding),
    }
}

fn phase(a: Activity) -> v1::PlaybackPhase {
    match a {
        Activity::Mirroring => v1::PlaybackPhase::Waiting,
        Activity::Tracking => v1::PlaybackPhase::Tracking,
        Activity::Stopping => v1::PlaybackPhase::Braking,
        Activity::Holding => v1::PlaybackPhase::Holding,
    }
}

fn reason(r: IdleReason) -> v1::PlaybackReason {
    use v1::PlaybackReason as P;
    match r {
        IdleReason::None => P::None,
        IdleReason::NoPlan => P::NoPlan,
        IdleReason::PlanPending => P::PlanPending,
        IdleReason::PlanEnded => P::PlanEnded,
        IdleReason::LinkLost => P::LinkLost,
        IdleReason::SafetyStop => P::SafetyStop,
        IdleReason::MonitorMode => P::MonitorMode,
        IdleReason::ControllerFallback => P::ControllerFallback,
        IdleReason::PowerOff => P::PowerOff,
        IdleReason::ShuttingDown => P::ShuttingDown,
        IdleReason::Resynchronised => P::Resynchronised,
    }
}

fn nonzero(reasons: impl Iterator<Item = (&'static str, u64)>) -> Vec<v1::Rejection> {
    reasons
        .filter(|(_, count)| *count > 0)
        .map(|(reason, count)| v1::Rejection {
            reason: reason.to_owned(),
            count,
        })
        .collect()
}

/// The answer-latency figures of the FRI thread.
pub fn answer_latency(l: &LatencyStats) -> v1::AnswerLatency {
    v1::AnswerLatency {
        count: l.count,
        mean_s: l.mean_s,
        max_s: l.max_s,
        over_100us: l.over_100us,
        over_500us: l.over_500us,
        over_1ms: l.over_1ms,
        mean_from_arrival_s: l.mean_from_arrival_s,
        max_from_arrival_s: l.max_from_arrival_s,
    }
}

/// The simulated controller's own account.
pub fn simulated_controller(s: &SimSnapshot) -> v1::SimulatedController {
    v1::SimulatedController {
        cycles: s.cycles,
        answers_in_time: s.counters.in_time,
        answers_missed: u64::from(s.stats.miss_counter),
        answers_late: s.counters.late,
        answers_stray: s.counters.stray,
        answers_malformed: s.counters.rejected,
        fallbacks: s.counters.faults,
        overruns: s.overruns,
        max_late_s: s.max_late_s,
    }
}

/// The `BridgeStatus` message of a core status.
pub fn bridge_status(
    s: &BridgeStatus,
    header: v1::Header,
    latency: v1::AnswerLatency,
    node: &NodeCounters,
    sim: Option<&SimSnapshot>,
) -> v1::BridgeStatus {
    let c = &s.counters;
    let st = &s.controller_stats;
    v1::BridgeStatus {
        header: Some(header),
        link_up: s.link_up,
        fri_state: u32::from(s.fri_state.to_wire()),
        fri_quality: u32::from(s.quality.to_wire()),
        power_on: s.power_on,
        krl_ack: s.krl_ack,
        requesting_command_mode: s.requesting,
        commanding: s.commanding,
        phase: phase(s.activity) as i32,
        reason: reason(s.reason) as i32,
        robot_time_s: s.robot_time_s,
        cycle_time_s: s.cycle_time_s,
        plan_seq: s.plan.seq,
        plan_remaining_s: s.plan.remaining_s,
        plan_pending: s.plan.pending,
        fri: Some(v1::FriCounters {
            measurements: c.measurements,
            answers: c.answers,
            dropped: nonzero(
                DROP_KINDS
                    .iter()
                    .map(|&k| (drop_reason(k), c.dropped(k)))
                    .chain([(FOREIGN_SOURCE, c.foreign_datagrams)]),
            ),
            duplicates: c.duplicates,
            reordered: c.reordered,
            lost_measurements: c.lost_measurements,
            link_losses: c.link_losses,
            fallbacks: c.fallbacks,
        }),
        plans: Some(v1::PlanCounters {
            accepted: s.plan_counters.accepted,
            rejections: nonzero(PlanRejection::ALL.iter().map(|&r| {
                let on_arrival = node.plans_refused_on_arrival[r as usize];
                (r.reason(), s.plan_counters.rejected(r) + on_arrival)
            })),
            dropped_inbox_full: node.plans_dropped_full,
            rejections_not_published: node.rejections_not_published,
            missing: s.plan_counters.missing,
        }),
        safety: Some(v1::SafetyCounters {
            commanded_cycles: c.commanded_cycles,
            position_clamps: c.clamped_targets,
            velocity_clamps: c.velocity_limited_cycles,
            acceleration_clamps: c.acceleration_limited_cycles,
            braking_clamps: c.braking_limited_cycles,
            non_finite_refused: c.non_finite_demands,
            jerk_clamps: c.jerk_limited_cycles,
            starts_outside_limits: c.starts_outside_limits,
        }),
        latency: Some(latency),
        controller: Some(v1::FriStatistics {
            answer_rate: f64::from(st.answer_rate),
            latency_s: f64::from(st.latency),
            jitter_s: f64::from(st.jitter),
            miss_rate: f64::from(st.miss_rate),
            miss_counter: u64::from(st.miss_counter),
        }),
        sim: sim.map(simulated_controller),
        board_poses_accepted: node.board_poses_accepted,
        board_poses_rejected: node.board_poses_rejected,
        resyncs: c.resyncs,
        resynced_at_s: s.resynced_at_s,
    }
}

/// Reason string of a plan dropped because the FRI thread's inbox was full.
pub const INBOX_FULL: &str = "joint_plan/inbox_full";

/// The `RejectedInput` of a refused plan received on `key` at robot time `received_s`, of
/// `payload_size` bytes as received (`payload` is empty when it was too long to copy).
pub fn rejected_input(
    header: v1::Header,
    key: &str,
    reason: &str,
    payload: &[u8],
    payload_size: usize,
    received_s: f64,
) -> v1::RejectedInput {
    let origin_sender = v1::JointPlan::decode(payload)
        .ok()
        .and_then(|p| p.header)
        .map(|h| h.sender.chars().take(MAX_SENDER_CHARS).collect())
        .unwrap_or_default();
    v1::RejectedInput {
        key: key.to_owned(),
        reason: reason.to_owned(),
        payload: if payload.len() <= MAX_REJECTED_PAYLOAD {
            payload.to_vec()
        } else {
            Vec::new()
        },
        received_s,
        header: Some(header),
        origin_sender,
        payload_size: payload_size as u64,
        detail: String::new(),
    }
}

/// The reason string of a plan refusal or of a full inbox.
pub fn plan_refusal_reason(why: Option<PlanRejection>) -> &'static str {
    why.map_or(INBOX_FULL, PlanRejection::reason)
}

/// A token bucket: at most `burst` events at once and `rate_hz` on average.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateLimit {
    rate_hz: f64,
    burst: f64,
    tokens: f64,
    last_s: Option<f64>,
}

impl RateLimit {
    /// A full bucket (non-finite or negative figures count as zero: nothing passes).
    pub fn new(rate_hz: f64, burst: u32) -> Self {
        let rate_hz = if rate_hz.is_finite() {
            rate_hz.max(0.0)
        } else {
            0.0
        };
        Self {
            rate_hz,
            burst: f64::from(burst),
            tokens: f64::from(burst),
            last_s: None,
        }
    }

    /// Whether an event at time `now_s` passes (and takes a token).
    pub fn allow(&mut self, now_s: f64) -> bool {
        if let Some(last) = self.last_s {
            let dt = now_s - last;
            if dt.is_finite() && dt > 0.0 {
                self.tokens = (self.tokens + dt * self.rate_hz).min(self.burst);
            }
        }
        if now_s.is_finite() && self.last_s.is_none_or(|l| now_s > l) {
            self.last_s = Some(now_s);
        }
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// The newest accepted board pose per sender, for the order check.
#[derive(Clone, Debug, Default)]
pub struct BoardPoseCheck {
    last: Option<(String, u64)>,
}

impl BoardPoseCheck {
    /// Decodes and validates a `BoardPose` (a header with a finite stamp; a `seq` above the
    /// last accepted one of the same sender; a finite position and a unit quaternion within
    /// [`control_core::ik::QUATERNION_NORM_TOLERANCE`]); the reason string on refusal.
    pub fn check(&mut self, payload: &[u8]) -> Result<BoardFrame, &'static str> {
        let msg = v1::BoardPose::decode(payload).map_err(|_| "board_pose/decode")?;
        let header = msg
            .header
            .as_ref()
            .filter(|h| h.stamp_s.is_finite())
            .ok_or("board_pose/header")?;
        if self
            .last
            .as_ref()
            .is_some_and(|(sender, seq)| *sender == header.sender && header.seq <= *seq)
        {
            return Err("board_pose/out_of_order");
        }
        let pose = msg.pose.as_ref().ok_or("board_pose/no_pose")?;
        let (p, o) = (
            pose.position.unwrap_or_default(),
            pose.orientation.ok_or("board_pose/no_pose")?,
        );
        let position = [p.x, p.y, p.z];
        let quaternion = [o.w, o.x, o.y, o.z];
        if !position.iter().chain(&quaternion).all(|v| v.is_finite()) {
            return Err("board_pose/non_finite");
        }
        let frame = BoardFrame::from_pose(position, quaternion)
            .map_err(|_| "board_pose/non_unit_quaternion")?;
        self.last = Some((header.sender.clone(), header.seq));
        Ok(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use control_core::ik::{DEMO_BOARD_POSITION, DEMO_BOARD_QUATERNION, DEMO_PREFERRED_POSTURE};

    #[test]
    fn the_rate_limit_passes_a_burst_then_the_rate() {
        let mut r = RateLimit::new(10.0, 3);
        let passed = (0..10).filter(|_| r.allow(100.0)).count();
        assert_eq!(passed, 3, "the burst");
        assert!(!r.allow(100.05), "half a token");
        assert!(r.allow(100.2), "a token again after 0.2 s");
        let later = (0..100)
            .filter(|i| r.allow(101.0 + f64::from(*i) * 0.01))
            .count();
        assert!((10..=13).contains(&later), "{later} in 1 s");
        let mut none = RateLimit::new(f64::NAN, 0);
        assert!(!none.allow(1.0));
        let _ = r.allow(f64::NAN); // never panics
    }

    fn pose(seq: u64, sender: &str, position: [f64; 3], q: [f64; 4]) -> Vec<u8> {
        v1::BoardPose {
            header: Some(v1::Header {
                stamp_s: 1.0,
                seq,
                sender: sender.into(),
            }),
            pose: Some(v1::Pose {
                position: Some(v1::Vec3 {
                    x: position[0],
                    y: position[1],
                    z: position[2],
                }),
                orientation: Some(v1::Quaternion {
                    w: q[0],
                    x: q[1],
                    y: q[2],
                    z: q[3],
                }),
            }),
            bounds: None,
        }
        .encode_to_vec()
    }

    #[test]
    fn board_poses_are_validated() {
        let (p, q) = (DEMO_BOARD_POSITION, DEMO_BOARD_QUATERNION);
        let mut check = BoardPoseCheck::default();
        assert_eq!(check.check(&pose(1, "t", p, q)), Ok(BoardFrame::demo()));
        assert_eq!(
            check.check(&pose(1, "t", p, q)),
            Err("board_pose/out_of_order")
        );
        assert!(
            check.check(&pose(1, "other", p, q)).is_ok(),
            "another sender"
        );
        assert_eq!(
            check.check(&pose(5, "t", p, [0.9, 0.0, 0.0, 0.0])),
            Err("board_pose/non_unit_quaternion")
        );
        assert_eq!(
            check.check(&pose(6, "t", [f64::NAN, 0.0, 0.0], q)),
            Err("board_pose/non_finite")
        );
        assert_eq!(check.check(b"\xff\xff"), Err("board_pose/decode"));
        let no_header = v1::BoardPose::default().encode_to_vec();
        assert_eq!(check.check(&no_header), Err("board_pose/header"));
    }

    #[test]
    fn the_board_point_is_the_projection_of_the_forward_kinematics() {
        let model = LwrModel::default();
        let frame = BoardFrame::demo();
        let q = DEMO_PREFERRED_POSTURE;
        let b = board_point(&model, &frame, &q).unwrap();
        // Back to the base frame: on the board's normal through the tool point.
        let p = model.fk(&q).unwrap().translation.vector;
        let (x, height) = frame.board_coordinates(&p);
        assert!((frame.point([b.x, b.y], height) - p).norm() < 1e-12);
        assert_eq!([b.x, b.y], x);
        assert!(board_point(&model, &frame, &[f64::NAN; 7]).is_none());
        assert!(board_point(&model, &frame, &[0.0; 6]).is_none());
    }

    #[test]
    fn refused_payloads_are_passed_on_whole_or_by_size() {
        let plan = v1::JointPlan {
            header: Some(v1::Header {
                stamp_s: 1.0,
                seq: 3,
                sender: "service".into(),
            }),
            ..v1::JointPlan::default()
        }
        .encode_to_vec();
        let h = v1::Header::default();
        let r = rejected_input(h.clone(), "k", "joint_plan/length", &plan, plan.len(), 2.0);
        assert_eq!(
            (r.payload.as_slice(), r.origin_sender.as_str()),
            (&plan[..], "service")
        );
        assert_eq!(r.payload_size, plan.len() as u64);
        let big = vec![0u8; MAX_REJECTED_PAYLOAD + 1];
        let r = rejected_input(h, "k", INBOX_FULL, &big, big.len(), 2.0);
        assert!(r.payload.is_empty() && r.origin_sender.is_empty());
        assert_eq!(r.payload_size, big.len() as u64);
    }
}
