//! The operator's link: who holds control, its samples in its own clock, and its clock
//! estimated from the echoes of our status (see the parent module's timeline).
//!
//! Contract: [`Controller::joystick`] takes in one joystick payload or refuses it with a reason
//! (decode, header, stick, order, lease, freshness), changing nothing on refusal but the
//! receipt clock's refusal count and, for a sample out of order under the holder's own id, the
//! holder's record of them; an echo that does not verify is counted, not fatal.
//!
//! # Two streams under one id
//!
//! The holder's samples arrive in order (one client, one ordered link). Samples under its id
//! that keep arriving out of order (or again) mean a second stream under the same id: a client
//! started twice, or a stranger who claims the operator's id with seqs ahead of its own (its
//! samples are taken, the genuine ones refused). Nothing cheap tells which is genuine, so
//! neither is assisted: while [`CONFLICT_SAMPLES`] such samples fall within
//! [`CONFLICT_WINDOW_S`], the robot holds ([`Controller::operator_conflict`], hold reason
//! `operator conflict`).

use std::collections::VecDeque;

use proto::v1;
use proto::Message;

use super::inputs::{self, check_fresh, check_header, check_stick, echo_stamps, ReceiptClock};
use super::{echo_reason, Controller, DECODE, RECEIPT_WINDOW};
use crate::config::ServiceConfig;
use crate::latency::{Echo, PeerClock};

/// Out-of-order samples under the holder's id within [`CONFLICT_WINDOW_S`] that mean two
/// streams (see the module docs): at 50 Hz a conflicting stream gives 25 in that time, while a
/// sample delayed past a few of its successors gives one.
pub(super) const CONFLICT_SAMPLES: usize = 5;
/// The window of [`CONFLICT_SAMPLES`] (s), and so how long a conflict outlasts its last sample.
pub(super) const CONFLICT_WINDOW_S: f64 = 0.5;

/// The operator in control and what is known about its clock.
pub(super) struct Operator {
    pub(super) id: String,
    /// `(operator stamp, velocity)`, stamps strictly increasing.
    pub(super) samples: VecDeque<(f64, [f64; 2])>,
    pub(super) deadman: bool,
    pub(super) clock: PeerClock,
    pub(super) receipt: ReceiptClock,
    pub(super) last_echo_seq: Option<u64>,
    pub(super) last_received: f64,
    /// The newest accepted sample, echoed in every plan.
    pub(super) newest: Option<v1::ClockEcho>,
    /// Receipt times of the last [`CONFLICT_SAMPLES`] samples under this id refused as out of
    /// order or repeated.
    pub(super) disorder: VecDeque<f64>,
}

impl Operator {
    pub(super) fn new(id: &str, cfg: &ServiceConfig) -> Self {
        Self {
            id: id.to_owned(),
            samples: VecDeque::new(),
            deadman: false,
            clock: PeerClock::new(cfg.limits.echo_window, cfg.limits.max_echo_rtt_s),
            receipt: ReceiptClock::new(RECEIPT_WINDOW),
            last_echo_seq: None,
            last_received: f64::NEG_INFINITY,
            newest: None,
            disorder: VecDeque::with_capacity(CONFLICT_SAMPLES),
        }
    }

    /// Operator clock minus ours: from echoes, else from receipt times.
    pub(super) fn offset(&self) -> Option<f64> {
        self.clock
            .estimate()
            .map(|e| e.clock_offset_s)
            .or_else(|| self.receipt.offset())
    }
}

impl Controller {
    pub(super) fn joystick(
        &mut self,
        payload: &[u8],
        received: f64,
    ) -> Result<f64, inputs::Reason> {
        let msg = v1::JoystickSample::decode(payload).map_err(|_| DECODE)?;
        let h = check_header(&msg.header)?;
        let stick = check_stick(&msg, self.cfg.limits.max_speed)?;
        if let Err(why) = self.joystick_seq.check(h.sender, h.seq, received) {
            self.note_disorder(h.sender, received);
            return Err(why);
        }
        let stale_after = self.cfg.mpc.stale_after;
        let lease_timeout = self.cfg.limits.lease_timeout_s;
        if self.departures.refuses(h.sender, received, lease_timeout) {
            return Err("operator_left");
        }
        let takes_over = match &self.operator {
            None => true,
            Some(op) if op.id == h.sender => false,
            Some(op) if received - op.last_received > lease_timeout => true,
            Some(_) => return Err("not_in_control"),
        };
        let limits = &self.cfg.limits;
        // The holder's clock judges freshness; one taking over has none yet (no echoes, no
        // receipts), and becomes the holder only once its sample is accepted.
        if let Some(op) = self.operator.as_mut().filter(|_| !takes_over) {
            if let Some(offset) = op.offset() {
                if let Err(why) = check_fresh(
                    h.stamp_s - offset,
                    received,
                    limits.max_past_s,
                    limits.max_future_s,
                ) {
                    op.receipt.refused();
                    return Err(why);
                }
            }
        }
        if let Err(why) = self.joystick_seq.check_stamp(h.sender, h.stamp_s, received) {
            self.note_disorder(h.sender, received);
            return Err(why);
        }
        if takes_over {
            self.operator = Some(Operator::new(h.sender, &self.cfg));
        }
        let op = self.operator.as_mut().expect("set above");
        self.joystick_seq
            .accept(h.sender, h.seq, h.stamp_s, received);
        op.receipt.observe(h.stamp_s - received);
        op.samples.push_back((h.stamp_s, stick.velocity));
        op.deadman = stick.deadman;
        op.last_received = received;
        op.newest = Some(v1::ClockEcho {
            origin_stamp_s: h.stamp_s,
            received_s: received,
            origin_seq: h.seq,
        });
        let keep = self.cfg.mpc.history_s() + stale_after;
        while op.samples.front().is_some_and(|s| h.stamp_s - s.0 > keep) {
            op.samples.pop_front();
        }
        // The echo of our status: t1 ours, t2 and t3 the operator's, t4 = receipt.
        if let Some((t1, t2, seq)) = msg.status_echo.as_ref().and_then(echo_stamps) {
            if op.last_echo_seq != Some(seq) {
                op.last_echo_seq = Some(seq);
                let echo = Echo {
                    t1,
                    t2,
                    t3: h.stamp_s,
                    t4: received,
                };
                let verdict = if self.sent_status.contains(seq, t1) {
                    op.clock.add(echo).map_err(echo_reason)
                } else {
                    Err("echo_unknown")
                };
                if let Err(why) = verdict {
                    self.count_rejection(&format!("joystick/{why}"), 1);
                }
            }
        }
        Ok(h.stamp_s)
    }

    /// A sample under `sender`'s id, received at `received`, refused for its order.
    fn note_disorder(&mut self, sender: &str, received: f64) {
        if let Some(op) = self.operator.as_mut().filter(|op| op.id == sender) {
            if op.disorder.len() == CONFLICT_SAMPLES {
                op.disorder.pop_front();
            }
            op.disorder.push_back(received);
        }
    }

    /// `Some("operator conflict")` while two streams claim the holder's id at `now` (see the
    /// module docs).
    pub(super) fn operator_conflict(&self, now: f64) -> Option<&'static str> {
        let op = self.operator.as_ref()?;
        let oldest = *op.disorder.front()?;
        (op.disorder.len() == CONFLICT_SAMPLES && now - oldest <= CONFLICT_WINDOW_S)
            .then_some("operator conflict")
    }
}
