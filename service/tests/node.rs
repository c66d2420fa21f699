//! `service run` over real zenoh sessions on loopback (multicast off, explicit endpoints from
//! `free_tcp_endpoint()`), with the simulated operator and bridge of `service::peers`.
//!
//! The tests run one at a time (`SERIAL`): each starts a service whose loop must keep its rate
//! on a shared 2-core machine, and timing margins are generous. Nothing asserts wall-clock speed.

use std::collections::BTreeMap;
use std::time::Duration;

use proto::keys::Stream;
use proto::net::{free_tcp_endpoint, now_s, NetConfig};
use proto::v1;
use proto::Message;
use service::peers::{
    put_control, BridgeSettings, Execution, OperatorPeer, OperatorSettings, PlanReceipt,
    StatusWatcher, Stick,
};
use service::relay::DelayRelay;
use test_support::build::header;

mod common;
use common::*;

/// Statuses as the watcher received them: (the machine's clock at receipt, status).
type Statuses = [(f64, v1::ControllerStatus)];

/// Whether `t` lies in `window` (s after `start`; the end excluded).
fn within(t: f64, start: f64, window: (f64, f64)) -> bool {
    t >= start + window.0 && t < start + window.1
}

#[tokio::test(flavor = "multi_thread")]
async fn samples_in_plans_out_then_the_deadman_and_a_stopped_stream_hold() {
    let _serial = SERIAL.lock().await;
    let (node, endpoint) = start_node(50.0, None).await;
    let (op_session, bridge_session) = (peer(&endpoint).await, peer(&endpoint).await);
    let (watcher, bridge) = watch_and_bridge(&bridge_session, BridgeSettings::default()).await;
    assert_alive_and_answering(&bridge_session).await;

    let settings = OperatorSettings::default();
    let operator = OperatorPeer::start(&op_session, &keys(), settings, deadman_script())
        .await
        .unwrap();
    let start = now_s();
    tokio::time::sleep(Duration::from_secs_f64(6.8)).await;
    let sent = operator.stop();
    let (plans, _) = bridge.stop();
    let statuses = watcher.all();
    node.shutdown().await.unwrap();

    assert!(sent.len() > 250, "{}", sent.len());
    assert!(plans.iter().all(|r| plan_is_valid_joints(&r.plan)));
    assert_warm_up_then_shared(&plans, start);
    assert_shared_statuses_name_the_wave(&statuses, start);
    // Deadman released: hold plans that come to a stop.
    assert_statuses_hold(&statuses, start, (4.5, 5.0), "deadman released");
    // Stream stopped: hold for stale input, stopped.
    assert_statuses_hold(&statuses, start, (6.2, 6.8), "input stale");
    for window in [(4.7, 5.0), (6.5, 6.8)] {
        assert_held_plans_are_stopped(&plans, start, window);
    }
    let _ = op_session.close().await;
    let _ = bridge_session.close().await;
}

/// The node's liveliness token is up, and a query answers with its config and status (holding
/// for want of input).
async fn assert_alive_and_answering(session: &zenoh::Session) {
    let alive = session
        .liveliness()
        .get(keys().alive("service"))
        .await
        .unwrap();
    assert!(alive.recv_async().await.is_ok(), "liveliness token");
    let replies = session.get(keys().query()).await.unwrap();
    let reply = replies.recv_async().await.unwrap();
    let body: serde_json::Value =
        serde_json::from_slice(&reply.result().unwrap().payload().to_bytes()).unwrap();
    assert_eq!(body["config"]["robot_id"], "lwr");
    assert_eq!(body["config"]["rate_hz"], 50.0);
    assert_eq!(body["status"]["mode"], "hold");
    assert_eq!(body["status"]["hold_reason"], "no input");
}

