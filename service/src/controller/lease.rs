//! The single-operator rule as a lease, and the notices that tell a refused sender why.
//!
//! One operator holds control at a time. It takes the lease with its first accepted sample when
//! nobody holds it, and keeps it while
//! - its liveliness token lives: the shell reports the token's end with
//!   [`Controller::operator_left`](super::Controller::operator_left), which ends the lease at
//!   once (the robot holds: no samples; the next operator may take over), and
//! - it keeps streaming: silent past `mpc.stale_after` the robot holds (the core decides from
//!   the sample ages) but the lease stays; silent past `limits.lease_timeout_s` the lease ends.
//!
//! Another operator's samples are refused meanwhile (`joystick/not_in_control`, detail
//! `held by <holder>`). Samples of an operator whose token went away are refused
//! (`joystick/operator_left`) until it declares a token again or `lease_timeout_s` passes:
//! samples still in flight when a client dies must not hand it the lease back. An operator that
//! never declares a token is governed by the timeout alone.
//!
//! Every refusal becomes a [`RefusalNotice`] for the shell to publish: at most one per sender and
//! reason every [`NOTICE_INTERVAL_S`] (of receive time), at most [`MAX_PENDING_NOTICES`] waiting
//! (a controller whose notices nobody takes, as in `service bench`, does not grow).

use std::collections::HashMap;

use proto::keys::Stream;
use proto::v1;
use proto::Message;

use super::inputs::check_header;
use super::Controller;

/// Shortest interval between two notices of one sender and reason (s, receive time).
pub const NOTICE_INTERVAL_S: f64 = 0.5;
/// Notices kept until the shell takes them; later ones are dropped.
pub const MAX_PENDING_NOTICES: usize = 64;
/// (sender, reason) pairs remembered by the rate limit.
const MAX_NOTICE_KEYS: usize = 256;
/// Departed operators remembered.
const MAX_DEPARTED: usize = 32;

impl Controller {
    /// The liveliness token of operator `id` appeared: its samples are welcome again.
    pub fn operator_joined(&mut self, id: &str) {
        self.departures.joined(id);
    }

    /// The liveliness token of operator `id` went away at `now`: if it holds the lease, the lease
    /// ends at once (returns true); its samples are refused for `limits.lease_timeout_s` unless
    /// it comes back.
    pub fn operator_left(&mut self, id: &str, now: f64) -> bool {
        self.departures.left(id, now);
        let held = self.operator.as_ref().is_some_and(|op| op.id == id);
        if held {
            self.operator = None;
        }
        held
    }

    /// Who holds the lease at `now`, if anyone.
    pub fn operator_in_control(&self, now: f64) -> Option<&str> {
        self.operator
            .as_ref()
            .filter(|op| now - op.last_received <= self.cfg.limits.lease_timeout_s)
            .map(|op| op.id.as_str())
    }

    /// The refusals to publish since the last call (rate-limited: see the module docs).
    pub fn take_notices(&mut self) -> Vec<RefusalNotice> {
        self.notices.take()
    }
}

/// A refusal to tell its sender about (published as a `RejectedInput` without payload).
#[derive(Clone, Debug, PartialEq)]
pub struct RefusalNotice {
    pub stream: Stream,
    /// As counted, `<stream>/<why>`.
    pub reason: String,
    /// The refused message's `Header.sender` ("" if it had no valid header).
    pub sender: String,
    /// More about the reason (`held by <holder>`), or "".
    pub detail: String,
    /// Service clock at receipt (s).
    pub received_s: f64,
}

/// Operators whose liveliness token went away, with the time it did.
#[derive(Debug, Default)]
pub struct Departures {
    left: HashMap<String, f64>,
}

impl Departures {
    pub fn left(&mut self, id: &str, now: f64) {
        if !self.left.contains_key(id) && self.left.len() >= MAX_DEPARTED {
            if let Some(oldest) = self
                .left
                .iter()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .map(|(k, _)| k.clone())
            {
                self.left.remove(&oldest);
            }
        }
        self.left.insert(id.to_owned(), now);
    }

    pub fn joined(&mut self, id: &str) {
        self.left.remove(id);
    }

