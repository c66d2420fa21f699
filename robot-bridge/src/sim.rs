//! A pure, deterministic simulation of the KUKA LWR controller's side of FRI 1.x.
//!
//! The controller runs cycles at times `t_k` (passed in). In cycle `k` it
//!
//! 1. advances the arm from `t_{k−1}` to `t_k` along the reference set in cycle `k−1`
//!    (critically damped tracking within the velocity/acceleration limits);
//! 2. takes the answers that arrived since `t_{k−1}`: an answer is *in time* for measurement
//!    `k−1` if it decodes, reflects `sendSeqCount_{k−1}` and its latency
//!    `arrival − t_{k−1}` is at most `answer_deadline`; otherwise the cycle is a miss;
//! 3. updates the FRI statistics and quality (see [`TimingStatistics`], [`QualityThresholds`]);
//! 4. runs the KRL program and the FRI state machine:
//!    `MON → CMD` once the remote asks (see [`KrlRequest`]) and quality has been at least
//!    `handshake_quality` for `handshake_cycles` consecutive cycles;
//!    `CMD → MON` gracefully when the remote withdraws its request, and *forced* (robot stopped,
//!    a [`Fault`] latched until the remote withdraws its request) when quality falls below
//!    `keep_command_quality`, more than `max_consecutive_misses` answers are missed in a row, or
//!    a target lies outside the position limits or implies `|Δq|/T > v_max`;
//!    in `CMD` with power on the next reference is the answer's `jntPos`, a single miss is
//!    bridged by linear extrapolation;
//! 5. emits measurement `k` (916 bytes): `msrJntPos = q(t_k)`, `cmdJntPos` = the KRL program's
//!    hold position, `cmdJntPosFriOffset` = reference − hold (zero in monitor mode), so a
//!    mirroring remote sends back exactly the current reference.
//!
//! An answer is applied from the next cycle on, so the arm reaches an answered target two cycles
//! after the measurement it answered. Contract: no clock, no sockets, no randomness; the same
//! inputs give the same datagrams bit for bit; bad arguments are a [`CoreError`], malformed
//! answers are counted and treated as missing, nothing panics. Fields the simulation does not
//! model (Cartesian pose, torques, Jacobian, mass matrix, gravity) are zero; the Cartesian pose
//! will come from `control-core::lwr` once it exists.
//!
//! [`KrlRequest`]: crate::fri::KrlRequest

mod config;
mod measurement;
mod servo;
mod timing;

pub use config::SimConfig;
pub use servo::MAX_SUBSTEP;
pub use timing::{QualityLevel, QualityThresholds, TimingStatistics};

use control_core::lwr::JointLimits;
use control_core::{CoreError, CoreResult};

use crate::fri::{
    decode_command, encode_measurement, CmdFlags, Command, Measurement, Quality, State, LBR_MNJ,
    MEASUREMENT_SIZE,
};
use servo::{Segment, Servo};
use timing::Timing;

/// Send times remembered for matching reflected counters (cycles).
const SEND_HISTORY: usize = 64;

/// One datagram received by the controller, with its arrival time (s, same clock as `now`).
#[derive(Clone, Copy, Debug)]
pub struct Answer<'a> {
    pub bytes: &'a [u8],
    pub arrival: f64,
}

/// Why the controller forced monitor mode and stopped the robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// Timing quality fell below `keep_command_quality`, or too many answers in a row were missed.
    Timing {
        quality: Quality,
        consecutive_misses: u32,
    },
    /// A commanded joint position outside the position limits.
    PositionLimit { joint: usize, target: f64 },
    /// A commanded step implying a joint velocity beyond the velocity limit.
    VelocityLimit { joint: usize, velocity: f64 },
}

/// A change of the interface state in a cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Transition {
    /// Monitor → command (the KRL program called `friStart`).
    EnteredCommand,
    /// Command → monitor because the remote withdrew its request.
    LeftCommand,
    /// Command → monitor forced, robot stopped.
    Fallback(Fault),
}

