//! What a plan must be to be accepted: the reasons for refusal ([`PlanRejection`], with stable
//! names), the acceptance rules ([`PlanConfig`]), the checks of one decoded plan against them
//! and of its order among its sender's plans, and what passes them ([`ValidPlan`]).
//!
//! Contract: pure (now is an argument); a check returns the first reason that applies, never
//! panics, and changes nothing (counting the refusal is the player's).

use control_core::joint_plan::JointTrajectory;
use control_core::lwr::{JointLimits, N_JOINTS};
use proto::v1::JointPlan;

use super::PlanPlayer;
use crate::safety::Joints;

/// Why a plan was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PlanRejection {
    /// The payload is not a `JointPlan`.
    Decode,
    /// No header, or a non-finite stamp.
    Header,
    /// No knots, or more than `max_points`; or a payload longer than such a plan can be
    /// ([`PlanConfig::max_bytes`]), refused before it is verified or decoded.
    Length,
    /// A knot without seven joints and seven velocities.
    WrongJointCount,
    /// A NaN or infinite time, joint, velocity or offset.
    NonFinite,
    /// Knot times do not strictly increase.
    NotIncreasing,
    /// A joint outside the position limits.
    OutOfLimits,
    /// The plan ended before now.
    Stale,
    /// The plan starts too far in the future.
    TooFarAhead,
    /// A duplicate or older `seq`, or an older stamp, from the same sender (a replay).
    OutOfOrder,
    /// No signature, or one that does not verify against the trusted keys.
    Signature,
    /// Made before commanding last (re)started: for an arm that may since have stopped or been
    /// moved (see [`PlanPlayer::resync`]).
    BeforeResync,
    /// Not verified: far from its sender's sequence while the plan gate's budget for such
    /// plans was spent (a flood of forgeries; see `plan::PlanGate`).
    Unverified,
}

impl PlanRejection {
    /// Every reason, in a fixed order.
    pub const ALL: [PlanRejection; 13] = [
        Self::Decode,
        Self::Header,
        Self::Length,
        Self::WrongJointCount,
        Self::NonFinite,
        Self::NotIncreasing,
        Self::OutOfLimits,
        Self::Stale,
        Self::TooFarAhead,
        Self::OutOfOrder,
        Self::Signature,
        Self::BeforeResync,
        Self::Unverified,
    ];

    /// The reason as in `Rejection.reason` (`joint_plan/<reason>`).
    pub fn reason(self) -> &'static str {
        match self {
            Self::Decode => "joint_plan/decode",
            Self::Header => "joint_plan/header",
            Self::Length => "joint_plan/length",
            Self::WrongJointCount => "joint_plan/wrong_joint_count",
            Self::NonFinite => "joint_plan/non_finite",
            Self::NotIncreasing => "joint_plan/not_increasing",
            Self::OutOfLimits => "joint_plan/out_of_limits",
            Self::Stale => "joint_plan/stale",
            Self::TooFarAhead => "joint_plan/too_far_ahead",
            Self::OutOfOrder => "joint_plan/out_of_order",
            Self::Signature => "joint_plan/signature",
            Self::BeforeResync => "joint_plan/before_resync",
            Self::Unverified => "joint_plan/unverified",
        }
    }
}

/// Most bytes one knot takes on the wire: its time, seven joints, seven velocities and the
/// board point, every double even as an unpacked field (9 bytes; 153 in all), with the knot's
/// own tag and length, rounded up.
pub const MAX_KNOT_BYTES: usize = 192;

/// Most bytes a plan takes besides its knots: the header, mode, clock offset, skill name, the two
/// echoes and the signature (about 200 bytes from the service), with room for long names.
pub const MAX_ENVELOPE_BYTES: usize = 4096;

/// Acceptance rules for plans.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanConfig {
    /// Position limits a knot must respect.
    pub limits: JointLimits,
    /// Most knots in one plan (by default one more than the optimiser's largest grid).
    pub max_points: usize,
    /// Latest admissible start of a plan after now (s).
    pub max_lead_s: f64,
    /// A sender whose stamp jumps ahead this much (s) may restart its `seq`.
    pub restart_gap_s: f64,
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self {
            limits: JointLimits::conservative(),
            max_points: control_core::optimize::MAX_STEPS + 1,
            max_lead_s: 5.0,
            restart_gap_s: 2.0,
        }
    }
}

impl PlanConfig {
    /// The longest payload a plan of `max_points` knots can be. A longer one is refused as
    /// [`PlanRejection::Length`] on its length alone: verifying (hashing) and decoding it would
    /// cost the FRI thread time in proportion to its size (about 200 kB by default).
    pub fn max_bytes(&self) -> usize {
        self.max_points
            .saturating_mul(MAX_KNOT_BYTES)
            .saturating_add(MAX_ENVELOPE_BYTES)
    }
}

