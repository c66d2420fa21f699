//! The bridge core: one FRI measurement, the current plan and the robot time in; the answer and
//! the bridge's state out. No sockets, no clocks, no zenoh: the threads in [`crate::link`] only
//! move bytes and read the clock.
//!
//! Per measurement `m_k` received at robot time `τ_k`:
//!
//! ```text
//! n_k   = sendSeqCount_k − sendSeqCount_{k−1}  (mod 2¹⁶; 0 = duplicate, > 2¹⁵ = older)
//! t_k   = t_{k−1} + n_k T + g (τ_k − t_{k−1} − n_k T)     (cycle clock; reset to τ_k on a jump)
//! c_k   = mirror(m_k)                                     unless m_k is CMD with power on,
//!       = S^{n_k}( P(t_k + λT) )                         then: the safety filter S stepped
//!                                                          once per controller cycle on the plan
//!                                                          demand P at the commanded time
//! ```
//!
//! where `T` is the controller's `desiredCmdSampleTime`, `λ` the lead (cycles from the
//! measurement to the controller reaching the answered target: it takes the answer in the next
//! cycle and interpolates over the one after), and `g` a small gain: the cycle clock is the
//! controller's cycle count, phase-locked to the receive times, so that one late packet does not
//! jerk the samples taken from the plan.
//!
//! # Re-entry
//!
//! Whenever commanding starts — the first entry into command mode, and every re-entry after a
//! controller fallback, a link loss, the KRL program leaving command mode, drive power off —
//! the bridge *resynchronises*: the filter restarts at rest at the controller's own position
//! `cmdJntPos + cmdJntPosFriOffset` (where the controller holds the arm, which is the measured
//! position once settled; re-arming waits for that), so the first target is that position plus
//! at most one jerk-limited step; and every plan made before is dropped
//! ([`crate::plan::PlanPlayer::resync`]), so the arm never chases a position planned while it
//! was stopping or being moved elsewhere. It holds ([`IdleReason::Resynchronised`]) until a
//! plan made from a later `JointState` arrives, and joins it within the velocity,
//! acceleration and jerk limits. The status reports the resync count and time, and the
//! measured and first commanded joints then.
//!
//! The KRL request for command mode is sent in every answer while the bridge wants it; a
//! shutdown first stops the robot ([`crate::safety::Demand::Stop`]), then withdraws the
//! request, and is complete once the controller reports monitor mode. When the controller
//! forces monitor mode (bad timing, a limit), the bridge withdraws the request, which
//! acknowledges the fault, and asks again as [`Rearm`] says: once the link quality has been
//! good for a while and the arm has settled — following the link, not a fixed delay.
//!
//! The status says what the bridge does ([`Activity`]) and, when it does not track, why
//! ([`IdleReason`]: no plan, a plan pending, the plan ended, link lost, a safety stop on a
//! non-finite sample, monitor mode, a controller fallback, power off, shutdown, resynchronised),
//! how much of the plan is left ([`PlanProgress`]), and counts every safety intervention by kind
//! (position, velocity, acceleration, braking, jerk).
//!
//! Contract: pure and deterministic; no input makes it panic or command outside the limits.

mod clock;
mod command;
mod rearm;
mod types;

use std::net::SocketAddr;

use control_core::lwr::N_JOINTS;
use control_core::CoreResult;

pub use types::*;

use crate::fri::{
    build_reply, commands_allowed, decode_measurement, encode_command, Command, FriError,
    Measurement, RemoteState, ReplyIntent, State, COMMAND_SIZE,
};
use crate::plan::{Inbound, PlanPlayer, PlanRejection};
use crate::safety::{Joints, SafetyFilter};
use rearm::Withdrawn;

/// The answer to a measurement.
#[derive(Clone, Copy, Debug)]
pub struct Reply {
    pub datagram: [u8; COMMAND_SIZE],
    pub command: Command,
    /// The answer carries the safety filter's target (not a mirror).
    pub commanding: bool,
}

/// The bridge core (see the module docs).
#[derive(Clone, Debug)]
pub struct BridgeCore {
    config: BridgeConfig,
    remote: RemoteState,
    player: PlanPlayer,
    /// Present while commanding.
    filter: Option<SafetyFilter>,
    clock: Option<f64>,
    last_seq: Option<u16>,
    last_rx: Option<f64>,
    last_reply: Option<Command>,
    shutting_down: bool,
    /// After a fallback: the request is withdrawn (see [`Rearm`]).
    withdrawn: Option<Withdrawn>,
    /// Plans were dropped at the last start of commanding and none has run since.
    awaiting_plan: bool,
    /// The controller's address: the source of the measurements while the link is up.
    source: Option<SocketAddr>,
    status: BridgeStatus,
}

