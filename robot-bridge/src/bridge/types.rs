//! The bridge core's configuration, status and counters (the data of [`super`]).

use control_core::lwr::N_JOINTS;
use control_core::CoreResult;

use std::net::IpAddr;

use crate::fri::{
    CmdFlags, FriError, FriErrorKind, InterfaceStatistics, KrlRequest, Quality, State,
};
use crate::plan::{PlanConfig, PlanCounters, PlanEcho};
use crate::safety::{Joints, SafetyConfig};

/// Configuration of the bridge core.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BridgeConfig {
    /// How command mode is asked for in the KRL data.
    pub krl: KrlRequest,
    /// `cmdFlags` sent (latched in command mode by the reply rule).
    pub cmd_flags: CmdFlags,
    /// The safety layer; its `cycle_time` is replaced by the controller's sample time.
    pub safety: SafetyConfig,
    /// Plan acceptance.
    pub plan: PlanConfig,
    /// Cycles from a measurement to the controller reaching the answered target.
    pub lead_cycles: f64,
    /// Silence after which the FRI link counts as lost (s).
    pub link_timeout_s: f64,
    /// Gain of the cycle clock's phase lock, in `(0, 1]`.
    pub clock_gain: f64,
    /// The cycle clock resets to the receive time beyond this disagreement (s).
    pub clock_resync_s: f64,
    /// Joint stiffness (Nm/rad) and damping sent (used in joint impedance mode).
    pub jnt_stiffness: [f32; N_JOINTS],
    pub jnt_damping: [f32; N_JOINTS],
    /// After the controller forces monitor mode, when to ask for command mode again (see
    /// [`Rearm`]); `None` never asks again.
    pub rearm: Option<Rearm>,
    /// The controller's host: datagrams from anywhere else are dropped. `None`: the source of
    /// the measurements while the link is up (see [`BridgeCore::on_datagram_from`]).
    pub controller: Option<IpAddr>,
}

/// Why a datagram was not taken as the controller's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SourceRefusal {
    /// From another address than the controller's.
    Foreign,
    /// From the controller, but malformed.
    Fri(FriError),
}

/// When the bridge asks for command mode again after a forced fallback: the request stays
/// withdrawn (which acknowledges the fault) for at least `withdraw_s`, and until the link
/// quality has been at least `quality` for `steady_s` and the arm has settled on the
/// controller's position (`|msrJntPos − (cmdJntPos + cmdJntPosFriOffset)| ≤ settle_rad` on every
/// joint). So re-arming follows the link (a flapping link is not re-entered) and the filter
/// restarts at rest where the arm really is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rearm {
    pub withdraw_s: f64,
    pub quality: Quality,
    pub steady_s: f64,
    pub settle_rad: f64,
}

impl Default for Rearm {
    fn default() -> Self {
        Self {
            withdraw_s: 0.05,
            quality: Quality::Perfect,
            steady_s: 0.2,
            settle_rad: 1e-3,
        }
    }
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            krl: KrlRequest::default(),
            cmd_flags: CmdFlags::JOINT_POSITION,
            safety: SafetyConfig::default(),
            plan: PlanConfig::default(),
            lead_cycles: 2.0,
            link_timeout_s: 0.1,
            clock_gain: 0.02,
            clock_resync_s: 0.02,
            jnt_stiffness: [1000.0; N_JOINTS],
            jnt_damping: [0.7; N_JOINTS],
            rearm: Some(Rearm::default()),
            controller: None,
        }
    }
}

impl BridgeConfig {
    /// Checks the ranges of every field.
    pub fn validate(&self) -> CoreResult<()> {
        use control_core::error::{all_finite, in_range};
        self.safety.validate()?;
        in_range("lead_cycles", self.lead_cycles, 0.0, 10.0)?;
        in_range("link_timeout_s", self.link_timeout_s, 1e-3, 10.0)?;
        in_range("clock_gain", self.clock_gain, 1e-6, 1.0)?;
        in_range("clock_resync_s", self.clock_resync_s, 1e-4, 1.0)?;
        in_range("max_lead_s", self.plan.max_lead_s, 0.0, 3600.0)?;
        in_range("restart_gap_s", self.plan.restart_gap_s, 0.0, 3600.0)?;
        if let Some(r) = self.rearm {
            in_range("rearm.withdraw_s", r.withdraw_s, 0.0, 3600.0)?;
            in_range("rearm.steady_s", r.steady_s, 0.0, 3600.0)?;
            in_range("rearm.settle_rad", r.settle_rad, 0.0, 1.0)?;
        }
        let f = |x: &[f32; N_JOINTS]| x.map(f64::from);
        all_finite("jnt_stiffness", &f(&self.jnt_stiffness))?;
        all_finite("jnt_damping", &f(&self.jnt_damping))?;
        self.plan.limits.validate()
    }
}

/// What the bridge is doing with the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Activity {
    /// Not commanding (monitor mode, power off, no link): answers mirror.
    #[default]
    Mirroring,
    /// Following a plan.
    Tracking,
    /// No plan to follow: decelerating.
    Stopping,
    /// No plan to follow: at rest.
    Holding,
}

