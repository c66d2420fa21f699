//! Where the node's records go: the recording, the Foxglove views and the live view.
//!
//! Contract: an [`Outlet`] takes every record the node makes (inputs as accepted, refusals,
//! plans, statuses, the journal) on a queue the control loop never waits for: what a replay
//! needs always goes in, what it can do without only while the backlog is under a budget
//! ([`queue`]: a flood of junk cannot make the node buffer without bound).
//! Its own thread derives the Foxglove views from them ([`crate::viz`]) and hands records and
//! views, in order, to the live view (a Foxglove WebSocket server: lossy, a slow viewer loses
//! messages, never the loop its time) and writes them to the MCAP recording (every one, until a
//! write fails; the first failure is returned by [`Outlet::finish`]).
//! [`Outlet::finish`] drains the queue, closes the recording and stops the server.

use crate::config::BoardConfig;
use crate::recorder::{create_file, encoding, FileRecorder, Record};
use crate::viz::{configured_board, VizBuilder};
use control_core::lwr::LwrModel;
use proto::keys::RobotKeys;
use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::Path;
use std::sync::Arc;
use std::thread::JoinHandle;

mod queue;
pub use queue::{RecordSender, BACKLOG_BYTES, OFFERED_BURST_BYTES, OFFERED_BYTES_PER_S};

/// The live view's port when `--foxglove` gives none (Foxglove's default).
pub const DEFAULT_FOXGLOVE_PORT: u16 = 8765;

/// Reads `--foxglove`'s value: `PORT` (on loopback), `HOST:PORT` or `[V6]:PORT`.
pub fn parse_foxglove_addr(text: &str) -> Result<SocketAddr, String> {
    let text = text.trim();
    if let Ok(port) = text.parse::<u16>() {
        return Ok(SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), port));
    }
    if let Ok(addr) = text.parse::<SocketAddr>() {
        return Ok(addr);
    }
    if let Ok(ip) = text.parse::<IpAddr>() {
        return Ok(SocketAddr::new(ip, DEFAULT_FOXGLOVE_PORT));
    }
    Err(format!(
        "foxglove: {text:?} is not PORT, HOST:PORT or an IP address (example: 127.0.0.1:8765)"
    ))
}

/// The live view: a Foxglove WebSocket server and a channel per topic, made on first use.
pub struct LiveView {
    context: Arc<foxglove::Context>,
    server: Option<foxglove::WebSocketServerHandle>,
    channels: HashMap<String, Option<Arc<foxglove::RawChannel>>>,
}

