//! The client's zenoh plumbing: streaming operator commands, the stand-in tracker, and the
//! monitor that feeds the live view. Every function takes an open session, so the same code
//! runs in the binary, in tests on loopback, and against the real service.
//!
//! Conventions (the network brief): every Header is stamped with `proto::net::now_s()` at
//! publication, `seq` starts at 1 and grows by one per message per stream, `sender` is the
//! node's id. Joystick samples go on `Stream::Joystick` with the control QoS and echo the newest
//! `ControllerStatus` received (`status_echo`: its stamp, its seq, our receive time), for the
//! service's clock estimate. The tracker's `BoardPose` and `ObstacleUpdate` also use the control
//! QoS: each message carries the full state, so a dropped one is replaced by the next. Each
//! node holds a liveliness token (`alive/operator-<id>`, `alive/<tracker id>`) while it streams:
//! the service's operator lease ends at once when the operator's token goes away.
//! [`watch_refusals`] listens to the service's refusal notices (`RejectedInput` on the rejected
//! key) and hands on those addressed to this operator — e.g. `joystick/not_in_control`,
//! `held by op-1` when another operator holds the lease.
//!
//! Contract: streams stop when the source ends, when `stop` turns true or its sender is dropped,
//! or on the first zenoh error (returned, with the key). Incoming messages are decoded and
//! checked; malformed ones are counted, never trusted, never a panic.

mod monitor;
mod refusals;
#[cfg(test)]
mod tests;
mod tracking;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use proto::keys::{RobotKeys, Stream};
use proto::net::{control_publisher, now_s, NetConfig, ATTACHED_DEFAULTS};
use proto::v1::{ClockEcho, ControllerStatus, Header, JoystickSample, Vec2};
use proto::Message;
use tokio::sync::watch;
use tokio::time::Instant;

pub use monitor::{monitor, Monitor};
pub use refusals::{refusal_for, watch_refusals, Refusal, RefusalWatch};
pub use tracking::{stream_tracker, TrackerOptions, TrackerReport};

use crate::source::CommandSource;

/// Why the client stopped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClientError(pub String);

impl std::fmt::Display for ClientError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ClientError {}

fn zerr(what: &str, key: &str) -> impl FnOnce(zenoh::Error) -> ClientError {
    let (what, key) = (what.to_string(), key.to_string());
    move |e| ClientError(format!("{what} on {key}: {e}"))
}

/// Opens a zenoh session with the client's settings.
pub async fn open_session(net: &NetConfig) -> Result<zenoh::Session, ClientError> {
    let (config, resolved) = net
        .resolve(&ATTACHED_DEFAULTS)
        .map_err(|e| ClientError(e.to_string()))?;
    for o in &resolved.overrides {
        eprintln!("warning: zenoh file overridden: {o}");
    }
    zenoh::open(config)
        .await
        .map_err(|e| ClientError(format!("cannot open the zenoh session: {e}")))
}

/// Headers of one stream: stamp now, `seq` 1, 2, 3, …, one sender.
#[derive(Clone, Debug)]
pub struct Stamper {
    sender: String,
    seq: u64,
}

impl Stamper {
    /// A stream of `sender` whose first message gets `seq = 1`.
    pub fn new(sender: &str) -> Self {
        Self {
            sender: sender.to_string(),
            seq: 0,
        }
    }

    /// The next header, stamped `stamp_s`.
    pub fn header(&mut self, stamp_s: f64) -> Header {
        self.seq += 1;
        Header {
            stamp_s,
            seq: self.seq,
            sender: self.sender.clone(),
        }
    }
}

/// The newest `ControllerStatus` as a [`ClockEcho`], shared with a subscriber callback.
#[derive(Clone, Debug, Default)]
pub struct StatusEcho {
    latest: Arc<Mutex<Option<ClockEcho>>>,
    ignored: Arc<Mutex<u64>>,
}

impl StatusEcho {
    /// A status payload arrived at `received_s` (our clock): keep it as the echo if it decodes
    /// and its stamp is finite; returns the status.
    pub fn on_payload(&self, payload: &[u8], received_s: f64) -> Option<ControllerStatus> {
        let status = ControllerStatus::decode(payload).ok();
        let echo = status
            .as_ref()
            .and_then(|s| s.header.as_ref())
            .filter(|h| h.stamp_s.is_finite())
            .map(|h| ClockEcho {
                origin_stamp_s: h.stamp_s,
                received_s,
                origin_seq: h.seq,
            });
        match echo {
            Some(echo) => {
                if let Ok(mut latest) = self.latest.lock() {
                    *latest = Some(echo);
                }
                status
            }
            None => {
                if let Ok(mut n) = self.ignored.lock() {
                    *n += 1;
                }
                None
            }
        }
    }

    /// The echo to send now.
    pub fn latest(&self) -> Option<ClockEcho> {
        self.latest.lock().ok().and_then(|l| *l)
    }

    /// Status payloads that did not decode or had no valid header.
    pub fn ignored(&self) -> u64 {
        self.ignored.lock().map_or(0, |n| *n)
    }
}

/// How a command stream runs.
#[derive(Clone, Debug)]
pub struct StreamOptions {
    /// The operator id (`Header.sender`, liveliness role `operator-<id>`).
    pub operator_id: String,
    /// Wait up to this long for a subscriber of the joystick key before streaming (and fail if
    /// none comes); `None` streams at once.
    pub wait_for_subscriber: Option<Duration>,
}

