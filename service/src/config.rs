//! The service's configuration: one TOML file, every field defaulted.
//!
//! The problem: a user edits a few settings (the rate, an endpoint, a weight deep inside the
//! optimiser) and expects everything else to keep its default, while any typo or out-of-range
//! value must stop the service at start with a message that names the field. Loading is
//!
//! ```text
//! config = validate( deserialize( defaults ⊕ file ) ),   unknown(file) = keys(file) ∖ keys(config)
//! ```
//!
//! where `⊕` merges tables recursively (the file's values replace the defaults' leaves), so a
//! partial file works even for core structs that have no serde defaults of their own, and a key
//! of the file that does not survive the round trip through the typed config is an unknown
//! field (this catches typos in nested core structs that do not deny unknown fields).
//!
//! Contract: [`ServiceConfig::default`] works out of the box (a peer listening on
//! `tcp/127.0.0.1:7447`, robot `lwr`, 50 Hz, shared control with every built-in skill, the demo
//! board); `config/default.toml` is that default written out (a test keeps them equal);
//! [`ServiceConfig::from_toml`] returns a [`ConfigError`] naming the dotted field path for
//! syntax errors, wrong types, unknown fields and invalid values.

mod cycle;
mod layers;
mod skills;
#[cfg(all(test, feature = "node"))]
mod tests;
pub use cycle::{CycleConfig, Trigger};
use layers::{core_field, first_unknown, locate_type_error, merge};

use control_core::constraints::Board;
use control_core::ik::{
    BoardFrame, IkConfig, DEMO_BOARD_HALF_EXTENTS, DEMO_BOARD_POSITION, DEMO_BOARD_QUATERNION,
    DEMO_STANDOFF,
};
use control_core::mpc::{Assist, MpcConfig, PlanLimits, ACCELERATION_TIME_S};
use control_core::skill::builtin_skills;
use proto::net::NetConfig;
#[cfg(feature = "node")]
use proto::net::SERVICE_DEFAULTS;
#[cfg(feature = "node")]
use proto::signing::choose_key;
use serde::{Deserialize, Serialize};
#[cfg(feature = "node")]
use std::path::Path;

/// The default configuration, as shipped (`service/config/default.toml`).
pub const DEFAULT_TOML: &str = include_str!("../config/default.toml");

/// Highest loop rate accepted (Hz).
pub const MAX_RATE_HZ: f64 = 2000.0;

/// Everything `service run` reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceConfig {
    /// Robot id, the second chunk of every key (`skillctl/<robot_id>/...`).
    pub robot_id: String,
    /// How the node joins zenoh: what is set here beats the zenoh file, the file beats the
    /// defaults (`proto::net`; unset: a peer listening on `tcp/127.0.0.1:7447`).
    pub net: NetConfig,
    /// Plan signing (`proto::signing`).
    pub security: SecurityConfig,
    /// Control loop rate (Hz): the timer's, while no input starts cycles (see `cycle`).
    pub rate_hz: f64,
    /// What starts a cycle: fresh input (default) or the timer only.
    pub cycle: CycleConfig,
    /// Assistance once a full window is there (`shared`, `minimal_intervention`, `direct`).
    /// This is the one place to set it: an `mpc.assist` that differs from it is refused.
    pub assist: Assist,
    /// Names of the built-in skills to estimate (`line`, `wave`, `cycloid`).
    pub skills: Vec<String>,
    /// The core's MPC settings (estimation window, horizon, weights, hold timing, ...).
    /// `mpc.stale_after` is the joystick deadman timeout.
    pub mpc: MpcConfig,
    /// Inverse kinematics settings.
    pub ik: IkConfig,
    /// The board used until (and unless) a tracker reports one.
    pub board: BoardConfig,
    /// Validation limits of network inputs.
    pub limits: InputLimits,
    /// MCAP recording of every input and output (`--record` overrides it).
    pub recording: Option<String>,
    /// Serve the live Foxglove view here: `PORT` (on loopback), `HOST:PORT` (`--foxglove`
    /// overrides it). Unset: no live view.
    pub foxglove: Option<String>,
}

