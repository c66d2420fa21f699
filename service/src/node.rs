//! `service run`: the [`Controller`] on zenoh, its loop on its own thread at a fixed rate.
//!
//! The problem: run a cycle every `Δ = 1 / rate_hz` on the newest data, whatever the network
//! does. Cycle `k` starts at the absolute deadline `t_0 + k Δ` (no drift: a late cycle does not
//! push the later ones); a cycle later than one whole period skips the deadlines it missed and
//! counts them as overruns. Zenoh's callbacks only push `(receive time, payload)` into one bounded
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

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use control_core::lwr::LwrModel;
use proto::keys::{RobotKeys, Stream};
use proto::net::{control_publisher, now_s, SERVICE_DEFAULTS};
use proto::signing::{choose_key, load_signer, PlanSigner};
use proto::v1;
use proto::Message;
use zenoh::Wait;

use crate::config::ServiceConfig;
use crate::controller::{status_json, ComputeEstimate, Controller, Verdict, QUEUE_FULL};
use crate::outlet::{parse_foxglove_addr, Outlet};
use crate::recorder::{ns_to_secs, secs_to_ns, Record};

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
    /// The recorder, for payloads dropped in callbacks; taken at shutdown.
    recorder: Mutex<Option<mpsc::Sender<Record>>>,
    /// Liveliness events dropped by a full queue.
    liveliness_dropped: AtomicU64,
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

