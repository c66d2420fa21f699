//! The zenoh half of [`super`]: reading the zenoh file, resolving the layers into a
//! `zenoh::Config` ([`NetConfig::resolve`]), and the control streams' QoS. Built with the
//! feature `zenoh` (default); without it `proto` is the schema, the keys, the signing and the
//! session settings as data, for code that never opens a session (the fuzz targets).

use super::{
    is_loopback_endpoint, strings, NetConfig, NetConfigError, NetDefaults, ResolvedNet, Source,
    CONTROL_QUEUE, NO_DEFAULTS, RECONNECT_RETRY, RX_LIMITS,
};

/// The file as zenoh reads it, and as JSON to see which keys it sets.
struct ZenohFile {
    config: zenoh::Config,
    raw: serde_json::Value,
}

fn read_zenoh_file(path: &str) -> Result<ZenohFile, NetConfigError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| NetConfigError(format!("cannot read {path}: {e}")))?;
    let raw: serde_json::Value = json5::from_str(&text)
        .map_err(|e| NetConfigError(format!("{path} is not a JSON5 zenoh configuration: {e}")))?;
    let config = zenoh::Config::from_file(path)
        .map_err(|e| NetConfigError(format!("cannot read {path}: {e}")))?;
    Ok(ZenohFile { config, raw })
}

/// Endpoints of a zenoh `listen/endpoints` or `connect/endpoints` value for `mode`: a list, or
/// a per-mode object (`{ router: [...], peer: [...] }`).
pub(super) fn endpoints_for(value: &serde_json::Value, mode: &str) -> Vec<String> {
    let list = match value {
        serde_json::Value::Object(m) => m.get(mode).cloned().unwrap_or_default(),
        v => v.clone(),
    };
    list.as_array()
        .map(|a| {
            a.iter()
                .filter_map(|e| e.as_str().map(str::to_owned))
                .collect()
        })
        .unwrap_or_default()
}

fn set(config: &mut zenoh::Config, key: &str, value: String) -> Result<(), NetConfigError> {
    config
        .insert_json5(key, &value)
        .map_err(|e| NetConfigError(format!("{key} = {value}: {e}")))
}

fn json_list(v: &[String]) -> String {
    serde_json::Value::from(v.to_vec()).to_string()
}

/// Picks one layer's endpoints (see the module docs) and writes them into `config` unless the
/// file's stand.
struct EndpointPick<'a> {
    key: &'a str,
    explicit: Option<&'a Vec<String>>,
    defaults: Vec<String>,
}

impl EndpointPick<'_> {
    fn apply(
        &self,
        config: &mut zenoh::Config,
        file: Option<&ZenohFile>,
        mode: &str,
        overrides: &mut Vec<String>,
    ) -> Result<(Vec<String>, Source), NetConfigError> {
        let pointer = format!("/{}", self.key);
        let in_file = file.and_then(|f| f.raw.pointer(&pointer));
        let (chosen, from) = match (self.explicit, in_file) {
            (Some(v), Some(f)) => {
                let was = endpoints_for(f, mode);
                if &was != v {
                    overrides.push(format!(
                        "{} {v:?} (explicit) replaces the zenoh file's {was:?}",
                        self.key
                    ));
                }
                (v.clone(), Source::Explicit)
            }
            (Some(v), None) => (v.clone(), Source::Explicit),
            (None, Some(f)) => (endpoints_for(f, mode), Source::File),
            // A file that says nothing: nowhere (never zenoh's own listener default).
            (None, None) if file.is_some() => (Vec::new(), Source::File),
            (None, None) => (self.defaults.clone(), Source::Default),
        };
        set(config, self.key, json_list(&chosen))?;
        Ok((chosen, from))
    }
}

fn file_flag(file: Option<&ZenohFile>, pointer: &str) -> bool {
    file.and_then(|f| f.raw.pointer(pointer))
        .and_then(serde_json::Value::as_bool)
        .unwrap_or(false)
}

/// The reconnect retry, the control queue and the receive limits, each unless the file sets it.
fn set_unless_in_file(
    config: &mut zenoh::Config,
    file: Option<&ZenohFile>,
) -> Result<(), NetConfigError> {
    if file.and_then(|f| f.raw.pointer("/connect/retry")).is_none() {
        set(config, "connect/retry", RECONNECT_RETRY.into())?;
    }
    for (key, value) in CONTROL_QUEUE.iter().chain(RX_LIMITS) {
        if file
            .and_then(|f| f.raw.pointer(&format!("/{key}")))
            .is_none()
        {
            set(config, key, (*value).into())?;
        }
    }
    Ok(())
}