/// How plans are signed.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SecurityConfig {
    /// The service's Ed25519 private key (PKCS#8 PEM) that signs every plan; the bridges trust
    /// its public half. Required when deployed (a zenoh file, or endpoints beyond loopback);
    /// unset on loopback: the per-user development key.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan_signing_key: Option<String>,
}

/// The board pose and usable area from the configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoardConfig {
    /// Board centre in the robot base frame (m).
    pub position: [f64; 3],
    /// Board orientation, unit quaternion `[w, x, y, z]`.
    pub orientation: [f64; 4],
    /// Usable area, board coordinates (m).
    pub min: [f64; 2],
    pub max: [f64; 2],
    /// Tool distance from the board along its normal (m).
    pub standoff: f64,
    /// Where the plan starts at rest (board coordinates, m).
    pub start: [f64; 2],
}

/// What the service accepts from the network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InputLimits {
    /// Largest joystick velocity accepted (m/s).
    pub max_speed: f64,
    /// A message stamped further in the future than this (after clock alignment) is refused (s).
    pub max_future_s: f64,
    /// A message older than this on arrival (after clock alignment) is refused (s).
    pub max_past_s: f64,
    /// Once a tracker has been seen, board pose or obstacles older than this hold the robot (s).
    pub tracker_timeout_s: f64,
    /// The operator lease: an operator in control keeps it while its liveliness token lives and
    /// it is silent for no longer than this (s); past `mpc.stale_after` the robot already holds,
    /// past this another operator may take over. At least `mpc.stale_after`.
    pub lease_timeout_s: f64,
    /// Capacity of each input queue between the network and the loop (messages).
    pub queue_capacity: usize,
    /// Most obstacles in one update.
    pub max_obstacles: usize,
    /// Echoes in each clock estimate's window.
    pub echo_window: usize,
    /// Echoes with a longer round trip are refused (s).
    pub max_echo_rtt_s: f64,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        let limits = InputLimits::default();
        let mpc = MpcConfig {
            plan_limits: PlanLimits::tied_to(limits.max_speed),
            ..MpcConfig::default()
        };
        Self {
            robot_id: "lwr".into(),
            net: NetConfig::default(),
            security: SecurityConfig::default(),
            rate_hz: 50.0,
            cycle: CycleConfig::default(),
            assist: mpc.assist,
            skills: builtin_skills()
                .iter()
                .map(|s| s.name().to_owned())
                .collect(),
            mpc,
            ik: IkConfig::default(),
            board: BoardConfig::default(),
            limits,
            recording: None,
            foxglove: None,
        }
    }
}

impl Default for BoardConfig {
    fn default() -> Self {
        let [hx, hy] = DEMO_BOARD_HALF_EXTENTS;
        Self {
            position: DEMO_BOARD_POSITION,
            orientation: DEMO_BOARD_QUATERNION,
            min: [-hx, -hy],
            max: [hx, hy],
            standoff: DEMO_STANDOFF,
            start: [0.0, 0.0],
        }
    }
}

impl Default for InputLimits {
    fn default() -> Self {
        Self {
            max_speed: 1.0,
            max_future_s: 0.1,
            max_past_s: 1.0,
            tracker_timeout_s: 0.5,
            lease_timeout_s: 3.0,
            queue_capacity: 1024,
            max_obstacles: 64,
            echo_window: 64,
            max_echo_rtt_s: 5.0,
        }
    }
}

/// Most bytes a message other than an obstacle update takes, with room to spare (a joystick
/// sample, a board pose or a joint state takes a few hundred).
pub const MAX_SMALL_MESSAGE_BYTES: usize = 16 * 1024;
/// Most bytes one obstacle takes in an update: a polygon of the most vertices (20 bytes each),
/// with room to spare.
pub const MAX_OBSTACLE_BYTES: usize = 2048;

impl InputLimits {
    /// The longest payload accepted on `stream` (bytes): what its largest valid message can take
    /// (`max_obstacles` obstacles for an update). A longer one is refused on its length
    /// (`<stream>/too_large`), before it is copied, queued or decoded.
    pub fn max_message_bytes(&self, stream: proto::keys::Stream) -> usize {
        match stream {
            proto::keys::Stream::Obstacles => self
                .max_obstacles
                .saturating_mul(MAX_OBSTACLE_BYTES)
                .saturating_add(MAX_SMALL_MESSAGE_BYTES),
            _ => MAX_SMALL_MESSAGE_BYTES,
        }
    }
}