fn rejected_record(topic: &str, key: &str, reason: &str, payload: &[u8], received: f64) -> Record {
    let msg = v1::RejectedInput {
        key: key.to_owned(),
        reason: reason.to_owned(),
        payload: payload.to_vec(),
        received_s: received,
        payload_size: payload.len() as u64,
        ..v1::RejectedInput::default()
    };
    Record {
        topic: topic.to_owned(),
        message_name: Stream::Rejected.message_name(),
        log_time_ns: secs_to_ns(received),
        publish_time_ns: secs_to_ns(received),
        data: msg.encode_to_vec(),
    }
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
        let key_path = cfg.security.plan_signing_key.as_deref().map(Path::new);
        let key = choose_key(key_path, &resolved, "security.plan_signing_key")
            .map_err(|e| e.to_string())?;
        let signer = load_signer(&key).map_err(|e| e.to_string())?;
        tracing::info!(
            key = %signer.public_key().fingerprint(),
            "signing plans with {key}"
        );
        let session = zenoh::open(zcfg)
            .await
            .map_err(|e| format!("cannot open the zenoh session: {e}"))?;
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            status: Mutex::new(None),
            dropped: Default::default(),
            recorder: Mutex::new(outlet.as_ref().and_then(Outlet::sender)),
            liveliness_dropped: AtomicU64::new(0),
        });

        let mut subscribers = Vec::new();
        let mut queues = Vec::new();
        for (i, stream) in INPUTS.into_iter().enumerate() {
            let (tx, rx): (SyncSender<(u64, Vec<u8>)>, Receiver<_>) =
                mpsc::sync_channel(cfg.limits.queue_capacity);
            let key = keys.stream(stream);
            let rejected = rejected_topic(&keys);
            let reason = format!("{}/{QUEUE_FULL}", stream.chunk());
            let shared_cb = shared.clone();
            let sub = session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    // Whole nanoseconds, as recorded: a replay takes in the same receive time.
                    let received_ns = secs_to_ns(now_s());
                    let payload = sample.payload().to_bytes().into_owned();
                    if let Err(TrySendError::Full((t_ns, payload))) =
                        tx.try_send((received_ns, payload))
                    {
                        let t = ns_to_secs(t_ns);
                        shared_cb.dropped[i].fetch_add(1, Ordering::Relaxed);
                        if let Ok(guard) = shared_cb.recorder.lock() {
                            if let Some(rec) = guard.as_ref() {
                                let _ = rec
                                    .send(rejected_record(&rejected, &key, &reason, &payload, t));
                            }
                        }
                    }
                })
                .await
                .map_err(|e| format!("cannot subscribe to {}: {e}", keys.stream(stream)))?;
            subscribers.push(sub);
            queues.push((stream, rx));
        }

        let (presence_tx, presence) = mpsc::sync_channel::<Presence>(cfg.limits.queue_capacity);
        let (keys_cb, shared_cb) = (keys.clone(), shared.clone());
        let presence_sub = session
            .liveliness()
            .declare_subscriber(keys.alive_any())
            .history(true)
            .callback(move |sample| {
                let Some(operator_id) = operator_of(&keys_cb, sample.key_expr().as_str()) else {
                    return;
                };
                let event = Presence {
                    received: now_s(),
                    operator_id,
                    joined: sample.kind() == zenoh::sample::SampleKind::Put,
                };
                if presence_tx.try_send(event).is_err() {
                    shared_cb.liveliness_dropped.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(|e| format!("cannot subscribe to liveliness {}: {e}", keys.alive_any()))?;
        subscribers.push(presence_sub);

        let token = session
            .liveliness()
            .declare_token(keys.alive("service"))
            .await
            .map_err(|e| format!("cannot declare the liveliness token: {e}"))?;

        let queryable = session
            .declare_queryable(keys.query())
            .await
            .map_err(|e| format!("cannot declare the queryable: {e}"))?;
        let config_json = cfg.to_json();
        let query_key = keys.query();
        let shared_q = shared.clone();
        let query_task = tokio::spawn(async move {
            while let Ok(query) = queryable.recv_async().await {
                let status = shared_q
                    .status
                    .lock()
                    .ok()
                    .and_then(|s| s.as_ref().map(status_json));
                let body = serde_json::json!({"config": config_json, "status": status});
                if let Err(e) = query.reply(query_key.clone(), body.to_string()).await {
                    tracing::debug!("query reply failed: {e}");
                }
            }
        });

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
            rate_hz: cfg.rate_hz,
            signer,
            journal: Journal {
                topic: keys_journal,
                created_s,
                compute: ComputeEstimate::default(),
                external: Vec::new(),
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

/// An input stream's queue end: `(receive time in ns since the UNIX epoch, payload)`.
type InputQueue = (Stream, Receiver<(u64, Vec<u8>)>);

/// What the loop thread owns.
struct LoopContext {
    controller: Controller,
    keys: RobotKeys,
    session: zenoh::Session,
    runtime: tokio::runtime::Handle,
    queues: Vec<InputQueue>,
    presence: Receiver<Presence>,
    /// Presence events taken from the queue, not yet applied (see [`LoopContext::apply_presence`]).
    pending_presence: VecDeque<Presence>,
    shared: Arc<Shared>,
    recorder: Option<mpsc::Sender<Record>>,
    rate_hz: f64,
    /// Signs every plan before it is published.
    signer: PlanSigner,
    journal: Journal,
}

/// What the loop feeds the controller besides the inputs, kept and recorded for replay
/// (`ControllerJournal` on [`RobotKeys::journal`]).
struct Journal {
    topic: String,
    /// When the controller was made (service clock).
    created_s: f64,
    compute: ComputeEstimate,
    /// Refusals counted outside the controller since the last cycle.
    external: Vec<v1::Rejection>,
}

impl LoopContext {
    fn record(
        &self,
        topic: String,
        message_name: &'static str,
        log_ns: u64,
        publish: f64,
        data: Vec<u8>,
    ) {
        if let Some(rec) = &self.recorder {
            let _ = rec.send(Record {
                topic,
                message_name,
                log_time_ns: log_ns,
                publish_time_ns: secs_to_ns(publish),
                data,
            });
        }
    }

    /// Records one journal entry, logged at `at` (service clock).
    fn record_journal(&self, entry: v1::controller_journal::Entry, at: f64) {
        let msg = v1::ControllerJournal { entry: Some(entry) };
        self.record(
            self.journal.topic.clone(),
            RobotKeys::JOURNAL_MESSAGE,
            secs_to_ns(at),
            at,
            msg.encode_to_vec(),
        );
    }

    /// Counts a refusal made outside the controller, for the status and the journal.
    fn count_external(&mut self, reason: String, n: u64) {
        if n > 0 {
            self.controller.count_rejection(&reason, n);
            self.journal
                .external
                .push(v1::Rejection { reason, count: n });
        }
    }

    /// Hands the operators' comings and goings that took effect by `until` to the lease, in
    /// order of receipt: a sample received before its operator's departure took effect is taken
    /// in as the operator's last one, a sample received after is refused (it must not give the
    /// lease back). A departure takes effect [`DEPARTURE_GRACE_S`] after its receipt.
    fn apply_presence(&mut self, until: f64) {
        while let Some(p) = self.pending_presence.front() {
            let effective = if p.joined {
                p.received
            } else {
                p.received + DEPARTURE_GRACE_S
            };
            if effective > until {
                break;
            }
            let p = self.pending_presence.pop_front().expect("front exists");
            self.record_journal(
                v1::controller_journal::Entry::Presence(v1::JournalPresence {
                    operator_id: p.operator_id.clone(),
                    joined: p.joined,
                    received_s: p.received,
                }),
                p.received,
            );
            if p.joined {
                self.controller.operator_joined(&p.operator_id);
                // A token alone proves nothing (anyone a router admits may declare one): the
                // lease is taken by accepted samples, and a token only ends it by going away.
                tracing::info!(operator = %p.operator_id, "operator token declared");
            } else if self.controller.operator_left(&p.operator_id, p.received) {
                tracing::info!(operator = %p.operator_id, "operator left: lease ended, holding");
            } else {
                tracing::info!(operator = %p.operator_id, "operator left");
            }
        }
    }

    /// Publishes the controller's refusal notices on the rejected key.
    fn publish_notices(&mut self, publisher: &zenoh::pubsub::Publisher<'_>) {
        for n in self.controller.take_notices() {
            let msg = v1::RejectedInput {
                key: self.keys.stream(n.stream),
                reason: n.reason,
                payload: Vec::new(),
                received_s: n.received_s,
                origin_sender: n.sender,
                detail: n.detail,
                ..v1::RejectedInput::default()
            };
            if let Err(e) = publisher.put(msg.encode_to_vec()).wait() {
                tracing::warn!("publishing a refusal: {e}");
            }
        }
    }

    /// Takes in what is queued (at most one queue's capacity per stream and cycle).
    fn drain(&mut self, summary: &mut RunSummary) {
        while let Ok(p) = self.presence.try_recv() {
            self.pending_presence.push_back(p);
        }
        let dropped = self.shared.liveliness_dropped.swap(0, Ordering::Relaxed);
        self.count_external(format!("liveliness/{QUEUE_FULL}"), dropped);
        let rejected = rejected_topic(&self.keys);
        for q in 0..self.queues.len() {
            let stream = self.queues[q].0;
            let key = self.keys.stream(stream);
            let mut taken = 0;
            while let Ok((received_ns, payload)) = self.queues[q].1.try_recv() {
                let received = ns_to_secs(received_ns);
                self.apply_presence(received);
                match self.controller.ingest(stream, &payload, received) {
                    Verdict::Accepted { stamp_s } => {
                        summary.inputs_accepted += 1;
                        self.record(
                            key.clone(),
                            stream.message_name(),
                            received_ns,
                            stamp_s,
                            payload,
                        );
                    }
                    Verdict::Rejected { reason } => {
                        summary.inputs_rejected += 1;
                        if let Some(rec) = &self.recorder {
                            let _ = rec.send(rejected_record(
                                &rejected, &key, &reason, &payload, received,
                            ));
                        }
                    }
                }
                taken += 1;
                if taken >= self.controller.config().limits.queue_capacity {
                    break;
                }
            }
            let dropped = self.shared.dropped[q].swap(0, Ordering::Relaxed);
            summary.inputs_rejected += dropped;
            self.count_external(format!("{}/{QUEUE_FULL}", stream.chunk()), dropped);
        }
        self.apply_presence(now_s());
    }
}

fn control_loop(mut ctx: LoopContext, ready: mpsc::Sender<Result<(), String>>) -> RunSummary {
    let session = ctx.session.clone();
    let plan_key = ctx.keys.stream(Stream::JointPlan);
    let status_key = ctx.keys.stream(Stream::Status);
    let publishers = ctx.runtime.block_on(async {
        let plan = control_publisher(&session, plan_key.clone()).await?;
        let status = control_publisher(&session, status_key.clone()).await?;
        let rejected = session.declare_publisher(rejected_topic(&ctx.keys)).await?;
        zenoh::Result::Ok((plan, status, rejected))
    });
    let (plan_pub, status_pub, rejected_pub) = match publishers {
        Ok(p) => {
            let _ = ready.send(Ok(()));
            p
        }
        Err(e) => {
            let _ = ready.send(Err(format!("cannot declare the publishers: {e}")));
            return RunSummary::default();
        }
    };
    drop(ready);
    ctx.record_journal(
        v1::controller_journal::Entry::Start(v1::JournalStart {
            config_toml: ctx.controller.config().to_toml(),
            created_s: ctx.journal.created_s,
            version: env!("CARGO_PKG_VERSION").to_owned(),
        }),
        ctx.journal.created_s,
    );

    let period = Duration::from_secs_f64(1.0 / ctx.rate_hz);
    let period_ns = period.as_nanos() as u64;
    let at = |k: u64| Duration::from_nanos(period_ns.saturating_mul(k));
    let start = Instant::now();
    let mut summary = RunSummary::default();
    let mut k: u64 = 0;
    let mut next_line = start + Duration::from_secs(1);
    let (mut cycles_since_line, mut overruns_since_line) = (0u64, 0u64);
    loop {
        let deadline = start + at(k);
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
        if ctx.shared.stop.load(Ordering::SeqCst) {
            // The subscribers are gone: take in (and record) what is still queued.
            ctx.drain(&mut summary);
            break;
        }
        ctx.drain(&mut summary);
        ctx.publish_notices(&rejected_pub);
        let (cycle_now, compute_estimate) = (now_s(), ctx.journal.compute.seconds());
        let cycle = ctx.controller.step(cycle_now, compute_estimate, &now_s);
        ctx.journal.compute.observe(cycle.compute_s);
        let plan_bytes = ctx
            .signer
            .sign(ctx.keys.robot_id(), cycle.plan.encode_to_vec());
        let status_bytes = cycle.status.encode_to_vec();
        if let Err(e) = plan_pub.put(plan_bytes.clone()).wait() {
            tracing::warn!("publishing the plan: {e}");
        }
        if let Err(e) = status_pub.put(status_bytes.clone()).wait() {
            tracing::warn!("publishing the status: {e}");
        }
        let stamp = cycle.plan.header.as_ref().map_or(0.0, |h| h.stamp_s);
        let external = std::mem::take(&mut ctx.journal.external);
        ctx.record_journal(
            v1::controller_journal::Entry::Cycle(v1::JournalCycle {
                now_s: cycle_now,
                compute_estimate_s: compute_estimate,
                stamp_s: stamp,
                external_rejections: external,
            }),
            cycle_now,
        );
        ctx.record(
            plan_key.clone(),
            Stream::JointPlan.message_name(),
            secs_to_ns(stamp),
            stamp,
            plan_bytes,
        );
        ctx.record(
            status_key.clone(),
            Stream::Status.message_name(),
            secs_to_ns(stamp),
            stamp,
            status_bytes,
        );
        if let Ok(mut s) = ctx.shared.status.lock() {
            *s = Some(cycle.status.clone());
        }
        summary.cycles += 1;
        cycles_since_line += 1;

        k += 1;
        let late = Instant::now().saturating_duration_since(start + at(k));
        if late > period {
            let skipped = (late.as_secs_f64() / period.as_secs_f64()).floor() as u64;
            k += skipped;
            summary.overruns += skipped;
            overruns_since_line += skipped;
        }
        if Instant::now() >= next_line {
            tracing::info!(target: "service::status", "{}", status_line(&cycle.status, cycles_since_line, overruns_since_line));
            next_line += Duration::from_secs(1);
            cycles_since_line = 0;
            overruns_since_line = 0;
        }
    }
    summary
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
