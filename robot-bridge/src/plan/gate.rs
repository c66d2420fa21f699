//! The plan gate: what a plan payload must pass, in the bridge's zenoh callback, before it may
//! take a place in the FRI thread's inbox, so that neither junk, nor replayed genuine plans,
//! nor forgeries crowd the genuine plans out of it.
//!
//! The checks run cheapest first, and each refuses with a [`PlanRejection`]:
//! 1. the length, at most [`PlanConfig::max_bytes`] (`Length`);
//! 2. a signature trailer's shape ([`has_signature_trailer`], `Signature`);
//! 3. the header, read without decoding the knots ([`peek_plan_header`]; `Decode`, or
//!    `Header` without one or with a stamp that is not finite);
//! 4. the order among the sender's *verified* plans, by the player's own rule ([`replays`],
//!    `OutOfOrder`): a replayed genuine plan is refused without a verification;
//! 5. the verification budget (`Unverified`, below);
//! 6. the signature (`Signature`), 60–80 µs.
//!
//! Only a plan that verifies moves the gate's bookkeeping (its sender's newest `seq` and
//! stamp), so no forgery can make the gate refuse a genuine plan for its order. What passes is
//! [`Verified`]: the FRI thread decodes and validates it without verifying it again.
//!
//! # The budget
//!
//! A forgery that passes the first four checks costs a whole verification, and a flood of them
//! at the control streams' priority keeps the callback busy while the transport drops what it
//! cannot deliver, genuine plans included. A genuine plan follows its sender's newest verified
//! one within [`NEAR_SEQS`] seqs (plans lost on the way leave gaps), so such a plan is always
//! verified. The others (a sender's first plan, a restarted sender's, one after a long loss,
//! and forgeries that do not follow the sequence) are verified within a budget of
//! [`FAR_RATE_HZ`] a second (bursts of [`FAR_BURST`]) and refused unverified beyond it. Without a
//! flood the budget is never reached. A forger that follows the genuine sequence still costs a
//! verification per plan: the budget bounds the naive flood, not that one.
//!
//! Contract: pure (time is an argument), never panics, bounded memory (at most `MAX_SENDERS`
//! senders).

use std::collections::HashMap;

use proto::signing::{has_signature_trailer, peek_plan_header, PlanVerifier, Verified};

use super::accept::replays;
use super::{PlanConfig, PlanRejection, MAX_SENDERS};
use crate::status::RateLimit;

/// Seqs after its sender's newest verified plan within which a plan is verified whatever the
/// budget (1.3 s of plans at 50 Hz).
pub const NEAR_SEQS: u64 = 64;
/// Verifications a second, on average, of plans not within [`NEAR_SEQS`] of their sender's.
pub const FAR_RATE_HZ: f64 = 500.0;
/// The most of those verified at once.
pub const FAR_BURST: u32 = 50;

/// The checks before the inbox (see the module docs).
#[derive(Clone, Debug)]
pub struct PlanGate {
    verifier: PlanVerifier,
    max_bytes: usize,
    restart_gap_s: f64,
    /// Per sender: newest verified `(seq, stamp)`.
    newest: HashMap<String, (u64, f64)>,
    /// The budget for plans far from their sender's sequence.
    far_budget: RateLimit,
    verifications: u64,
}

impl PlanGate {
    /// A gate for plans under `config`'s length and order rules, signed as `verifier` trusts.
    pub fn new(config: &PlanConfig, verifier: PlanVerifier) -> Self {
        Self {
            verifier,
            max_bytes: config.max_bytes(),
            restart_gap_s: config.restart_gap_s,
            newest: HashMap::new(),
            far_budget: RateLimit::new(FAR_RATE_HZ, FAR_BURST),
            verifications: 0,
        }
    }

    /// The longest payload the gate takes: a caller may refuse longer ones as
    /// [`PlanRejection::Length`] before copying them.
    pub fn max_bytes(&self) -> usize {
        self.max_bytes
    }

    /// How many signatures the gate has checked.
    pub fn verifications(&self) -> u64 {
        self.verifications
    }

    /// Checks `bytes`, received at `now_s` (any clock that does not go back: it paces the
    /// budget); a verified copy if they pass (see the module docs).
    pub fn admit(&mut self, bytes: &[u8], now_s: f64) -> Result<Verified, PlanRejection> {
        if bytes.len() > self.max_bytes {
            return Err(PlanRejection::Length);
        }
        if !has_signature_trailer(bytes) {
            return Err(PlanRejection::Signature);
        }
        let header = peek_plan_header(bytes)
            .map_err(|_| PlanRejection::Decode)?
            .filter(|h| h.stamp_s.is_finite())
            .ok_or(PlanRejection::Header)?;
        let last = self.newest.get(&header.sender).copied();
        if replays(last, header.seq, header.stamp_s, self.restart_gap_s) {
            return Err(PlanRejection::OutOfOrder);
        }
        let near =
            last.is_some_and(|(seq, _)| (1..=NEAR_SEQS).contains(&header.seq.wrapping_sub(seq)));
        if !near && !self.far_budget.allow(now_s) {
            return Err(PlanRejection::Unverified);
        }
        self.verifications += 1;
        let verified = self
            .verifier
            .admit(bytes.to_vec())
            .map_err(|_| PlanRejection::Signature)?;
        // A newer verified plan, or a restarted sender's first (`replays` let it through).
        if self.newest.len() >= MAX_SENDERS && !self.newest.contains_key(&header.sender) {
            self.newest.clear();
        }
        self.newest
            .insert(header.sender, (header.seq, header.stamp_s));
        Ok(verified)
    }
}
