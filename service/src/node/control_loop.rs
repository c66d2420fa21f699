//! The control loop's thread: drains the input queues into the [`Controller`], steps it when
//! the [`Schedule`] says a cycle is due, signs and publishes the plan and the status, and records
//! every input, output and journal entry (see the parent module for the whole node's contract).
//!
//! Waiting: with an input-driven schedule the zenoh callback of the operator's samples also
//! posts a token on a one-slot wake channel after queueing the payload;
//! the loop waits on it until the timer is due, so a sample starts a cycle within the wake-up
//! time of a thread, and any number of samples queued meanwhile are taken in by that one cycle.
//! A wake-up whose inputs the controller refuses all (garbage, replays, a second operator's
//! samples) runs no cycle: only an accepted operator sample does.

use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use proto::keys::{RobotKeys, Stream};
use proto::net::{control_publisher, now_s};
use proto::signing::PlanSigner;
use proto::v1;
use proto::Message;
use zenoh::Wait;

use super::schedule::{Cause, Schedule};
use super::wiring::rejected_record;
use super::{rejected_topic, status_line, Presence, RunSummary, Shared, DEPARTURE_GRACE_S};
use crate::controller::{
    ComputeEstimate, Controller, Cycle, Verdict, DECODE, QUEUE_FULL, TOO_LARGE,
};
use crate::outlet::RecordSender;
use crate::recorder::{ns_to_secs, secs_to_ns, Record};

/// An input stream's queue end: `(receive time in ns since the UNIX epoch, payload)`.
pub(super) type InputQueue = (Stream, Receiver<(u64, Vec<u8>)>);

/// What the loop thread owns.
pub(super) struct LoopContext {
    pub(super) controller: Controller,
    pub(super) keys: RobotKeys,
    pub(super) session: zenoh::Session,
    pub(super) runtime: tokio::runtime::Handle,
    pub(super) queues: Vec<InputQueue>,
    pub(super) presence: Receiver<Presence>,
    /// Presence events taken from the queue, not yet applied (see [`LoopContext::apply_presence`]).
    pub(super) pending_presence: VecDeque<Presence>,
    pub(super) shared: Arc<Shared>,
    pub(super) recorder: Option<RecordSender>,
    pub(super) schedule: Schedule,
    /// Tokens of queued inputs that start cycles (input-driven schedules).
    pub(super) wake: Receiver<()>,
    /// Signs every plan before it is published.
    pub(super) signer: PlanSigner,
    pub(super) journal: Journal,
}

/// What the loop feeds the controller besides the inputs, kept and recorded for replay
/// (`ControllerJournal` on [`RobotKeys::journal`]).
pub(super) struct Journal {
    pub(super) topic: String,
    /// When the controller was made (service clock).
    pub(super) created_s: f64,
    pub(super) compute: ComputeEstimate,
    /// Refusals counted outside the controller since the last cycle.
    pub(super) external: Vec<v1::Rejection>,
    /// The controller's refusals of undecodable payloads left out of the recording since the
    /// last cycle, by reason.
    pub(super) unrecorded: Vec<v1::Rejection>,
}

/// While the recording is behind, a cycle stops taking in a stream once this many of its
/// refusals had to be recorded whole (well-formed messages refused, which may have changed the
/// controller's state): a flood of them no longer reaches the recording at a queue's capacity
/// a cycle; the rest wait, or are refused as `queue_full` by the callbacks.
const BEHIND_REFUSALS: usize = 16;

