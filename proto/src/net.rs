//! How every node of the system joins zenoh: one definition of the session settings, their
//! precedence, the QoS of control streams, and the clock stamped on messages.
//!
//! # Precedence: who wins, the zenoh file or a setting
//!
//! A node's session comes from three layers, strongest first:
//!
//! 1. **explicit settings**: a command-line flag the user typed, or a key the user's TOML file
//!    sets ([`NetConfig`], every field optional: `None` means "not said");
//! 2. **the zenoh JSON5 file** ([`NetConfig::zenoh_config_file`]: TLS, access control, and
//!    possibly mode and endpoints);
//! 3. **the node's built-in defaults** ([`NetDefaults`], one per binary).
//!
//! Rules, each tested below:
//! - a default never overrides the file: a bridge started with only `--zenoh-config FILE` runs
//!   in the file's mode, on the file's endpoints, exactly;
//! - an explicit setting overrides the file, and the override is reported
//!   ([`ResolvedNet::overrides`]; every binary logs them as warnings);
//! - **a node with a file never listens where the file did not say**: with no `listen`
//!   endpoints in the file and none given explicitly, the node listens nowhere (zenoh's own
//!   default would open `tcp/[::]:<random>` for a peer, outside TLS and access control);
//! - without a file, the defaults fill what was not said; a node in `client` mode never takes
//!   the default listeners;
//! - multicast scouting is off unless the file or a setting turns it on; `connect/retry` is
//!   [`RECONNECT_RETRY`], the real-time queue is [`CONTROL_QUEUE`] and the largest message
//!   reassembled is [`RX_LIMITS`] unless the file sets them.
//!
//! Contract: [`NetConfig::resolve`] returns the `zenoh::Config` and a [`ResolvedNet`] summary
//! of what the node will do (mode, listeners, connections, TLS, access control, and where each
//! value came from), or a clear error for anything unreadable or refused by zenoh. Control
//! streams (joystick, plans, joint state, status) use [`CONTROL_QOS`]: express (no batching),
//! real-time priority, drop under congestion — a late control sample is worth less than a
//! fresh one.

use serde::{Deserialize, Serialize};

/// Session settings of one node as the user gave them: `None` (or absent in TOML) is "not
/// said", and then the zenoh file, else the node's [`NetDefaults`], decides.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetConfig {
    /// `peer`, `client` or `router`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mode: Option<String>,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub listen: Option<Vec<String>>,
    /// Endpoints to connect to.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub connect: Option<Vec<String>>,
    /// Multicast scouting (off unless said: explicit endpoints are predictable).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub multicast_scouting: Option<bool>,
    /// Optional zenoh JSON5 configuration file (TLS, access control, endpoints, ...).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_config_file: Option<String>,
}

/// A binary's built-in session defaults (layer 3 of the precedence).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NetDefaults {
    pub mode: &'static str,
    pub listen: &'static [&'static str],
    pub connect: &'static [&'static str],
}

/// Where the service listens and everyone else connects by default, on one machine.
pub const LOCAL_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Defaults of the service: a peer listening on [`LOCAL_ENDPOINT`].
pub const SERVICE_DEFAULTS: NetDefaults = NetDefaults {
    mode: "peer",
    listen: &[LOCAL_ENDPOINT],
    connect: &[],
};

/// Defaults of the nodes that attach to the service (bridge, operator client, tracker): a
/// peer connecting to [`LOCAL_ENDPOINT`], listening nowhere.
pub const ATTACHED_DEFAULTS: NetDefaults = NetDefaults {
    mode: "peer",
    listen: &[],
    connect: &[LOCAL_ENDPOINT],
};

/// No defaults at all: a peer with exactly the endpoints it was given (tests, tools).
pub const NO_DEFAULTS: NetDefaults = NetDefaults {
    mode: "peer",
    listen: &[],
    connect: &[],
};

/// Defaults of `service router`: a router; endpoints come from the file or the flags.
pub const ROUTER_DEFAULTS: NetDefaults = NetDefaults {
    mode: "router",
    listen: &[],
    connect: &[],
};

/// The zenoh command-line flags, the same in every binary (flatten into a clap parser).
/// Unlike a default, a flag the user typed overrides the zenoh file (see the module docs).
#[derive(Clone, Debug, Default, PartialEq, Eq, clap::Args)]
pub struct NetArgs {
    /// zenoh mode: peer, client or router [default: the zenoh file's, else the node's].
    #[arg(long, global = true)]
    pub mode: Option<String>,
    /// zenoh endpoint to connect to (repeatable) [default: the zenoh file's, else
    /// tcp/127.0.0.1:7447 for nodes that attach to the service].
    #[arg(long, global = true, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// zenoh endpoint to listen on (repeatable) [default: the zenoh file's, else none].
    #[arg(long, global = true, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// zenoh JSON5 configuration file (TLS, access control, mode, endpoints).
    #[arg(long, global = true, value_name = "FILE")]
    pub zenoh_config: Option<String>,
}

