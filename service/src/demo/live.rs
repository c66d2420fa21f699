//! The live part of the demo: the bridge's echo awaited, the tracker started, command mode
//! awaited (for a while), the scripted operator streamed with a progress line (Ctrl-C stops it
//! cleanly), then the hold awaited until the arm is at rest under command, and the tracker
//! stopped.
//!
//! Contract: every task started here is stopped or finished before [`drive`] returns `Ok`; an
//! error names the node that failed.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use operator_client::script::ScriptSource;
use operator_client::stream::{
    open_session, stream_commands, stream_tracker, ClientError, StreamOptions, StreamReport,
    TrackerOptions, TrackerReport,
};
use proto::keys::Stream;
use proto::net::NetConfig;
use proto::v1;
use proto::Message;
use robot_bridge::fri;
use robot_bridge::node::NodeReport;
use tokio::sync::watch;
use tokio::task::JoinHandle;

use super::{progress, DemoSettings, Plant, Session, COME_UP, COMMAND_WAIT, SETTLE};
use crate::node::ServiceNode;

/// The bridge's task, as the demo watches it.
pub(super) type BridgeTask = JoinHandle<Result<NodeReport, robot_bridge::node::NodeError>>;

/// The newest `JointState`'s FRI state and measured joints.
type ArmState = (u32, Vec<f64>);

