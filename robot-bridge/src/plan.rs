//! Plan playback: which joint point the robot should be at *now*.
//!
//! A `JointPlan` holds knots `(t_j, q_j, q̇_j)` over absolute time in the service's clock and the
//! service's estimate `δ = robot clock − service clock`. At robot time `t_r` the bridge executes
//!
//! ```text
//! (q, q̇)(t_r) = Hermite(plan, t_r − δ)          (control_core::joint_plan::JointTrajectory)
//! ```
//!
//! and never "the first point on arrival". A newly accepted plan replaces the current one as soon
//! as its first knot is due (`t_0 ≤ t_r − δ`); until then the current plan goes on. Several plans
//! may wait at once (a stalled link delivers a burst): each takes over in turn when it is due,
//! because each continues its predecessor from its own first knot (the service plans so), and a
//! plan supersedes every older waiting one that would start no earlier than it. At most
//! [`MAX_PENDING`] wait; beyond, the oldest waiting is dropped. Past the
//! last knot of the current plan there is nothing to follow: the answer is [`Demand::Stop`]
//! (decelerate and hold), and the same without any plan.
//!
//! Plans come from the network. With a [`PlanVerifier`] (the bridge node always has one,
//! `proto::signing`), [`PlanPlayer::offer_bytes`] first checks the signature of the bytes as
//! received, before anything else is read from them: a forged plan changes nothing but the
//! `joint_plan/signature` count — not the echo, not the order bookkeeping. Then it decodes
//! and validates them and counts every refusal by [`PlanRejection`]: a header with a finite
//! stamp; 1…`max_points` knots;
//! seven finite joints and velocities per knot; strictly increasing finite times; every joint
//! inside the position limits; a finite offset; not over already (`t_last ≥ t_r − δ`); not
//! starting more than `max_lead_s` ahead; a `seq` above the last accepted one of the same
//! sender (a sender whose stamp jumps ahead by more than `restart_gap_s` is taken as restarted);
//! and a stamp no older than the last accepted one's. The last two refuse replays of genuine
//! plans (`joint_plan/out_of_order`): the same plan again, an older one, and one from before
//! the sender's restart.
//!
//! After commanding (re)starts ([`PlanPlayer::resync`]) only plans made from a later arm state
//! are followed: a plan's basis is the stamp of the `JointState` it echoes (the service echoes
//! the newest it has), else its receipt.
//!
//! The echo for the service's clock estimation ([`PlanEcho`]) is taken from every plan whose
//! header decodes, accepted or not, as long as it is the newest of its sender: a plan refused as
//! stale because the offset estimate is still wrong must still help that estimate converge.
//!
//! Contract: pure (time is an argument), never panics, bounded memory.

use std::collections::{HashMap, VecDeque};

use control_core::joint_plan::JointTrajectory;
use control_core::lwr::{JointLimits, N_JOINTS};
use proto::signing::PlanVerifier;
use proto::v1::JointPlan;
use proto::Message;

use crate::safety::{Demand, Joints};

/// Why a plan was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PlanRejection {
    /// The payload is not a `JointPlan`.
    Decode,
    /// No header, or a non-finite stamp.
    Header,
    /// No knots, or more than `max_points`.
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
}

impl PlanRejection {
    /// Every reason, in a fixed order.
    pub const ALL: [PlanRejection; 12] = [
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
        }
    }
}

/// Acceptance rules for plans.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanConfig {
    /// Position limits a knot must respect.
    pub limits: JointLimits,
    /// Most knots in one plan.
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
            max_points: 10_000,
            max_lead_s: 5.0,
            restart_gap_s: 2.0,
        }
    }
}

/// The echo of a received plan (`ClockEcho` fields).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanEcho {
    /// The plan's header stamp (service clock).
    pub origin_stamp_s: f64,
    /// Robot clock at receipt.
    pub received_s: f64,
    pub origin_seq: u64,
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

/// Counts of refused plans, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlanCounters {
    pub accepted: u64,
    pub rejected: [u64; PlanRejection::ALL.len()],
    /// Plans never received: the gaps in each sender's `seq` between the plans that were
    /// (lost on the way, or dropped by the transport under congestion). A sender whose `seq`
    /// goes back (restarted) starts afresh.
    pub missing: u64,
}

