//! The client's streams over zenoh on loopback: the script source's JoystickSamples arrive in
//! order with valid headers and echo the newest status; the tracker's BoardPose and
//! ObstacleUpdate are valid; a replay keeps the recorded timing.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use operator_client::replay::{load_csv, ReplaySource};
use operator_client::script::{ScriptConfig, ScriptSource};
use operator_client::stream::{stream_commands, stream_tracker, StreamOptions, TrackerOptions};
use operator_client::tracker::TrackerScene;
use proto::keys::{RobotKeys, Stream};
use proto::net::{control_publisher, now_s};
use proto::v1::{
    obstacle::Shape, BoardPose, ControllerStatus, Header, JoystickSample, ObstacleUpdate,
};
use proto::Message;
use simulation::scenario::Scenario;
use test_support::net::{collect, pair};
use tokio::sync::watch;

fn check_headers<'a>(headers: impl Iterator<Item = &'a Header>, sender: &str, t_start: f64) {
    let mut last: Option<&Header> = None;
    for h in headers {
        assert_eq!(h.sender, sender);
        assert!(h.stamp_s.is_finite() && h.stamp_s >= t_start && h.stamp_s <= now_s());
        if let Some(prev) = last {
            assert!(h.seq > prev.seq, "in order: {} after {}", h.seq, prev.seq);
            assert!(h.stamp_s >= prev.stamp_s);
        } else {
            assert_eq!(h.seq, 1, "first message of the stream");
        }
        last = Some(h);
    }
}

/// The "service" publishes a status at 20 Hz for 2 s, which the client must echo; the headers
/// it sent.
fn publish_statuses(
    service: &zenoh::Session,
    keys: &RobotKeys,
) -> (tokio::task::JoinHandle<()>, Arc<Mutex<Vec<Header>>>) {
    let sent_status: Arc<Mutex<Vec<Header>>> = Arc::default();
    let sent_in = sent_status.clone();
    let (status_session, status_key) = (service.clone(), keys.stream(Stream::Status));
    let task = tokio::spawn(async move {
        let status_pub = control_publisher(&status_session, status_key)
            .await
            .unwrap();
        for seq in 1..=40u64 {
            let h = Header {
                stamp_s: now_s(),
                seq,
                sender: "service".into(),
            };
            sent_in.lock().unwrap().push(h.clone());
            let s = ControllerStatus {
                header: Some(h),
                ..Default::default()
            };
            status_pub.put(s.encode_to_vec()).await.unwrap();
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    (task, sent_status)
}

/// Halfway through the stream (0.7 s), the "service" asks who is alive.
fn liveliness_halfway(
    service: &zenoh::Session,
    keys: &RobotKeys,
) -> tokio::task::JoinHandle<Vec<String>> {
    let service_in = service.clone();
    let alive_any = keys.alive_any();
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(700)).await;
        let replies = service_in.liveliness().get(alive_any).await.unwrap();
        let mut alive = Vec::new();
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result() {
                alive.push(s.key_expr().to_string());
            }
        }
        alive
    })
}

/// Every sample received is one published, unchanged, in range, with the deadman held.
fn received_what_was_published(got: &[JoystickSample], published: &[JoystickSample]) {
    for s in got {
        let same = published
            .iter()
            .find(|p| p.header == s.header)
            .expect("received what was published");
        assert_eq!(same, s);
        let v = s.velocity.unwrap();
        assert!(v.x.is_finite() && v.y.is_finite() && v.x.abs() <= 0.6 && v.y.abs() <= 0.6);
        assert!(s.deadman);
    }
}

