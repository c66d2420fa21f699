//! How every node of the system joins zenoh: one definition of the session settings, the QoS of
//! control streams, and the clock stamped on messages.
//!
//! Contract: [`NetConfig::zenoh_config`] turns the few settings a user edits (mode, endpoints,
//! scouting, an optional zenoh JSON5 file for TLS and access control) into a `zenoh::Config`,
//! with a clear error for anything zenoh refuses. Control streams (joystick, plans, joint state,
//! status) use [`CONTROL_QOS`]: express (no batching), real-time priority, drop under congestion —
//! a late control sample is worth less than a fresh one.

use serde::{Deserialize, Serialize};

/// Session settings of one node.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetConfig {
    /// `peer`, `client` or `router`.
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Multicast scouting (off by default: explicit endpoints are predictable).
    pub multicast_scouting: bool,
    /// Optional zenoh JSON5 configuration file (TLS, access control, ...) applied first; the
    /// fields above override it.
    pub zenoh_config_file: Option<String>,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            zenoh_config_file: None,
        }
    }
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

impl NetConfig {
    /// A peer that connects to `endpoints` (the usual client-side default).
    pub fn connecting(endpoints: &[&str]) -> Self {
        Self {
            connect: endpoints.iter().map(|e| e.to_string()).collect(),
            ..Self::default()
        }
    }

    /// The zenoh configuration.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, NetConfigError> {
        if !matches!(self.mode.as_str(), "peer" | "client" | "router") {
            return Err(NetConfigError(format!(
                "mode `{}` is not one of peer, client, router",
                self.mode
            )));
        }
        let mut config = match &self.zenoh_config_file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| NetConfigError(format!("cannot read {path}: {e}")))?,
            None => zenoh::Config::default(),
        };
        let json = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| NetConfigError(format!("{key} = {value}: {e}")))
        };
        set(&mut config, "mode", format!("\"{}\"", self.mode))?;
        if !self.listen.is_empty() || self.zenoh_config_file.is_none() {
            set(&mut config, "listen/endpoints", json(&self.listen))?;
        }
        if !self.connect.is_empty() || self.zenoh_config_file.is_none() {
            set(&mut config, "connect/endpoints", json(&self.connect))?;
        }
        set(
            &mut config,
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        if self.zenoh_config_file.is_none() {
            set(&mut config, "connect/retry", RECONNECT_RETRY.into())?;
        }
        Ok(config)
    }
}

/// How a node retries its `connect` endpoints after a link fails (zenoh `connect/retry`, set
/// unless a zenoh file is given): first after 250 ms, backing off to at most 1 s. Zenoh's own
/// default backs off to 4 s, which is most of a teleoperation link's recovery after a cut; a
/// connection attempt a second per link is cheap.
pub const RECONNECT_RETRY: &str =
    "{ period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2 }";

/// Quality of service of a control stream.
#[derive(Clone, Copy, Debug)]
pub struct Qos {
    pub express: bool,
    pub priority: zenoh::qos::Priority,
    pub congestion_control: zenoh::qos::CongestionControl,
}

/// Control streams: no batching, real-time priority, drop when congested.
pub const CONTROL_QOS: Qos = Qos {
    express: true,
    priority: zenoh::qos::Priority::RealTime,
    congestion_control: zenoh::qos::CongestionControl::Drop,
};

/// Declares a publisher on `key` with the control-stream QoS.
pub async fn control_publisher<'a>(
    session: &'a zenoh::Session,
    key: String,
) -> zenoh::Result<zenoh::pubsub::Publisher<'a>> {
    session
        .declare_publisher(key)
        .express(CONTROL_QOS.express)
        .priority(CONTROL_QOS.priority)
        .congestion_control(CONTROL_QOS.congestion_control)
        .await
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builds_a_config_and_refuses_bad_settings() {
        let cfg = NetConfig {
            listen: vec!["tcp/127.0.0.1:0".into()],
            ..NetConfig::default()
        };
        assert!(cfg.zenoh_config().is_ok());
        let bad_mode = NetConfig {
            mode: "satellite".into(),
            ..NetConfig::default()
        };
        assert!(bad_mode.zenoh_config().is_err());
        let bad_endpoint = NetConfig {
            connect: vec!["not an endpoint".into()],
            ..NetConfig::default()
        };
        assert!(bad_endpoint.zenoh_config().is_err());
        let missing = NetConfig {
            zenoh_config_file: Some("/nonexistent/zenoh.json5".into()),
            ..NetConfig::default()
        };
        assert!(missing
            .zenoh_config()
            .unwrap_err()
            .0
            .contains("cannot read"));
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn two_peers_exchange_a_control_sample_on_loopback() {
        let endpoint = free_tcp_endpoint().unwrap();
        let listener = NetConfig {
            listen: vec![endpoint.clone()],
            ..NetConfig::default()
        };
        let a = zenoh::open(listener.zenoh_config().unwrap()).await.unwrap();
        let b = zenoh::open(NetConfig::connecting(&[&endpoint]).zenoh_config().unwrap())
            .await
            .unwrap();
        let sub = a
            .declare_subscriber("skillctl/test/joystick")
            .await
            .unwrap();
        let publisher = control_publisher(&b, "skillctl/test/joystick".into())
            .await
            .unwrap();
        let mut got = None;
        for _ in 0..200 {
            publisher.put(vec![1u8, 2, 3]).await.unwrap();
            if let Ok(Some(s)) =
                tokio::time::timeout(std::time::Duration::from_millis(20), sub.recv_async())
                    .await
                    .map(|r| r.ok())
            {
                got = Some(s.payload().to_bytes().to_vec());
                break;
            }
        }
        assert_eq!(got, Some(vec![1, 2, 3]));
    }
}