impl PlanCounters {
    pub fn rejected(&self, why: PlanRejection) -> u64 {
        self.rejected[why as usize]
    }
    pub fn total_rejected(&self) -> u64 {
        self.rejected.iter().sum()
    }
}

/// Most plans waiting for their first knot (at 50 Hz: 1.3 s of plans).
pub const MAX_PENDING: usize = 64;

/// Senders remembered for the order check (a bound on memory; more are forgotten).
const MAX_SENDERS: usize = 64;

/// The plans the bridge executes (see the module docs).
#[derive(Clone, Debug)]
pub struct PlanPlayer {
    config: PlanConfig,
    current: Option<ValidPlan>,
    /// Accepted plans waiting for their first knot, in order of seq and of start.
    pending: VecDeque<ValidPlan>,
    /// Per sender: last accepted `(seq, stamp)`.
    accepted: HashMap<String, (u64, f64)>,
    /// Per sender: newest echoed `seq`.
    echoed: HashMap<String, u64>,
    echo: Option<PlanEcho>,
    counters: PlanCounters,
    /// With one, only verified bytes are offered (see the module docs).
    verifier: Option<PlanVerifier>,
    /// Plans made before this robot time are not followed (see [`PlanPlayer::resync`]).
    floor_s: f64,
}

impl PlanPlayer {
    pub fn new(config: PlanConfig) -> Self {
        Self {
            config,
            current: None,
            pending: VecDeque::with_capacity(MAX_PENDING),
            accepted: HashMap::new(),
            echoed: HashMap::new(),
            echo: None,
            counters: PlanCounters::default(),
            verifier: None,
            floor_s: f64::NEG_INFINITY,
        }
    }

    /// A player that takes only plans signed for its robot by one of `verifier`'s keys.
    pub fn with_verifier(config: PlanConfig, verifier: PlanVerifier) -> Self {
        Self {
            verifier: Some(verifier),
            ..Self::new(config)
        }
    }

    /// Whether plans must be signed.
    pub fn verifies(&self) -> bool {
        self.verifier.is_some()
    }

    /// Commanding (re)started at robot time `t`: plans made before `t` (their
    /// [`ValidPlan::basis_s`]) are dropped now and refused from now on
    /// ([`PlanRejection::BeforeResync`]), so the robot never chases a position planned for an
    /// arm that has since stopped elsewhere. Returns whether a plan was dropped.
    pub fn resync(&mut self, t: f64) -> bool {
        if !t.is_finite() {
            return false;
        }
        self.floor_s = t;
        let count = |p: &Self| usize::from(p.current.is_some()) + p.pending.len();
        let before = count(self);
        if self.current.as_ref().is_some_and(|p| p.basis_s < t) {
            self.current = None;
        }
        self.pending.retain(|p| p.basis_s >= t);
        count(self) < before
    }

    pub fn counters(&self) -> PlanCounters {
        self.counters
    }
    /// The echo of the newest plan received.
    pub fn echo(&self) -> Option<PlanEcho> {
        self.echo
    }
    /// The plan being executed.
    pub fn current(&self) -> Option<&ValidPlan> {
        self.current.as_ref()
    }
    /// The newest accepted plan waiting for its first knot.
    pub fn pending(&self) -> Option<&ValidPlan> {
        self.pending.back()
    }
    /// How many accepted plans wait for their first knot.
    pub fn pending_len(&self) -> usize {
        self.pending.len()
    }

    /// Forgets the plans (not the order bookkeeping): the robot stops.
    pub fn clear(&mut self) {
        self.current = None;
        self.pending.clear();
    }

    /// Verifies (with a verifier), decodes and offers a plan received at robot time
    /// `received_s`.
    pub fn offer_bytes(&mut self, bytes: &[u8], received_s: f64) -> Result<(), PlanRejection> {
        if let Some(v) = &mut self.verifier {
            if v.verify(bytes).is_err() {
                return Err(self.refuse(PlanRejection::Signature));
            }
        }
        match JointPlan::decode(bytes) {
            Ok(plan) => self.take(&plan, received_s),
            Err(_) => Err(self.refuse(PlanRejection::Decode)),
        }
    }

    /// Validates a decoded plan received at robot time `received_s` and installs it (see the
    /// module docs); a refusal is counted and changes nothing but the echo. A player with a
    /// verifier refuses every decoded plan (`Signature`): only bytes can be verified.
    pub fn offer(&mut self, plan: &JointPlan, received_s: f64) -> Result<(), PlanRejection> {
        if self.verifier.is_some() {
            return Err(self.refuse(PlanRejection::Signature));
        }
        self.take(plan, received_s)
    }

