//! The bridge's configuration as data: one TOML file (`robot-bridge --config FILE`), every field
//! with a default, printed whole by `robot-bridge print-config`.
//!
//! Contract: [`BridgeSettings`] parses from a partial TOML ([`BridgeSettings::from_toml`]: what
//! the file leaves out keeps its default; unknown fields, wrong types and out-of-range values are
//! refused with the field's path) and resolves to the bridge core's [`BridgeConfig`] and the
//! simulated controller's [`SimConfig`] ([`BridgeSettings::bridge_config`],
//! [`BridgeSettings::sim_config`]). Its defaults are the one definition of the bridge's settings:
//! the binary's flags override them, the service's demo runs them, and the Python tests read the
//! limits from `print-config`. Printing then parsing gives the same settings.
//!
//! Limits: the safety layer enforces `safety.limits` (by default the LWR's conservative rows,
//! `control_core::lwr::JointLimits::conservative`). A file may tighten them (a slower velocity
//! clamp for a cell, say), never loosen them: each value must be positive and at most the LWR's.
//! Jerk limits follow the accelerations, `J = A / safety.jerk_ramp_ms`. The simulated
//! controller enforces `sim.limits` (by default the controller's rows, which it simulates).

use std::net::IpAddr;

use control_core::lwr::{JointLimits, N_JOINTS};
use proto::net::NetConfig;
use serde::{Deserialize, Serialize};

use crate::bridge::BridgeConfig;
use crate::fri::{CmdFlags, KrlRequest, Quality, DEFAULT_CYCLE_S};
use crate::safety::{SafetyConfig, DEFAULT_JERK_RAMP_S};
use crate::sim::{QualityThresholds, SimConfig};

/// Why a configuration was refused: the field's path and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SettingsError {
    #[error("invalid TOML: {0}")]
    Syntax(String),
    #[error("field `{field}`: {message}")]
    Field { field: String, message: String },
}

fn field(field: &str, message: impl std::fmt::Display) -> SettingsError {
    SettingsError::Field {
        field: field.into(),
        message: message.to_string(),
    }
}

/// Everything the bridge is configured with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeSettings {
    /// Robot id (the second chunk of every key).
    pub robot_id: String,
    /// The zenoh session (as the service's `[net]`); the flags override it.
    pub net: NetConfig,
    /// The service's public plan keys (SPKI PEM files; more than one during a rotation).
    /// Empty: on loopback the development key, deployed a refusal to start.
    pub plan_keys: Vec<String>,
    pub fri: FriSettings,
    pub safety: SafetySettings,
    pub node: NodeSettings,
    pub sim: SimSettings,
}

/// The FRI link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FriSettings {
    /// Cycle time (ms) of the simulated controller, and the nominal cycle until the
    /// controller reports its own; in [1, 100].
    pub cycle_ms: f64,
    /// Cycles from a measurement to the controller reaching the answered target.
    pub lead_cycles: f64,
    /// Silence (ms) after which the link counts as lost.
    pub link_timeout_ms: f64,
    /// The controller's IP address: datagrams from any other host are dropped. Unset: the
    /// source of the measurements while the link is up.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller: Option<IpAddr>,
    /// How to ask the KRL program for command mode: `int:INDEX:REQUEST:IDLE` (intData[INDEX])
    /// or `bool:BIT` (boolData bit).
    pub krl: String,
    /// The control strategy the commands are for.
    pub control: Control,
}

/// The control strategy of the commands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "node", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum Control {
    Position,
    JointImpedance,
}

/// The safety layer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetySettings {
    /// Margin kept inside the joint position limits (rad), in [0, 10°].
    pub position_margin_rad: f64,
    /// Time to full acceleration (ms): the jerk limits are the accelerations over it.
    pub jerk_ramp_ms: f64,
    /// Fraction of the acceleration limits used to stop, in (0, 1].
    pub stop_fraction: f64,
    /// Fraction of the acceleration limits used to join a plan from afar, in (0, 1].
    pub approach_fraction: f64,
    /// Time constant of the return to the plan (s).
    pub tracking_time_constant_s: f64,
    /// The limits the commands are held to: at most the LWR's rows.
    pub limits: SafetyLimits,
}

/// Joint limits in a file: rows left out keep their defaults, `D`'s.
macro_rules! limit_rows {
    ($name:ident, $default:expr, $doc:literal) => {
        #[doc = $doc]
        #[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct $name {
            /// Position limits (rad).
            pub pos: [f64; N_JOINTS],
            /// Velocity limits (rad/s).
            pub vel: [f64; N_JOINTS],
            /// Acceleration limits (rad/s²).
            pub acc: [f64; N_JOINTS],
        }

        impl Default for $name {
            fn default() -> Self {
                let JointLimits { pos, vel, acc } = $default;
                Self { pos, vel, acc }
            }
        }

        impl From<$name> for JointLimits {
            fn from(l: $name) -> Self {
                JointLimits {
                    pos: l.pos,
                    vel: l.vel,
                    acc: l.acc,
                }
            }
        }
    };
}