impl NetArgs {
    /// The explicit settings these flags make (an empty repeatable flag is "not said").
    pub fn net_config(&self) -> NetConfig {
        let some = |v: &Vec<String>| (!v.is_empty()).then(|| v.clone());
        NetConfig {
            mode: self.mode.clone(),
            listen: some(&self.listen),
            connect: some(&self.connect),
            multicast_scouting: None,
            zenoh_config_file: self.zenoh_config.clone(),
        }
    }
}

/// Where an effective value came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// A flag or the user's TOML.
    Explicit,
    /// The zenoh file.
    File,
    /// The node's built-in default.
    Default,
}

/// What a node's session will do, and why: for logs, `--check` and `service doctor`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ResolvedNet {
    pub mode: String,
    pub mode_from: Source,
    pub listen: Vec<String>,
    pub listen_from: Source,
    pub connect: Vec<String>,
    pub connect_from: Source,
    pub multicast_scouting: bool,
    pub zenoh_config_file: Option<String>,
    /// Some endpoint (listen or connect) is TLS or QUIC.
    pub tls_endpoints: bool,
    /// The file sets up TLS (`transport.link.tls`: a CA or a certificate).
    pub tls_configured: bool,
    /// Client certificates are required on TLS links (`transport.link.tls.enable_mtls`).
    pub mtls: bool,
    /// Access control is enabled (`access_control.enabled`).
    pub access_control: bool,
    /// Every endpoint is on loopback and no file is given: a local demo or test.
    pub loopback_only: bool,
    /// Explicit settings that replaced a value of the file, one sentence each.
    pub overrides: Vec<String>,
}

/// Why a session configuration was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NetConfigError(pub String);

impl std::fmt::Display for NetConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "zenoh configuration: {}", self.0)
    }
}