/// What a stream did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamReport {
    /// Messages published.
    pub published: u64,
    /// Largest delay of a publication after its due time (s).
    pub max_lateness_s: f64,
    /// Stream time at the end (s).
    pub elapsed_s: f64,
    /// Messages published with a status echo.
    pub echoed: u64,
    /// Due samples the source passed over because the stream was late for them
    /// ([`crate::source::CommandSource::skipped`]).
    pub skipped: u64,
}

impl StreamReport {
    /// A note when the stream could not hold its source's rate: more than 1 % of the due
    /// samples were skipped (a timer coarser than the period, or a busy machine).
    pub fn rate_note(&self) -> Option<String> {
        let due = self.published + self.skipped;
        (self.skipped * 100 > due).then(|| {
            format!(
                "note: {} of {} due samples were skipped because the stream was late for them \
                 ({:.0} Hz sent): this machine's timer or load could not hold the rate",
                self.skipped,
                due,
                self.published as f64 / self.elapsed_s.max(1e-9)
            )
        })
    }
}

/// Polls the publisher's matching status until a subscriber is there, or fails after `wait`.
async fn wait_for_match(
    publisher: &zenoh::pubsub::Publisher<'_>,
    key: &str,
    wait: Duration,
) -> Result<(), ClientError> {
    let deadline = Instant::now() + wait;
    loop {
        let matching = publisher
            .matching_status()
            .await
            .map_err(zerr("matching status", key))?
            .matching();
        if matching {
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(ClientError(format!(
                "nobody subscribes to {key} after {:.1} s: is the service running and reachable?",
                wait.as_secs_f64()
            )));
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Sleeps until `deadline` unless `stop` fires first; returns whether to stop.
async fn sleep_or_stop(deadline: Instant, stop: &mut watch::Receiver<bool>) -> bool {
    if *stop.borrow() {
        return true;
    }
    tokio::select! {
        _ = tokio::time::sleep_until(deadline) => *stop.borrow(),
        changed = stop.changed() => changed.is_err() || *stop.borrow(),
    }
}

/// A scripted operator ([`crate::script::ScriptSource`]'s default script, `duration_s` long)
/// streamed as `operator_id` with [`stream_commands`], after waiting up to `wait` for a
/// subscriber: what the tests and the examples run as their operator.
pub async fn stream_script(
    session: &zenoh::Session,
    keys: &RobotKeys,
    operator_id: &str,
    (duration_s, wait): (f64, Duration),
    stop: watch::Receiver<bool>,
) -> Result<StreamReport, ClientError> {
    let mut source = crate::script::ScriptSource::new(&crate::script::ScriptConfig {
        duration_s: Some(duration_s),
        ..crate::script::ScriptConfig::default()
    })
    .map_err(|e| ClientError(e.to_string()))?;
    let options = StreamOptions {
        operator_id: operator_id.into(),
        wait_for_subscriber: Some(wait),
    };
    let mut on_sample = |_: &JoystickSample, _: String| {};
    stream_commands(session, keys, &options, &mut source, stop, &mut on_sample).await
}

/// Streams `source` as `JoystickSample`s on `keys`' joystick stream until it ends or `stop`.
/// `on_sample` sees every published sample with the source's label (for the view).
pub async fn stream_commands(
    session: &zenoh::Session,
    keys: &RobotKeys,
    options: &StreamOptions,
    source: &mut dyn CommandSource,
    mut stop: watch::Receiver<bool>,
    on_sample: &mut (dyn FnMut(&JoystickSample, String) + Send),
) -> Result<StreamReport, ClientError> {
    let key = keys.stream(Stream::Joystick);
    let status_key = keys.stream(Stream::Status);
    let echo = StatusEcho::default();
    let echo_in = echo.clone();
    let _status_sub = session
        .declare_subscriber(&status_key)
        .callback(move |sample| {
            echo_in.on_payload(&sample.payload().to_bytes(), now_s());
        })
        .await
        .map_err(zerr("status subscriber", &status_key))?;
    let alive_key = keys.operator_alive(&options.operator_id);
    let _token = session
        .liveliness()
        .declare_token(&alive_key)
        .await
        .map_err(zerr("liveliness token", &alive_key))?;
    let publisher = control_publisher(session, key.clone())
        .await
        .map_err(zerr("publisher", &key))?;
    if let Some(wait) = options.wait_for_subscriber {
        wait_for_match(&publisher, &key, wait).await?;
    }

    let mut stamper = Stamper::new(&options.operator_id);
    let mut report = StreamReport::default();
    let start = Instant::now();
    loop {
        let now = start.elapsed().as_secs_f64();
        let Some(due) = source.next_due(now) else {
            break;
        };
        if sleep_or_stop(start + Duration::from_secs_f64(due), &mut stop).await {
            break;
        }
        let command = source
            .command_at(due)
            .map_err(|e| ClientError(format!("{}: {e}", source.label())))?;
        let status_echo = echo.latest();
        let sample = JoystickSample {
            header: Some(stamper.header(now_s())),
            velocity: Some(Vec2 {
                x: command.velocity[0],
                y: command.velocity[1],
            }),
            axes: command.axes,
            buttons: command.buttons,
            deadman: command.deadman,
            status_echo,
        };
        publisher
            .put(sample.encode_to_vec())
            .await
            .map_err(zerr("publish", &key))?;
        report.published += 1;
        report.echoed += u64::from(status_echo.is_some());
        report.max_lateness_s = report
            .max_lateness_s
            .max(start.elapsed().as_secs_f64() - due);
        on_sample(&sample, source.label());
    }
    report.elapsed_s = start.elapsed().as_secs_f64();
    report.skipped = source.skipped();
    Ok(report)
}