impl LiveView {
    /// Starts serving on `addr` (port 0: any free port); a non-loopback address is served as
    /// asked, with a warning, since the protocol has no authentication.
    pub async fn start(addr: SocketAddr) -> Result<Self, String> {
        if !addr.ip().is_loopback() {
            tracing::warn!(
                %addr,
                "the Foxglove view is served beyond loopback without authentication; \
                 prefer 127.0.0.1 and an SSH tunnel"
            );
        }
        let context = foxglove::Context::new();
        let server = foxglove::WebSocketServer::new()
            .name("skillctl service")
            .context(&context)
            .bind(addr.ip().to_string(), addr.port())
            .start()
            .await
            .map_err(|e| format!("cannot serve the Foxglove view on {addr}: {e}"))?;
        tracing::info!(
            port = server.port(),
            "Foxglove view on ws://{}:{}",
            addr.ip(),
            server.port()
        );
        Ok(Self {
            context,
            server: Some(server),
            channels: HashMap::new(),
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.server.as_ref().map_or(0, |s| s.port())
    }

    /// Sends one record to the viewers subscribed to its topic.
    pub fn log(&mut self, rec: &Record) {
        let context = &self.context;
        let channel = self.channels.entry(rec.topic.clone()).or_insert_with(|| {
            let e = encoding(rec.message_name);
            let schema = foxglove::Schema::new(rec.message_name, e.schema_encoding, e.schema);
            match foxglove::ChannelBuilder::new(rec.topic.clone())
                .context(context)
                .message_encoding(e.message_encoding)
                .schema(schema)
                .build_raw()
            {
                Ok(c) => Some(c),
                Err(e) => {
                    tracing::warn!(topic = %rec.topic, "no live channel: {e}");
                    None
                }
            }
        });
        if let Some(c) = channel {
            c.log_with_meta(
                &rec.data,
                foxglove::PartialMetadata {
                    log_time: Some(rec.log_time_ns),
                },
            );
        }
    }

    /// Stops the server and waits for its tasks.
    pub async fn stop(mut self) {
        if let Some(server) = self.server.take() {
            server.stop().wait().await;
        }
    }
}

/// Writes `records` in order; the first failure ends it.
fn write<'a>(
    recorder: &mut FileRecorder,
    records: impl Iterator<Item = &'a Record>,
) -> Result<(), String> {
    for rec in records {
        recorder.record(rec).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// What the outlet's thread leaves: the records written, and the live view to stop.
type Finished = (Result<u64, String>, Option<LiveView>);

/// The node's records' way out: a thread that derives the views and feeds the sinks.
pub struct Outlet {
    tx: Option<RecordSender>,
    handle: Option<JoinHandle<Finished>>,
    live_port: Option<u16>,
}

impl Outlet {
    /// Starts the outlet: `recording` is created (and written until [`Outlet::finish`]), `live`
    /// is served. `None` when there is neither.
    pub async fn start(
        recording: Option<&Path>,
        live: Option<SocketAddr>,
        keys: &RobotKeys,
        model: &LwrModel,
        board: &BoardConfig,
    ) -> Result<Option<Self>, String> {
        if recording.is_none() && live.is_none() {
            return Ok(None);
        }
        let mut recorder = recording.map(create_file).transpose()?;
        let mut live = match live {
            Some(addr) => Some(LiveView::start(addr).await?),
            None => None,
        };
        let live_port = live.as_ref().map(LiveView::port);
        let mut views = VizBuilder::new(keys, model, Some(configured_board(board)));
        let (tx, rx) = queue::record_queue(BACKLOG_BYTES, OFFERED_BYTES_PER_S, OFFERED_BURST_BYTES);
        let handle = std::thread::Builder::new()
            .name("outlet".into())
            .spawn(move || {
                let mut failed: Option<String> = None;
                rx.for_each(|rec| {
                    let derived = views.take(rec);
                    if let Some(l) = live.as_mut() {
                        l.log(rec);
                        derived.iter().for_each(|v| l.log(v));
                    }
                    if let (Some(r), None) = (recorder.as_mut(), &failed) {
                        failed = write(r, std::iter::once(rec).chain(&derived)).err();
                    }
                });
                let written = match (recorder, failed) {
                    (_, Some(e)) => Err(format!("writing the recording: {e}")),
                    (Some(r), None) => r.finish().map_err(|e| e.to_string()),
                    (None, None) => Ok(0),
                };
                (written, live)
            })
            .map_err(|e| format!("cannot start the outlet: {e}"))?;
        Ok(Some(Self {
            tx: Some(tx),
            handle: Some(handle),
            live_port,
        }))
    }

    /// A cheap handle to send records through.
    pub fn sender(&self) -> Option<RecordSender> {
        self.tx.clone()
    }

    /// The live view's port, if it serves one.
    pub fn live_port(&self) -> Option<u16> {
        self.live_port
    }

    /// Closes the queue, waits until every record is written, closes the recording and stops
    /// the live view; returns how many records the recording holds. Every other
    /// [`sender`](Self::sender) must have been dropped first.
    pub async fn finish(mut self) -> Result<u64, String> {
        self.tx.take();
        let Some(h) = self.handle.take() else {
            return Ok(0);
        };
        let (written, live) = tokio::task::spawn_blocking(move || h.join())
            .await
            .map_err(|e| e.to_string())?
            .map_err(|_| "the outlet thread panicked".to_string())?;
        if let Some(l) = live {
            l.stop().await;
        }
        written
    }
}

impl Drop for Outlet {
    fn drop(&mut self) {
        self.tx.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foxglove_addresses_default_to_loopback() {
        assert_eq!(
            parse_foxglove_addr("8765").unwrap(),
            "127.0.0.1:8765".parse().unwrap()
        );
        assert_eq!(
            parse_foxglove_addr("0.0.0.0:9000").unwrap(),
            "0.0.0.0:9000".parse().unwrap()
        );
        assert_eq!(
            parse_foxglove_addr("::1").unwrap(),
            "[::1]:8765".parse().unwrap()
        );
        let e = parse_foxglove_addr("localhost:x").unwrap_err();
        assert!(e.contains("HOST:PORT"), "{e}");
    }
}
