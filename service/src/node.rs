//! `service run`: the [`Controller`] on zenoh, its loop on its own thread.
//!
//! The problem: run a cycle on the newest data as soon as a fresh operator sample is accepted
//! (at most `cycle.max_rate_hz`), and every `Δ = 1 / rate_hz` while none is,
//! whatever the network does; or, with `cycle.trigger = "timer"`, at the absolute deadlines
//! `t_0 + k Δ` only ([`schedule`]: no drift, and cycles that overrun are counted). Zenoh's
//! callbacks only push `(receive time, payload)` into one bounded
//! queue per input stream (a full queue drops the payload and counts it; the payload still goes
//! to the recording as a `RejectedInput`); the loop drains the queues, lets the controller
//! decode, validate and take them in, steps it, and publishes the plan and the status with the
//! control QoS. Nothing in the loop waits on the network. Operators' liveliness tokens
//! (`alive/operator-<id>`) come in the same way, through a liveliness subscriber and a queue, and
//! are handed to the controller's lease ([`Controller::operator_joined`] / `operator_left`, with
//! their receive time); the controller's refusal notices are published on the rejected key as
//! `RejectedInput`s (no payload) so that a refused sender — a second operator — is told why.
//!
//! Every plan is signed with the service's plan key before it is published and recorded
//! (`proto::signing`; the key is chosen by `security.plan_signing_key`, else on loopback the
//! development key): the bridges execute nothing else. The session follows `proto::net`'s
//! precedence, and the node logs what it resolved and every override of the zenoh file.
//!
//! Contract: [`ServiceNode::start`] opens the session and declares everything (subscribers,
//! publishers, liveliness token `alive/service`, the operators' liveliness subscriber, the
//! queryable on `query` answering
//! `{"config": …, "status": …}` as JSON) or fails with a message; [`ServiceNode::shutdown`]
//! undeclares the inputs, lets the loop take in what is queued, stops it, closes the session and
//! the recording (every input, accepted or refused, and every output is in it).

mod control_loop;
pub mod schedule;
mod wiring;

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use control_core::lwr::LwrModel;
use proto::keys::{RobotKeys, Stream};
use proto::net::{now_s, SERVICE_DEFAULTS};
use proto::v1;

use crate::config::ServiceConfig;
use crate::controller::{status_json, ComputeEstimate, Controller};
use crate::outlet::{parse_foxglove_addr, Outlet, RecordSender};
use crate::recorder::Record;
use control_loop::{control_loop, Journal, LoopContext};
use schedule::Schedule;

/// The input streams the service subscribes to: those the controller takes in.
pub use crate::controller::INPUTS;

/// Recording topic of refused inputs ([`Stream::Rejected`]: `skillctl/<robot>/rejected`).
pub fn rejected_topic(keys: &RobotKeys) -> String {
    keys.stream(Stream::Rejected)
}

/// What the loop shares with the rest of the node.
struct Shared {
    stop: AtomicBool,
    /// The newest status, for the queryable.
    status: Mutex<Option<v1::ControllerStatus>>,
    /// Payloads dropped by full queues, per input stream (same order as [`INPUTS`]).
    dropped: [AtomicU64; 4],
    /// Payloads refused as too long to be valid, per input stream (same order).
    oversized: [AtomicU64; 4],
    /// The recorder, for payloads dropped in callbacks; taken at shutdown.
    recorder: Mutex<Option<RecordSender>>,
    /// Callbacks' refusals left out of the recording under a flood ([`RecordSender::offer_with`]).
    unrecorded: AtomicU64,
    /// Liveliness events dropped by a full queue.
    liveliness_dropped: AtomicU64,
}