/// Counters of what the controller received.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimCounters {
    pub cycles: u64,
    /// Answers that decoded and counted for their cycle.
    pub in_time: u64,
    /// Answers that decoded but reflected an older measurement or came after the deadline.
    pub late: u64,
    /// Answers reflecting a counter the controller never sent (recently).
    pub stray: u64,
    /// Datagrams refused by the codec (wrong size, id, packet size, non-finite values).
    pub rejected: u64,
    /// Forced fallbacks to monitor mode.
    pub faults: u64,
}

/// What one cycle produced.
#[derive(Clone, Copy, Debug)]
pub struct CycleOutput {
    /// The measurement datagram to send.
    pub datagram: [u8; MEASUREMENT_SIZE],
    /// The same, typed.
    pub measurement: Measurement,
    pub transition: Option<Transition>,
}

/// The simulated controller (see the module docs).
#[derive(Clone, Debug)]
pub struct SimController {
    config: SimConfig,
    servo: Servo,
    /// Reference of the cycle being integrated next.
    segment: Segment,
    /// The KRL program's position (`cmdJntPos`).
    hold: [f64; LBR_MNJ],
    state: State,
    quality: Quality,
    timing: Timing,
    power_on: bool,
    fault: Option<Fault>,
    /// Last request read from an in-time answer.
    requested: bool,
    good_streak: u32,
    send_seq: u16,
    /// `sendSeqCount` of the last valid answer (reflected in the next measurement).
    refl_seq: u16,
    /// Send times of recent measurements, by sequence counter.
    sent: [(u16, f64); SEND_HISTORY],
    last_now: Option<f64>,
    counters: SimCounters,
}

impl SimController {
    /// A controller in monitor mode at rest at `config.initial_q`.
    pub fn new(config: SimConfig) -> CoreResult<Self> {
        config.validate()?;
        let q = config.initial_q;
        Ok(Self {
            config,
            servo: Servo::at_rest(q),
            segment: Segment::hold(q, config.cycle_time),
            hold: q,
            state: State::Monitor,
            quality: Quality::Unacceptable,
            timing: Timing::new(config.stats_window),
            power_on: config.power_on,
            fault: None,
            requested: false,
            good_streak: 0,
            send_seq: 0,
            refl_seq: 0,
            sent: [(0, f64::NEG_INFINITY); SEND_HISTORY],
            last_now: None,
            counters: SimCounters::default(),
        })
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }
    pub fn state(&self) -> State {
        self.state
    }
    pub fn quality(&self) -> Quality {
        self.quality
    }
    /// The latched fault, if the last fallback has not been acknowledged by the remote.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }
    /// The last measurement actually left at `t` (s, the cycle's clock), later than its cycle's
    /// time (a controller whose own thread was held up after the cycle began): its answer's
    /// latency counts from then. Earlier or non-finite times are ignored.
    pub fn mark_sent(&mut self, t: f64) {
        let last = self.send_seq.wrapping_sub(1);
        let slot = &mut self.sent[usize::from(last) % SEND_HISTORY];
        if self.last_now.is_some() && slot.0 == last && t.is_finite() && t > slot.1 {
            slot.1 = t;
        }
    }

    pub fn counters(&self) -> SimCounters {
        self.counters
    }
    pub fn statistics(&self) -> TimingStatistics {
        self.timing.statistics()
    }
    /// Joint positions now (rad).
    pub fn q(&self) -> [f64; LBR_MNJ] {
        self.servo.q
    }
    /// Joint velocities now (rad/s).
    pub fn qd(&self) -> [f64; LBR_MNJ] {
        self.servo.qd
    }
    /// The reference the arm is tracking in the coming cycle (rad).
    pub fn reference(&self) -> [f64; LBR_MNJ] {
        self.segment.to
    }

    /// Switches drive power. Without power the arm is braked where it is and targets are ignored;
    /// the interface state is unchanged (the remote must mirror).
    pub fn set_power(&mut self, on: bool) {
        if self.power_on && !on {
            self.stop_here();
        }
        self.power_on = on;
    }