/// 0–4 s: the wave with the deadman held; 4–5 s: released; 5–5.6 s: held; then silence, and the
/// stream's end at 7 s.
fn deadman_script() -> impl FnMut(f64) -> Stick + Send + 'static {
    let mut sim = wave();
    move |t| {
        let h = sim.sample(t).unwrap().h;
        match t {
            t if t < 4.0 => Stick::Sample {
                velocity: h,
                deadman: true,
            },
            t if t < 5.0 => Stick::Sample {
                velocity: h,
                deadman: false,
            },
            t if t < 5.6 => Stick::Sample {
                velocity: h,
                deadman: true,
            },
            t if t < 7.0 => Stick::Silent,
            _ => Stick::End,
        }
    }
}

/// While streaming (0–4 s): warm-up (minimal intervention or direct) first, then shared control.
fn assert_warm_up_then_shared(plans: &[PlanReceipt], start: f64) {
    let streaming: Vec<v1::Mode> = plans
        .iter()
        .filter(|r| within(r.wall_s, start, (0.0, 4.0)))
        .map(|r| mode(r.plan.mode))
        .collect();
    let first_active = streaming
        .iter()
        .position(|m| *m != v1::Mode::Hold)
        .expect("active plans while streaming");
    assert!(matches!(
        streaming[first_active],
        v1::Mode::MinimalIntervention | v1::Mode::Direct
    ));
    let shared = streaming.iter().filter(|m| **m == v1::Mode::Shared).count();
    assert!(shared > 50, "{shared} shared plans of {}", streaming.len());
}

/// Status names the skill in shared control, the wave most often, and op-1 is in control late
/// in the streaming (2.5–4 s).
fn assert_shared_statuses_name_the_wave(statuses: &Statuses, start: f64) {
    let mut chosen: BTreeMap<String, usize> = BTreeMap::new();
    for (_, s) in statuses
        .iter()
        .filter(|(_, s)| mode(s.mode) == v1::Mode::Shared)
    {
        assert!(["line", "wave", "cycloid"].contains(&s.chosen_skill.as_str()));
        *chosen.entry(s.chosen_skill.clone()).or_default() += 1;
    }
    let top = chosen.iter().max_by_key(|e| e.1).map(|e| e.0.clone());
    assert_eq!(top.as_deref(), Some("wave"), "{chosen:?}");
    assert!(statuses
        .iter()
        .filter(|(t, _)| within(*t, start, (2.5, 4.0)))
        .all(|(_, s)| s.operator_in_control == "op-1"));
}

/// Some statuses arrived in `window`, and every one of them holds for `reason`.
fn assert_statuses_hold(statuses: &Statuses, start: f64, window: (f64, f64), reason: &str) {
    let held: Vec<_> = statuses
        .iter()
        .filter(|(t, _)| within(*t, start, window))
        .collect();
    assert!(!held.is_empty(), "{window:?}");
    assert!(
        held.iter()
            .all(|(_, s)| mode(s.mode) == v1::Mode::Hold && s.hold_reason == reason),
        "{reason}"
    );
}

/// Some plans arrived in `window`, all of them hold plans that have stopped.
fn assert_held_plans_are_stopped(plans: &[PlanReceipt], start: f64, window: (f64, f64)) {
    let held: Vec<_> = plans
        .iter()
        .filter(|r| within(r.wall_s, start, window))
        .collect();
    assert!(!held.is_empty());
    assert!(held.iter().all(|r| mode(r.plan.mode) == v1::Mode::Hold));
    for r in held.iter().filter(|r| !plan_is_stopped(&r.plan)) {
        report_unstopped(r, start);
    }
    assert!(held.iter().all(|r| plan_is_stopped(&r.plan)), "{window:?}");
}

