//! The operator lease over zenoh, with the real client and the real service on loopback: op-1
//! streams and holds control; op-2 streams too, is refused and is told why (the service's
//! refusal notice, `joystick/not_in_control` "held by op-1", reaches op-2's `watch_refusals`);
//! op-1's session closes (its liveliness token goes) and op-2 takes over — well before the
//! lease timeout, which this test sets to 30 s so that only the token can have ended the lease.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use operator_client::stream::{stream_script, watch_refusals, ClientError, Refusal, StreamReport};
use proto::keys::RobotKeys;
use proto::net::{free_tcp_endpoint, NetConfig};
use service::config::{InputLimits, ServiceConfig};
use service::node::ServiceNode;
use tokio::sync::watch;
use tokio::task::JoinHandle;

const ROBOT: &str = "lease-it";

fn operator(
    session: zenoh::Session,
    id: &str,
) -> (
    JoinHandle<Result<StreamReport, ClientError>>,
    watch::Sender<bool>,
) {
    let (stop_tx, stop_rx) = watch::channel(false);
    let id = id.to_owned();
    let task = tokio::spawn(async move {
        let keys = RobotKeys::new(ROBOT).unwrap();
        stream_script(
            &session,
            &keys,
            &id,
            (30.0, Duration::from_secs(10)),
            stop_rx,
        )
        .await
    });
    (task, stop_tx)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_operator_is_refused_and_told_why_then_takes_over_when_the_first_leaves() {
    let endpoint = free_tcp_endpoint().unwrap();
    let cfg = ServiceConfig {
        robot_id: ROBOT.into(),
        net: NetConfig::listening(&[&endpoint]),
        limits: InputLimits {
            lease_timeout_s: 30.0,
            ..InputLimits::default()
        },
        ..ServiceConfig::default()
    };
    let node = ServiceNode::start(cfg, None).await.unwrap();
    let keys = RobotKeys::new(ROBOT).unwrap();
    let connect = || async {
        zenoh::open(NetConfig::connecting(&[&endpoint]).zenoh_config().unwrap())
            .await
            .unwrap()
    };
    let in_control = |node: &ServiceNode| {
        node.latest_status()
            .map(|s| s.operator_in_control)
            .unwrap_or_default()
    };

    let op1_session = connect().await;
    let (op1, stop1) = operator(op1_session.clone(), "op-1");
    test_support::wait::until("op-1 in control", Duration::from_secs(10), || {
        in_control(&node) == "op-1"
    })
    .await;

    let op2_session = connect().await;
    let refusals: Arc<Mutex<Vec<Refusal>>> = Arc::default();
    let seen = refusals.clone();
    let _watch = watch_refusals(&op2_session, &keys, "op-2", move |r| {
        seen.lock().unwrap().push(r);
    })
    .await
    .unwrap();
    let (op2, stop2) = operator(op2_session.clone(), "op-2");
    let told =
        test_support::wait::until("op-2 told of its refusal", Duration::from_secs(10), || {
            !refusals.lock().unwrap().is_empty()
        })
        .await;
    let first = refusals.lock().unwrap()[0].clone();
    assert_eq!(first.reason, "joystick/not_in_control");
    assert_eq!(first.detail, "held by op-1");
    assert_eq!(first.key, keys.stream(proto::keys::Stream::Joystick));
    assert_eq!(
        first.to_string(),
        "refused by the service: joystick/not_in_control (held by op-1)"
    );
    // Two more seconds of both streaming: op-1 keeps control, op-2 keeps being told (rate
    // limited: about one notice every 0.5 s, not one per refused sample).
    let before = refusals.lock().unwrap().len();
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(in_control(&node), "op-1");
    let notices = refusals.lock().unwrap().len() - before;
    assert!((2..=6).contains(&notices), "{notices} notices in 2 s");

    // op-1's session closes: its token goes, the lease ends at once, op-2 takes over.
    let closed = Instant::now();
    op1_session.close().await.unwrap();
    test_support::wait::until("op-2 in control", Duration::from_secs(10), || {
        in_control(&node) == "op-2"
    })
    .await;
    let takeover = closed.elapsed();
    let takeover_ms = takeover.as_secs_f64() * 1e3;
    println!(
        "op-2 told of its refusal {:.0} ms after it started; {notices} notices in 2 s; \
         took over {takeover_ms:.0} ms after op-1's session closed (lease timeout 30 s)",
        told.as_secs_f64() * 1e3
    );
    assert!(takeover < Duration::from_secs(10));
    let _ = stop1.send(true);
    let _ = op1.await.unwrap();

    let _ = stop2.send(true);
    let report = op2.await.unwrap().unwrap();
    assert!(report.published > 80, "{report:?}");
    let last = node.latest_status().unwrap();
    node.shutdown().await.unwrap();
    let refused: u64 = last
        .rejections
        .iter()
        .filter(|r| r.reason == "joystick/not_in_control")
        .map(|r| r.count)
        .sum();
    assert!(refused > 50, "{:?}", last.rejections);
}