/// Polls the service's status until `ready` holds, failing after `wait` or when the bridge
/// stops.
pub(super) async fn wait_for(
    node: &ServiceNode,
    bridge: &BridgeTask,
    wait: Duration,
    what: &str,
    mut ready: impl FnMut(&v1::ControllerStatus) -> bool,
) -> Result<(), String> {
    let deadline = Instant::now() + wait;
    loop {
        if bridge.is_finished() {
            return Err("the robot bridge stopped early".into());
        }
        if node.latest_status().as_ref().is_some_and(&mut ready) {
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(format!("{what} after {:.0} s", wait.as_secs_f64()));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// The live part: bridge up, tracker, operator, progress, hold and rest.
pub(super) async fn drive(
    node: &ServiceNode,
    bridge: &BridgeTask,
    plant: &Plant,
    settings: &DemoSettings,
) -> Result<Session, String> {
    wait_for(
        node,
        bridge,
        COME_UP,
        "the service hears no plan echo from the robot bridge",
        |s| s.robot.as_ref().is_some_and(|r| r.samples > 0),
    )
    .await?;

    let net = NetConfig::connecting(&[&plant.endpoint]);
    let (tracker, tracker_stop) = start_tracker(&net, plant).await?;
    await_command_mode(node, bridge, plant).await?;
    let stream = operate(node, bridge, plant, settings, &net).await?;
    come_to_rest(node, bridge, plant).await?;
    // A little longer, so that the recording holds the arm at rest.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let _ = tracker_stop.send(true);
    let tracker_ticks = match tracker.await {
        Ok(Ok(r)) => r.ticks,
        Ok(Err(e)) => return Err(format!("tracker: {e}")),
        Err(e) => return Err(format!("tracker task: {e}")),
    };
    Ok(Session {
        stream,
        tracker_ticks,
    })
}

/// The tracker's task and its stop signal, once it has sent five updates.
async fn start_tracker(
    net: &NetConfig,
    plant: &Plant,
) -> Result<
    (
        JoinHandle<Result<TrackerReport, ClientError>>,
        watch::Sender<bool>,
    ),
    String,
> {
    let tracker_session = open_session(net).await.map_err(|e| e.to_string())?;
    let (tracker_stop, tracker_stop_rx) = watch::channel(false);
    let ticks = Arc::new(AtomicU64::new(0));
    let tracker = {
        let (keys, scene, ticks) = (plant.keys.clone(), plant.scene.clone(), ticks.clone());
        tokio::spawn(async move {
            let options = TrackerOptions {
                wait_for_subscriber: Some(COME_UP),
                ..TrackerOptions::default()
            };
            let mut on_tick = move |_: &v1::ObstacleUpdate| {
                ticks.fetch_add(1, Ordering::Relaxed);
            };
            let r = stream_tracker(
                &tracker_session,
                &keys,
                &scene,
                &options,
                tracker_stop_rx,
                &mut on_tick,
            )
            .await;
            let _ = tracker_session.close().await;
            r
        })
    };
    let deadline = Instant::now() + COME_UP;
    while ticks.load(Ordering::Relaxed) < 5 {
        if tracker.is_finished() || Instant::now() >= deadline {
            return Err(match tracker.await {
                Ok(Err(e)) => format!("tracker: {e}"),
                _ => "the tracker did not start".into(),
            });
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }

    Ok((tracker, tracker_stop))
}

/// Streams the operator's script to its end (or Ctrl-C, or the bridge stopping), with the
/// progress line.
async fn operate(
    node: &ServiceNode,
    bridge: &BridgeTask,
    plant: &Plant,
    settings: &DemoSettings,
    net: &NetConfig,
) -> Result<StreamReport, String> {
    let op_session = open_session(net).await.map_err(|e| e.to_string())?;
    let (op_stop, op_stop_rx) = watch::channel(false);
    let mut source =
        ScriptSource::new(&settings.script()).map_err(|e| format!("operator script: {e}"))?;
    let operator = {
        let keys = plant.keys.clone();
        tokio::spawn(async move {
            let options = StreamOptions {
                operator_id: "op1".into(),
                wait_for_subscriber: Some(COME_UP),
            };
            let mut on_sample = |_: &v1::JoystickSample, _: String| {};
            let r = stream_commands(
                &op_session,
                &keys,
                &options,
                &mut source,
                op_stop_rx,
                &mut on_sample,
            )
            .await;
            let _ = op_session.close().await;
            r
        })
    };

    let mut line = progress::Progress::new(settings.progress, settings.duration_s);
    let began = Instant::now();
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut interrupted = false;
    while !operator.is_finished() {
        tokio::select! {
            _ = tokio::time::sleep(line.period()) => {}
            _ = &mut ctrl_c, if !interrupted => {
                interrupted = true;
                let _ = op_stop.send(true);
            }
        }
        if let Some(status) = node.latest_status() {
            line.update(began.elapsed().as_secs_f64(), &status);
        }
        if bridge.is_finished() {
            let _ = op_stop.send(true);
        }
    }
    line.finish();
    let stream = match operator.await {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => return Err(format!("operator: {e}")),
        Err(e) => return Err(format!("operator task: {e}")),
    };
    if interrupted {
        eprintln!("interrupted: stopping cleanly");
    }

    Ok(stream)
}

/// The bridge's newest `JointState` (FRI state and measured joints), kept by a subscriber that
/// lives as long as the watch.
struct ArmWatch {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    newest: Arc<std::sync::Mutex<Option<ArmState>>>,
}

impl ArmWatch {
    async fn start(node: &ServiceNode, plant: &Plant) -> Result<Self, String> {
        let newest: Arc<std::sync::Mutex<Option<ArmState>>> = Arc::default();
        let into = newest.clone();
        let subscriber = node
            .session()
            .declare_subscriber(plant.keys.stream(Stream::JointState))
            .callback(move |sample| {
                if let Ok(js) = v1::JointState::decode(&*sample.payload().to_bytes()) {
                    if let Ok(mut a) = into.lock() {
                        *a = Some((js.fri_state, js.q_measured));
                    }
                }
            })
            .await
            .map_err(|e| format!("joint state subscriber: {e}"))?;
        Ok(Self {
            _subscriber: subscriber,
            newest,
        })
    }

    /// The newest state, if one has come.
    fn newest(&self) -> Option<ArmState> {
        self.newest.lock().ok().and_then(|a| a.clone())
    }

    /// Whether the newest state is in FRI command mode.
    fn commanding(&self) -> bool {
        self.newest().is_some_and(|(state, _)| is_command(state))
    }
}

/// Whether a `JointState`'s FRI state is command mode.
fn is_command(fri_state: u32) -> bool {
    fri_state == u32::from(fri::State::Command.to_wire())
}

/// Waits up to [`COMMAND_WAIT`] for the simulated controller to enter command mode, so that
/// the operator's script is not spent while the arm cannot move (a loaded machine delays the
/// handshake); after that the session starts anyway, and the summary's note says why the arm
/// held. Only a failed subscriber or a stopped bridge is an error.
async fn await_command_mode(
    node: &ServiceNode,
    bridge: &BridgeTask,
    plant: &Plant,
) -> Result<(), String> {
    let arm = ArmWatch::start(node, plant).await?;
    let entered = wait_for(node, bridge, COMMAND_WAIT, "command mode", |_| {
        arm.commanding()
    })
    .await;
    match entered {
        Ok(()) => Ok(()),
        Err(_) if bridge.is_finished() => Err("the robot bridge stopped early".into()),
        Err(_) => {
            tracing::warn!(
                "the simulated controller has not entered command mode after {:.0} s; the \
                 operator starts anyway",
                COMMAND_WAIT.as_secs_f64()
            );
            Ok(())
        }
    }
}

/// Waits for the hold to bring the arm to rest under command; only a failed subscriber is an
/// error (a robot that does not settle in time is logged).
async fn come_to_rest(
    node: &ServiceNode,
    bridge: &BridgeTask,
    plant: &Plant,
) -> Result<(), String> {
    // The operator is gone: the service holds; wait for the plan's start to come to rest, and
    // the arm with it, under command (after an FRI fallback the re-armed bridge first brings the
    // arm back onto the held plan).
    let arm = ArmWatch::start(node, plant).await?;
    let mut last: Option<[f64; 2]> = None;
    let mut last_q: Option<Vec<f64>> = None;
    let mut still = 0;
    let settle = wait_for(
        node,
        bridge,
        SETTLE,
        "the robot did not come to rest",
        |s| {
            let held = s.mode == v1::Mode::Hold as i32;
            let p = s.board_position.map(|p| [p.x, p.y]);
            let rest =
                matches!((last, p), (Some(a), Some(b)) if (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-6);
            last = p;
            let (fri_state, q) = arm.newest().unwrap_or_default();
            let arm_still = is_command(fri_state)
                && last_q.as_ref().is_some_and(|l| {
                    l.len() == q.len() && l.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-5)
                });
            last_q = Some(q);
            still = if held && rest && arm_still {
                still + 1
            } else {
                0
            };
            still >= 25
        },
    )
    .await;
    if let Err(e) = settle {
        tracing::warn!("{e}");
    }
    Ok(())
}