/// Whether a controller refusal's payload can be left out of a flooded recording: the
/// controller could not decode it, so it changed nothing but the counts.
fn replay_needs_no_payload(reason: &str) -> bool {
    reason.rsplit('/').next() == Some(DECODE)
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
            rec.send(Record {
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

    /// Records a payload the controller refused: always if the replay needs it, else only if
    /// the recording takes the offer (otherwise counted in the journal by its reason). Whether
    /// it was one the replay needs.
    fn record_refusal(
        &mut self,
        topic: &str,
        key: &str,
        reason: String,
        payload: &[u8],
        received: f64,
        summary: &mut RunSummary,
    ) -> bool {
        let Some(rec) = &self.recorder else {
            return false;
        };
        let record = || rejected_record(topic, key, &reason, payload, received);
        if !replay_needs_no_payload(&reason) {
            rec.send(record());
            return true;
        }
        if !rec.offer_with(record) {
            summary.unrecorded += 1;
            match self
                .journal
                .unrecorded
                .iter_mut()
                .find(|r| r.reason == reason)
            {
                Some(r) => r.count += 1,
                None => self
                    .journal
                    .unrecorded
                    .push(v1::Rejection { reason, count: 1 }),
            }
        }
        false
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

    /// Waits until a cycle is due: the timer's time, or (input-driven) a queued input no
    /// earlier than the flood bound allows. What started it and when it was due (s since
    /// `start`).
    fn wait_for_cycle(&mut self, start: Instant) -> (Cause, f64) {
        let at = |s: f64| start + Duration::from_secs_f64(s.max(0.0));
        let timer = self.schedule.timer_due();
        if !self.schedule.input_driven() {
            sleep_until(at(timer));
            return (Cause::Timer, timer);
        }
        // A due timer wins: a flood of tokens whose inputs are all refused must not starve it.
        // It takes in whatever is queued, so its token is spent.
        let Some(wait) = at(timer).checked_duration_since(Instant::now()) else {
            let _ = self.wake.try_recv();
            return (Cause::Timer, timer);
        };
        let woke = match self.wake.recv_timeout(wait) {
            Ok(()) => true,
            Err(RecvTimeoutError::Timeout) => false,
            Err(RecvTimeoutError::Disconnected) => {
                sleep_until(at(timer));
                false
            }
        };
        if !woke {
            return (Cause::Timer, timer);
        }
        let due = start.elapsed().as_secs_f64();
        let earliest = self.schedule.input_earliest();
        sleep_until(at(earliest));
        (Cause::Input, due.max(earliest))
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

    /// Takes in what is queued (at most one queue's capacity per stream and cycle); whether an
    /// operator sample was accepted.
    fn drain(&mut self, summary: &mut RunSummary) -> bool {
        let mut fresh = false;
        while let Ok(p) = self.presence.try_recv() {
            self.pending_presence.push_back(p);
        }
        let dropped = self.shared.liveliness_dropped.swap(0, Ordering::Relaxed);
        self.count_external(format!("liveliness/{QUEUE_FULL}"), dropped);
        let rejected = rejected_topic(&self.keys);
        let capacity = self.controller.config().limits.queue_capacity;
        // While the recording is behind, a stream whose refusals it must keep is taken in
        // more slowly (see BEHIND_REFUSALS); junk it can leave out does not slow the others.
        let behind = self.recorder.as_ref().is_some_and(RecordSender::behind);
        for q in 0..self.queues.len() {
            let stream = self.queues[q].0;
            let key = self.keys.stream(stream);
            let (mut taken, mut kept_refusals) = (0, 0);
            while let Ok((received_ns, payload)) = self.queues[q].1.try_recv() {
                let received = ns_to_secs(received_ns);
                self.apply_presence(received);
                match self.controller.ingest(stream, &payload, received) {
                    Verdict::Accepted { stamp_s } => {
                        summary.inputs_accepted += 1;
                        fresh |= stream == Stream::Joystick;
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
                        if self.record_refusal(&rejected, &key, reason, &payload, received, summary)
                        {
                            kept_refusals += 1;
                        }
                    }
                }
                taken += 1;
                if taken >= capacity || (behind && kept_refusals >= BEHIND_REFUSALS) {
                    break;
                }
            }
            let dropped = self.shared.dropped[q].swap(0, Ordering::Relaxed);
            let oversized = self.shared.oversized[q].swap(0, Ordering::Relaxed);
            summary.inputs_rejected += dropped + oversized;
            self.count_external(format!("{}/{QUEUE_FULL}", stream.chunk()), dropped);
            self.count_external(format!("{}/{TOO_LARGE}", stream.chunk()), oversized);
        }
        self.apply_presence(now_s());
        fresh
    }
}

/// The loop's publishers (control QoS for plans and status) and their keys.
struct Outputs<'a> {
    plan: zenoh::pubsub::Publisher<'a>,
    status: zenoh::pubsub::Publisher<'a>,
    rejected: zenoh::pubsub::Publisher<'a>,
    plan_key: String,
    status_key: String,
}

/// Declares the loop's publishers and tells `ready` whether that worked.
fn declare_outputs<'a>(
    session: &'a zenoh::Session,
    keys: &RobotKeys,
    runtime: &tokio::runtime::Handle,
    ready: &mpsc::Sender<Result<(), String>>,
) -> Option<Outputs<'a>> {
    let plan_key = keys.stream(Stream::JointPlan);
    let status_key = keys.stream(Stream::Status);
    // This is the loop's own thread: the node's runtime, not a current one.
    let publishers = runtime.block_on(async {
        let plan = control_publisher(session, plan_key.clone()).await?;
        let status = control_publisher(session, status_key.clone()).await?;
        let rejected = session.declare_publisher(rejected_topic(keys)).await?;
        zenoh::Result::Ok((plan, status, rejected))
    });
    match publishers {
        Ok((plan, status, rejected)) => {
            let _ = ready.send(Ok(()));
            Some(Outputs {
                plan,
                status,
                rejected,
                plan_key,
                status_key,
            })
        }
        Err(e) => {
            let _ = ready.send(Err(format!("cannot declare the publishers: {e}")));
            None
        }
    }
}

impl LoopContext {
    /// Signs and publishes one cycle's plan and status, journals the cycle and records both.
    fn publish_cycle(
        &mut self,
        cycle: &Cycle,
        (cycle_now, compute_estimate): (f64, f64),
        outputs: &Outputs<'_>,
    ) {
        let plan_bytes = self
            .signer
            .sign(self.keys.robot_id(), cycle.plan.encode_to_vec());
        let status_bytes = cycle.status.encode_to_vec();
        if let Err(e) = outputs.plan.put(plan_bytes.clone()).wait() {
            tracing::warn!("publishing the plan: {e}");
        }
        if let Err(e) = outputs.status.put(status_bytes.clone()).wait() {
            tracing::warn!("publishing the status: {e}");
        }
        let stamp = cycle.plan.header.as_ref().map_or(0.0, |h| h.stamp_s);
        let external = std::mem::take(&mut self.journal.external);
        let unrecorded = std::mem::take(&mut self.journal.unrecorded);
        self.record_journal(
            v1::controller_journal::Entry::Cycle(v1::JournalCycle {
                now_s: cycle_now,
                compute_estimate_s: compute_estimate,
                stamp_s: stamp,
                external_rejections: external,
                unrecorded_rejections: unrecorded,
            }),
            cycle_now,
        );
        self.record(
            outputs.plan_key.clone(),
            Stream::JointPlan.message_name(),
            secs_to_ns(stamp),
            stamp,
            plan_bytes,
        );
        self.record(
            outputs.status_key.clone(),
            Stream::Status.message_name(),
            secs_to_ns(stamp),
            stamp,
            status_bytes,
        );
    }
}

pub(super) fn control_loop(
    mut ctx: LoopContext,
    ready: mpsc::Sender<Result<(), String>>,
) -> RunSummary {
    let session = ctx.session.clone();
    let Some(outputs) = declare_outputs(&session, &ctx.keys, &ctx.runtime, &ready) else {
        return RunSummary::default();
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

    let start = Instant::now();
    let since = |t: Instant| t.saturating_duration_since(start).as_secs_f64();
    let mut summary = RunSummary::default();
    let mut next_line = start + Duration::from_secs(1);
    let (mut cycles_since_line, mut overruns_since_line) = (0u64, 0u64);
    loop {
        let (cause, due) = ctx.wait_for_cycle(start);
        if ctx.shared.stop.load(Ordering::SeqCst) {
            // The subscribers are gone: take in (and record) what is still queued.
            ctx.drain(&mut summary);
            break;
        }
        let fresh = ctx.drain(&mut summary);
        ctx.publish_notices(&outputs.rejected);
        if cause == Cause::Input && !fresh {
            // Only an accepted sample starts a cycle: a flood of refused input (garbage,
            // replays, another operator's samples) must not drive the loop to max_rate_hz.
            continue;
        }
        ctx.schedule.started(since(Instant::now()), cause, due);
        let (cycle_now, compute_estimate) = (now_s(), ctx.journal.compute.seconds());
        let cycle = ctx.controller.step(cycle_now, compute_estimate, &now_s);
        ctx.journal.compute.observe(cycle.compute_s);
        ctx.publish_cycle(&cycle, (cycle_now, compute_estimate), &outputs);
        if let Ok(mut s) = ctx.shared.status.lock() {
            *s = Some(cycle.status.clone());
        }
        summary.cycles += 1;
        cycles_since_line += 1;

        let overruns = ctx.schedule.finished(since(Instant::now()));
        summary.overruns += overruns;
        overruns_since_line += overruns;
        if Instant::now() >= next_line {
            tracing::info!(target: "service::status", "{}", status_line(&cycle.status, cycles_since_line, overruns_since_line));
            next_line += Duration::from_secs(1);
            cycles_since_line = 0;
            overruns_since_line = 0;
        }
    }
    summary
}

fn sleep_until(t: Instant) {
    if let Some(d) = t.checked_duration_since(Instant::now()) {
        std::thread::sleep(d);
    }
}
