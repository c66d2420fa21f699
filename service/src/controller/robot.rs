//! The robot link: joint states in (validated, their plan echoes feeding the robot's clock
//! estimate), and how long after sending a plan reaches the robot.
//!
//! The bridge echoes, in each joint state, the newest plan it had received (`seq`, our stamp
//! `t1`, its receipt `t2` in its clock). Each new echo is one clock sample ([`PeerClock`]) and
//! one arrival ([`ArrivalWindow`]); the plans between two echoes, which the bridge received in
//! one joint-state period and did not echo, are put at the later receipt when the previous
//! joint state brackets it closely (a stall delivers them together; an upper bound). The
//! plan delay a new plan's start must cover ([`Controller::robot_plan_delay`]) is the slowest
//! arrival of the last [`ARRIVAL_SPAN_S`], as the bridge reckons time with the offset estimate.
//!
//! The joint state also says whether the bridge commands the arm (`JointState.commanding`,
//! absent from older bridges): while it does not, the service holds ("robot not commanding"),
//! and when it starts (again) the service restarts its plans from the measured joints
//! ([`Robot::take_restart`]): the bridge follows only plans made from a joint state after its
//! re-entry.
//!
//! Contract: pure (receipt times are arguments); refusals are counted by the caller's reason.

use proto::v1;
use proto::Message;

use super::inputs::{
    self, check_fresh, check_header, check_joint_state, echo_stamps, SequenceTracker,
};
use super::{echo_reason, Controller, DECODE};
use crate::latency::{ArrivalWindow, Echo, PeerClock, PeerEstimate};

/// Span of the plan arrivals a plan's start must cover (s): long enough to hold several of a
/// lossy link's stalls, short enough to let a past one go.
const ARRIVAL_SPAN_S: f64 = 5.0;
/// Most plan arrivals kept (a bound on memory: 5 s at 200 Hz).
const ARRIVAL_CAPACITY: usize = 1024;
/// Joint states at most this far apart (robot clock) bracket a receipt closely enough to bound
/// the arrival of plans the bridge never echoed (it echoes only the newest of those received
/// between two joint states); across a longer gap (a cut link) the plans in between may have
/// been lost, not late.
const ARRIVAL_BRACKET_S: f64 = 0.05;
/// The robot bridge's clock and the newest joint state (echoed in every plan).
pub(super) struct Robot {
    pub(super) seq: SequenceTracker,
    pub(super) clock: PeerClock,
    /// How late our plans reached the bridge (its clock): the plan start's lead.
    arrivals: ArrivalWindow,
    sender: Option<String>,
    /// The newest echoed plan `seq`, and the latest joint-state stamp (robot clock) that still
    /// echoed it: plans after it were received after that stamp.
    last_echo: Option<(u64, f64)>,
    pub(super) echo: Option<v1::ClockEcho>,
    /// The newest joint state's `commanding` (None: not reported) and measured joints.
    pub(super) commanding: Option<bool>,
    q_measured: Option<[f64; 7]>,
    /// Commanding started since the last cycle: restart from these measured joints.
    restart: Option<[f64; 7]>,
}

impl Robot {
    pub(super) fn new(seq: SequenceTracker, clock: PeerClock) -> Self {
        Self {
            seq,
            clock,
            arrivals: ArrivalWindow::new(ARRIVAL_SPAN_S, ARRIVAL_CAPACITY),
            sender: None,
            last_echo: None,
            echo: None,
            commanding: None,
            q_measured: None,
            restart: None,
        }
    }

    /// Why the service holds on the robot's account: the bridge reports that it does not
    /// command the arm.
    pub(super) fn hold(&self) -> Option<&'static str> {
        (self.commanding == Some(false)).then_some("robot not commanding")
    }

    /// The measured joints to restart from, once per start of commanding.
    pub(super) fn take_restart(&mut self) -> Option<[f64; 7]> {
        self.restart.take()
    }

    fn note_commanding(&mut self, msg: &v1::JointState) {
        let q: Option<[f64; 7]> = msg.q_measured.as_slice().try_into().ok();
        if msg.commanding == Some(true) && self.commanding != Some(true) {
            self.restart = q;
        }
        self.commanding = msg.commanding;
        self.q_measured = q.or(self.q_measured);
    }
}