impl std::error::Error for NetConfigError {}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// Whether an endpoint (`proto/host:port[#...]`) is on loopback.
pub fn is_loopback_endpoint(endpoint: &str) -> bool {
    let Some((_, rest)) = endpoint.split_once('/') else {
        return false;
    };
    let address = rest.split(['#', '?']).next().unwrap_or("");
    let host = match address.rsplit_once(':') {
        Some((h, _)) => h,
        None => address,
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host.eq_ignore_ascii_case("localhost")
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

impl NetConfig {
    /// Explicit settings of a node that connects to `endpoints`.
    pub fn connecting(endpoints: &[&str]) -> Self {
        Self {
            connect: Some(strings(endpoints)),
            ..Self::default()
        }
    }

    /// Explicit settings of a peer that listens on `endpoints`.
    pub fn listening(endpoints: &[&str]) -> Self {
        Self {
            listen: Some(strings(endpoints)),
            ..Self::default()
        }
    }
}

impl ResolvedNet {
    /// What this session leaves open, one warning each (shown by `report`).
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let secure = |e: &&String| e.starts_with("tls/") || e.starts_with("quic/");
        let plain_wide: Vec<&String> = self
            .listen
            .iter()
            .filter(|e| !is_loopback_endpoint(e) && !secure(e))
            .collect();
        if !plain_wide.is_empty() {
            w.push(format!(
                "listens in plain text beyond loopback on {plain_wide:?}: anyone who reaches \
                 it is a peer (bind it to a trusted network only)"
            ));
        }
        if self.tls_endpoints && !self.tls_configured {
            w.push("TLS endpoints but no certificates in the zenoh file".into());
        }
        if self.tls_endpoints && !self.mtls {
            w.push("TLS without client certificates: any client may connect".into());
        }
        if !self.loopback_only && !self.access_control && self.mode == "router" {
            w.push("a router beyond loopback without access control".into());
        }
        if self.multicast_scouting {
            w.push("multicast scouting is on: nodes may find and join each other unasked".into());
        }
        w
    }

    /// What `robot-bridge --check` and `service doctor` print: one fact a line, then the
    /// overrides and the warnings.
    pub fn report(&self) -> Vec<String> {
        let listen = if self.listen.is_empty() {
            "nowhere".to_string()
        } else {
            format!("{:?}", self.listen)
        };
        let mut lines = vec![
            format!("mode          {} (from {:?})", self.mode, self.mode_from),
            format!("listen        {listen} (from {:?})", self.listen_from),
            format!(
                "connect       {:?} (from {:?})",
                self.connect, self.connect_from
            ),
            format!(
                "tls           endpoints {}, configured {}, client certificates {}",
                self.tls_endpoints, self.tls_configured, self.mtls
            ),
            format!("access ctrl   {}", self.access_control),
            format!("scouting      multicast {}", self.multicast_scouting),
            format!(
                "zenoh file    {}",
                self.zenoh_config_file.as_deref().unwrap_or("none")
            ),
        ];
        lines.extend(self.overrides.iter().map(|o| format!("override      {o}")));
        lines.extend(self.warnings().iter().map(|w| format!("warning       {w}")));
        lines
    }

    /// A `--check` / `doctor` line saying what was refused (`label`, then why), and their exit
    /// code for it: 2.
    pub fn refused(label: &str, why: impl std::fmt::Display) -> std::process::ExitCode {
        println!("{label:<14}REFUSED: {why}");
        std::process::ExitCode::from(2)
    }

    /// The last line of `--check` / `doctor`, and their exit code: 0 if the node would
    /// start, 2 if not.
    pub fn verdict(would_start: bool) -> std::process::ExitCode {
        if would_start {
            println!("verdict       would start");
            std::process::ExitCode::SUCCESS
        } else {
            println!("verdict       would not start");
            std::process::ExitCode::from(2)
        }
    }

    /// One line for the logs: mode, listeners, connections, TLS and access control.
    pub fn summary(&self) -> String {
        format!(
            "mode {} ({:?}), listen {:?} ({:?}), connect {:?} ({:?}), tls {}, mtls {}, \
             access control {}, zenoh file {}",
            self.mode,
            self.mode_from,
            self.listen,
            self.listen_from,
            self.connect,
            self.connect_from,
            self.tls_endpoints && self.tls_configured,
            self.mtls,
            self.access_control,
            self.zenoh_config_file.as_deref().unwrap_or("none"),
        )
    }
}

/// The transmission queue of the real-time priority (the control streams), each key unless the
/// zenoh file sets it. Zenoh's defaults (2 batches, a droppable message waits 1 ms for one)
/// dropped 165 plans in 76 s (outside the forced faults) of the bursts a lossy link delivers
/// after each retransmission stall (10% loss, `tests/python/test_soak.py`, 100 s); a plan is the robot's next
/// second of motion, so the queue holds the 16 batches zenoh allows and a plan waits up to
/// 10 ms for one, still dropped rather than blocking the sender.
pub const CONTROL_QUEUE: &[(&str, &str)] = &[
    ("transport/link/tx/queue/size/real_time", "16"),
    (
        "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
        "10000",
    ),
];

/// The largest message a node reassembles from fragments (bytes), unless the zenoh file sets
/// it: 8 MiB, forty times the longest plan the bridge takes and fifty times the largest obstacle
/// update the service's default limits allow. Zenoh's own default, 1 GiB, lets any peer make a
/// node buffer a gigabyte before the node's own length checks see the message; a larger message
/// is dropped by zenoh.
pub const RX_LIMITS: &[(&str, &str)] = &[("transport/link/rx/max_message_size", "8388608")];

/// How a node retries its `connect` endpoints after a link fails (zenoh `connect/retry`, set
/// unless a zenoh file is given): first after 250 ms, backing off to at most 1 s. Zenoh's own
/// default backs off to 4 s, which is most of a teleoperation link's recovery after a cut; a
/// connection attempt a second per link is cheap.
pub const RECONNECT_RETRY: &str =
    "{ period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2 }";

/// The clock every node stamps its messages with: seconds since the UNIX epoch (f64, ~0.2 µs
/// resolution today). Clocks of different sites disagree; receivers estimate the offsets from
/// echoes (`ClockEcho`) rather than trusting this.
pub fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// A loopback TCP endpoint on a port that was free a moment ago (`tcp/127.0.0.1:PORT`), for
/// tests and local demos that must not collide with each other. (The OS picks the port; the
/// tiny window before zenoh binds it is harmless on a test machine.)
pub fn free_tcp_endpoint() -> std::io::Result<String> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(format!("tcp/127.0.0.1:{}", listener.local_addr()?.port()))
}

#[cfg(feature = "zenoh")]
mod session;
#[cfg(feature = "zenoh")]
pub use session::{control_publisher, Qos, CONTROL_QOS};

#[cfg(all(test, feature = "zenoh"))]
mod tests;