/// Prints how far a plan that should have stopped still moves (for the failure's diagnosis).
fn report_unstopped(r: &PlanReceipt, start: f64) {
    let p = &r.plan;
    let qd = p
        .points
        .iter()
        .flat_map(|pt| pt.qd.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let dq = p
        .points
        .iter()
        .flat_map(|pt| pt.q.iter().zip(&p.points[0].q).map(|(a, b)| (a - b).abs()))
        .fold(0.0f64, f64::max);
    eprintln!(
        "not stopped at {:.3}: seq {:?} max qd {qd:e} max dq {dq:e} board {:?} .. {:?}",
        r.wall_s - start,
        p.header.as_ref().map(|h| h.seq),
        p.points[0].board,
        p.points.last().unwrap().board
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn the_loop_runs_at_500_hz_with_shared_control() {
    let _serial = SERIAL.lock().await;
    let rate = 500.0;
    let (node, endpoint) = start_node(rate, None).await;
    let s = peer(&endpoint).await;
    let (watcher, bridge) = watch_and_bridge(&s, BridgeSettings::default()).await;
    let settings = OperatorSettings {
        rate_hz: rate,
        ..OperatorSettings::default()
    };
    let operator = OperatorPeer::start(&s, &keys(), settings, wave_until(f64::INFINITY))
        .await
        .unwrap();
    let (t0, seq0) = (now_s(), watcher.latest().unwrap().header.unwrap().seq);
    tokio::time::sleep(Duration::from_secs(3)).await;
    let (t1, seq1) = (now_s(), watcher.latest().unwrap().header.unwrap().seq);
    operator.stop();
    let (plans, _) = bridge.stop();
    let summary = node.shutdown().await.unwrap();
    let _ = s.close().await;
    let observed = (seq1 - seq0) as f64 / (t1 - t0);
    let shared = plans
        .iter()
        .filter(|r| mode(r.plan.mode) == v1::Mode::Shared)
        .count();
    eprintln!(
        "500 Hz: {observed:.0} cycles/s observed, {} cycles and {} overruns in the run, {shared} shared plans of {}",
        summary.cycles, summary.overruns, plans.len()
    );
    // Generous: a loaded 2-core machine skips deadlines now and then (counted as overruns).
    assert!(
        observed > 0.5 * rate && observed < 1.05 * rate,
        "{observed}"
    );
    assert!(shared > 200, "{shared}");
    assert!(plans.iter().all(|r| plan_is_valid_joints(&r.plan)));
}

#[tokio::test(flavor = "multi_thread")]
async fn bad_inputs_are_rejected_and_counted_and_a_flood_does_not_slow_the_loop() {
    let _serial = SERIAL.lock().await;
    let rate = 50.0;
    let (node, endpoint) = start_node(rate, None).await;
    let s = peer(&endpoint).await;
    let watcher = StatusWatcher::start(&s, &keys()).await.unwrap();
    wait_until_up(&watcher).await;
    put_bad_joystick_samples(&s).await;
    put_bad_tracker_inputs(&s);
    assert_every_bad_input_is_counted(&watcher).await;

    let before = watcher.latest().unwrap();
    let t0 = now_s();
    let sent = flood_with_garbage(&s).await;
    let t1 = now_s();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let after = watcher.latest().unwrap();
    let during_flood = watcher
        .all()
        .into_iter()
        .filter(|(t, _)| *t >= t0 && *t <= t1)
        .count();
    node.shutdown().await.unwrap();

    let cycles = after.header.as_ref().unwrap().seq - before.header.as_ref().unwrap().seq;
    let elapsed = t1 - t0 + 0.3;
    let observed_rate = cycles as f64 / elapsed;
    eprintln!(
        "flood: {sent} garbage messages in {:.2} s; status seq advanced {cycles} in {elapsed:.2} s ({observed_rate:.1} Hz); {during_flood} statuses received during the flood",
        t1 - t0
    );
    assert!(
        observed_rate > 0.7 * rate && observed_rate < 1.2 * rate,
        "{observed_rate}"
    );
    assert_the_flood_was_refused(&after, sent);
}

/// Puts one good joystick sample, then one of each kind of bad one, 30 ms apart.
async fn put_bad_joystick_samples(s: &zenoh::Session) {
    let joystick = keys().stream(Stream::Joystick);
    let put = |bytes: Vec<u8>| put_control(s, &joystick, bytes).unwrap();
    let pause = || tokio::time::sleep(Duration::from_millis(30));
    // One good sample first: the sender is known, its clock aligned.
    put(sample("op", 10, now_s(), [0.05, 0.0]));
    pause().await;
    put(vec![0xde, 0xad, 0xbe, 0xef, 0x01]);
    pause().await;
    // A megabyte, longer than any sample can be: refused on its length, uncopied.
    put(vec![0x0a; 1 << 20]);
    pause().await;
    // Non-finite, duplicate, out of order, stale, from the future, too fast: (seq, stamp's
    // offset from now, velocity).
    for (seq, offset_s, h) in [
        (11, 0.0, [f64::NAN, 0.0]),
        (10, 0.0, [0.05, 0.0]),
        (9, 0.0, [0.05, 0.0]),
        (12, -30.0, [0.05, 0.0]),
        (13, 30.0, [0.05, 0.0]),
        (14, 0.0, [5.0, 0.0]),
    ] {
        put(sample("op", seq, now_s() + offset_s, h));
        pause().await;
    }
}

/// Puts the tracker's bad inputs: a zero-length segment and a non-unit board quaternion.
fn put_bad_tracker_inputs(s: &zenoh::Session) {
    let obstacles = v1::ObstacleUpdate {
        header: header("tracker", 1, now_s()),
        obstacles: vec![v1::Obstacle {
            id: 1,
            shape: Some(v1::obstacle::Shape::Segment(v1::Segment {
                a: Some(v1::Vec2 { x: 0.1, y: 0.1 }),
                b: Some(v1::Vec2 { x: 0.1, y: 0.1 }),
                side: 1,
                ..Default::default()
            })),
        }],
    };
    put_control(
        s,
        &keys().stream(Stream::Obstacles),
        obstacles.encode_to_vec(),
    )
    .unwrap();
    let pose = v1::BoardPose {
        header: header("tracker", 1, now_s()),
        pose: Some(v1::Pose {
            position: Some(v1::Vec3::default()),
            orientation: Some(v1::Quaternion {
                w: 2.0,
                ..Default::default()
            }),
        }),
        bounds: None,
    };
    put_control(s, &keys().stream(Stream::BoardPose), pose.encode_to_vec()).unwrap();
}

/// Within 3 s the status counts each bad input once under its reason, and nothing holds for
/// the tracker, which was never accepted.
async fn assert_every_bad_input_is_counted(watcher: &StatusWatcher) {
    let counted = watcher
        .wait_for(Duration::from_secs(3), |st| {
            let r = rejections(st);
            r.len() >= 10
        })
        .await
        .expect("every bad input counted");
    let r = rejections(&counted);
    for (reason, n) in [
        ("joystick/decode", 1),
        ("joystick/too_large", 1),
        ("joystick/non_finite", 1),
        ("joystick/duplicate", 1),
        ("joystick/out_of_order", 1),
        ("joystick/stale", 1),
        ("joystick/future", 1),
        ("joystick/too_fast", 1),
        ("obstacles/zero_length", 1),
        ("board_pose/non_unit_quaternion", 1),
    ] {
        assert_eq!(r.get(reason), Some(&n), "{reason}: {r:?}");
    }
    // The tracker was never accepted, so nothing holds for it.
    assert_ne!(counted.hold_reason, "obstacles stale");
}

/// A 10 kHz flood of garbage joystick payloads for 2 s: 10 messages every millisecond, from a
/// thread of its own. Returns how many were put.
async fn flood_with_garbage(s: &zenoh::Session) -> u64 {
    let flood_session = s.clone();
    let flood = std::thread::spawn(move || {
        let key = keys().stream(Stream::Joystick);
        let start = std::time::Instant::now();
        let mut sent = 0u64;
        for ms in 0..2000u64 {
            let due = start + Duration::from_millis(ms);
            if let Some(wait) = due.checked_duration_since(std::time::Instant::now()) {
                std::thread::sleep(wait);
            }
            for _ in 0..10 {
                let _ = put_control(&flood_session, &key, vec![0xff; 24]);
                sent += 1;
            }
        }
        sent
    });
    tokio::task::spawn_blocking(move || flood.join().unwrap())
        .await
        .unwrap()
}

/// More than half of the `sent` garbage was refused as undecodable or dropped by a full queue
/// (beside the one garbage sample before the flood), and no more than was sent.
fn assert_the_flood_was_refused(after: &v1::ControllerStatus, sent: u64) {
    let r = rejections(after);
    let garbage = r.get("joystick/decode").copied().unwrap_or(0) - 1
        + r.get("joystick/queue_full").copied().unwrap_or(0);
    eprintln!("flood: rejected as garbage or dropped by a full queue: {garbage} of {sent}: {r:?}");
    assert!(garbage as f64 > 0.5 * sent as f64, "{garbage} of {sent}");
    assert!(garbage <= sent);
}

#[tokio::test(flavor = "multi_thread")]
async fn delays_of_100_ms_each_way_are_estimated_and_the_plans_cover_the_lead() {
    let _serial = SERIAL.lock().await;
    let (node, endpoint) = start_node(50.0, None).await;
    // Operator and bridge are clients behind their own delaying TCP relays (100 ms each way),
    // with clocks 3.7 s ahead and 2.1 s behind the service's.
    let delay = Duration::from_millis(100);
    let op_relay = DelayRelay::start(&free_tcp_endpoint().unwrap(), &endpoint, delay).unwrap();
    let robot_relay = DelayRelay::start(&free_tcp_endpoint().unwrap(), &endpoint, delay).unwrap();
    let op_session = client_session(op_relay.endpoint()).await;
    let bridge_session = client_session(robot_relay.endpoint()).await;
    let (op_offset, robot_offset) = (3.7, -2.1);
    let bridge_settings = BridgeSettings {
        clock_offset_s: robot_offset,
        ..BridgeSettings::default()
    };
    let (_watcher, bridge) = watch_and_bridge(&bridge_session, bridge_settings).await;
    let settings = OperatorSettings {
        clock_offset_s: op_offset,
        ..OperatorSettings::default()
    };
    let operator = OperatorPeer::start(&op_session, &keys(), settings, wave_until(6.0))
        .await
        .unwrap();
    let start = now_s();
    tokio::time::sleep(Duration::from_secs_f64(6.0)).await;
    let status = node.latest_status().unwrap();
    operator.stop();
    let (_, executions) = bridge.stop();
    node.shutdown().await.unwrap();

    assert_delays_and_offsets_are_estimated(&status, op_offset, robot_offset);
    // Once the robot clock is known (the first second), every control tick of the bridge finds
    // its time inside the plan it executes: never past the end (it would hold), never before
    // the start.
    let settled: Vec<_> = executions
        .iter()
        .filter(|e| e.robot_s - robot_offset > start + 2.0)
        .collect();
    assert!(settled.len() > 300, "{}", settled.len());
    assert_ticks_fall_inside_their_plans(&settled);
    assert_no_gross_step_between_ticks(&settled);
    let _ = op_session.close().await;
    let _ = bridge_session.close().await;
    drop((op_relay, robot_relay));
}

/// A session in client mode connecting to `endpoint`.
async fn client_session(endpoint: &str) -> zenoh::Session {
    session(NetConfig {
        mode: Some("client".into()),
        ..NetConfig::connecting(&[endpoint])
    })
    .await
}

/// Both links' delays (0.1 s) and clock offsets are estimated within 10 ms, the lead covers
/// them within the horizon, and the service is not holding.
fn assert_delays_and_offsets_are_estimated(
    status: &v1::ControllerStatus,
    op_offset: f64,
    robot_offset: f64,
) {
    let op = status.operator.unwrap();
    let robot = status.robot.unwrap();
    eprintln!(
        "operator: delay {:.2} ms offset {:+.4} s ({} echoes); robot: delay {:.2} ms offset {:+.4} s ({} echoes); lead {:.1} ms",
        1e3 * op.delay_s, op.clock_offset_s, op.samples,
        1e3 * robot.delay_s, robot.clock_offset_s, robot.samples, 1e3 * status.lead_s
    );
    assert!(op.samples > 10 && robot.samples > 10);
    assert!((op.delay_s - 0.1).abs() < 0.01, "{op:?}");
    assert!((robot.delay_s - 0.1).abs() < 0.01, "{robot:?}");
    assert!((op.clock_offset_s - op_offset).abs() < 0.01, "{op:?}");
    assert!(
        (robot.clock_offset_s - robot_offset).abs() < 0.01,
        "{robot:?}"
    );
    assert!(
        status.lead_s > 0.22 && status.lead_s < 0.3,
        "{}",
        status.lead_s
    );
    assert!(!status.lead_exceeds_horizon);
    assert_ne!(mode(status.mode), v1::Mode::Hold, "{}", status.hold_reason);
}

/// Every settled tick's plan time lies between its plan's first and last point.
fn assert_ticks_fall_inside_their_plans(settled: &[&Execution]) {
    let outside: Vec<_> = settled
        .iter()
        .filter(|e| e.plan_s < e.plan_first_s || e.plan_s > e.plan_last_s)
        .collect();
    let margin_to_end = settled
        .iter()
        .map(|e| e.plan_last_s - e.plan_s)
        .fold(f64::INFINITY, f64::min);
    let since_start = settled
        .iter()
        .map(|e| e.plan_s - e.plan_first_s)
        .fold(0.0, f64::max);
    eprintln!(
        "executed {} ticks: {} outside their plan; plan time used up to {:.0} ms after its start, at least {:.0} ms of plan left",
        settled.len(), outside.len(), 1e3 * since_start, 1e3 * margin_to_end
    );
    assert!(outside.is_empty(), "{:?}", outside.first());
}

/// No joint steps 0.25 rad or more between consecutive settled ticks.
fn assert_no_gross_step_between_ticks(settled: &[&Execution]) {
    // Between plans the executed motion may step: each plan starts where the last one was at
    // its own start t_c, but the robot is already a lead (~0.22 s) further on, where consecutive
    // plans can differ (e.g. when the identifier switches skills). Reported; only a gross step
    // (a time-mapping error) fails.
    let (step, at) = settled
        .windows(2)
        .map(|w| {
            let dq = w[0].q.iter().zip(&w[1].q).map(|(a, b)| (a - b).abs());
            (dq.fold(0.0, f64::max), w)
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap();
    let board = (at[0].board[0] - at[1].board[0]).hypot(at[0].board[1] - at[1].board[1]);
    let same_plan = settled
        .windows(2)
        .filter(|w| w[0].plan_seq == w[1].plan_seq)
        .map(|w| (w[0].board[0] - w[1].board[0]).hypot(w[0].board[1] - w[1].board[1]))
        .fold(0.0, f64::max);
    eprintln!(
        "largest step between 10 ms ticks: {step:.4} rad ({:.1} mm on the board) at a switch from plan {} to {}; largest step within one plan: {:.1} mm",
        1e3 * board, at[0].plan_seq, at[1].plan_seq, 1e3 * same_plan
    );
    assert!(step < 0.25, "{step}");
}

#[tokio::test(flavor = "multi_thread")]
async fn the_recording_holds_every_input_accepted_or_not_and_every_output() {
    let _serial = SERIAL.lock().await;
    let dir = std::env::temp_dir().join(format!("svc-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("session.mcap");
    let (node, endpoint) = start_node(100.0, Some(path.clone())).await;
    let s = peer(&endpoint).await;
    let (_watcher, bridge) = watch_and_bridge(&s, BridgeSettings::default()).await;
    let operator = OperatorPeer::start(&s, &keys(), OperatorSettings::default(), wave_until(1.5))
        .await
        .unwrap();
    let joystick = keys().stream(Stream::Joystick);
    let garbage = vec![0x42u8, 0x00, 0xff, 0x17];
    for _ in 0..5 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        put_control(&s, &joystick, garbage.clone()).unwrap();
    }
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let sent = operator.stop();
    let _ = bridge.stop();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let summary = node.shutdown().await.unwrap();
    let _ = s.close().await;

    let by_topic = read_mcap(&std::fs::read(&path).unwrap());
    let count = |topic: &str| by_topic.get(topic).map_or(0, Vec::len) as u64;
    let k = keys();
    let rejected_topic = service::node::rejected_topic(&k);
    let inputs: u64 = service::node::INPUTS
        .iter()
        .map(|s| count(&k.stream(*s)))
        .sum();
    eprintln!(
        "recording: {:?}",
        by_topic
            .iter()
            .map(|(t, m)| (t.clone(), m.len()))
            .collect::<Vec<_>>()
    );
    assert_eq!(inputs, summary.inputs_accepted);
    assert_eq!(count(&rejected_topic), summary.inputs_rejected);
    assert_eq!(count(&k.stream(Stream::JointPlan)), summary.cycles);
    assert_eq!(count(&k.stream(Stream::Status)), summary.cycles);
    assert_eq!(
        by_topic.values().map(Vec::len).sum::<usize>() as u64,
        summary.recorded
    );
    // Every operator sample is there, in order, and so is every garbage payload, whole.
    let recorded_seqs: Vec<u64> = by_topic[&joystick]
        .iter()
        .map(|b| {
            v1::JoystickSample::decode(&b[..])
                .unwrap()
                .header
                .unwrap()
                .seq
        })
        .collect();
    let sent_seqs: Vec<u64> = sent.iter().map(|s| s.seq).collect();
    assert_eq!(recorded_seqs, sent_seqs);
    let refused: Vec<v1::RejectedInput> = by_topic[&rejected_topic]
        .iter()
        .map(|b| v1::RejectedInput::decode(&b[..]).unwrap())
        .collect();
    let garbage_seen = refused
        .iter()
        .filter(|r| r.payload == garbage && r.reason == "joystick/decode" && r.key == joystick)
        .count();
    assert_eq!(garbage_seen, 5);
    assert!(by_topic[&k.stream(Stream::JointState)].len() > 100);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread")]
async fn the_binary_refuses_a_bad_config_and_closes_its_recording_on_sigterm() {
    let _serial = SERIAL.lock().await;
    let exe = env!("CARGO_BIN_EXE_service");
    let dir = std::env::temp_dir().join(format!("svc-bin-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[limits]\nmax_past_s = -1.0\n").unwrap();
    let out = std::process::Command::new(exe)
        .args(["run", "--config"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("limits.max_past_s"), "{stderr}");

    let endpoint = free_tcp_endpoint().unwrap();
    let good = dir.join("good.toml");
    std::fs::write(&good, format!("[net]\nlisten = [\"{endpoint}\"]\n")).unwrap();
    let recording = dir.join("run.mcap");
    let mut child = std::process::Command::new(exe)
        .args(["run", "--config"])
        .arg(&good)
        .arg("--record")
        .arg(&recording)
        .env("RUST_LOG", "warn")
        .spawn()
        .unwrap();
    let s = peer(&endpoint).await;
    let watcher = StatusWatcher::start(&s, &keys()).await.unwrap();
    wait_until_up(&watcher).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let status = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let exit = tokio::task::spawn_blocking(move || child.wait())
        .await
        .unwrap()
        .unwrap();
    assert!(exit.success(), "{exit:?}");
    let received = watcher.all().len();
    let _ = s.close().await;
    let by_topic = read_mcap(&std::fs::read(&recording).unwrap());
    let statuses = by_topic[&keys().stream(Stream::Status)].len();
    assert!(
        statuses >= received,
        "{statuses} recorded, {received} received"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
