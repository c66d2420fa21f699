//! The bridge as a zenoh node: `JointPlan`s in, `JointState` (with the plan echo) and the bridge
//! status out, a liveliness token `alive/bridge`, and the FRI link (to a robot or to the built-in
//! simulated controller) on its own threads.
//!
//! Data flow: the plan subscriber's callback copies the payload and the receive time into a
//! bounded channel (never blocks; a full channel drops the plan and counts it); the FRI thread
//! takes plans between answers; the FRI thread hands its status to this task through another
//! bounded channel; this task stamps and publishes. `JointState` goes out every `state_every`
//! measurements on [`Stream::JointState`], the same message every `status_period` on
//! [`Stream::BridgeStatus`] (the schema carries bridge status as a `JointState`), and the
//! counters are logged with `tracing` at the same period.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use proto::keys::{RobotKeys, Stream};
use proto::net::{control_publisher, now_s, NetConfig};
use proto::v1::{ClockEcho, Header, JointState};
use proto::Message;

use crate::bridge::{BridgeConfig, BridgeCore, BridgeStatus};
use crate::link::{FriLink, LatencyStats, LinkReport, SimLink, SimReport};
use crate::sim::SimConfig;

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
    pub core: BridgeConfig,
    /// Publish `JointState` every this many measurements.
    pub state_every: u32,
    /// Period of the bridge status and the counter log.
    pub status_period: Duration,
    /// Real-time (`SCHED_FIFO`) priority of the FRI thread (and of the simulated controller).
    pub rt_priority: Option<i32>,
}

/// Default of [`NodeOptions::state_every`].
pub const DEFAULT_STATE_EVERY: u32 = 5;
/// Default of [`NodeOptions::status_period`] (ms).
pub const DEFAULT_STATUS_PERIOD_MS: u64 = 500;

impl NodeOptions {
    /// The `robot-bridge` command's defaults (the one definition, also used by the service's
    /// demo): the default bridge core ([`BridgeConfig::default`]), joint state every
    /// [`DEFAULT_STATE_EVERY`] measurements, status every [`DEFAULT_STATUS_PERIOD_MS`], no
    /// real-time priority.
    pub fn new(robot: RobotKeys, net: NetConfig, target: FriTarget) -> Self {
        Self {
            robot,
            net,
            target,
            core: BridgeConfig::default(),
            state_every: DEFAULT_STATE_EVERY,
            status_period: Duration::from_millis(DEFAULT_STATUS_PERIOD_MS),
            rt_priority: None,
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
    let core = BridgeCore::new(options.core).map_err(|e| NodeError::Config(e.to_string()))?;
    let zcfg = options
        .net
        .zenoh_config()
        .map_err(|e| NodeError::Config(e.to_string()))?;
    let keys = &options.robot;
    let session = zenoh::open(zcfg).await.map_err(zerr)?;
    let token = session
        .liveliness()
        .declare_token(keys.alive("bridge"))
        .await
        .map_err(zerr)?;
    let state_pub = control_publisher(&session, keys.stream(Stream::JointState))
        .await
        .map_err(zerr)?;
    let status_pub = control_publisher(&session, keys.stream(Stream::BridgeStatus))
        .await
        .map_err(zerr)?;

    let (plan_tx, plan_rx) = std::sync::mpsc::sync_channel(64);
    let dropped_full = Arc::new(AtomicU64::new(0));
    let dropped = dropped_full.clone();
    let subscriber = session
        .declare_subscriber(keys.stream(Stream::JointPlan))
        .callback(move |sample| {
            let received = now_s();
            if plan_tx
                .try_send((sample.payload().to_bytes().into_owned(), received))
                .is_err()
            {
                dropped.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .map_err(zerr)?;

    let (socket, sim_config) = match &options.target {
        FriTarget::Robot(addr) => (UdpSocket::bind(addr).map_err(NodeError::Io)?, None),
        FriTarget::Sim(c) => (
            UdpSocket::bind(("127.0.0.1", 0)).map_err(NodeError::Io)?,
            Some(**c),
        ),
    };
    let (status_tx, mut status_rx) = tokio::sync::mpsc::channel::<BridgeStatus>(16);
    let on_status = Box::new(move |s: &BridgeStatus, _: &LatencyStats| {
        let _ = status_tx.try_send(s.clone()); // a full channel skips a state, never blocks
    });
    let link = FriLink::spawn(
        socket,
        core,
        plan_rx,
        options.state_every,
        options.rt_priority,
        on_status,
    )
    .map_err(NodeError::Io)?;
    let sim = match sim_config {
        Some(c) => Some(
            SimLink::spawn(c, link.local_addr(), false, options.rt_priority)
                .map_err(NodeError::Io)?,
        ),
        None => None,
    };
    tracing::info!(
        fri = %link.local_addr(),
        sim = sim.as_ref().map(|s| s.local_addr().to_string()),
        robot = keys.robot_id(),
        "bridge running"
    );

    let sender = keys.robot_id().to_owned();
    let (mut state_seq, mut status_seq) = (0u64, 0u64);
    let mut last: Option<BridgeStatus> = None;
    let mut ticker = tokio::time::interval(options.status_period);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            s = status_rx.recv() => {
                let Some(s) = s else { break };
                if last.as_ref().is_none_or(|l| changed(l, &s)) {
                    tracing::info!(state = ?s.fri_state, quality = ?s.quality,
                        activity = ?s.activity, link = s.link_up, "FRI");
                }
                state_seq += 1;
                let msg = joint_state(&s, &sender, state_seq);
                let _ = state_pub.put(msg.encode_to_vec()).await;
                last = Some(s);
            }
            _ = ticker.tick() => {
                if let Some(s) = &last {
                    status_seq += 1;
                    let msg = joint_state(s, &sender, status_seq);
                    let _ = status_pub.put(msg.encode_to_vec()).await;
                    tracing::debug!(counters = ?s.counters, plans = ?s.plan_counters,
                        controller = ?s.controller_stats, "bridge counters");
                }
            }
        }
    }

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
    drop(subscriber);
    drop(token);
    let _ = session.close().await;
    Ok(NodeReport {
        link: link_report,
        sim: sim_report,
        plans_dropped_full: dropped_full.load(Ordering::Relaxed),
    })
}

fn changed(a: &BridgeStatus, b: &BridgeStatus) -> bool {
    a.fri_state != b.fri_state
        || a.quality != b.quality
        || a.activity != b.activity
        || a.link_up != b.link_up
}

/// The `JointState` message of a status.
pub fn joint_state(s: &BridgeStatus, sender: &str, seq: u64) -> JointState {
    JointState {
        header: Some(Header {
            stamp_s: now_s(),
            seq,
            sender: sender.to_owned(),
        }),
        q_measured: s.q_measured.to_vec(),
        q_commanded: s.q_commanded.to_vec(),
        fri_state: u32::from(s.fri_state.to_wire()),
        fri_quality: u32::from(s.quality.to_wire()),
        plan_echo: s.plan_echo.map(|e| ClockEcho {
            origin_stamp_s: e.origin_stamp_s,
            received_s: e.received_s,
            origin_seq: e.origin_seq,
        }),
        board: None,
    }
}