/// Why a configuration was refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ConfigError {
    /// Not TOML.
    Syntax(String),
    /// A field has the wrong type, is unknown, or holds an invalid value.
    Field { field: String, message: String },
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ConfigError::Syntax(m) => write!(f, "invalid configuration (TOML syntax): {m}"),
            ConfigError::Field { field, message } => {
                write!(f, "invalid configuration: field `{field}`: {message}")
            }
        }
    }
}

impl std::error::Error for ConfigError {}

fn field_error(field: &str, message: impl std::fmt::Display) -> ConfigError {
    ConfigError::Field {
        field: field.to_owned(),
        message: message.to_string(),
    }
}

impl ServiceConfig {
    /// Parses a (partial) TOML file over the defaults and validates the result.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let user: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ConfigError::Syntax(e.to_string()))?;
        let defaults = toml::Table::try_from(Self::default())
            .map_err(|e| ConfigError::Syntax(format!("defaults do not serialise: {e}")))?;
        let mut merged = defaults.clone();
        merge(&mut merged, user.clone());
        let mut cfg: Self = match merged.try_into() {
            Ok(cfg) => cfg,
            Err(e) => return Err(locate_type_error(&defaults, &user, e)),
        };
        let back = toml::Table::try_from(&cfg)
            .map_err(|e| ConfigError::Syntax(format!("configuration does not serialise: {e}")))?;
        if let Some(path) = first_unknown(&user, &back, "") {
            return Err(field_error(&path, "unknown field"));
        }
        let mpc_assist_given =
            matches!(user.get("mpc"), Some(toml::Value::Table(m)) if m.contains_key("assist"));
        if mpc_assist_given && cfg.mpc.assist != cfg.assist {
            return Err(field_error(
                "mpc.assist",
                "differs from `assist`: set the assistance mode with the top-level `assist`",
            ));
        }
        cfg.mpc.assist = cfg.assist;
        // The plan limits follow `limits.max_speed` unless the file sets them.
        let plan_limit_given = |key: &str| {
            let mpc = user.get("mpc").and_then(toml::Value::as_table);
            let limits = mpc
                .and_then(|m| m.get("plan_limits"))
                .and_then(toml::Value::as_table);
            limits.is_some_and(|l| l.contains_key(key))
        };
        // (An invalid `limits.max_speed` is left to its own check, which names it.)
        let valid = cfg.limits.max_speed.is_finite() && cfg.limits.max_speed > 0.0;
        let tied = PlanLimits::tied_to(cfg.limits.max_speed);
        if valid && !plan_limit_given("max_speed") {
            cfg.mpc.plan_limits.max_speed = tied.max_speed;
        }
        if valid && !plan_limit_given("max_acceleration") {
            cfg.mpc.plan_limits.max_acceleration =
                cfg.mpc.plan_limits.max_speed / ACCELERATION_TIME_S;
        }
        // The core's messages name its fields loosely: point at what the user set.
        cfg.validate().map_err(|e| match e {
            ConfigError::Field { field, message }
                if field == "mpc"
                    || field.starts_with("mpc.")
                    || field == "ik"
                    || field.starts_with("ik.") =>
            {
                let prefix = field.split('.').next().unwrap_or("").to_owned();
                ConfigError::Field {
                    field: core_field(&prefix, &message, Some(&user)),
                    message,
                }
            }
            e => e,
        })?;
        Ok(cfg)
    }

    /// Parses `text` (partial TOML) layered over `base` (TOML too, e.g. a recording's full
    /// configuration) over the defaults: what `text` leaves out keeps `base`'s value, as if the
    /// two files were one.
    pub fn from_toml_layers(base: &str, text: &str) -> Result<Self, ConfigError> {
        let syntax = |e: toml::de::Error| ConfigError::Syntax(e.to_string());
        let mut merged: toml::Table = base.parse().map_err(syntax)?;
        merge(&mut merged, text.parse().map_err(syntax)?);
        let text = toml::to_string(&merged)
            .map_err(|e| ConfigError::Syntax(format!("layers do not serialise: {e}")))?;
        Self::from_toml(&text)
    }

    /// Checks every value; the error names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        proto::keys::RobotKeys::new(&self.robot_id).map_err(|e| field_error("robot_id", e))?;
        // The session and the plan key are checked where a session can be opened (feature
        // `node`); without it there is no node for them to configure.
        #[cfg(feature = "node")]
        {
            let (_, net) = self
                .net
                .resolve(&SERVICE_DEFAULTS)
                .map_err(|e| field_error("net", e.0))?;
            let key = self.security.plan_signing_key.as_deref().map(Path::new);
            choose_key(key, &net, "security.plan_signing_key")
                .map_err(|e| field_error("security.plan_signing_key", e.0))?;
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= MAX_RATE_HZ) {
            return Err(field_error(
                "rate_hz",
                format!("must be in (0, {MAX_RATE_HZ}] Hz, got {}", self.rate_hz),
            ));
        }
        let max_rate = self.cycle.max_rate_hz;
        if !(max_rate.is_finite() && max_rate >= self.rate_hz && max_rate <= MAX_RATE_HZ) {
            return Err(field_error(
                "cycle.max_rate_hz",
                format!(
                    "must be in [rate_hz, {MAX_RATE_HZ}] = [{}, {MAX_RATE_HZ}] Hz, got {max_rate}",
                    self.rate_hz
                ),
            ));
        }
        self.skill_set()?;
        let mut mpc = self.mpc.clone();
        mpc.assist = self.assist;
        mpc.validate()
            .map_err(|e| field_error(&core_field("mpc", &e.to_string(), None), e))?;
        self.ik
            .validate()
            .map_err(|e| field_error(&core_field("ik", &e.to_string(), None), e))?;
        self.board.validate()?;
        self.limits.validate()?;
        if self.limits.lease_timeout_s < self.mpc.stale_after {
            return Err(field_error(
                "limits.lease_timeout_s",
                format!(
                    "must be at least mpc.stale_after ({} s), got {}",
                    self.mpc.stale_after, self.limits.lease_timeout_s
                ),
            ));
        }
        Ok(())
    }

    /// The active configuration as JSON (for the queryable).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }

    /// The full configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }
}