limit_rows!(
    SafetyLimits,
    JointLimits::conservative(),
    "The limits the safety layer holds the commands to (default: the LWR's conservative rows)."
);
limit_rows!(
    SimLimits,
    JointLimits::controller(),
    "The limits the simulated controller enforces (default: the controller's rows)."
);

/// The node around the core.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NodeSettings {
    /// Publish `JointState` every this many FRI cycles, >= 1.
    pub state_every: u32,
    /// Period of the bridge status (ms), >= 1.
    pub status_period_ms: u64,
    /// SCHED_FIFO priority of the FRI thread (1-99); unset: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rt_priority: Option<i32>,
}

/// The simulated controller (`--sim`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimSettings {
    /// Servo bandwidth (rad/s), in (0, 400].
    pub servo_bandwidth: f64,
    /// Consecutive perfect cycles before the switch to command mode.
    pub handshake_cycles: u32,
    /// Joint positions at start (rad).
    pub initial_q: [f64; N_JOINTS],
    /// On SIGUSR1 the simulated controller ignores the answers this long (ms), in [1, 60000].
    pub blackout_ms: f64,
    /// Longest run of missed answers the simulated controller bridges by extrapolation; one
    /// more forces monitor mode. In [0, 1000]; the KRC's 2 by default. A larger value stands
    /// for a tolerant controller on a machine whose scheduler (a loaded virtual machine)
    /// stalls the link now and then, as the tests about other things than timing run it.
    pub max_consecutive_misses: u32,
    /// The lowest link quality the simulated controller stays in command mode at (the KRL
    /// program's choice): "perfect", "ok" (default) or "bad".
    pub keep_command_quality: String,
    /// The limits the simulated controller enforces on the arm.
    pub limits: SimLimits,
}

impl Default for BridgeSettings {
    fn default() -> Self {
        Self {
            robot_id: "lwr".into(),
            net: NetConfig::default(),
            plan_keys: Vec::new(),
            fri: FriSettings::default(),
            safety: SafetySettings::default(),
            node: NodeSettings::default(),
            sim: SimSettings::default(),
        }
    }
}

impl Default for FriSettings {
    fn default() -> Self {
        let core = BridgeConfig::default();
        Self {
            cycle_ms: DEFAULT_CYCLE_S * 1e3,
            lead_cycles: core.lead_cycles,
            link_timeout_ms: core.link_timeout_s * 1e3,
            controller: None,
            krl: core.krl.to_string(),
            control: Control::Position,
        }
    }
}

impl Default for SafetySettings {
    fn default() -> Self {
        let s = SafetyConfig::default();
        Self {
            position_margin_rad: s.position_margin,
            jerk_ramp_ms: DEFAULT_JERK_RAMP_S * 1e3,
            stop_fraction: s.stop_fraction,
            approach_fraction: s.approach_fraction,
            tracking_time_constant_s: s.tracking_time_constant_s,
            limits: SafetyLimits::default(),
        }
    }
}

/// Default of [`NodeSettings::state_every`].
pub const DEFAULT_STATE_EVERY: u32 = 5;
/// Default of [`NodeSettings::status_period_ms`].
pub const DEFAULT_STATUS_PERIOD_MS: u64 = 500;

impl Default for NodeSettings {
    fn default() -> Self {
        Self {
            state_every: DEFAULT_STATE_EVERY,
            status_period_ms: DEFAULT_STATUS_PERIOD_MS,
            rt_priority: None,
        }
    }
}

impl Default for SimSettings {
    fn default() -> Self {
        let s = SimConfig::default();
        Self {
            servo_bandwidth: s.servo_bandwidth,
            handshake_cycles: s.handshake_cycles,
            initial_q: s.initial_q,
            blackout_ms: 300.0,
            max_consecutive_misses: s.quality.max_consecutive_misses,
            keep_command_quality: KEPT_QUALITIES
                .iter()
                .find(|(_, q)| *q == s.keep_command_quality)
                .map_or("ok", |(n, _)| n)
                .into(),
            limits: SimLimits::default(),
        }
    }
}

impl BridgeSettings {
    /// Parses a (partial) TOML file over the defaults and checks it.
    pub fn from_toml(text: &str) -> Result<Self, SettingsError> {
        let settings: Self = toml::from_str(text).map_err(|e| syntax(text, &e))?;
        settings.validate()?;
        Ok(settings)
    }

