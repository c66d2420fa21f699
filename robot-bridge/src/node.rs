//! The bridge as a zenoh node: `JointPlan`s (and the tracker's `BoardPose`) in; `JointState`
//! (with the plan echo and the board point), `BridgeStatus` and refused plans out; a liveliness
//! token `alive/bridge`; and the FRI link (to a robot or to the built-in simulated controller)
//! on its own threads.
//!
//! Data flow: the plan subscriber's callback puts each payload through the plan gate
//! ([`PlanGate`]: length, trailer, header, order, signature; what it refuses is counted and
//! reported there) and copies what it verified, with the receive time, into a bounded channel
//! (never blocks; a full channel drops the plan, counts it and reports it as refused,
//! `joint_plan/inbox_full`); the FRI thread takes plans between answers and hands its
//! status and each refused plan to this task through bounded channels; this task stamps and
//! publishes (see [`crate::status`] for the messages). `JointState` goes out every
//! `state_every` measurements on [`Stream::JointState`], `BridgeStatus` every `status_period`
//! on [`Stream::BridgeStatus`] (the counters are logged with `tracing` at the same period), and
//! each refused plan as a `RejectedInput` on [`Stream::Rejected`], at most
//! [`REJECTED_RATE_HZ`] a second on average (bursts of [`REJECTED_BURST`]; the rest is only
//! counted). With a real-time priority the FRI threads run under `SCHED_FIFO` and the process's
//! memory is locked.
//!
//! Plans are executed only when signed for this robot by one of [`NodeOptions::plan_keys`]
//! (`proto::signing`): the gate verifies the bytes as received before the FRI thread sees them,
//! and only a verified plan moves any bookkeeping; a node with no trusted key does not start.
//! The session's settings follow `proto::net`'s precedence; what it resolved, and every
//! explicit override of the zenoh file, is logged.

mod wiring;

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::Ordering;
use std::sync::mpsc::Receiver;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use control_core::ik::BoardFrame;
use control_core::lwr::LwrModel;
use proto::keys::{RobotKeys, Stream};
use proto::net::{now_s, NetConfig, ATTACHED_DEFAULTS};
use proto::signing::{PlanKey, PlanVerifier};
use proto::v1;
use proto::Message;
use tokio::sync::mpsc;
use zenoh::pubsub::Subscriber;

use crate::bridge::{BridgeConfig, BridgeCore, BridgeStatus};
use crate::config::BridgeSettings;
use crate::link::{
    last_allowed_cpu, lock_memory, FriLink, InboxPlan, LinkReport, Realtime, SimFaults, SimLink,
    SimReport,
};
use crate::plan::{PlanGate, PlanRejection};
use crate::sim::SimConfig;
use crate::status::{self, BoardPoseCheck, RateLimit};
use wiring::{subscribe_plans, Board, Outlets, Refused, SharedCounts, StatusRx};

/// Average rate (per second) and burst of refused plans published on [`Stream::Rejected`].
pub const REJECTED_RATE_HZ: f64 = 10.0;
pub const REJECTED_BURST: u32 = 20;

/// Where the FRI link goes.
#[derive(Clone, Debug)]
pub enum FriTarget {
    /// A real controller: listen on this address (the controller sends to it).
    Robot(SocketAddr),
    /// The built-in simulated controller on loopback.
    Sim(Box<SimConfig>),
}

/// Everything the node needs.
#[derive(Clone, Debug)]
pub struct NodeOptions {
    pub robot: RobotKeys,
    pub net: NetConfig,
    pub target: FriTarget,
    /// The service keys whose signed plans are executed (more than one during a rotation).
    pub plan_keys: Vec<PlanKey>,
    pub core: BridgeConfig,
    /// Publish `JointState` every this many measurements.
    pub state_every: u32,
    /// Period of the bridge status and the counter log.
    pub status_period: Duration,
    /// Real-time (`SCHED_FIFO`) priority of the FRI thread (the simulated controller gets one
    /// more, and both share one CPU); with it the process's memory is locked.
    pub rt_priority: Option<i32>,
    /// Faults to inject into the simulated controller (with [`FriTarget::Sim`]).
    pub sim_faults: SimFaults,
}