impl BoardConfig {
    /// The configured board frame.
    pub fn frame(&self) -> Result<BoardFrame, ConfigError> {
        BoardFrame::from_pose(self.position, self.orientation)
            .map_err(|e| field_error("board.orientation", e))
    }

    /// The configured usable area.
    pub fn bounds(&self) -> Board {
        Board {
            min: self.min,
            max: self.max,
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        if !self.position.iter().all(|v| v.is_finite()) {
            return Err(field_error("board.position", "must be finite"));
        }
        self.frame()?;
        for (name, v) in [("board.min", self.min), ("board.max", self.max)] {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(field_error(name, "must be finite"));
            }
        }
        if !(self.min[0] < self.max[0] && self.min[1] < self.max[1]) {
            return Err(field_error(
                "board.max",
                "must exceed board.min on both axes",
            ));
        }
        if !(self.standoff.is_finite() && self.standoff >= 0.0) {
            return Err(field_error("board.standoff", "must be finite and >= 0"));
        }
        let inside = (0..2).all(|k| self.start[k] >= self.min[k] && self.start[k] <= self.max[k]);
        if !inside {
            return Err(field_error(
                "board.start",
                "must lie inside board.min..board.max",
            ));
        }
        Ok(())
    }
}

impl InputLimits {
    fn validate(&self) -> Result<(), ConfigError> {
        for (name, v) in [
            ("limits.max_speed", self.max_speed),
            ("limits.max_future_s", self.max_future_s),
            ("limits.max_past_s", self.max_past_s),
            ("limits.tracker_timeout_s", self.tracker_timeout_s),
            ("limits.lease_timeout_s", self.lease_timeout_s),
            ("limits.max_echo_rtt_s", self.max_echo_rtt_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(field_error(name, format!("must be positive, got {v}")));
            }
        }
        for (name, v) in [
            ("limits.queue_capacity", self.queue_capacity),
            ("limits.max_obstacles", self.max_obstacles),
            ("limits.echo_window", self.echo_window),
        ] {
            if v == 0 || v > 1_000_000 {
                return Err(field_error(
                    name,
                    format!("must be in 1..=1000000, got {v}"),
                ));
            }
        }
        Ok(())
    }
}
