//! Helpers of the zenoh integration tests.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use proto::keys::RobotKeys;
use proto::net::{free_tcp_endpoint, NetConfig};
use proto::v1;
use service::config::ServiceConfig;
use service::node::ServiceNode;
use service::peers::{BridgePeer, BridgeSettings, StatusWatcher, Stick};
use simulation::operator_model::{NoviceProfile, SimOperator};
use simulation::scenario::Scenario;

/// The tests run one at a time.
pub static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

pub fn config(endpoint: &str, rate_hz: f64) -> ServiceConfig {
    ServiceConfig {
        rate_hz,
        net: NetConfig::listening(&[endpoint]),
        ..ServiceConfig::default()
    }
}

pub async fn session(net: NetConfig) -> zenoh::Session {
    test_support::net::open(&net).await
}

pub use test_support::net::connecting as peer;

/// A service node at `rate_hz` listening on a free loopback endpoint (recording to `record`
/// if given), and that endpoint.
pub async fn start_node(rate_hz: f64, record: Option<PathBuf>) -> (ServiceNode, String) {
    let endpoint = free_tcp_endpoint().unwrap();
    let node = ServiceNode::start(config(&endpoint, rate_hz), record)
        .await
        .unwrap();
    (node, endpoint)
}

/// A status watcher and a simulated bridge on `session`, returned once the status flows.
pub async fn watch_and_bridge(
    session: &zenoh::Session,
    settings: BridgeSettings,
) -> (StatusWatcher, BridgePeer) {
    let watcher = StatusWatcher::start(session, &keys()).await.unwrap();
    let bridge = BridgePeer::start(session, &keys(), settings).await.unwrap();
    wait_until_up(&watcher).await;
    (watcher, bridge)
}

pub fn keys() -> RobotKeys {
    RobotKeys::new("lwr").unwrap()
}

/// The standard session's practised operator (wave first, no pauses).
pub fn wave() -> SimOperator {
    SimOperator::new(Scenario::default().operator(11, NoviceProfile::expert())).unwrap()
}

/// The practised operator's wave with the deadman held until `end_s`, then the stream's end
/// (`f64::INFINITY`: it never ends).
pub fn wave_until(end_s: f64) -> impl FnMut(f64) -> Stick + Send + 'static {
    let mut sim = wave();
    move |t| match t {
        t if t < end_s => Stick::Sample {
            velocity: sim.sample(t).unwrap().h,
            deadman: true,
        },
        _ => Stick::End,
    }
}

pub fn mode(m: i32) -> v1::Mode {
    v1::Mode::try_from(m).unwrap_or(v1::Mode::Unspecified)
}

pub fn rejections(s: &v1::ControllerStatus) -> BTreeMap<String, u64> {
    s.rejections
        .iter()
        .map(|r| (r.reason.clone(), r.count))
        .collect()
}

/// Waits for the service's status to flow to `watcher` (links up, subscriptions known).
pub async fn wait_until_up(watcher: &StatusWatcher) {
    assert!(watcher
        .wait_for(Duration::from_secs(10), |_| true)
        .await
        .is_some());
    tokio::time::sleep(Duration::from_millis(300)).await;
}

pub fn plan_is_valid_joints(p: &v1::JointPlan) -> bool {
    !p.points.is_empty()
        && p.points.iter().all(|pt| {
            pt.q.len() == 7
                && pt.qd.len() == 7
                && pt.q.iter().chain(&pt.qd).all(|v| v.is_finite())
                && pt.q.iter().all(|q| q.abs() < 3.0)
        })
        && p.points.windows(2).all(|w| w[0].t_s < w[1].t_s)
}

/// The plan has stopped: zero joint velocity at every point, one posture throughout.
pub fn plan_is_stopped(p: &v1::JointPlan) -> bool {
    let first = &p.points[0].q;
    p.points.iter().all(|pt| {
        pt.qd.iter().all(|v| v.abs() < 1e-9)
            && pt.q.iter().zip(first).all(|(a, b)| (a - b).abs() < 1e-9)
    })
}

/// Every message of an MCAP file by topic.
pub fn read_mcap(bytes: &[u8]) -> BTreeMap<String, Vec<Vec<u8>>> {
    assert!(
        proto::recording::is_finished(bytes),
        "the file has its summary: it was closed cleanly"
    );
    let mut by_topic: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for m in proto::recording::read(bytes).unwrap() {
        let m = m.unwrap();
        let want = service::recorder::encoding(m.schema_name().unwrap());
        assert_eq!(
            m.schema_encoding(),
            Some(want.schema_encoding),
            "{:?}",
            m.schema_name()
        );
        by_topic
            .entry(m.topic().to_owned())
            .or_default()
            .push(m.data().to_vec());
    }
    by_topic
}

pub use test_support::build::joystick_bytes as sample;