impl NodeOptions {
    /// The `robot-bridge` command's defaults ([`BridgeSettings::default`], the one
    /// definition, also used by the service's demo): its bridge core, joint state every
    /// `node.state_every` measurements, status every `node.status_period_ms`, no real-time
    /// priority.
    pub fn new(
        robot: RobotKeys,
        net: NetConfig,
        target: FriTarget,
        plan_keys: Vec<PlanKey>,
    ) -> Self {
        let defaults = BridgeSettings::default().node;
        Self {
            robot,
            net,
            target,
            plan_keys,
            core: BridgeConfig::default(),
            state_every: defaults.state_every,
            status_period: Duration::from_millis(defaults.status_period_ms),
            rt_priority: defaults.rt_priority,
            sim_faults: SimFaults::new(),
        }
    }
}

/// Why the node could not run.
#[derive(Debug)]
pub enum NodeError {
    Config(String),
    Io(std::io::Error),
    Zenoh(String),
}

impl std::fmt::Display for NodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Config(e) => write!(f, "configuration: {e}"),
            Self::Io(e) => write!(f, "FRI socket: {e}"),
            Self::Zenoh(e) => write!(f, "zenoh: {e}"),
        }
    }
}

impl std::error::Error for NodeError {}

/// What a finished run leaves behind.
#[derive(Debug)]
pub struct NodeReport {
    pub link: LinkReport,
    pub sim: Option<SimReport>,
    /// Plans dropped because the FRI thread's inbox was full.
    pub plans_dropped_full: u64,
}