    /// Whether a sample of `id` received at `received` comes from an operator that left less
    /// than `lease_timeout` ago.
    pub fn refuses(&self, id: &str, received: f64, lease_timeout: f64) -> bool {
        self.left
            .get(id)
            .is_some_and(|&t| received - t <= lease_timeout)
    }
}

/// The rate-limited queue of notices.
#[derive(Debug, Default)]
pub struct Notices {
    last: HashMap<(String, String), f64>,
    pending: Vec<RefusalNotice>,
}

impl Notices {
    /// Queues `notice` unless one of the same sender and reason was queued less than
    /// [`NOTICE_INTERVAL_S`] before it; returns whether it was queued.
    pub fn offer(&mut self, notice: RefusalNotice) -> bool {
        let key = (notice.sender.clone(), notice.reason.clone());
        let t = notice.received_s;
        if self
            .last
            .get(&key)
            .is_some_and(|&last| (t - last).abs() < NOTICE_INTERVAL_S)
        {
            return false;
        }
        if self.pending.len() >= MAX_PENDING_NOTICES {
            return false;
        }
        if !self.last.contains_key(&key) && self.last.len() >= MAX_NOTICE_KEYS {
            self.last
                .retain(|_, &mut last| (t - last).abs() < NOTICE_INTERVAL_S);
            if self.last.len() >= MAX_NOTICE_KEYS {
                self.last.clear();
            }
        }
        self.last.insert(key, t);
        self.pending.push(notice);
        true
    }

    /// The queued notices, oldest first.
    pub fn take(&mut self) -> Vec<RefusalNotice> {
        std::mem::take(&mut self.pending)
    }
}

