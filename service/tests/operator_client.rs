//! The operator client against the real service over zenoh on loopback: a scripted novice's
//! samples take the service from hold through the warm-up into shared control, and none of
//! them is rejected. (Moved from operator-client/tests, which no longer depends on the service.)

use std::time::Duration;

use operator_client::stream::stream_script;
use proto::keys::RobotKeys;
use proto::net::{free_tcp_endpoint, NetConfig};
use proto::v1::Mode;
use service::config::ServiceConfig;
use service::node::ServiceNode;
use tokio::sync::watch;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scripted_operator_drives_the_real_service_into_shared_control() {
    let endpoint = free_tcp_endpoint().unwrap();
    let robot = "opclient-it";
    let cfg = ServiceConfig {
        robot_id: robot.into(),
        net: NetConfig::listening(&[&endpoint]),
        ..ServiceConfig::default()
    };
    let node = ServiceNode::start(cfg, None).await.unwrap();

    let client = test_support::net::connecting(&endpoint).await;
    let keys = RobotKeys::new(robot).unwrap();
    let stream = tokio::spawn(async move {
        let (_stop_tx, stop_rx) = watch::channel(false);
        let script = (6.0, Duration::from_secs(10));
        stream_script(&client, &keys, "op1", script, stop_rx)
            .await
            .unwrap()
    });

    // Watch the service's status while the operator streams.
    let mut modes = Vec::new();
    let mut skills = Vec::new();
    while !stream.is_finished() {
        if let Some(status) = node.latest_status() {
            modes.push(status.mode);
            skills.push(status.chosen_skill.clone());
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let report = stream.await.unwrap();
    let last = node.latest_status().expect("the service publishes status");
    node.shutdown().await.unwrap();

    assert!(report.published >= 250, "{report:?}");
    assert!(
        modes.contains(&(Mode::Shared as i32)),
        "the service reached shared control: {modes:?}"
    );
    assert!(skills.iter().any(|s| s == "wave"), "{skills:?}");
    let rejected_joystick: u64 = last
        .rejections
        .iter()
        .filter(|r| r.reason.starts_with("joystick/"))
        .map(|r| r.count)
        .sum();
    assert_eq!(rejected_joystick, 0, "{:?}", last.rejections);
}