fn zerr(e: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

/// Runs the bridge until `shutdown` completes, then brakes the robot, releases command mode and
/// returns.
pub async fn run(
    options: NodeOptions,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<NodeReport, NodeError> {
    if options.plan_keys.is_empty() {
        return Err(NodeError::Config(
            "no trusted plan key: the bridge executes only signed plans".into(),
        ));
    }
    let keys = &options.robot;
    let verifier = PlanVerifier::new(options.plan_keys.clone(), keys.robot_id());
    let gate = PlanGate::new(&options.core.plan, verifier.clone());
    let core = BridgeCore::with_verifier(options.core, verifier)
        .map_err(|e| NodeError::Config(e.to_string()))?;
    let session = open_session(&options.net, &options.plan_keys).await?;
    let token = session
        .liveliness()
        .declare_token(keys.alive("bridge"))
        .await
        .map_err(zerr)?;
    let outlets = Outlets::declare(&session, keys).await?;

    let (refused_tx, refused_rx) = mpsc::channel::<Refused>(64);
    let counts = Arc::new(SharedCounts::default());
    let (plan_tx, plan_rx) = std::sync::mpsc::sync_channel(64);
    let subscriber = subscribe_plans(
        &session,
        outlets.plan_key.clone(),
        gate,
        plan_tx,
        refused_tx.clone(),
        counts.clone(),
    )
    .await?;

    // The tracker's board pose (validated in the callback; the newest valid one is used).
    let board: Board = Arc::new(Mutex::new((BoardPoseCheck::default(), BoardFrame::demo())));
    let board_subscriber = subscribe_board(&session, keys, board.clone(), counts.clone()).await?;

    let (link, sim, status_rx) = start_fri(&options, core, plan_rx, refused_tx, counts.clone())?;
    let inputs = (status_rx, refused_rx);
    let period = options.status_period;
    publish_until(
        shutdown,
        &outlets,
        inputs,
        &board,
        &counts,
        sim.as_ref(),
        period,
    )
    .await;

    let (link_report, sim_report) = stop_links(link, sim).await?;
    drop(subscriber);
    drop(board_subscriber);
    drop(token);
    let _ = session.close().await;
    Ok(NodeReport {
        link: link_report,
        sim: sim_report,
        plans_dropped_full: counts.dropped_full.load(Ordering::Relaxed),
    })
}

/// Opens the node's zenoh session (`proto::net`'s precedence), logging what it resolved, every
/// explicit override of the zenoh file, and the trusted plan keys.
async fn open_session(net: &NetConfig, plan_keys: &[PlanKey]) -> Result<zenoh::Session, NodeError> {
    let (zcfg, resolved) = net
        .resolve(&ATTACHED_DEFAULTS)
        .map_err(|e| NodeError::Config(e.to_string()))?;
    for o in &resolved.overrides {
        tracing::warn!("zenoh file overridden: {o}");
    }
    tracing::info!(
        keys = ?plan_keys,
        "zenoh session: {}; plans must be signed",
        resolved.summary()
    );
    zenoh::open(zcfg).await.map_err(zerr)
}

/// Subscribes to the tracker's board pose: each is checked in the callback, and the newest
/// valid one kept in `board`.
async fn subscribe_board(
    session: &zenoh::Session,
    keys: &RobotKeys,
    board: Board,
    counts: Arc<SharedCounts>,
) -> Result<Subscriber<()>, NodeError> {
    session
        .declare_subscriber(keys.stream(Stream::BoardPose))
        .callback(move |sample| {
            let payload = sample.payload().to_bytes();
            if let Ok(mut guard) = board.lock() {
                let (check, frame) = &mut *guard;
                match check.check(&payload) {
                    Ok(f) => {
                        *frame = f;
                        counts.board[0].fetch_add(1, Ordering::Relaxed);
                    }
                    Err(why) => {
                        counts.board[1].fetch_add(1, Ordering::Relaxed);
                        tracing::debug!(why, "board pose refused");
                    }
                }
            }
        })
        .await
        .map_err(zerr)
}

/// Binds the FRI socket and starts the FRI thread on `core` with the plans from `plans` (and
/// the simulated controller with [`FriTarget::Sim`]); with a real-time priority the process's
/// memory is locked first. The FRI thread's refused plans go to `refused`; its status comes out
/// of the returned channel.
fn start_fri(
    options: &NodeOptions,
    core: BridgeCore,
    plans: Receiver<InboxPlan>,
    refused: mpsc::Sender<Refused>,
    counts: Arc<SharedCounts>,
) -> Result<(FriLink, Option<SimLink>, StatusRx), NodeError> {
    let (socket, sim_config) = match &options.target {
        FriTarget::Robot(addr) => (UdpSocket::bind(addr).map_err(NodeError::Io)?, None),
        FriTarget::Sim(c) => (
            UdpSocket::bind(("127.0.0.1", 0)).map_err(NodeError::Io)?,
            Some(**c),
        ),
    };
    if options.rt_priority.is_some() {
        if let Err(e) = lock_memory() {
            tracing::warn!("memory not locked: {e}");
        }
    }
    let (status_tx, status_rx) = mpsc::channel::<(BridgeStatus, v1::AnswerLatency)>(16);
    let on_status = Box::new(move |s: &BridgeStatus, l: &crate::link::LatencyStats| {
        // A full channel skips a state, never blocks.
        let _ = status_tx.try_send((s.clone(), status::answer_latency(l)));
    });
    let on_rejected = Box::new(move |why: PlanRejection, payload: Vec<u8>, t: f64| {
        if refused
            .try_send(Refused::with_payload(Some(why), payload, t))
            .is_err()
        {
            counts.not_published.fetch_add(1, Ordering::Relaxed);
        }
    });
    // With real-time priority and the simulated controller, both FRI threads share one CPU
    // (see `link::pin_to_cpu`); the controller stands for a hard real-time one: a notch above.
    let cpu = options
        .rt_priority
        .and(sim_config.as_ref())
        .and_then(|_| last_allowed_cpu());
    let bridge_rt = Realtime {
        priority: options.rt_priority,
        cpu,
    };
    let sim_rt = Realtime {
        priority: options.rt_priority.map(|p| (p + 1).min(99)),
        cpu,
    };
    let link = FriLink::spawn(
        socket,
        core,
        plans,
        options.state_every,
        bridge_rt,
        on_status,
        on_rejected,
    )
    .map_err(NodeError::Io)?;
    let sim = match sim_config {
        Some(c) => {
            let faults = options.sim_faults.clone();
            Some(
                SimLink::spawn(c, link.local_addr(), false, sim_rt, faults)
                    .map_err(NodeError::Io)?,
            )
        }
        None => None,
    };
    tracing::info!(
        fri = %link.local_addr(),
        sim = sim.as_ref().map(|s| s.local_addr().to_string()),
        robot = options.robot.robot_id(),
        "bridge running"
    );
    Ok((link, sim, status_rx))
}

/// Publishes until `shutdown` completes (or the FRI thread's status channel closes): a
/// `JointState` for each status the FRI thread hands on, a `RejectedInput` for each refused
/// plan (within the rate bound), and the `BridgeStatus` every `period`, the counters logged
/// with it.
async fn publish_until(
    shutdown: impl std::future::Future<Output = ()>,
    out: &Outlets<'_>,
    (mut status_rx, mut refused_rx): (StatusRx, mpsc::Receiver<Refused>),
    board: &Board,
    counts: &SharedCounts,
    sim: Option<&SimLink>,
    period: Duration,
) {
    let model = LwrModel::default();
    let (mut state_seq, mut status_seq, mut rejected_seq) = (0u64, 0u64, 0u64);
    let mut limit = RateLimit::new(REJECTED_RATE_HZ, REJECTED_BURST);
    let mut last: Option<(BridgeStatus, v1::AnswerLatency)> = None;
    let mut ticker = tokio::time::interval(period);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            s = status_rx.recv() => {
                let Some((s, latency)) = s else { break };
                if last.as_ref().is_none_or(|(l, _)| changed(l, &s)) {
                    tracing::info!(state = ?s.fri_state, quality = ?s.quality,
                        activity = ?s.activity, reason = ?s.reason, link = s.link_up, "FRI");
                }
                state_seq += 1;
                let frame = board.lock().map_or_else(|_| BoardFrame::demo(), |b| b.1);
                let msg = status::joint_state(&s, out.header(state_seq), &model, &frame);
                let _ = out.state.put(msg.encode_to_vec()).await;
                last = Some((s, latency));
            }
            r = refused_rx.recv() => {
                let Some(r) = r else { continue };
                let reason = status::plan_refusal_reason(r.why);
                if limit.allow(now_s()) {
                    rejected_seq += 1;
                    let msg = status::rejected_input(
                        out.header(rejected_seq), &out.plan_key, reason, &r.payload, r.size,
                        r.received_s);
                    let _ = out.rejected.put(msg.encode_to_vec()).await;
                } else {
                    counts.not_published.fetch_add(1, Ordering::Relaxed);
                }
                tracing::debug!(reason, bytes = r.size, "plan refused");
            }
            _ = ticker.tick() => {
                if let Some((s, latency)) = &last {
                    status_seq += 1;
                    let node = counts.node_counters();
                    let snapshot = sim.map(SimLink::snapshot);
                    let msg = status::bridge_status(
                        s, out.header(status_seq), *latency, &node, snapshot.as_ref());
                    let _ = out.status.put(msg.encode_to_vec()).await;
                    tracing::debug!(counters = ?s.counters, plans = ?s.plan_counters,
                        controller = ?s.controller_stats, ?node, "bridge counters");
                }
            }
        }
    }
}

/// Stops the FRI thread (braking the robot and releasing command mode) and the simulated
/// controller, off the async runtime's threads.
async fn stop_links(
    link: FriLink,
    sim: Option<SimLink>,
) -> Result<(LinkReport, Option<SimReport>), NodeError> {
    tracing::info!("stopping: braking and releasing command mode");
    let link_report = tokio::task::spawn_blocking(move || link.stop())
        .await
        .map_err(zerr)?;
    let sim_report = match sim {
        Some(s) => Some(
            tokio::task::spawn_blocking(move || s.stop())
                .await
                .map_err(zerr)?,
        ),
        None => None,
    };
    Ok((link_report, sim_report))
}

fn changed(a: &BridgeStatus, b: &BridgeStatus) -> bool {
    a.fri_state != b.fri_state
        || a.quality != b.quality
        || a.activity != b.activity
        || a.reason != b.reason
        || a.link_up != b.link_up
}