    /// The KRL program moves the arm in monitor mode (a PTP motion, or a hand guiding it): the
    /// controller's position becomes `q` and the arm goes there within the controller's limits.
    /// Refused in command mode or outside the position limits.
    pub fn krl_move(&mut self, q: [f64; LBR_MNJ]) -> CoreResult<()> {
        if self.state == State::Command {
            return Err(CoreError::InvalidConfig(
                "krl_move: the KRL program moves the arm only in monitor mode".into(),
            ));
        }
        if let Some(j) = (0..LBR_MNJ).find(|&j| !within(&self.config.limits, j, q[j])) {
            return Err(CoreError::OutOfRange {
                what: "krl_move target",
                value: q[j],
                min: -self.config.limits.pos[j],
                max: self.config.limits.pos[j],
            });
        }
        self.hold = q;
        self.segment = Segment::hold(q, self.config.cycle_time);
        Ok(())
    }

    /// The KRL program leaves command mode by itself (`friStop`), without a fault: the robot
    /// stops where it is and the interface goes to monitor mode; command mode comes back only
    /// through a new handshake (a request in an answer to a monitor-mode measurement, and the
    /// handshake quality held again). Nothing happens outside command mode.
    pub fn krl_stop(&mut self) {
        if self.state == State::Command {
            self.state = State::Monitor;
            self.requested = false;
            self.good_streak = 0;
            self.stop_here();
        }
    }

    /// Runs one controller cycle at time `now` (s) with the datagrams that arrived since the
    /// previous cycle, and returns the measurement to send (see the module docs).
    ///
    /// Errors: `now` not finite or not after the previous cycle, an arrival time not finite or
    /// after `now`. Nothing is changed on error.
    pub fn cycle(&mut self, now: f64, answers: &[Answer]) -> CoreResult<CycleOutput> {
        let prev = self.last_now;
        if !now.is_finite() {
            return Err(CoreError::NonFinite { what: "cycle time" });
        }
        if let Some(p) = prev.filter(|p| now <= *p) {
            return Err(CoreError::OutOfRange {
                what: "cycle time (must increase)",
                value: now,
                min: p,
                max: f64::INFINITY,
            });
        }
        if let Some(a) = answers
            .iter()
            .find(|a| !(a.arrival.is_finite() && a.arrival <= now))
        {
            return Err(CoreError::OutOfRange {
                what: "answer arrival time",
                value: a.arrival,
                min: f64::NEG_INFINITY,
                max: now,
            });
        }

        // 1. The arm moves along the reference of the last cycle.
        if let (Some(p), true) = (prev, self.power_on) {
            let (omega, limits) = (self.config.servo_bandwidth, self.config.limits);
            self.servo.advance(&self.segment, now - p, omega, &limits);
        }

        // 2.–3. Answers, statistics, quality.
        let answer = prev.and_then(|_| self.take_answer(answers));
        if prev.is_some() {
            self.timing.record(answer.map(|(_, latency)| latency));
        }
        let stats = self.timing.statistics();
        self.quality = stats.quality(&self.config.quality, self.config.cycle_time);
        let answer = answer.map(|(command, _)| command);
        if let Some(c) = &answer {
            self.requested = self.config.krl_request.is_requested(&c.krl);
        }
        self.good_streak = if self.quality >= self.config.handshake_quality {
            self.good_streak.saturating_add(1)
        } else {
            0
        };

        // 4. KRL program and FRI state machine; the next reference.
        let transition = match self.state {
            State::Command => self.command_cycle(answer.as_ref(), &stats),
            _ => self.monitor_cycle(),
        };
        if transition.is_some_and(|t| matches!(t, Transition::Fallback(_))) {
            self.counters.faults += 1;
        }

        // 5. The measurement.
        let measurement = self.measurement(now, &stats);
        self.sent[usize::from(self.send_seq) % SEND_HISTORY] = (self.send_seq, now);
        self.send_seq = self.send_seq.wrapping_add(1);
        self.last_now = Some(now);
        self.counters.cycles += 1;
        Ok(CycleOutput {
            datagram: encode_measurement(&measurement),
            measurement,
            transition,
        })
    }