/// Whether the file's `transport/link/tls` names a certificate.
fn file_tls_configured(file: Option<&ZenohFile>) -> bool {
    let tls = file.and_then(|f| f.raw.pointer("/transport/link/tls"));
    tls.is_some_and(|t| {
        [
            "root_ca_certificate",
            "listen_certificate",
            "connect_certificate",
        ]
        .iter()
        .any(|k| t.get(k).is_some())
    })
}

impl NetConfig {
    /// The zenoh configuration of exactly these settings ([`NO_DEFAULTS`] under them).
    pub fn zenoh_config(&self) -> Result<zenoh::Config, NetConfigError> {
        self.resolve(&NO_DEFAULTS).map(|(config, _)| config)
    }

    /// The opening lines of `robot-bridge --check` and `service doctor`: how the session would
    /// resolve, one fact a line ([`ResolvedNet::report`]); a refusal is printed as
    /// `session REFUSED: …` and is `Err` with the exit code.
    pub fn check(&self, defaults: &NetDefaults) -> Result<ResolvedNet, std::process::ExitCode> {
        match self.resolve(defaults) {
            Ok((_, resolved)) => {
                for line in resolved.report() {
                    println!("{line}");
                }
                Ok(resolved)
            }
            Err(e) => Err(ResolvedNet::refused("session", e)),
        }
    }

    /// The zenoh configuration, with the precedence of the module docs over `defaults`.
    pub fn resolve(
        &self,
        defaults: &NetDefaults,
    ) -> Result<(zenoh::Config, ResolvedNet), NetConfigError> {
        let file = match &self.zenoh_config_file {
            Some(path) => Some(read_zenoh_file(path)?),
            None => None,
        };
        let file = file.as_ref();
        let mut config = file.map_or_else(zenoh::Config::default, |f| f.config.clone());
        let mut overrides = Vec::new();

        let file_mode = file
            .and_then(|f| f.raw.get("mode"))
            .and_then(|m| m.as_str());
        let (mode, mode_from) = match (&self.mode, file_mode) {
            (Some(m), f) => {
                if let Some(f) = f.filter(|f| f != m) {
                    overrides.push(format!(
                        "mode `{m}` (explicit) replaces the zenoh file's `{f}`"
                    ));
                }
                (m.clone(), Source::Explicit)
            }
            (None, Some(f)) => (f.to_owned(), Source::File),
            (None, None) => (defaults.mode.to_owned(), Source::Default),
        };
        if !matches!(mode.as_str(), "peer" | "client" | "router") {
            return Err(NetConfigError(format!(
                "mode `{mode}` is not one of peer, client, router"
            )));
        }
        set(&mut config, "mode", format!("\"{mode}\""))?;

        let listen_defaults = if mode == "client" {
            Vec::new()
        } else {
            strings(defaults.listen)
        };
        let (listen, listen_from) = EndpointPick {
            key: "listen/endpoints",
            explicit: self.listen.as_ref(),
            defaults: listen_defaults,
        }
        .apply(&mut config, file, &mode, &mut overrides)?;
        let (connect, connect_from) = EndpointPick {
            key: "connect/endpoints",
            explicit: self.connect.as_ref(),
            defaults: strings(defaults.connect),
        }
        .apply(&mut config, file, &mode, &mut overrides)?;

        let multicast_scouting = self.set_scouting(&mut config, file)?;
        set_unless_in_file(&mut config, file)?;

        let secure = |e: &String| e.starts_with("tls/") || e.starts_with("quic/");
        let tls_configured = file_tls_configured(file);
        let resolved = ResolvedNet {
            tls_endpoints: listen.iter().chain(&connect).any(secure),
            tls_configured,
            mtls: file_flag(file, "/transport/link/tls/enable_mtls"),
            access_control: file_flag(file, "/access_control/enabled"),
            loopback_only: file.is_none()
                && listen
                    .iter()
                    .chain(&connect)
                    .all(|e| is_loopback_endpoint(e)),
            mode,
            mode_from,
            listen,
            listen_from,
            connect,
            connect_from,
            multicast_scouting,
            zenoh_config_file: self.zenoh_config_file.clone(),
            overrides,
        };
        Ok((config, resolved))
    }

    /// Multicast scouting (explicit, else the file's, else off), written into `config`.
    fn set_scouting(
        &self,
        config: &mut zenoh::Config,
        file: Option<&ZenohFile>,
    ) -> Result<bool, NetConfigError> {
        let file_scouting = file
            .and_then(|f| f.raw.pointer("/scouting/multicast/enabled"))
            .and_then(serde_json::Value::as_bool);
        let multicast_scouting = self.multicast_scouting.or(file_scouting).unwrap_or(false);
        set(
            config,
            "scouting/multicast/enabled",
            multicast_scouting.to_string(),
        )?;
        Ok(multicast_scouting)
    }
}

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