/// The sender named in a payload of input `stream`, if it decodes and its header passes the checks.
pub fn sender_of(stream: Stream, payload: &[u8]) -> String {
    fn sender<M: Message + Default>(
        payload: &[u8],
        header: fn(&M) -> &Option<v1::Header>,
    ) -> String {
        M::decode(payload)
            .ok()
            .and_then(|m| check_header(header(&m)).ok().map(|h| h.sender.to_owned()))
            .unwrap_or_default()
    }
    match stream {
        Stream::Joystick => sender::<v1::JoystickSample>(payload, |m| &m.header),
        Stream::Obstacles => sender::<v1::ObstacleUpdate>(payload, |m| &m.header),
        Stream::BoardPose => sender::<v1::BoardPose>(payload, |m| &m.header),
        Stream::JointState => sender::<v1::JointState>(payload, |m| &m.header),
        // Not inputs of the service: refused before decoding.
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::super::Verdict;
    use super::*;
    use crate::config::ServiceConfig;

    fn sample(sender: &str, seq: u64, stamp_s: f64) -> Vec<u8> {
        v1::JoystickSample {
            header: Some(v1::Header {
                stamp_s,
                seq,
                sender: sender.into(),
            }),
            velocity: Some(v1::Vec2 { x: 0.05, y: 0.0 }),
            deadman: true,
            ..Default::default()
        }
        .encode_to_vec()
    }

    /// Streams `sender` at 50 Hz over `[from, to)` (receipt = stamp), returning the verdicts.
    fn stream(
        ctl: &mut Controller,
        sender: &str,
        seq: &mut u64,
        from: f64,
        to: f64,
    ) -> Vec<Verdict> {
        let mut out = Vec::new();
        let mut t = from;
        while t < to {
            *seq += 1;
            out.push(ctl.ingest(Stream::Joystick, &sample(sender, *seq, t), t));
            t += 0.02;
        }
        out
    }

    fn refused(verdicts: &[Verdict], reason: &str) -> bool {
        !verdicts.is_empty()
            && verdicts
                .iter()
                .all(|v| matches!(v, Verdict::Rejected { reason: r } if r == reason))
    }

    fn accepted(verdicts: &[Verdict]) -> bool {
        !verdicts.is_empty()
            && verdicts
                .iter()
                .all(|v| matches!(v, Verdict::Accepted { .. }))
    }

    #[test]
    fn a_second_operator_is_refused_and_told_who_holds_the_lease() {
        let cfg = ServiceConfig::default();
        let mut ctl = Controller::new(&cfg, 100.0).unwrap();
        let (mut s1, mut s2) = (0, 0);
        assert!(accepted(&stream(&mut ctl, "op-1", &mut s1, 100.0, 101.0)));
        assert_eq!(ctl.operator_in_control(101.0), Some("op-1"));
        assert!(ctl.take_notices().is_empty());
        // op-2 streams for 1 s while op-1 does: 50 refusals, a notice every 0.5 s.
        let mut t = 101.0;
        let mut verdicts = Vec::new();
        while t < 102.0 {
            verdicts.extend(stream(&mut ctl, "op-1", &mut s1, t, t + 0.01));
            verdicts.extend(stream(&mut ctl, "op-2", &mut s2, t + 0.01, t + 0.02));
            t += 0.02;
        }
        let (of_1, of_2): (Vec<Verdict>, Vec<Verdict>) = (
            verdicts.iter().step_by(2).cloned().collect(),
            verdicts.iter().skip(1).step_by(2).cloned().collect(),
        );
        assert!(accepted(&of_1));
        assert!(refused(&of_2, "joystick/not_in_control"));
        let notices = ctl.take_notices();
        assert_eq!(notices.len(), 2, "{notices:?}");
        for n in &notices {
            assert_eq!(n.stream, Stream::Joystick);
            assert_eq!(n.reason, "joystick/not_in_control");
            assert_eq!(n.sender, "op-2");
            assert_eq!(n.detail, "held by op-1");
        }
        assert!(notices[1].received_s - notices[0].received_s >= NOTICE_INTERVAL_S);
        assert_eq!(
            ctl.rejections()["joystick/not_in_control"],
            of_2.len() as u64
        );
    }

    #[test]
    fn silence_holds_the_robot_but_only_the_lease_timeout_frees_the_lease() {
        let cfg = ServiceConfig::default();
        let (stale_after, lease) = (cfg.mpc.stale_after, cfg.limits.lease_timeout_s);
        let mut ctl = Controller::new(&cfg, 100.0).unwrap();
        let (mut s1, mut s2) = (0, 0);
        assert!(accepted(&stream(&mut ctl, "op-1", &mut s1, 100.0, 101.0)));
        let last = 101.0 - 0.02;
        // Silent past stale_after: the robot holds, op-1 keeps the lease, op-2 is refused.
        let t = last + stale_after + 0.1;
        let c = ctl.step(t, 0.0, &|| t);
        assert_eq!(c.status.mode, v1::Mode::Hold as i32);
        assert_eq!(c.status.operator_in_control, "op-1");
        assert!(refused(
            &stream(&mut ctl, "op-2", &mut s2, t, last + lease - 0.1),
            "joystick/not_in_control"
        ));
        // op-1 resumes within the lease: still its.
        let resume = last + lease - 0.05;
        assert!(accepted(&stream(
            &mut ctl,
            "op-1",
            &mut s1,
            resume,
            resume + 0.1
        )));
        // Silent past the lease timeout: op-2 takes over.
        let last = resume + 0.1; // at or after the last sample
        let after = last + lease + 0.01;
        assert_eq!(ctl.operator_in_control(after), None);
        assert_eq!(
            ctl.step(after, 0.0, &|| after).status.operator_in_control,
            ""
        );
        assert!(accepted(&stream(
            &mut ctl,
            "op-2",
            &mut s2,
            after,
            after + 0.5
        )));
        assert_eq!(ctl.operator_in_control(after + 0.5), Some("op-2"));
        assert!(refused(
            &stream(&mut ctl, "op-1", &mut s1, after + 0.5, after + 0.6),
            "joystick/not_in_control"
        ));
    }

    #[test]
    fn a_refused_takeover_leaves_the_lease_as_it_was() {
        // A sender's order is remembered for `max_past_s`; longer than the lease here, so a
        // former holder's out-of-order sample can arrive once the lease is free.
        let mut cfg = ServiceConfig::default();
        cfg.limits.max_past_s = 10.0;
        let mut ctl = Controller::new(&cfg, 100.0).unwrap();
        let (mut s1, mut s2) = (0, 0);
        assert!(accepted(&stream(&mut ctl, "op-2", &mut s2, 100.0, 101.0)));
        assert!(accepted(&stream(&mut ctl, "op-1", &mut s1, 104.1, 104.5)));
        // op-1's lease has lapsed; op-2 sends a sample older than its last accepted one.
        let at = 104.5 + cfg.limits.lease_timeout_s + 0.1;
        let verdict = ctl.ingest(Stream::Joystick, &sample("op-2", s2 + 1, 100.5), at);
        assert!(refused(&[verdict], "joystick/out_of_order"));
        // Still op-1's link, its clock estimate kept: it takes up again as it was.
        let holder = ctl
            .operator
            .as_ref()
            .map(|o| (o.id.as_str(), o.offset().is_some()));
        assert_eq!(holder, Some(("op-1", true)));
        assert!(accepted(&stream(&mut ctl, "op-1", &mut s1, at, at + 0.1)));
    }

    #[test]
    fn a_departed_token_ends_the_lease_at_once_and_its_late_samples_are_refused() {
        let cfg = ServiceConfig::default();
        let lease = cfg.limits.lease_timeout_s;
        let mut ctl = Controller::new(&cfg, 100.0).unwrap();
        let (mut s1, mut s2) = (0, 0);
        assert!(accepted(&stream(&mut ctl, "op-1", &mut s1, 100.0, 101.0)));
        // Leaving of someone who does not hold the lease changes nothing.
        assert!(!ctl.operator_left("op-2", 101.0));
        assert_eq!(ctl.operator_in_control(101.0), Some("op-1"));
        ctl.operator_joined("op-2");
        // op-1's token goes: the lease ends now, the robot holds.
        assert!(ctl.operator_left("op-1", 101.0));
        assert_eq!(ctl.operator_in_control(101.0), None);
        let c = ctl.step(101.0, 0.0, &|| 101.0);
        assert_eq!(c.status.mode, v1::Mode::Hold as i32);
        assert_eq!(c.status.operator_in_control, "");
        // A sample of op-1 still in flight does not give it the lease back.
        assert!(refused(
            &stream(&mut ctl, "op-1", &mut s1, 101.0, 101.01),
            "joystick/operator_left"
        ));
        // op-2 takes over at once.
        assert!(accepted(&stream(&mut ctl, "op-2", &mut s2, 101.02, 101.5)));
        assert_eq!(ctl.operator_in_control(101.5), Some("op-2"));
        // op-1 comes back (new token): refused as op-2 holds, and told so.
        ctl.operator_joined("op-1");
        assert!(refused(
            &stream(&mut ctl, "op-1", &mut s1, 101.5, 101.6),
            "joystick/not_in_control"
        ));
        let last = ctl.take_notices().pop().unwrap();
        assert_eq!(
            (last.sender.as_str(), last.detail.as_str()),
            ("op-1", "held by op-2")
        );
        // A tokenless departed operator may stream again once the lease timeout has passed.
        assert!(ctl.operator_left("op-2", 101.6));
        ctl.operator_left("op-1", 101.6);
        assert!(refused(
            &stream(&mut ctl, "op-1", &mut s1, 101.6, 101.6 + lease - 0.1),
            "joystick/operator_left"
        ));
        assert!(accepted(&stream(
            &mut ctl,
            "op-1",
            &mut s1,
            101.6 + lease + 0.01,
            101.6 + lease + 0.2
        )));
    }

    #[test]
    fn notices_are_rate_limited_per_sender_and_reason_and_bounded() {
        let mut notices = Notices::default();
        let n = |sender: &str, reason: &str, t: f64| RefusalNotice {
            stream: Stream::Joystick,
            reason: reason.into(),
            sender: sender.into(),
            detail: String::new(),
            received_s: t,
        };
        assert!(notices.offer(n("a", "joystick/x", 0.0)));
        assert!(!notices.offer(n("a", "joystick/x", 0.1)));
        assert!(notices.offer(n("a", "joystick/y", 0.1)));
        assert!(notices.offer(n("b", "joystick/x", 0.1)));
        assert!(notices.offer(n("a", "joystick/x", NOTICE_INTERVAL_S)));
        assert_eq!(notices.take().len(), 4);
        // Nobody takes them: the queue stops growing.
        for i in 0..10 * MAX_PENDING_NOTICES {
            notices.offer(n(&format!("s{i}"), "joystick/x", 1.0));
        }
        assert_eq!(notices.take().len(), MAX_PENDING_NOTICES);
        assert_eq!(sender_of(Stream::Joystick, &[0xff, 0x01]), "");
        assert_eq!(sender_of(Stream::Joystick, &sample("op-7", 1, 1.0)), "op-7");
    }
}