    /// Classifies the received datagrams; returns the last in-time answer to the latest
    /// measurement and its latency.
    fn take_answer(&mut self, answers: &[Answer]) -> Option<(Command, f64)> {
        let latest = self.send_seq.wrapping_sub(1);
        let mut best: Option<(Command, f64, f64)> = None;
        for a in answers {
            let Ok(c) = decode_command(a.bytes) else {
                self.counters.rejected += 1;
                continue;
            };
            let refl = c.header.refl_seq_count;
            let (seq, sent_at) = self.sent[usize::from(refl) % SEND_HISTORY];
            if seq != refl || !sent_at.is_finite() || a.arrival < sent_at {
                self.counters.stray += 1;
                continue;
            }
            self.refl_seq = c.header.send_seq_count;
            let latency = a.arrival - sent_at;
            if refl != latest || latency > self.config.answer_deadline {
                self.counters.late += 1;
                continue;
            }
            self.counters.in_time += 1;
            if best.as_ref().is_none_or(|b| a.arrival >= b.2) {
                best = Some((c, latency, a.arrival));
            }
        }
        best.map(|(c, latency, _)| (c, latency))
    }

    fn monitor_cycle(&mut self) -> Option<Transition> {
        if !self.requested {
            self.fault = None; // the remote withdrew: the fault is acknowledged
        }
        self.segment = Segment::hold(self.segment.to, self.config.cycle_time);
        let ready = self.requested
            && self.fault.is_none()
            && self.good_streak >= self.config.handshake_cycles;
        if ready {
            self.state = State::Command;
            self.hold = self.segment.to;
            return Some(Transition::EnteredCommand);
        }
        None
    }

    fn command_cycle(
        &mut self,
        answer: Option<&Command>,
        stats: &TimingStatistics,
    ) -> Option<Transition> {
        if !self.requested {
            self.state = State::Monitor;
            self.hold = self.segment.to;
            self.segment = Segment::hold(self.segment.to, self.config.cycle_time);
            return Some(Transition::LeftCommand);
        }
        let th = &self.config.quality;
        if self.quality < self.config.keep_command_quality
            || stats.consecutive_misses > th.max_consecutive_misses
        {
            return Some(self.fall_back(Fault::Timing {
                quality: self.quality,
                consecutive_misses: stats.consecutive_misses,
            }));
        }
        if !self.power_on {
            self.segment = Segment::hold(self.servo.q, self.config.cycle_time);
            return None;
        }
        let current = self.segment.to;
        let target = match answer {
            Some(c) if c.cmd.cmd_flags.contains(CmdFlags::JNTPOS) => c.cmd.jnt_pos.map(f64::from),
            Some(_) => current, // no joint position commanded: hold
            None => self.extrapolate(),
        };
        if let Some(fault) = self.check_target(&current, &target) {
            return Some(self.fall_back(fault));
        }
        self.segment = Segment {
            from: current,
            to: target,
            duration: self.config.cycle_time,
        };
        None
    }

    /// One cycle of constant velocity from the current reference, kept inside the limits.
    fn extrapolate(&self) -> [f64; LBR_MNJ] {
        let (s, l) = (&self.segment, &self.config.limits);
        std::array::from_fn(|j| (2.0 * s.to[j] - s.from[j]).clamp(-l.pos[j], l.pos[j]))
    }

    fn check_target(&self, current: &[f64; LBR_MNJ], target: &[f64; LBR_MNJ]) -> Option<Fault> {
        let l = &self.config.limits;
        (0..LBR_MNJ).find_map(|j| {
            let velocity = (target[j] - current[j]) / self.config.cycle_time;
            if !within(l, j, target[j]) {
                Some(Fault::PositionLimit {
                    joint: j,
                    target: target[j],
                })
            } else if velocity.abs() > l.vel[j] {
                Some(Fault::VelocityLimit { joint: j, velocity })
            } else {
                None
            }
        })
    }

    fn fall_back(&mut self, fault: Fault) -> Transition {
        self.state = State::Monitor;
        self.fault = Some(fault);
        self.good_streak = 0;
        self.stop_here();
        Transition::Fallback(fault)
    }

    /// Stops the robot: the reference becomes the current position, at rest.
    fn stop_here(&mut self) {
        let q = self.servo.q;
        self.segment = Segment::hold(q, self.config.cycle_time);
        self.hold = q;
    }
}

/// Whether joint `j` at `q` lies inside the position limits (inclusive; NaN never does).
pub fn within(limits: &JointLimits, j: usize, q: f64) -> bool {
    j < LBR_MNJ && q.abs() <= limits.pos[j]
}