    fn take(&mut self, plan: &JointPlan, received_s: f64) -> Result<(), PlanRejection> {
        let header = match &plan.header {
            Some(h) if h.stamp_s.is_finite() && received_s.is_finite() => h,
            _ => return Err(self.refuse(PlanRejection::Header)),
        };
        self.note_echo(&header.sender, header.seq, header.stamp_s, received_s);
        let valid = self
            .validate(plan, received_s)
            .and_then(|v| self.check_order(&v, header.stamp_s).map(|_| v));
        let valid = match valid {
            Ok(v) if v.basis_s < self.floor_s => {
                return Err(self.refuse(PlanRejection::BeforeResync))
            }
            Ok(v) => v,
            Err(why) => return Err(self.refuse(why)),
        };
        self.remember_sender(valid.sender.clone(), (valid.seq, header.stamp_s));
        self.counters.accepted += 1;
        let start = valid.start_robot_s();
        if start <= received_s {
            self.current = Some(valid);
            self.pending.clear();
        } else {
            // Older waiting plans that would take over from this one are superseded by it.
            while self
                .pending
                .back()
                .is_some_and(|p| p.start_robot_s() >= start)
            {
                self.pending.pop_back();
            }
            if self.pending.len() == MAX_PENDING {
                self.pending.pop_front();
            }
            self.pending.push_back(valid);
        }
        Ok(())
    }

    /// What to do for robot time `t_r` (see the module docs).
    pub fn demand(&mut self, t_r: f64) -> Demand {
        while self
            .pending
            .front()
            .is_some_and(|p| p.start_robot_s() <= t_r)
        {
            self.current = self.pending.pop_front();
        }
        match &self.current {
            Some(plan) if t_r.is_finite() && t_r <= plan.end_robot_s() => {
                let (q, qd) = plan.sample_robot(t_r);
                Demand::Track { q, qd }
            }
            _ => Demand::Stop,
        }
    }

    fn refuse(&mut self, why: PlanRejection) -> PlanRejection {
        self.counters.rejected[why as usize] += 1;
        why
    }

    fn note_echo(&mut self, sender: &str, seq: u64, stamp_s: f64, received_s: f64) {
        if let Some(&last) = self.echoed.get(sender) {
            self.counters.missing += seq.saturating_sub(last.saturating_add(1));
        }
        let newer = self.echoed.get(sender).is_none_or(|&last| seq > last)
            || self.accepted.get(sender).is_some_and(|&(_, stamp)| {
                stamp_s > stamp + self.config.restart_gap_s // restarted sender
            });
        if newer {
            if self.echoed.len() >= MAX_SENDERS && !self.echoed.contains_key(sender) {
                self.echoed.clear();
            }
            self.echoed.insert(sender.to_owned(), seq);
            self.echo = Some(PlanEcho {
                origin_stamp_s: stamp_s,
                received_s,
                origin_seq: seq,
            });
        }
    }

    fn remember_sender(&mut self, sender: String, last: (u64, f64)) {
        if self.accepted.len() >= MAX_SENDERS && !self.accepted.contains_key(&sender) {
            self.accepted.clear();
        }
        self.accepted.insert(sender, last);
    }

    fn check_order(&self, plan: &ValidPlan, stamp_s: f64) -> Result<(), PlanRejection> {
        match self.accepted.get(&plan.sender) {
            // An older stamp: a replay, also of a plan from before the sender restarted.
            Some(&(_, stamp)) if stamp_s < stamp => Err(PlanRejection::OutOfOrder),
            Some(&(seq, stamp))
                if plan.seq <= seq && stamp_s <= stamp + self.config.restart_gap_s =>
            {
                Err(PlanRejection::OutOfOrder)
            }
            _ => Ok(()),
        }
    }

    fn validate(&self, plan: &JointPlan, now_r: f64) -> Result<ValidPlan, PlanRejection> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use proto::v1::{Header, JointPoint};