impl Shared {
    /// Offers a refusal made before the controller (built by `record` only if it may be taken)
    /// to the recorder, if there is one (never blocks); one it does not take (a flood) is
    /// counted as unrecorded. A replay does not need
    /// it: the journal counts these refusals.
    fn record(&self, record: impl FnOnce() -> Record) {
        if let Ok(guard) = self.recorder.lock() {
            if let Some(rec) = guard.as_ref() {
                if !rec.offer_with(record) {
                    self.unrecorded.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }
}

/// How long after its receipt an operator's departure (its liveliness token gone) ends its
/// lease (s). Zenoh sends the undeclaration at control priority, ahead of the operator's last
/// samples still in flight on the same link; they were sent before it left and are its own.
/// The robot does not wait for it: without samples it holds after `mpc.stale_after` anyway.
pub const DEPARTURE_GRACE_S: f64 = 0.1;

/// An operator's liveliness token appeared (`joined`) or went away, at `received` (our clock).
struct Presence {
    received: f64,
    operator_id: String,
    joined: bool,
}

/// The operator id of a liveliness key `.../alive/operator-<id>`, if it is one.
fn operator_of(keys: &RobotKeys, key: &str) -> Option<String> {
    keys.operator_of_alive(key).map(str::to_owned)
}

/// What a run did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RunSummary {
    pub cycles: u64,
    pub overruns: u64,
    pub inputs_accepted: u64,
    pub inputs_rejected: u64,
    /// Records written to the recording (0 without one).
    pub recorded: u64,
    /// Refused inputs left out of the recording under a flood (over a megabyte a second of
    /// refused payloads, or faster than the disk; [`crate::outlet::RecordSender`]): counted in
    /// the status and the journal, so a replay still matches.
    pub unrecorded: u64,
}

/// A running service.
pub struct ServiceNode {
    session: zenoh::Session,
    shared: Arc<Shared>,
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    token: Option<zenoh::liveliness::LivelinessToken>,
    query_task: tokio::task::JoinHandle<()>,
    loop_thread: Option<JoinHandle<RunSummary>>,
    outlet: Option<Outlet>,
}

impl ServiceNode {
    /// Opens the session and starts the loop. `record` overrides the configured recording.
    pub async fn start(cfg: ServiceConfig, record: Option<PathBuf>) -> Result<Self, String> {
        cfg.validate().map_err(|e| e.to_string())?;
        let keys = RobotKeys::new(&cfg.robot_id).map_err(|e| e.to_string())?;
        let created_s = now_s();
        let controller = Controller::new(&cfg, created_s).map_err(|e| e.to_string())?;
        let recording = record.or_else(|| cfg.recording.as_ref().map(PathBuf::from));
        let live = cfg
            .foxglove
            .as_deref()
            .map(parse_foxglove_addr)
            .transpose()?;
        let model = LwrModel::default();
        let outlet = Outlet::start(recording.as_deref(), live, &keys, &model, &cfg.board).await?;
        let (zcfg, resolved) = cfg
            .net
            .resolve(&SERVICE_DEFAULTS)
            .map_err(|e| e.to_string())?;
        for o in &resolved.overrides {
            tracing::warn!("zenoh file overridden: {o}");
        }
        let signer = wiring::plan_signer(&cfg, &resolved)?;
        let session = zenoh::open(zcfg)
            .await
            .map_err(|e| format!("cannot open the zenoh session: {e}"))?;
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            status: Mutex::new(None),
            dropped: Default::default(),
            oversized: Default::default(),
            recorder: Mutex::new(outlet.as_ref().and_then(Outlet::sender)),
            liveliness_dropped: AtomicU64::new(0),
            unrecorded: AtomicU64::new(0),
        });

        let schedule = Schedule::new(cfg.rate_hz, &cfg.cycle);
        let (wake_tx, wake) = mpsc::sync_channel::<()>(1);
        let (mut subscribers, queues) =
            wiring::subscribe_inputs(&session, &keys, &cfg, &shared, &schedule, &wake_tx).await?;
        let (presence_sub, presence) =
            wiring::subscribe_presence(&session, &keys, &cfg, &shared).await?;
        subscribers.push(presence_sub);

        let token = session
            .liveliness()
            .declare_token(keys.alive("service"))
            .await
            .map_err(|e| format!("cannot declare the liveliness token: {e}"))?;
        let query_task = wiring::serve_queries(&session, &keys, &cfg, &shared).await?;

        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
        let keys_journal = keys.journal();
        let context = LoopContext {
            controller,
            keys,
            session: session.clone(),
            runtime: tokio::runtime::Handle::current(),
            queues,
            presence,
            pending_presence: VecDeque::new(),
            shared: shared.clone(),
            recorder: outlet.as_ref().and_then(Outlet::sender),
            schedule,
            wake,
            signer,
            journal: Journal {
                topic: keys_journal,
                created_s,
                compute: ComputeEstimate::default(),
                external: Vec::new(),
                unrecorded: Vec::new(),
            },
        };
        let loop_thread = std::thread::Builder::new()
            .name("control-loop".into())
            .spawn(move || control_loop(context, ready_tx))
            .map_err(|e| format!("cannot start the control loop: {e}"))?;
        let ready = tokio::task::spawn_blocking(move || ready_rx.recv())
            .await
            .map_err(|e| e.to_string())?;
        match ready {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err("the control loop ended at start".into()),
        }
        tracing::info!(
            robot = %cfg.robot_id,
            rate_hz = cfg.rate_hz,
            trigger = ?cfg.cycle.trigger,
            recording = ?recording,
            foxglove_port = ?outlet.as_ref().and_then(Outlet::live_port),
            "service running; zenoh session: {}",
            resolved.summary()
        );
        Ok(Self {
            session,
            shared,
            subscribers,
            token: Some(token),
            query_task,
            loop_thread: Some(loop_thread),
            outlet,
        })
    }