/// An accepted plan.
#[derive(Clone, Debug, PartialEq)]
pub struct ValidPlan {
    pub seq: u64,
    pub sender: String,
    /// Robot clock minus service clock (s).
    pub robot_clock_offset_s: f64,
    /// The knots, in the service's clock.
    pub trajectory: JointTrajectory,
    /// Robot time of the arm state the plan was made from: the stamp of the `JointState` it
    /// echoes, else (no echo) its receipt; never later than its receipt.
    pub basis_s: f64,
}

impl ValidPlan {
    /// First knot time, in robot time.
    pub fn start_robot_s(&self) -> f64 {
        self.trajectory.times[0] + self.robot_clock_offset_s
    }
    /// Last knot time, in robot time.
    pub fn end_robot_s(&self) -> f64 {
        self.trajectory.times[self.trajectory.times.len() - 1] + self.robot_clock_offset_s
    }
    /// Joints and velocities at robot time `t_r`.
    pub fn sample_robot(&self, t_r: f64) -> (Joints, Joints) {
        self.trajectory
            .sample(t_r - self.robot_clock_offset_s)
            .unwrap_or(([f64::NAN; N_JOINTS], [f64::NAN; N_JOINTS]))
    }
}

/// Whether a plan `(seq, stamp_s)` replays its sender's plans, `last` being the newest taken
/// `(seq, stamp)`: an older stamp (also a plan from before the sender restarted), or a `seq`
/// no higher without a stamp more than `restart_gap_s` ahead (a restarted sender).
pub(super) fn replays(
    last: Option<(u64, f64)>,
    seq: u64,
    stamp_s: f64,
    restart_gap_s: f64,
) -> bool {
    last.is_some_and(|(last_seq, last_stamp)| {
        stamp_s < last_stamp || (seq <= last_seq && stamp_s <= last_stamp + restart_gap_s)
    })
}

impl PlanPlayer {
    pub(super) fn check_order(&self, plan: &ValidPlan, stamp_s: f64) -> Result<(), PlanRejection> {
        let last = self.accepted.get(&plan.sender).copied();
        if replays(last, plan.seq, stamp_s, self.config.restart_gap_s) {
            return Err(PlanRejection::OutOfOrder);
        }
        Ok(())
    }

    pub(super) fn validate(
        &self,
        plan: &JointPlan,
        now_r: f64,
    ) -> Result<ValidPlan, PlanRejection> {
        let header = plan.header.as_ref().ok_or(PlanRejection::Header)?;
        let points = &plan.points;
        if points.is_empty() || points.len() > self.config.max_points {
            return Err(PlanRejection::Length);
        }
        let offset = plan.robot_clock_offset_s;
        if !offset.is_finite() {
            return Err(PlanRejection::NonFinite);
        }
        let mut trajectory = JointTrajectory {
            times: Vec::with_capacity(points.len()),
            q: Vec::with_capacity(points.len()),
            qd: Vec::with_capacity(points.len()),
        };
        for p in points {
            if p.q.len() != N_JOINTS || p.qd.len() != N_JOINTS {
                return Err(PlanRejection::WrongJointCount);
            }
            let q: Joints = std::array::from_fn(|j| p.q[j]);
            let qd: Joints = std::array::from_fn(|j| p.qd[j]);
            let finite = p.t_s.is_finite() && q.iter().chain(&qd).all(|x| x.is_finite());
            if !finite {
                return Err(PlanRejection::NonFinite);
            }
            if trajectory.times.last().is_some_and(|&t| p.t_s <= t) {
                return Err(PlanRejection::NotIncreasing);
            }
            if self
                .config
                .limits
                .position_headroom(&q)
                .iter()
                .any(|h| *h < 0.0)
            {
                return Err(PlanRejection::OutOfLimits);
            }
            trajectory.times.push(p.t_s);
            trajectory.q.push(q);
            trajectory.qd.push(qd);
        }
        let basis_s = plan
            .joint_state_echo
            .as_ref()
            .map(|e| e.origin_stamp_s)
            .filter(|s| s.is_finite())
            .map_or(now_r, |s| s.min(now_r));
        let valid = ValidPlan {
            seq: header.seq,
            sender: header.sender.clone(),
            robot_clock_offset_s: offset,
            trajectory,
            basis_s,
        };
        // Robot-time checks, on the sums (an absurd offset makes them fail, not overflow).
        if valid.end_robot_s() < now_r || valid.end_robot_s().is_nan() {
            return Err(PlanRejection::Stale);
        }
        let latest = now_r + self.config.max_lead_s;
        if valid.start_robot_s() > latest || valid.start_robot_s().is_nan() {
            return Err(PlanRejection::TooFarAhead);
        }
        Ok(valid)
    }
}