    pub(crate) fn plan(seq: u64, times: &[f64], q: impl Fn(f64) -> f64, offset: f64) -> JointPlan {
        JointPlan {
            header: Some(Header {
                stamp_s: times[0],
                seq,
                sender: "service".into(),
            }),
            points: times
                .iter()
                .map(|&t| JointPoint {
                    t_s: t,
                    q: vec![q(t); N_JOINTS],
                    qd: vec![0.0; N_JOINTS],
                    board: None,
                })
                .collect(),
            robot_clock_offset_s: offset,
            ..JointPlan::default()
        }
    }

    #[test]
    fn executes_the_point_for_now_in_the_plan_clock() {
        let mut p = PlanPlayer::new(PlanConfig::default());
        // Service clock 100 s behind the robot clock.
        let msg = plan(1, &[0.0, 1.0, 2.0], |t| 0.1 * t, 100.0);
        p.offer(&msg, 100.5).unwrap();
        match p.demand(101.0) {
            Demand::Track { q, .. } => assert!((q[0] - 0.1).abs() < 1e-12),
            d => panic!("{d:?}"),
        }
        assert_eq!(p.demand(102.5), Demand::Stop, "past the end");
        let echo = p.echo().unwrap();
        assert_eq!((echo.origin_stamp_s, echo.received_s), (0.0, 100.5));
    }

    #[test]
    fn a_future_plan_waits_for_its_first_knot() {
        let mut p = PlanPlayer::new(PlanConfig::default());
        p.offer(&plan(1, &[0.0, 10.0], |_| 0.1, 0.0), 0.0).unwrap();
        p.offer(&plan(2, &[2.0, 10.0], |_| 0.2, 0.0), 1.0).unwrap();
        assert!(matches!(p.demand(1.5), Demand::Track { q, .. } if q[0] == 0.1));
        assert!(matches!(p.demand(2.0), Demand::Track { q, .. } if q[0] == 0.2));
        assert!(p.pending().is_none());
    }

    #[test]
    fn a_burst_of_waiting_plans_takes_over_in_turn_and_newer_plans_supersede_later_starts() {
        let mut p = PlanPlayer::new(PlanConfig::default());
        // A sender's stamps never go back, even where its plans start earlier.
        let stamped = |mut m: JointPlan, stamp: f64| {
            m.header.as_mut().unwrap().stamp_s = stamp;
            m
        };
        p.offer(&plan(1, &[0.0, 10.0], |_| 0.1, 0.0), 0.0).unwrap();
        // A stall delivers plans 2..=5 at once, starting at 1, 2, 3, 4.
        for k in 2..=5u64 {
            let start = (k - 1) as f64;
            p.offer(&plan(k, &[start, 10.0], |_| k as f64 * 0.1, 0.0), 0.5)
                .unwrap();
        }
        assert_eq!(p.pending_len(), 4);
        // The plan being played, by its joints (plan k holds k / 10).
        let q_at = |p: &mut PlanPlayer, t| match p.demand(t) {
            Demand::Track { q, .. } => (q[0] * 10.0).round() / 10.0,
            d => panic!("{d:?}"),
        };
        assert_eq!(q_at(&mut p, 0.9), 0.1);
        assert_eq!(q_at(&mut p, 1.0), 0.2);
        assert_eq!(q_at(&mut p, 2.5), 0.3);
        // Plan 6 starts at 3: plan 4 (start 3) and 5 (start 4) are superseded.
        p.offer(&stamped(plan(6, &[3.0, 10.0], |_| 0.6, 0.0), 4.5), 2.6)
            .unwrap();
        assert_eq!(p.pending_len(), 1);
        assert_eq!(q_at(&mut p, 3.0), 0.6);
        assert_eq!(q_at(&mut p, 5.0), 0.6);
        // A due plan ends every wait.
        p.offer(&plan(7, &[8.0, 10.0], |_| 0.7, 0.0), 5.0).unwrap();
        p.offer(&stamped(plan(8, &[4.0, 10.0], |_| 0.8, 0.0), 8.0), 5.0)
            .unwrap();
        assert_eq!(p.pending_len(), 0);
        assert_eq!(q_at(&mut p, 9.0), 0.8);
        // The wait is bounded.
        for k in 0..(MAX_PENDING as u64 + 10) {
            let start = 6.0 + k as f64 * 0.01;
            p.offer(
                &stamped(plan(9 + k, &[start, 10.0], |_| 0.0, 0.0), 8.0),
                5.5,
            )
            .unwrap();
        }
        assert_eq!(p.pending_len(), MAX_PENDING);
    }