    /// The newest status.
    pub fn latest_status(&self) -> Option<v1::ControllerStatus> {
        self.shared.status.lock().ok().and_then(|s| s.clone())
    }

    /// The session (for tests that want to look around).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Stops everything in order and closes the recording.
    pub async fn shutdown(mut self) -> Result<RunSummary, String> {
        for sub in self.subscribers.drain(..) {
            if let Err(e) = sub.undeclare().await {
                tracing::warn!("undeclaring a subscriber: {e}");
            }
        }
        if let Ok(mut rec) = self.shared.recorder.lock() {
            rec.take();
        }
        self.shared.stop.store(true, Ordering::SeqCst);
        let handle = self.loop_thread.take();
        let mut summary = match handle {
            Some(h) => tokio::task::spawn_blocking(move || h.join())
                .await
                .map_err(|e| e.to_string())?
                .map_err(|_| "the control loop panicked".to_string())?,
            None => RunSummary::default(),
        };
        self.query_task.abort();
        if let Some(token) = self.token.take() {
            let _ = token.undeclare().await;
        }
        if let Err(e) = self.session.close().await {
            tracing::warn!("closing the session: {e}");
        }
        summary.unrecorded += self.shared.unrecorded.load(Ordering::Relaxed);
        if let Some(outlet) = self.outlet.take() {
            summary.recorded = outlet.finish().await?;
        }
        Ok(summary)
    }
}

impl Drop for ServiceNode {
    /// Dropped without [`ServiceNode::shutdown`] (a failing test, an early return): the loop is
    /// stopped first, since the recording's writer waits for every sender to go (it would wait
    /// forever for the loop's).
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Ok(mut rec) = self.shared.recorder.lock() {
            rec.take();
        }
        if let Some(h) = self.loop_thread.take() {
            let _ = h.join();
        }
    }
}

/// The one-line summary printed every second.
pub fn status_line(s: &v1::ControllerStatus, cycles: u64, overruns: u64) -> String {
    let mode = status_json(s)["mode"].as_str().unwrap_or("?").to_owned();
    let ms = |l: &Option<v1::PeerLatency>| match l {
        Some(l) if l.samples > 0 => {
            format!("{:.1} ms ({:+.3} s)", 1e3 * l.delay_s, l.clock_offset_s)
        }
        Some(l) => format!("? ms ({:+.3} s, receipt times)", l.clock_offset_s),
        None => "-".into(),
    };
    let rejected: u64 = s.rejections.iter().map(|r| r.count).sum();
    let times = s.times.unwrap_or_default();
    format!(
        "{mode}{skill}{hold} | {cycles} cycles/s, {overruns} overruns, cycle {:.2} ms | operator {} {} robot {} | lead {:.0} ms{} | rejected {rejected}",
        times.cycle_us / 1e3,
        if s.operator_in_control.is_empty() { "-" } else { &s.operator_in_control },
        ms(&s.operator),
        ms(&s.robot),
        1e3 * s.lead_s,
        if s.lead_exceeds_horizon { " EXCEEDS HORIZON" } else { "" },
        skill = if s.chosen_skill.is_empty() { String::new() } else { format!(" {}", s.chosen_skill) },
        hold = if s.hold_reason.is_empty() { String::new() } else { format!(" ({})", s.hold_reason) },
    )
}

/// Resolves when Ctrl-C or SIGTERM arrives.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