impl BridgeCore {
    /// A core that executes only plans `verifier` accepts (what the bridge node runs).
    pub fn with_verifier(
        config: BridgeConfig,
        verifier: proto::signing::PlanVerifier,
    ) -> CoreResult<Self> {
        let mut core = Self::new(config)?;
        core.player = PlanPlayer::with_verifier(config.plan, verifier);
        Ok(core)
    }

    /// A core that takes unsigned plans (tests and in-process tools that feed it directly).
    pub fn new(config: BridgeConfig) -> CoreResult<Self> {
        config.validate()?;
        Ok(Self {
            config,
            remote: RemoteState {
                send_seq_count: 0,
                cmd_flags: config.cmd_flags,
            },
            player: PlanPlayer::new(config.plan),
            filter: None,
            clock: None,
            last_seq: None,
            last_rx: None,
            source: None,
            last_reply: None,
            shutting_down: false,
            withdrawn: None,
            awaiting_plan: false,
            status: BridgeStatus {
                requesting: true,
                cycle_time_s: config.safety.cycle_time,
                ..BridgeStatus::default()
            },
        })
    }

    pub fn config(&self) -> &BridgeConfig {
        &self.config
    }
    pub fn status(&self) -> &BridgeStatus {
        &self.status
    }
    pub fn player(&self) -> &PlanPlayer {
        &self.player
    }

    /// Decodes and offers a plan received at robot time `received_s` (ignored once shutting
    /// down).
    pub fn offer_plan_bytes(&mut self, bytes: &[u8], received_s: f64) -> Result<(), PlanRejection> {
        self.offer_with(|p| p.offer_bytes(bytes, received_s))
    }

    /// Offers a plan from the inbox, received at robot time `received_s`: a verified one is
    /// not verified again (ignored once shutting down).
    pub fn offer_inbound(&mut self, plan: &Inbound, received_s: f64) -> Result<(), PlanRejection> {
        self.offer_with(|p| p.offer_inbound(plan, received_s))
    }

    fn offer_with(
        &mut self,
        offer: impl FnOnce(&mut PlanPlayer) -> Result<(), PlanRejection>,
    ) -> Result<(), PlanRejection> {
        if self.shutting_down {
            return Ok(());
        }
        let r = offer(&mut self.player);
        self.status.plan_counters = self.player.counters();
        self.status.plan_echo = self.player.echo();
        r
    }

    /// Offers a decoded plan received at robot time `received_s` (ignored once shutting down).
    pub fn offer_plan(
        &mut self,
        plan: &proto::v1::JointPlan,
        received_s: f64,
    ) -> Result<(), PlanRejection> {
        self.offer_with(|p| p.offer(plan, received_s))
    }

    /// No measurement for too long: stop commanding; the next measurement starts afresh.
    pub fn link_lost(&mut self) {
        if self.status.link_up {
            self.status.counters.link_losses += 1;
        }
        self.status.link_up = false;
        self.status.activity = Activity::Mirroring;
        self.status.reason = IdleReason::LinkLost;
        self.status.commanding = false;
        self.filter = None;
        self.clock = None;
        self.last_seq = None;
    }

    /// Starts a graceful shutdown: drop the plans, stop, then withdraw the command-mode request.
    pub fn begin_shutdown(&mut self) {
        self.shutting_down = true;
        self.player.clear();
    }

    /// The shutdown is complete: the controller no longer commands from us.
    pub fn shutdown_complete(&self) -> bool {
        let released = !self.status.requesting && self.status.fri_state != State::Command;
        self.shutting_down && (released || !self.status.link_up)
    }

    /// Handles a received datagram: a measurement is answered, anything else is dropped and
    /// counted.
    /// As [`BridgeCore::on_datagram`] for a datagram from `from`: while the link is up, only
    /// the address the measurements come from is the controller, and a datagram from any
    /// other is dropped unanswered (`fri/foreign_source`) — a process on the cell that reaches
    /// the bridge's port cannot pose as the controller. With [`BridgeConfig::controller`] set,
    /// only that host ever is; otherwise the first source of a valid measurement after the link
    /// was lost (or at start) becomes it.
    pub fn on_datagram_from(
        &mut self,
        bytes: &[u8],
        from: SocketAddr,
        now_r: f64,
    ) -> Result<Reply, SourceRefusal> {
        let link_up = self.status.link_up
            && self
                .last_rx
                .is_some_and(|t| now_r - t <= self.config.link_timeout_s);
        let foreign = match (self.config.controller, self.source) {
            (Some(host), _) if from.ip() != host => true,
            (_, Some(known)) => link_up && from != known,
            _ => false,
        };
        if foreign {
            self.status.counters.foreign_datagrams += 1;
            return Err(SourceRefusal::Foreign);
        }
        let reply = self.on_datagram(bytes, now_r).map_err(SourceRefusal::Fri)?;
        self.source = Some(from);
        Ok(reply)
    }