/// Why the bridge is not tracking a plan (see [`BridgeStatus::reason`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum IdleReason {
    /// It is tracking.
    #[default]
    None,
    /// No plan accepted yet (or the plans were dropped).
    NoPlan,
    /// An accepted plan waits for its first knot, and none runs.
    PlanPending,
    /// The running plan's last knot is past.
    PlanEnded,
    /// No measurement within the link timeout.
    LinkLost,
    /// The safety filter refused the plan's sample (not finite) and brakes; or the controller
    /// reports a position beyond a position limit, from which the bridge does not start
    /// commanding (it mirrors).
    SafetyStop,
    /// The controller is in monitor mode (no handshake yet).
    MonitorMode,
    /// The controller forced monitor mode; the request is withdrawn until the re-arm.
    ControllerFallback,
    /// Drive power is off.
    PowerOff,
    /// A graceful shutdown is under way.
    ShuttingDown,
    /// Commanding (re)started and the plans made before were dropped: holding where the arm is
    /// until a plan made after it arrives.
    Resynchronised,
}

/// The plan being played, as of the last cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlanProgress {
    /// `seq` of the newest accepted plan (0 before any).
    pub seq: u64,
    /// Robot time left of the plan being played (s, 0 without one).
    pub remaining_s: f64,
    /// A newer accepted plan waits for its first knot.
    pub pending: bool,
}

/// Counts of what the core received and did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BridgeCounters {
    pub measurements: u64,
    pub answers: u64,
    /// Datagrams dropped by the codec, by [`FriErrorKind`] (see [`BridgeCounters::dropped`]).
    pub dropped_by_kind: [u64; 5],
    /// Datagrams dropped unanswered because they came from another address than the
    /// controller's (`fri/foreign_source`).
    pub foreign_datagrams: u64,
    /// Measurements with the counter of the previous one.
    pub duplicates: u64,
    /// Measurements older than the previous one.
    pub reordered: u64,
    /// Measurements missing between consecutive counters.
    pub lost_measurements: u64,
    /// Times the link was lost (silence, or more lost measurements than can be caught up).
    pub link_losses: u64,
    /// Controller cycles commanded from the safety filter.
    pub commanded_cycles: u64,
    /// Plan samples that were not finite (treated as stop).
    pub non_finite_demands: u64,
    /// Plan samples outside the position bound (clamped).
    pub clamped_targets: u64,
    /// Cycles where a velocity, acceleration or braking bound was active, and by which bound
    /// (a cycle may count for several).
    pub limited_cycles: u64,
    pub velocity_limited_cycles: u64,
    pub acceleration_limited_cycles: u64,
    pub braking_limited_cycles: u64,
    pub jerk_limited_cycles: u64,
    /// Measurements in command mode whose controller position lay beyond a position limit, so
    /// that commanding did not start.
    pub starts_outside_limits: u64,
    /// Times the controller left command mode while the bridge still asked for it (a forced
    /// fallback: bad timing or a limit).
    pub fallbacks: u64,
    /// Times commanding started (first entry, and re-entries after a fallback, a link loss, the
    /// KRL program leaving command mode, drive power off).
    pub resyncs: u64,
}

impl BridgeCounters {
    /// Datagrams dropped for the given reason.
    pub fn dropped(&self, kind: FriErrorKind) -> u64 {
        self.dropped_by_kind[kind_index(kind)]
    }
    /// Datagrams dropped for any reason.
    pub fn total_dropped(&self) -> u64 {
        self.dropped_by_kind.iter().sum::<u64>() + self.foreign_datagrams
    }
}

/// Every codec error kind, in the order of [`BridgeCounters::dropped_by_kind`].
pub const DROP_KINDS: [FriErrorKind; 5] = [
    FriErrorKind::WrongSize,
    FriErrorKind::WrongDatagramId,
    FriErrorKind::WrongPacketSize,
    FriErrorKind::UnknownEnum,
    FriErrorKind::NonFinite,
];

pub(crate) fn kind_index(kind: FriErrorKind) -> usize {
    match kind {
        FriErrorKind::WrongSize => 0,
        FriErrorKind::WrongDatagramId => 1,
        FriErrorKind::WrongPacketSize => 2,
        FriErrorKind::UnknownEnum => 3,
        FriErrorKind::NonFinite => 4,
    }
}

/// The bridge's state after the last measurement (what the node publishes).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BridgeStatus {
    /// A measurement arrived within the link timeout.
    pub link_up: bool,
    pub fri_state: State,
    pub quality: Quality,
    pub power_on: bool,
    /// The KRL program acknowledges command mode.
    pub krl_ack: bool,
    /// The bridge asks for command mode.
    pub requesting: bool,
    /// The last answer carried the safety filter's target (not a mirror).
    pub commanding: bool,
    pub activity: Activity,
    /// Why it is not tracking ([`IdleReason::None`] while it tracks).
    pub reason: IdleReason,
    pub plan: PlanProgress,
    /// Robot time of the last cycle (cycle clock, s).
    pub robot_time_s: f64,
    /// Controller cycle time (s).
    pub cycle_time_s: f64,
    /// The controller's timestamp of the last measurement (its clock, s).
    pub controller_time_s: f64,
    pub q_measured: Joints,
    /// What the last answer sent (the mirror when not commanding).
    pub q_commanded: Joints,
    /// Robot time of the last start of commanding (0 before any): plans made before it are
    /// not followed.
    pub resynced_at_s: f64,
    /// The measured joints at that start, and the first target sent then.
    pub resync_measured: Joints,
    pub resync_commanded: Joints,
    /// The controller's view of our timing.
    pub controller_stats: InterfaceStatistics,
    pub plan_echo: Option<PlanEcho>,
    pub counters: BridgeCounters,
    pub plan_counters: PlanCounters,
}