    /// The whole configuration as TOML (what `print-config` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks every field (the error names it).
    pub fn validate(&self) -> Result<(), SettingsError> {
        proto::keys::RobotKeys::new(&self.robot_id).map_err(|e| field("robot_id", e))?;
        let f = &self.fri;
        if !(1.0..=100.0).contains(&f.cycle_ms) {
            return Err(field(
                "fri.cycle_ms",
                format!("{} is outside [1, 100]", f.cycle_ms),
            ));
        }
        self.krl()?;
        let n = &self.node;
        if n.state_every == 0 || n.status_period_ms == 0 {
            return Err(field(
                "node",
                "state_every and status_period_ms must be positive",
            ));
        }
        if let Some(p) = n.rt_priority.filter(|p| !(1..=99).contains(p)) {
            return Err(field("node.rt_priority", format!("{p} is outside 1-99")));
        }
        if !(1.0..=60_000.0).contains(&self.sim.blackout_ms) {
            return Err(field("sim.blackout_ms", "must be in [1, 60000] ms"));
        }
        let s = &self.safety;
        if !(s.jerk_ramp_ms.is_finite() && s.jerk_ramp_ms > 0.0) {
            return Err(field("safety.jerk_ramp_ms", "must be positive"));
        }
        tighter_than_the_lwr(&s.limits.into())?;
        self.bridge_config()?;
        self.sim_config()?;
        Ok(())
    }

    fn krl(&self) -> Result<KrlRequest, SettingsError> {
        self.fri.krl.parse().map_err(|e| field("fri.krl", e))
    }

    /// The bridge core's configuration.
    pub fn bridge_config(&self) -> Result<BridgeConfig, SettingsError> {
        let (f, s) = (&self.fri, &self.safety);
        let limits: JointLimits = s.limits.into();
        let defaults = BridgeConfig::default();
        let core = BridgeConfig {
            krl: self.krl()?,
            cmd_flags: match f.control {
                Control::Position => CmdFlags::JOINT_POSITION,
                Control::JointImpedance => CmdFlags::JOINT_IMPEDANCE,
            },
            safety: SafetyConfig {
                limits,
                jerk: limits.acc.map(|a| a / (s.jerk_ramp_ms / 1e3)),
                position_margin: s.position_margin_rad,
                cycle_time: f.cycle_ms / 1e3,
                stop_fraction: s.stop_fraction,
                approach_fraction: s.approach_fraction,
                tracking_time_constant_s: s.tracking_time_constant_s,
            },
            plan: crate::plan::PlanConfig {
                limits,
                ..defaults.plan
            },
            lead_cycles: f.lead_cycles,
            link_timeout_s: f.link_timeout_ms / 1e3,
            controller: f.controller,
            ..defaults
        };
        core.validate()
            .map_err(|e| field("safety/fri", format!("bridge configuration: {e}")))?;
        Ok(core)
    }

    /// The simulated controller's configuration (same cycle and KRL request as the bridge).
    pub fn sim_config(&self) -> Result<SimConfig, SettingsError> {
        let cycle_time = self.fri.cycle_ms / 1e3;
        let defaults = SimConfig::default();
        if self.sim.max_consecutive_misses > 1000 {
            return Err(field("sim.max_consecutive_misses", "must be in [0, 1000]"));
        }
        let name = self.sim.keep_command_quality.as_str();
        let Some(&(_, keep_command_quality)) = KEPT_QUALITIES.iter().find(|(n, _)| *n == name)
        else {
            return Err(field(
                "sim.keep_command_quality",
                format!("{name:?} is not one of \"perfect\", \"ok\", \"bad\""),
            ));
        };
        let sim = SimConfig {
            cycle_time,
            answer_deadline: cycle_time,
            krl_request: self.krl()?,
            servo_bandwidth: self.sim.servo_bandwidth,
            handshake_cycles: self.sim.handshake_cycles,
            initial_q: self.sim.initial_q,
            limits: self.sim.limits.into(),
            keep_command_quality,
            quality: QualityThresholds {
                max_consecutive_misses: self.sim.max_consecutive_misses,
                ..defaults.quality
            },
            ..defaults
        };
        sim.validate()
            .map_err(|e| field("sim", format!("simulated controller: {e}")))?;
        Ok(sim)
    }
}

/// The qualities the simulated controller may keep command mode at, by their settings names
/// (`sim.keep_command_quality`).
const KEPT_QUALITIES: [(&str, Quality); 3] = [
    ("perfect", Quality::Perfect),
    ("ok", Quality::Ok),
    ("bad", Quality::Bad),
];

/// A parse error with the line it is on (serde's messages do not always name the field).
fn syntax(text: &str, e: &toml::de::Error) -> SettingsError {
    let line = e
        .span()
        .map(|span| text[..span.start.min(text.len())].lines().count().max(1));
    SettingsError::Syntax(match line {
        Some(n) => format!("line {n}: {}", e.message()),
        None => e.message().to_owned(),
    })
}

/// Each of `limits` positive and at most the LWR's conservative row.
fn tighter_than_the_lwr(limits: &JointLimits) -> Result<(), SettingsError> {
    let lwr = JointLimits::conservative();
    for (name, got, max) in [
        ("pos", &limits.pos, &lwr.pos),
        ("vel", &limits.vel, &lwr.vel),
        ("acc", &limits.acc, &lwr.acc),
    ] {
        for j in 0..N_JOINTS {
            if !(got[j].is_finite() && got[j] > 0.0 && got[j] <= max[j]) {
                return Err(field(
                    &format!("safety.limits.{name}[{j}]"),
                    format!(
                        "{} must be positive and at most the LWR's {} (a file may tighten the \
                         limits, never loosen them)",
                        got[j], max[j]
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
