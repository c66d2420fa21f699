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
//! Plans come from the network. The bridge node puts each through a [`PlanGate`] first, in its
//! zenoh callback: junk, replays of genuine plans and forgeries are refused there, and what
//! passes is [`Verified`], which [`PlanPlayer::offer_verified`] takes without verifying it
//! again. Bytes offered directly are checked here: with a [`PlanVerifier`] (the bridge node's
//! core always has one, `proto::signing`), [`PlanPlayer::offer_bytes`] first refuses a payload
//! longer than a plan of `max_points` knots can be (`joint_plan/length`,
//! [`PlanConfig::max_bytes`]: its length alone, so that a flood of large forgeries costs
//! nothing in proportion to its size), then checks the signature of the bytes as received,
//! before anything else is read from them: a forged plan changes nothing but the
//! `joint_plan/signature` count — not the echo, not the order bookkeeping.
//!
//! Then the plan is decoded and validated, and every refusal counted by [`PlanRejection`]: a
//! header with a finite stamp; 1…`max_points` knots; seven finite joints and velocities per
//! knot; strictly increasing finite times; every joint inside the position limits; a finite
//! offset; not over already (`t_last ≥ t_r − δ`); not starting more than `max_lead_s` ahead; a
//! `seq` above the last accepted one of the same sender (a sender whose stamp jumps ahead by
//! more than `restart_gap_s` is taken as restarted); and a stamp no older than the last accepted
//! one's. The last two refuse replays of genuine plans (`joint_plan/out_of_order`): the same
//! plan again, an older one, and one from before the sender's restart.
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

mod accept;
mod gate;
#[cfg(test)]
mod tests;

use std::collections::{HashMap, VecDeque};

use proto::signing::{PlanVerifier, Verified};
use proto::v1::JointPlan;
use proto::Message;

use crate::safety::Demand;

pub use accept::{PlanConfig, PlanRejection, ValidPlan, MAX_ENVELOPE_BYTES, MAX_KNOT_BYTES};
pub use gate::{PlanGate, FAR_BURST, FAR_RATE_HZ, NEAR_SEQS};

/// A plan payload on its way to the player: verified by the [`PlanGate`] (the bridge node's
/// plans), or bytes still to be checked (tests and tools that feed a core directly).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Inbound {
    Verified(Verified),
    Bytes(Vec<u8>),
}

impl Inbound {
    /// The payload as received.
    pub fn into_bytes(self) -> Vec<u8> {
        match self {
            Self::Verified(v) => v.into_bytes(),
            Self::Bytes(b) => b,
        }
    }
}

impl From<Vec<u8>> for Inbound {
    fn from(bytes: Vec<u8>) -> Self {
        Self::Bytes(bytes)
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
        if bytes.len() > self.config.max_bytes() {
            return Err(self.refuse(PlanRejection::Length));
        }
        if let Some(v) = &mut self.verifier {
            if v.verify(bytes).is_err() {
                return Err(self.refuse(PlanRejection::Signature));
            }
        }
        self.decode_and_take(bytes, received_s)
    }

    /// Offers a plan received at robot time `received_s`: bytes as [`offer_bytes`]
    /// does, and a [`Verified`] plan without verifying it again.
    ///
    /// [`offer_bytes`]: Self::offer_bytes
    pub fn offer_inbound(&mut self, plan: &Inbound, received_s: f64) -> Result<(), PlanRejection> {
        match plan {
            Inbound::Bytes(bytes) => self.offer_bytes(bytes, received_s),
            Inbound::Verified(v) => self.offer_verified(v, received_s),
        }
    }

    /// Decodes and offers a plan whose signature verified, received at robot time
    /// `received_s`.
    pub fn offer_verified(
        &mut self,
        plan: &Verified,
        received_s: f64,
    ) -> Result<(), PlanRejection> {
        if plan.bytes().len() > self.config.max_bytes() {
            return Err(self.refuse(PlanRejection::Length));
        }
        self.decode_and_take(plan.bytes(), received_s)
    }

    fn decode_and_take(&mut self, bytes: &[u8], received_s: f64) -> Result<(), PlanRejection> {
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
}
