//! The node's wiring to zenoh, declared at start: the input subscribers and their bounded
//! queues, the operators' liveliness subscriber, the queryable, and the plan key.
//!
//! Contract: callbacks only stamp, queue (or count a drop and record the refused payload) and
//! wake the loop; nothing here blocks on the network after start; every failure is a message
//! naming what could not be declared.

use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::Arc;

use proto::keys::{RobotKeys, Stream};
use proto::net::{now_s, ResolvedNet};
use proto::signing::{choose_key, load_signer, PlanSigner};
use proto::v1;
use proto::Message;

use super::control_loop::InputQueue;
use super::schedule::Schedule;
use super::{operator_of, rejected_topic, Presence, Shared, INPUTS};
use crate::config::ServiceConfig;
use crate::controller::{status_json, QUEUE_FULL, TOO_LARGE};
use crate::recorder::{ns_to_secs, secs_to_ns, Record};

/// The record of a payload refused on `key` for `reason`, received at `received` (s).
pub(super) fn rejected_record(
    topic: &str,
    key: &str,
    reason: &str,
    payload: &[u8],
    received: f64,
) -> Record {
    refusal_record(topic, key, reason, payload, payload.len(), received)
}

/// The record of a payload of `size` bytes refused on its length alone: without the payload,
/// which was never copied.
fn oversized_record(topic: &str, key: &str, reason: &str, size: usize, received: f64) -> Record {
    refusal_record(topic, key, reason, &[], size, received)
}

fn refusal_record(
    topic: &str,
    key: &str,
    reason: &str,
    payload: &[u8],
    payload_size: usize,
    received: f64,
) -> Record {
    let msg = v1::RejectedInput {
        key: key.to_owned(),
        reason: reason.to_owned(),
        payload: payload.to_vec(),
        received_s: received,
        payload_size: payload_size as u64,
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

/// The plan key `security.plan_signing_key` chooses (on loopback, the development key).
pub(super) fn plan_signer(
    cfg: &ServiceConfig,
    resolved: &ResolvedNet,
) -> Result<PlanSigner, String> {
    let key_path = cfg.security.plan_signing_key.as_deref().map(Path::new);
    let key =
        choose_key(key_path, resolved, "security.plan_signing_key").map_err(|e| e.to_string())?;
    let signer = load_signer(&key).map_err(|e| e.to_string())?;
    tracing::info!(
        key = %signer.public_key().fingerprint(),
        "signing plans with {key}"
    );
    Ok(signer)
}

/// One subscriber and one bounded queue per input stream; only the operator's samples wake
/// the loop (with a sample-driven schedule).
pub(super) async fn subscribe_inputs(
    session: &zenoh::Session,
    keys: &RobotKeys,
    cfg: &ServiceConfig,
    shared: &Arc<Shared>,
    schedule: &Schedule,
    wake_tx: &SyncSender<()>,
) -> Result<(Vec<zenoh::pubsub::Subscriber<()>>, Vec<InputQueue>), String> {
    let mut subscribers = Vec::new();
    let mut queues = Vec::new();
    for (i, stream) in INPUTS.into_iter().enumerate() {
        // Only the operator's samples start cycles: trackers stream at their camera's
        // rate (100 Hz and more) whether or not anything moved, and a cycle on each update
        // would triple the cycle rate for nothing. An update is taken in by the next cycle,
        // at most one operator sample or one timer period later.
        let wakes =
            (schedule.input_driven() && stream == Stream::Joystick).then(|| wake_tx.clone());
        let (tx, rx): (SyncSender<(u64, Vec<u8>)>, Receiver<_>) =
            mpsc::sync_channel(cfg.limits.queue_capacity);
        let key = keys.stream(stream);
        let rejected = rejected_topic(keys);
        let reason = format!("{}/{QUEUE_FULL}", stream.chunk());
        let too_large = format!("{}/{TOO_LARGE}", stream.chunk());
        let max_bytes = cfg.limits.max_message_bytes(stream);
        let shared_cb = shared.clone();
        let sub = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                // Whole nanoseconds, as recorded: a replay takes in the same receive time.
                let received_ns = secs_to_ns(now_s());
                let size = sample.payload().len();
                if size > max_bytes {
                    // Refused uncopied: recorded by its size alone.
                    shared_cb.oversized[i].fetch_add(1, Ordering::Relaxed);
                    let t = ns_to_secs(received_ns);
                    shared_cb.record(|| oversized_record(&rejected, &key, &too_large, size, t));
                    return;
                }
                let payload = sample.payload().to_bytes().into_owned();
                match tx.try_send((received_ns, payload)) {
                    Ok(()) => {
                        if let Some(w) = &wakes {
                            // One slot: a token already there wakes the loop all the same.
                            let _ = w.try_send(());
                        }
                    }
                    Err(TrySendError::Full((t_ns, payload))) => {
                        let t = ns_to_secs(t_ns);
                        shared_cb.dropped[i].fetch_add(1, Ordering::Relaxed);
                        shared_cb.record(|| rejected_record(&rejected, &key, &reason, &payload, t));
                    }
                    Err(TrySendError::Disconnected(_)) => {}
                }
            })
            .await
            .map_err(|e| format!("cannot subscribe to {}: {e}", keys.stream(stream)))?;
        subscribers.push(sub);
        queues.push((stream, rx));
    }
    Ok((subscribers, queues))
}

/// The operators' liveliness subscriber and the queue of their comings and goings.
pub(super) async fn subscribe_presence(
    session: &zenoh::Session,
    keys: &RobotKeys,
    cfg: &ServiceConfig,
    shared: &Arc<Shared>,
) -> Result<(zenoh::pubsub::Subscriber<()>, Receiver<Presence>), String> {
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
    Ok((presence_sub, presence))
}

/// The queryable on `query`: `{"config": …, "status": …}` as JSON, from its own task.
pub(super) async fn serve_queries(
    session: &zenoh::Session,
    keys: &RobotKeys,
    cfg: &ServiceConfig,
    shared: &Arc<Shared>,
) -> Result<tokio::task::JoinHandle<()>, String> {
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
    Ok(query_task)
}
