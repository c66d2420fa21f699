//! The node's wiring: its publishers and the stamping of what it publishes ([`Outlets`]), the
//! channels between the zenoh callbacks, the FRI thread and the node's task, the counts they
//! share ([`SharedCounts`]), and the plan subscriber that fills the FRI thread's inbox.
//!
//! Contract: nothing here blocks a zenoh callback or the FRI thread: every hand-over is a
//! `try_send` or a relaxed atomic, and what does not fit is counted.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::SyncSender;
use std::sync::{Arc, Mutex, PoisonError};

use control_core::ik::BoardFrame;
use proto::keys::{RobotKeys, Stream};
use proto::net::{control_publisher, now_s};
use proto::v1::{self, Header};
use tokio::sync::mpsc;
use zenoh::pubsub::{Publisher, Subscriber};

use super::{zerr, NodeError};
use crate::bridge::BridgeStatus;
use crate::link::InboxPlan;
use crate::plan::{Inbound, PlanGate, PlanRejection};
use crate::status::{BoardPoseCheck, NodeCounters};

/// A refused plan, from the FRI thread or the plan callback, to be published.
#[derive(Debug)]
pub(super) struct Refused {
    /// Why; `None`: the FRI thread's inbox was full.
    pub(super) why: Option<PlanRejection>,
    /// The payload as received, or nothing when it was too long to copy.
    pub(super) payload: Vec<u8>,
    /// The payload's length as received (bytes).
    pub(super) size: usize,
    /// Receipt (robot time, s).
    pub(super) received_s: f64,
}

impl Refused {
    pub(super) fn with_payload(
        why: Option<PlanRejection>,
        payload: Vec<u8>,
        received_s: f64,
    ) -> Self {
        let size = payload.len();
        Self {
            why,
            payload,
            size,
            received_s,
        }
    }
}

/// The FRI thread's status, handed to the node's task.
pub(super) type StatusRx = mpsc::Receiver<(BridgeStatus, v1::AnswerLatency)>;

/// The tracker's newest valid board pose, with its check.
pub(super) type Board = Arc<Mutex<(BoardPoseCheck, BoardFrame)>>;

/// What the zenoh callbacks and the FRI thread count for the bridge status (lock-free).
#[derive(Debug, Default)]
pub(super) struct SharedCounts {
    /// Plans dropped because the FRI thread's inbox was full.
    pub(super) dropped_full: AtomicU64,
    /// Plans refused in the callback, by [`PlanRejection`] (`as usize`): by the [`PlanGate`],
    /// or longer than any plan can be (`Length`).
    pub(super) on_arrival: [AtomicU64; PlanRejection::ALL.len()],
    /// Refusals not published (beyond the rate bound, or a full queue).
    pub(super) not_published: AtomicU64,
    /// Board poses accepted, refused.
    pub(super) board: [AtomicU64; 2],
}

impl SharedCounts {
    pub(super) fn node_counters(&self) -> NodeCounters {
        NodeCounters {
            plans_dropped_full: self.dropped_full.load(Ordering::Relaxed),
            plans_refused_on_arrival: self
                .on_arrival
                .each_ref()
                .map(|n| n.load(Ordering::Relaxed)),
            rejections_not_published: self.not_published.load(Ordering::Relaxed),
            board_poses_accepted: self.board[0].load(Ordering::Relaxed),
            board_poses_rejected: self.board[1].load(Ordering::Relaxed),
        }
    }
}

/// The node's publishers, and the stamping of what it publishes.
pub(super) struct Outlets<'a> {
    pub(super) state: Publisher<'a>,
    pub(super) status: Publisher<'a>,
    pub(super) rejected: Publisher<'a>,
    /// The key the plans arrive on (named in each refusal notice).
    pub(super) plan_key: String,
    sender: String,
}

impl<'a> Outlets<'a> {
    pub(super) async fn declare(
        session: &'a zenoh::Session,
        keys: &RobotKeys,
    ) -> Result<Self, NodeError> {
        let state = control_publisher(session, keys.stream(Stream::JointState))
            .await
            .map_err(zerr)?;
        let status = control_publisher(session, keys.stream(Stream::BridgeStatus))
            .await
            .map_err(zerr)?;

        let rejected = session
            .declare_publisher(keys.stream(Stream::Rejected))
            .await
            .map_err(zerr)?;
        Ok(Self {
            state,
            status,
            rejected,
            plan_key: keys.stream(Stream::JointPlan),
            sender: keys.robot_id().to_owned(),
        })
    }

    /// A header stamped now.
    pub(super) fn header(&self, seq: u64) -> Header {
        Header {
            stamp_s: now_s(),
            seq,
            sender: self.sender.clone(),
        }
    }
}

/// Subscribes to the plans on `key`: the callback puts each payload through `gate` (its
/// length, trailer, header, order and signature: [`PlanGate`]) and copies what passes, verified,
/// with its receive time into the FRI thread's `inbox` (never blocks); a full inbox drops the
/// plan, counts it and hands it on to `refused`. What the gate refuses is counted and handed on
/// there and then, uncopied: junk, replays and forgeries never reach the FRI thread, nor take a
/// genuine plan's place in the inbox. A payload longer than the gate takes is refused before it
/// is even gathered from the transport's buffers.
pub(super) async fn subscribe_plans(
    session: &zenoh::Session,
    key: String,
    gate: PlanGate,
    inbox: SyncSender<InboxPlan>,
    refused: mpsc::Sender<Refused>,
    counts: Arc<SharedCounts>,
) -> Result<Subscriber<()>, NodeError> {
    let max_bytes = gate.max_bytes();
    // Callbacks of different links may run at once; verifying under the lock keeps a flood of
    // forgeries to one core.
    let gate = Mutex::new(gate);
    session
        .declare_subscriber(key)
        .callback(move |sample| {
            let received = now_s();
            let size = sample.payload().len();
            let refuse = |why: PlanRejection| {
                counts.on_arrival[why as usize].fetch_add(1, Ordering::Relaxed);
                let r = Refused {
                    why: Some(why),
                    payload: Vec::new(),
                    size,
                    received_s: received,
                };
                if refused.try_send(r).is_err() {
                    counts.not_published.fetch_add(1, Ordering::Relaxed);
                }
            };
            if size > max_bytes {
                return refuse(PlanRejection::Length);
            }
            let bytes = sample.payload().to_bytes();
            let admitted = gate
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .admit(&bytes, received);
            let plan = match admitted {
                Ok(plan) => Inbound::Verified(plan),
                Err(why) => return refuse(why),
            };
            if let Err(std::sync::mpsc::TrySendError::Full((plan, t))) =
                inbox.try_send((plan, received))
            {
                counts.dropped_full.fetch_add(1, Ordering::Relaxed);
                if refused
                    .try_send(Refused::with_payload(None, plan.into_bytes(), t))
                    .is_err()
                {
                    counts.not_published.fetch_add(1, Ordering::Relaxed);
                }
            }
        })
        .await
        .map_err(zerr)
}