    pub fn on_datagram(&mut self, bytes: &[u8], now_r: f64) -> Result<Reply, FriError> {
        match decode_measurement(bytes) {
            Ok(m) => Ok(self.on_measurement(&m, now_r)),
            Err(e) => {
                self.status.counters.dropped_by_kind[kind_index(e.kind())] += 1;
                Err(e)
            }
        }
    }

    /// Answers a decoded measurement received at robot time `now_r` (see the module docs).
    pub fn on_measurement(&mut self, m: &Measurement, now_r: f64) -> Reply {
        let period = self.cycle_time_of(m);
        self.note_receipt(now_r);
        let cycles = self.cycles_since_last(m.header.send_seq_count);
        let t = self.advance_clock(cycles, period, now_r);

        let mirror = m.data.mirrored_jnt_pos().map(f64::from);
        let measured = m.data.msr_jnt_pos.map(f64::from);
        let limits = self.config.safety.limits;
        let outside = (0..N_JOINTS).any(|j| mirror[j].abs() > limits.pos[j]);
        let target = if commands_allowed(m) && outside && self.filter.is_none() {
            // The controller holds the arm beyond a position limit (a corrupt datagram, or a
            // controller misconfigured): never start commanding from there; mirror.
            self.status.counters.starts_outside_limits += 1;
            self.status.activity = Activity::Mirroring;
            None
        } else if commands_allowed(m) && cycles > 0 {
            self.command(mirror, measured, t, period, cycles)
        } else if commands_allowed(m) {
            // A duplicate or reordered measurement: repeat the last target, advance nothing.
            self.filter.as_ref().map(|f| f.q())
        } else {
            self.filter = None;
            self.status.activity = Activity::Mirroring;
            None
        };
        let power_on = m.robot.is_power_on();

        self.note_fallback(m, t);
        self.update_withdrawal(m, mirror, t);
        if target.is_none() {
            self.status.reason = self.reason_without_target(m, power_on, outside);
        }
        // While shutting down, keep command mode only as long as the robot is still braking.
        self.status.requesting = self.withdrawn.is_none()
            && (!self.shutting_down
                || matches!(
                    self.status.activity,
                    Activity::Tracking | Activity::Stopping
                ));
        let command = self.answer(m, target);
        self.report(m, t, period, target.is_some(), &command);
        Reply {
            datagram: encode_command(&command),
            command,
            commanding: target.is_some(),
        }
    }

    /// Why the bridge does not command in answer to `m` (`outside`: the controller holds the
    /// arm beyond a position limit).
    fn reason_without_target(&self, m: &Measurement, power_on: bool, outside: bool) -> IdleReason {
        if !power_on {
            IdleReason::PowerOff
        } else if self.shutting_down {
            IdleReason::ShuttingDown
        } else if self.withdrawn.is_some() {
            IdleReason::ControllerFallback
        } else if commands_allowed(m) && outside {
            IdleReason::SafetyStop
        } else {
            IdleReason::MonitorMode
        }
    }

    /// The answer to `m` by the reply rule: the command-mode request, and `target` (`None`:
    /// mirror).
    fn answer(&mut self, m: &Measurement, target: Option<Joints>) -> Command {
        let intent = ReplyIntent {
            request_command_mode: self.status.requesting,
            cmd_flags: self.config.cmd_flags,
            jnt_pos: target.map(|q| q.map(|x| x as f32)),
            jnt_stiffness: self.config.jnt_stiffness,
            jnt_damping: self.config.jnt_damping,
            convention: self.config.krl,
            ..ReplyIntent::default()
        };
        let (command, next) = build_reply(m, &self.remote, &intent);
        self.remote = next;
        self.last_reply = Some(command);
        self.status.counters.answers += 1;
        command
    }

    /// The status once `m` is answered with `command` at robot time `t` (cycle time `period`).
    fn report(
        &mut self,
        m: &Measurement,
        t: f64,
        period: f64,
        commanding: bool,
        command: &Command,
    ) {
        let progress = self.progress(t);
        let s = &mut self.status;
        s.link_up = true;
        s.fri_state = m.intf.state;
        s.quality = m.intf.quality;
        s.power_on = m.robot.is_power_on();
        s.commanding = commanding;
        s.plan = progress;
        s.krl_ack = self.config.krl.is_acknowledged(&m.krl);
        s.robot_time_s = t;
        s.cycle_time_s = period;
        s.controller_time_s = f64::from(m.intf.timestamp);
        s.q_measured = m.data.msr_jnt_pos.map(f64::from);
        s.q_commanded = command.cmd.jnt_pos.map(f64::from);
        s.controller_stats = m.intf.stat;
    }

    /// The plan being played at robot time `t`.
    fn progress(&self, t: f64) -> PlanProgress {
        let (current, pending) = (self.player.current(), self.player.pending());
        PlanProgress {
            seq: pending.or(current).map_or(0, |p| p.seq),
            remaining_s: current.map_or(0.0, |p| (p.end_robot_s() - t).max(0.0)),
            pending: pending.is_some(),
        }
    }
}