impl Controller {
    pub(super) fn joint_state(
        &mut self,
        payload: &[u8],
        received: f64,
    ) -> Result<f64, inputs::Reason> {
        let msg = v1::JointState::decode(payload).map_err(|_| DECODE)?;
        let h = check_header(&msg.header)?;
        check_joint_state(&msg)?;
        self.robot.seq.check(h.sender, h.seq, received)?;
        if self.robot.sender.as_deref() != Some(h.sender) {
            // A new bridge: its clock is another one.
            self.robot.sender = Some(h.sender.to_owned());
            self.robot.clock.reset();
            self.robot.arrivals.reset();
            self.robot.last_echo = None;
        }
        if let Some(est) = self.robot.clock.estimate() {
            let limits = &self.cfg.limits;
            check_fresh(
                h.stamp_s - est.clock_offset_s,
                received,
                limits.max_past_s,
                limits.max_future_s,
            )?;
        }
        self.robot.seq.check_stamp(h.sender, h.stamp_s, received)?;
        self.robot.seq.accept(h.sender, h.seq, h.stamp_s, received);
        self.robot.note_commanding(&msg);
        self.robot.echo = Some(v1::ClockEcho {
            origin_stamp_s: h.stamp_s,
            received_s: received,
            origin_seq: h.seq,
        });
        if let Some((t1, t2, seq)) = msg.plan_echo.as_ref().and_then(echo_stamps) {
            let previous = self.robot.last_echo;
            if previous.is_none_or(|(s, _)| s != seq) {
                let echo = Echo {
                    t1,
                    t2,
                    t3: h.stamp_s,
                    t4: received,
                };
                let verdict = if self.sent_plans.contains(seq, t1) {
                    self.robot.clock.add(echo).map_err(echo_reason)
                } else {
                    Err("echo_unknown")
                };
                match verdict {
                    Ok(()) => self.note_arrivals(previous, seq, t1, t2),
                    Err(why) => self.count_rejection(&format!("joint_state/{why}"), 1),
                }
            }
            self.robot.last_echo = Some((seq, h.stamp_s));
        }
        Ok(h.stamp_s)
    }

    /// Records the arrival of plan `seq` (sent `t1`, received `t2`, robot clock) and, when the
    /// previous echo brackets it closely, of the plans since `previous` that the bridge did not
    /// echo: each was received after the previous joint state and by `t2`, and `t2` is taken
    /// (an upper bound: a stall delivers them together).
    fn note_arrivals(&mut self, previous: Option<(u64, f64)>, seq: u64, t1: f64, t2: f64) {
        let bracketed = previous.filter(|&(last, t3)| last < seq && t2 - t3 <= ARRIVAL_BRACKET_S);
        if let Some((last, _)) = bracketed {
            let first = (last + 1).max(seq.saturating_sub(ARRIVAL_CAPACITY as u64));
            for k in first..seq {
                if let Some(sent) = self.sent_plans.stamp(k) {
                    self.robot.arrivals.add(sent, t2);
                }
            }
        }
        self.robot.arrivals.add(t1, t2);
    }

    /// How long after sending a plan reaches the robot, as the bridge reckons time: the slowest
    /// recent arrival ([`ArrivalWindow`]); before any, the echoes' median delay.
    pub(super) fn robot_plan_delay(&self, est: Option<PeerEstimate>) -> f64 {
        est.map_or(0.0, |e| {
            self.robot
                .arrivals
                .due_delay(e.clock_offset_s)
                .unwrap_or(e.delay_s)
        })
    }
}