    #[test]
    fn refusals_are_counted_by_reason() {
        let mut p = PlanPlayer::new(PlanConfig::default());
        let ok = plan(5, &[0.0, 1.0], |_| 0.0, 0.0);
        p.offer(&ok, 0.0).unwrap();
        let mut cases: Vec<(JointPlan, PlanRejection)> = Vec::new();
        let mut m = ok.clone();
        m.header = None;
        cases.push((m, PlanRejection::Header));
        let mut m = plan(6, &[0.0, 1.0], |_| 0.0, 0.0);
        m.points.clear();
        cases.push((m, PlanRejection::Length));
        let mut m = plan(6, &[0.0, 1.0], |_| 0.0, 0.0);
        m.points[1].q.pop();
        cases.push((m, PlanRejection::WrongJointCount));
        let mut m = plan(6, &[0.0, 1.0], |_| 0.0, 0.0);
        m.points[1].qd[2] = f64::NAN;
        cases.push((m, PlanRejection::NonFinite));
        cases.push((
            plan(6, &[0.0, 1.0], |_| 0.0, f64::INFINITY),
            PlanRejection::NonFinite,
        ));
        cases.push((
            plan(6, &[1.0, 1.0], |_| 0.0, 0.0),
            PlanRejection::NotIncreasing,
        ));
        cases.push((
            plan(6, &[0.0, 1.0], |_| 3.5, 0.0),
            PlanRejection::OutOfLimits,
        ));
        cases.push((plan(6, &[-5.0, -1.0], |_| 0.0, 0.0), PlanRejection::Stale));
        cases.push((
            plan(6, &[9.0, 10.0], |_| 0.0, 0.0),
            PlanRejection::TooFarAhead,
        ));
        cases.push((
            plan(5, &[0.0, 1.0], |_| 0.0, 0.0),
            PlanRejection::OutOfOrder,
        ));
        for (m, why) in &cases {
            assert_eq!(p.offer(m, 0.0), Err(*why));
        }
        assert_eq!(
            p.offer_bytes(&[0xff, 0xff, 0xff], 0.0),
            Err(PlanRejection::Decode)
        );
        let c = p.counters();
        assert_eq!(c.accepted, 1);
        assert_eq!(c.total_rejected(), cases.len() as u64 + 1);
        assert_eq!(c.rejected(PlanRejection::NonFinite), 2);
        // The current plan survived every refusal.
        assert_eq!(p.current().unwrap().seq, 5);
    }

    #[test]
    fn stale_plans_still_echo_and_restarted_senders_are_accepted() {
        let mut p = PlanPlayer::new(PlanConfig::default());
        assert_eq!(
            p.offer(&plan(3, &[-5.0, -1.0], |_| 0.0, 0.0), 0.0),
            Err(PlanRejection::Stale)
        );
        assert_eq!(p.echo().unwrap().origin_seq, 3);
        p.offer(&plan(10, &[0.0, 1.0], |_| 0.0, 0.0), 0.0).unwrap();
        // Restart: seq back to 1 but the stamp is 5 s later.
        p.offer(&plan(1, &[5.0, 6.0], |_| 0.0, 0.0), 5.0).unwrap();
        assert_eq!(p.current().unwrap().seq, 1);
        assert_eq!(p.echo().unwrap().origin_seq, 1);
    }

    #[test]
    fn gaps_in_a_senders_seq_count_as_missing_plans() {
        let mut p = PlanPlayer::new(PlanConfig::default());
        p.offer(&plan(3, &[0.0, 1.0], |_| 0.0, 0.0), 0.0).unwrap();
        p.offer(&plan(4, &[0.1, 1.0], |_| 0.0, 0.0), 0.1).unwrap();
        // 5 and 6 never arrive; a refused plan still counts as received.
        p.offer(&plan(7, &[-5.0, -1.0], |_| 0.0, 0.0), 0.2)
            .unwrap_err();
        assert_eq!(p.counters().missing, 2);
        // A replay, and a restarted sender (seq back to 1), are no gap.
        p.offer(&plan(4, &[0.1, 1.0], |_| 0.0, 0.0), 0.3)
            .unwrap_err();
        p.offer(&plan(1, &[5.0, 6.0], |_| 0.0, 0.0), 5.0).unwrap();
        assert_eq!(p.counters().missing, 2);
    }
}