/// Most samples echo a status; the echoes name statuses that were sent, in order, with receive
/// times after their stamps.
fn echoes_name_sent_statuses(got: &[JoystickSample], sent: &[Header]) {
    let echoed: Vec<_> = got.iter().filter_map(|s| s.status_echo).collect();
    assert!(echoed.len() > got.len() / 2, "{} echoes", echoed.len());
    for e in &echoed {
        let h = sent
            .iter()
            .find(|h| h.seq == e.origin_seq)
            .expect("a sent status");
        assert_eq!(h.stamp_s, e.origin_stamp_s);
        assert!(e.received_s >= e.origin_stamp_s);
    }
    assert!(echoed
        .windows(2)
        .all(|w| w[1].origin_seq >= w[0].origin_seq));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_script_source_streams_ordered_samples_that_echo_the_status() {
    let (service, client, _) = pair().await;
    let keys = RobotKeys::new("loop1").unwrap();
    let (got, _sub) = collect::<JoystickSample>(&service, keys.stream(Stream::Joystick)).await;
    let (status_task, sent_status) = publish_statuses(&service, &keys);

    let config = ScriptConfig {
        duration_s: Some(1.5),
        ..ScriptConfig::default()
    };
    let mut source = ScriptSource::new(&config).unwrap();
    let options = StreamOptions {
        operator_id: "op1".into(),
        wait_for_subscriber: Some(Duration::from_secs(10)),
    };
    let (_stop_tx, stop_rx) = watch::channel(false);
    let published: Arc<Mutex<Vec<JoystickSample>>> = Arc::default();
    let published_in = published.clone();
    let mut on_sample =
        move |s: &JoystickSample, _: String| published_in.lock().unwrap().push(s.clone());
    let alive_task = liveliness_halfway(&service, &keys);
    let t_start = now_s();
    let report = stream_commands(
        &client,
        &keys,
        &options,
        &mut source,
        stop_rx,
        &mut on_sample,
    )
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    status_task.abort();

    let got = got.lock().unwrap().clone();
    let published = published.lock().unwrap().clone();
    assert_eq!(report.published as usize, published.len());
    assert!(published.len() >= 50, "{} published", published.len());
    // Loopback with the Drop QoS: allow a few losses under load, never reordering.
    assert!(
        got.len() + 5 >= published.len(),
        "{} of {}",
        got.len(),
        published.len()
    );
    check_headers(
        got.iter().map(|s| s.header.as_ref().unwrap()),
        "op1",
        t_start,
    );
    received_what_was_published(&got, &published);
    echoes_name_sent_statuses(&got, &sent_status.lock().unwrap());
    let alive = alive_task.await.unwrap();
    assert!(alive.contains(&keys.alive("operator-op1")), "{alive:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_tracker_publishes_valid_board_poses_and_moving_edges() {
    let (service, client, _) = pair().await;
    let keys = RobotKeys::new("loop2").unwrap();
    let (poses, _s1) = collect::<BoardPose>(&service, keys.stream(Stream::BoardPose)).await;
    let (updates, _s2) = collect::<ObstacleUpdate>(&service, keys.stream(Stream::Obstacles)).await;
    let scene = TrackerScene::default();
    let options = TrackerOptions {
        duration_s: Some(1.0),
        wait_for_subscriber: Some(Duration::from_secs(10)),
        ..TrackerOptions::default()
    };
    let (_stop_tx, stop_rx) = watch::channel(false);
    let t_start = now_s();
    let report = stream_tracker(&client, &keys, &scene, &options, stop_rx, &mut |_| {})
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(
        report.ticks >= 90,
        "{} ticks in 1 s at 100 Hz",
        report.ticks
    );

    let poses = poses.lock().unwrap().clone();
    let updates = updates.lock().unwrap().clone();
    assert!(poses.len() as u64 + 5 >= report.ticks && updates.len() as u64 + 5 >= report.ticks);
    check_headers(
        poses.iter().map(|p| p.header.as_ref().unwrap()),
        "tracker",
        t_start,
    );
    check_headers(
        updates.iter().map(|u| u.header.as_ref().unwrap()),
        "tracker",
        t_start,
    );
    let board = Scenario::default().board();
    for p in &poses {
        let q = p.pose.unwrap().orientation.unwrap();
        assert!(((q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z) - 1.0).abs() < 1e-9);
        let b = p.bounds.unwrap();
        assert_eq!([b.min.unwrap().x, b.min.unwrap().y], board.min);
        assert_eq!([b.max.unwrap().x, b.max.unwrap().y], board.max);
    }
    // In the first second the edge sweeps right from x = -0.4 at (0.28 m / 6 s).
    let sc = Scenario::default();
    let speed = (sc.edge_sweep.1 - sc.edge_sweep.0) / (0.5 * sc.edge_period_s);
    let mut last_x = f64::NEG_INFINITY;
    for u in &updates {
        assert_eq!(u.obstacles.len(), 1);
        let Some(Shape::Segment(s)) = &u.obstacles[0].shape else {
            panic!("a segment")
        };
        let (a, b, v) = (s.a.unwrap(), s.b.unwrap(), s.velocity.unwrap());
        assert_eq!(a.x, b.x, "a vertical edge");
        assert!(a.x >= sc.edge_sweep.0 && a.x <= sc.edge_sweep.0 + 1.5 * speed);
        assert!(a.x >= last_x, "moving right");
        last_x = a.x;
        assert!((v.x - speed).abs() < 1e-12 && v.y == 0.0);
        assert_eq!(s.side, -1);
        assert_eq!(s.margin, sc.edge_margin);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replay_keeps_the_recorded_gaps() {
    let (service, client, _) = pair().await;
    let keys = RobotKeys::new("loop3").unwrap();
    let (got, _sub) = collect::<JoystickSample>(&service, keys.stream(Stream::Joystick)).await;
    // Irregular gaps: 20 ms, a 250 ms pause, bursts of equal times.
    let mut csv = String::from("t_s,vx,vy,deadman\n");
    let mut t = 500.0;
    let mut times = Vec::new();
    for k in 0..40 {
        t += match k % 10 {
            0 if k > 0 => 0.25,
            5 => 0.0,
            _ => 0.02,
        };
        times.push(t - 500.0);
        csv.push_str(&format!(
            "{t},{},{},1\n",
            0.001 * k as f64,
            -0.001 * k as f64
        ));
    }
    let samples = load_csv(csv.as_bytes()).unwrap();
    let mut source = ReplaySource::new(samples, "test.csv".into());
    let options = StreamOptions {
        operator_id: "replayer".into(),
        wait_for_subscriber: Some(Duration::from_secs(10)),
    };
    let (_stop_tx, stop_rx) = watch::channel(false);
    let report = stream_commands(
        &client,
        &keys,
        &options,
        &mut source,
        stop_rx,
        &mut |_, _| {},
    )
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(report.published, 40);
    let got = got.lock().unwrap().clone();
    assert!(got.len() >= 35, "{} of 40", got.len());
    let first = got[0].header.as_ref().unwrap();
    let first_k = (first.seq - 1) as usize;
    let mut errors = Vec::new();
    for s in &got {
        let h = s.header.as_ref().unwrap();
        let k = (h.seq - 1) as usize;
        // Values as recorded, re-stamped with the gaps as recorded. Publications are never
        // early and rarely more than a few ms late, but a loaded 2-core machine can hold a
        // thread for tens of ms: bound every sample loosely and the typical one tightly.
        assert_eq!(s.velocity.unwrap().x, 0.001 * k as f64);
        let recorded = times[k] - times[first_k];
        let replayed = h.stamp_s - first.stamp_s;
        assert!(
            (replayed - recorded).abs() < 0.15,
            "sample {k}: {replayed} vs {recorded}"
        );
        errors.push((replayed - recorded).abs());
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    assert!(median < 0.01, "median timing error {median} s");
    assert!(report.elapsed_s >= times[39] - times[0] - 1e-3);
}
