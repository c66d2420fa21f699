//! The `robot-bridge --sim` binary on zenoh (loopback, a free port): its liveliness token
//! appears, JointPlans published to it make the simulated arm move, and it publishes JointState
//! with the plan echo the service needs for its clock estimate and the board point on the
//! tracker's board, a BridgeStatus with its counters, and each refused plan on `rejected`.
//! On loopback the bridge trusts the development plan key, so the test signs with it; an
//! unsigned plan is refused (`joint_plan/signature`).

mod common;

use std::process::Command;
use std::time::Duration;

use control_core::ik::{BoardFrame, DEMO_BOARD_POSITION, DEMO_BOARD_QUATERNION};
use control_core::lwr::LwrModel;
use proto::keys::{RobotKeys, Stream};
use proto::net::{control_publisher, free_tcp_endpoint, now_s};
use proto::signing::dev_signer;
use proto::v1::{
    BoardPose, BridgeStatus, Header, JointPlan, JointState, Mode, PlaybackPhase, PlaybackReason,
    Pose, Quaternion, RejectedInput, Vec3,
};
use proto::Message;
use robot_bridge::config::BridgeSettings;
use test_support::child::Spawned;
use test_support::net::next;
use test_support::wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;

/// Largest resident set (MB) of a bridge under `--rt-priority`: issue 18's bound. Locking
/// every mapping at once (`mlockall` without `MCL_ONFAULT`) made it 35 MB, its threads' whole
/// stacks included.
const LOCKED_RSS_MAX_MB: f64 = 30.0;

/// `VmLck` and `VmRSS` of process `pid` (kB), from `/proc`.
fn locked_and_resident_kb(pid: u32) -> (u64, u64) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .unwrap_or(0)
    };
    (field("VmLck:"), field("VmRSS:"))
}

/// Under `--rt-priority` the bridge locks its memory as it is touched: when the lock was
/// granted (root or `CAP_IPC_LOCK`), its resident set stays within [`LOCKED_RSS_MAX_MB`].
fn memory_is_locked_on_touch(pid: u32) {
    let (locked, resident) = locked_and_resident_kb(pid);
    println!("bridge VmLck {locked} kB, VmRSS {resident} kB");
    if locked > 0 {
        assert!(
            resident as f64 / 1024.0 <= LOCKED_RSS_MAX_MB,
            "a locked bridge holds {resident} kB"
        );
    }
}

/// A plan as the service sends it: signed for `robot` with the development key.
fn signed(p: &JointPlan, robot: &str) -> Vec<u8> {
    dev_signer().unwrap().sign(robot, p.encode_to_vec())
}

/// The demo board moved 0.1 m along its first axis (which is the base frame's −y).
const SHIFT: f64 = 0.1;

fn board_pose(seq: u64, quaternion: [f64; 4]) -> BoardPose {
    let [x, y, z] = DEMO_BOARD_POSITION;
    let [qw, qx, qy, qz] = quaternion;
    BoardPose {
        header: Some(Header {
            stamp_s: now_s(),
            seq,
            sender: "tracker".into(),
        }),
        pose: Some(Pose {
            position: Some(Vec3 { x, y: y - SHIFT, z }),
            orientation: Some(Quaternion {
                w: qw,
                x: qx,
                y: qy,
                z: qz,
            }),
        }),
        bounds: None,
    }
}

const HOME: [f64; 7] = [0.0, 0.5, 0.0, -1.0, 0.0, 0.5, 0.0];

/// A 1 s plan from `t0`: joint 1 moves from HOME towards HOME + 0.3 rad (smoothly, from rest).
fn plan(seq: u64, t0: f64, epoch: f64) -> JointPlan {
    let q = |t: f64| {
        let s = ((t - epoch) / 2.0).clamp(0.0, 1.0);
        let shape = s * s * (3.0 - 2.0 * s);
        let rate = if (0.0..1.0).contains(&s) {
            6.0 * s * (1.0 - s) / 2.0
        } else {
            0.0
        };
        let mut q = HOME;
        q[0] += 0.3 * shape;
        let mut qd = [0.0; 7];
        qd[0] = 0.3 * rate;
        (q, qd)
    };
    JointPlan {
        header: Some(Header {
            stamp_s: now_s(),
            seq,
            sender: "service".into(),
        }),
        mode: Mode::Shared as i32,
        points: common::points(t0, 26, 0.04, q),
        robot_clock_offset_s: 0.0,
        ..JointPlan::default()
    }
}

/// The test's side of the bridge: the streams it watches and feeds on its own zenoh session
/// (listening; the bridge connects), and the bridge's process.
struct Rig {
    robot: String,
    keys: RobotKeys,
    states: Subscriber<FifoChannelHandler<Sample>>,
    status: Subscriber<FifoChannelHandler<Sample>>,
    rejected: Subscriber<FifoChannelHandler<Sample>>,
    tracker: Publisher<'static>,
    plans: Publisher<'static>,
    bridge: Spawned,
}

impl Rig {
    /// Subscribes, then starts `robot-bridge --sim` for 12 s under `--rt-priority 40` and waits
    /// for its liveliness token.
    async fn start() -> Self {
        let endpoint = free_tcp_endpoint().unwrap();
        let robot = format!("zt{}", std::process::id());
        let keys = RobotKeys::new(&robot).unwrap();
        // Leaked: the publishers borrow it for the rest of the test (the process ends after).
        let session: &'static zenoh::Session =
            Box::leak(Box::new(test_support::net::listening(&endpoint).await));
        let (states, status, rejected) = {
            let sub = |stream| session.declare_subscriber(keys.stream(stream));
            (
                sub(Stream::JointState).await.unwrap(),
                sub(Stream::BridgeStatus).await.unwrap(),
                sub(Stream::Rejected).await.unwrap(),
            )
        };
        let tracker = session
            .declare_publisher(keys.stream(Stream::BoardPose))
            .await
            .unwrap();
        let alive = session
            .liveliness()
            .declare_subscriber(keys.alive("bridge"))
            .history(true)
            .await
            .unwrap();
        let plans = control_publisher(session, keys.stream(Stream::JointPlan))
            .await
            .unwrap();
        let bridge = Spawned::start(
            Command::new(env!("CARGO_BIN_EXE_robot-bridge"))
                .args(["--sim", "--robot-id", &robot, "--connect", &endpoint])
                .args(["--duration-s", "12", "--rt-priority", "40"]),
        );
        tokio::time::timeout(Duration::from_secs(10), alive.recv_async())
            .await
            .expect("liveliness token")
            .unwrap();
        Self {
            robot,
            keys,
            states,
            status,
            rejected,
            tracker,
            plans,
            bridge,
        }
    }

    async fn next_state(&self) -> JointState {
        next(&self.states, Duration::from_secs(2), "joint state").await
    }

    /// The first joint state in command mode.
    async fn command_mode(&self) -> JointState {
        wait::first("command mode", Duration::from_secs(10), || async {
            Some(self.next_state().await).filter(|js| js.fri_state == 2)
        })
        .await
    }

    /// Streams 150 plans at 50 Hz (3 s); their sequence numbers and stamps.
    async fn stream_plans(&self, epoch: f64) -> Vec<(u64, f64)> {
        let mut sent = Vec::new();
        for seq in 1..=150u64 {
            let p = plan(seq, now_s(), epoch);
            self.plans.put(signed(&p, &self.robot)).await.unwrap();
            sent.push((seq, p.header.as_ref().unwrap().stamp_s));
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        sent
    }

    /// Drains the joint states to the newest one (published within the last 10 ms).
    async fn newest_state(&self) -> JointState {
        let mut last = None;
        while let Ok(Ok(s)) =
            tokio::time::timeout(Duration::from_millis(200), self.states.recv_async()).await
        {
            let js: JointState = test_support::net::decode(&s);
            let fresh = js.header.as_ref().unwrap().stamp_s > now_s() - 0.01;
            last = Some(js);
            if fresh {
                break;
            }
        }
        last.expect("joint state after the plans")
    }

    /// The bridge's status once it counts `refusals` refused plans and holds (the last plan
    /// ends 1 s after it was sent).
    async fn holding_status(&self, refusals: u64) -> BridgeStatus {
        wait::first(
            "refusals counted and holding",
            Duration::from_secs(5),
            || async {
                let bs: BridgeStatus =
                    next(&self.status, Duration::from_secs(2), "bridge status").await;
                let counted: u64 = bs
                    .plans
                    .as_ref()
                    .map_or(0, |p| p.rejections.iter().map(|r| r.count).sum());
                (counted >= refusals && bs.phase() == PlaybackPhase::Holding).then_some(bs)
            },
        )
        .await
    }
}

/// Before any tracker, the board point is on the demo board.
fn on_the_demo_board(js: &JointState) {
    let board = js.board.expect("board point");
    let fk = LwrModel::default().fk(&js.q_measured).unwrap();
    let (expected, _) = BoardFrame::demo().board_coordinates(&fk.translation.vector);
    assert!((board.x - expected[0]).abs() < 1e-9 && (board.y - expected[1]).abs() < 1e-9);
}

/// The arm followed the plans, the state echoes the newest of them, the controller's clock
/// advanced with the publication stamps, and the board point is on the tracked board (shifted
/// by SHIFT along e1, base −y, from where the demo board puts it).
fn followed_and_echoed(start: &JointState, last: &JointState, sent: &[(u64, f64)], robot: &str) {
    let controller_s = last.controller_time_s - start.controller_time_s;
    let header = last.header.as_ref().unwrap();
    let published_s = header.stamp_s - start.header.as_ref().unwrap().stamp_s;
    assert!(start.controller_time_s > 0.0, "{}", start.controller_time_s);
    assert!(
        (controller_s - published_s).abs() < 0.1,
        "controller {controller_s} s, published {published_s} s"
    );
    let moved = last.q_measured[0] - start.q_measured[0];
    let echo = last.plan_echo.expect("plan echo");
    let &(_, stamp) = sent
        .iter()
        .find(|(seq, _)| *seq == echo.origin_seq)
        .expect("echo of a sent plan");
    println!(
        "moved {moved:.4} rad (plan 0.3); echo of seq {} received {:.1} ms after its stamp; \
         state published {:.1} ms after the echoed receipt",
        echo.origin_seq,
        (echo.received_s - stamp) * 1e3,
        (header.stamp_s - echo.received_s) * 1e3,
    );
    assert!(
        (moved - 0.3).abs() < 5e-3,
        "the arm followed the plan: {moved}"
    );
    assert_eq!(echo.origin_stamp_s, stamp);
    assert!(echo.origin_seq >= 140, "the newest plan is echoed");
    assert!(echo.received_s >= stamp && echo.received_s <= header.stamp_s);
    assert_eq!(last.q_commanded.len(), 7);
    assert_eq!(header.sender, robot);
    let board = last.board.expect("board point");
    let fk = LwrModel::default().fk(&last.q_measured).unwrap();
    let (on_demo, _) = BoardFrame::demo().board_coordinates(&fk.translation.vector);
    assert!(
        (board.x - (on_demo[0] - SHIFT)).abs() < 1e-9 && (board.y - on_demo[1]).abs() < 1e-9,
        "{board:?} vs demo {on_demo:?}"
    );
}

/// Three bad plans, a NaN, one that ended long ago and an unsigned one, are each published as
/// refused, with their reasons and the stale one's payload; the unsigned one, refused on
/// arrival (no signature trailer), by its size alone and possibly ahead of the other two,
/// which the FRI thread refuses; then a megabyte of junk, longer than any plan can be, by its
/// size alone.
async fn bad_plans_are_published_as_refused(rig: &Rig, epoch: f64) {
    let mut nan = plan(151, now_s(), epoch);
    nan.points[3].q[2] = f64::NAN;
    rig.plans.put(signed(&nan, &rig.robot)).await.unwrap();
    let stale_bytes = signed(&plan(152, now_s() - 100.0, epoch), &rig.robot);
    rig.plans.put(stale_bytes.clone()).await.unwrap();
    let unsigned = plan(153, now_s(), epoch).encode_to_vec();
    let unsigned_len = unsigned.len() as u64;
    rig.plans.put(unsigned).await.unwrap();
    let mut refused: Vec<RejectedInput> = Vec::new();
    for _ in 0..3 {
        refused.push(next(&rig.rejected, Duration::from_secs(2), "refused plans").await);
    }
    let reasons: Vec<&str> = refused.iter().map(|r| r.reason.as_str()).collect();
    let in_order: Vec<&str> = reasons
        .iter()
        .copied()
        .filter(|&r| r != "joint_plan/signature")
        .collect();
    assert_eq!(
        in_order,
        ["joint_plan/non_finite", "joint_plan/stale"],
        "{reasons:?}"
    );
    let by_reason = |why: &str| refused.iter().find(|r| r.reason == why);
    let r = by_reason("joint_plan/signature").expect("the unsigned plan refused");
    assert_eq!((r.payload.len(), r.payload_size), (0, unsigned_len));
    let r = by_reason("joint_plan/stale").expect("the stale plan refused");
    assert_eq!(r.key, rig.keys.stream(Stream::JointPlan));
    assert_eq!(
        (r.payload.clone(), r.payload_size),
        (stale_bytes.clone(), stale_bytes.len() as u64)
    );
    assert_eq!(r.origin_sender, "service");
    assert_eq!(r.header.as_ref().unwrap().sender, rig.robot);

    let junk = vec![0x7a; 1 << 20];
    rig.plans.put(junk).await.unwrap();
    let r: RejectedInput = next(&rig.rejected, Duration::from_secs(2), "the junk refused").await;
    assert_eq!(r.reason, "joint_plan/length");
    assert_eq!((r.payload.len(), r.payload_size), (0, 1 << 20));
}

/// The bridge's status counts all of it: plans, FRI answers, commanded cycles, board poses.
fn status_counts_everything(bs: &BridgeStatus, robot: &str) {
    println!("bridge status: {bs:?}");
    assert_eq!(bs.header.as_ref().unwrap().sender, robot);
    assert!(bs.link_up && bs.fri_state == 2 && bs.commanding && bs.krl_ack);
    assert_eq!(bs.reason(), PlaybackReason::PlanEnded);
    let plans = bs.plans.as_ref().unwrap();
    assert!(plans.accepted >= 140);
    assert_eq!(plans.dropped_inbox_full, 0);
    let length = plans
        .rejections
        .iter()
        .find(|r| r.reason == "joint_plan/length");
    assert_eq!(length.map(|r| r.count), Some(1), "{:?}", plans.rejections);
    let fri = bs.fri.as_ref().unwrap();
    assert!(fri.answers > 1000 && fri.answers == fri.measurements);
    assert!(fri.dropped.is_empty());
    assert!(bs.safety.as_ref().unwrap().commanded_cycles > 1000);
    assert!(bs.latency.as_ref().unwrap().count == fri.answers);
    let sim = bs.sim.as_ref().expect("simulated controller statistics");
    assert!(sim.cycles > 1000);
    assert_eq!((bs.board_poses_accepted, bs.board_poses_rejected), (1, 1));
}

#[tokio::test(flavor = "multi_thread")]
async fn plans_on_zenoh_move_the_simulated_arm_and_joint_state_echoes_them() {
    let rig = Rig::start().await;
    let start = rig.command_mode().await;
    assert_eq!(start.q_measured.len(), 7);
    assert!((start.q_measured[0] - HOME[0]).abs() < 1e-3);
    on_the_demo_board(&start);

    // A tracker moves the board; a pose with a non-unit quaternion is refused.
    for (seq, q) in [(1, DEMO_BOARD_QUATERNION), (2, [0.9, 0.0, 0.0, 0.0])] {
        let pose = board_pose(seq, q).encode_to_vec();
        rig.tracker.put(pose).await.unwrap();
    }

    let epoch = now_s();
    let sent = rig.stream_plans(epoch).await;
    let last = rig.newest_state().await;
    followed_and_echoed(&start, &last, &sent, &rig.robot);
    bad_plans_are_published_as_refused(&rig, epoch).await;
    status_counts_everything(&rig.holding_status(3).await, &rig.robot);
    memory_is_locked_on_touch(rig.bridge.id());

    // It stops by itself (--duration-s), gracefully.
    let (code, err) = rig.bridge.wait(Duration::from_secs(20)).await;
    assert!(code.success(), "{err}");
    println!("{}", err.lines().last().unwrap_or(""));
}

#[test]
fn bad_arguments_are_clear_errors() {
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_robot-bridge"))
            .args(args)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = run(&[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--fri") && err.contains("--sim"), "{err}");
    let (code, err) = run(&["--sim", "--fri", "127.0.0.1:1"]);
    assert_eq!(code, Some(2), "{err}");
    let (code, err) = run(&["--fri", "not-an-address"]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("ADDR:PORT") || err.contains("invalid"),
        "{err}"
    );
    let (code, err) = run(&["--sim", "--krl", "int:16:1:0"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("int:INDEX:REQUEST:IDLE"), "{err}");
    let (code, err) = run(&["--sim", "--cycle-ms", "0.5"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--cycle-ms"), "{err}");
    let (code, err) = run(&["--sim", "--robot-id", "a/b"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("robot id"), "{err}");
    let (code, err) = run(&["--sim", "--connect", "nonsense"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("zenoh"), "{err}");
    // Beyond loopback the development key is not trusted: a key must be given.
    let (code, err) = run(&["--sim", "--connect", "tcp/192.0.2.1:7447"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--plan-key"), "{err}");
    let (code, err) = run(&["--sim", "--plan-key", "/nonexistent.pem"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("/nonexistent.pem"), "{err}");
}

#[test]
fn the_configuration_is_a_file_the_flags_override_and_print_config_prints() {
    let dir = std::env::temp_dir().join(format!("bridge-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_robot-bridge"))
            .args(args)
            .output()
            .unwrap();
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        (out.status.code(), text(&out.stdout), text(&out.stderr))
    };
    // The defaults print to a file that parses back to the same settings.
    let (code, defaults, err) = run(&["print-config"]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(
        BridgeSettings::from_toml(&defaults).unwrap(),
        BridgeSettings::default()
    );
    // A file, then a flag over it.
    let file = dir.join("bridge.toml");
    std::fs::write(
        &file,
        "[fri]\ncycle_ms = 4.0\nlead_cycles = 3.0\n[safety.limits]\nvel = [1,1,1,1,1,1,1]\n",
    )
    .unwrap();
    let path = file.to_str().unwrap();
    let (code, out, err) = run(&["--config", path, "--cycle-ms", "5", "print-config"]);
    assert_eq!(code, Some(0), "{err}");
    let s = BridgeSettings::from_toml(&out).unwrap();
    assert_eq!((s.fri.cycle_ms, s.fri.lead_cycles), (5.0, 3.0));
    assert_eq!(s.safety.limits.vel, [1.0; 7]);
    // A file that loosens a limit, or names an unknown field, stops the bridge with the field.
    for (text, what) in [
        (
            "[safety.limits]\nvel = [9,1,1,1,1,1,1]\n",
            "safety.limits.vel[0]",
        ),
        ("[fri]\ncycle = 2\n", "unknown field `cycle`"),
    ] {
        std::fs::write(&file, text).unwrap();
        let (code, _, err) = run(&["--sim", "--config", path]);
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains(what) && err.contains(path), "{err}");
    }
    let (code, _, err) = run(&["--sim", "--config", "/nonexistent.toml"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("/nonexistent.toml"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bridge_with_only_a_zenoh_file_runs_as_the_file_says_and_needs_a_plan_key() {
    let dir = std::env::temp_dir().join(format!("bridge-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bridge.json5");
    std::fs::write(
        &file,
        r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7621"] } }"#,
    )
    .unwrap();
    let public = dir.join("service.pub.pem");
    std::fs::write(&public, dev_signer().unwrap().public_key().to_pem()).unwrap();
    let check = |extra: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_robot-bridge"))
            .args(["--sim", "--check", "--zenoh-config", file.to_str().unwrap()])
            .args(extra)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
        )
    };
    // The documented deployment: the file's mode and endpoints, exactly; listening nowhere.
    let (code, out) = check(&["--plan-key", public.to_str().unwrap()]);
    println!("{out}");
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("mode          client (from File)"), "{out}");
    assert!(out.contains("listen        nowhere (from File)"), "{out}");
    assert!(
        out.contains(r#"connect       ["tcp/127.0.0.1:7621"] (from File)"#),
        "{out}"
    );
    assert!(!out.contains("override"), "{out}");
    assert!(out.contains("plan signing  on"), "{out}");
    // A flag the user typed overrides the file, and says so.
    let (code, out) = check(&["--plan-key", public.to_str().unwrap(), "--mode", "peer"]);
    assert_eq!(code, Some(0), "{out}");
    assert!(
        out.contains("override      mode `peer` (explicit) replaces the zenoh file's `client`"),
        "{out}"
    );
    // Deployed (a zenoh file) without a plan key: refused.
    let (code, out) = check(&[]);
    assert_eq!(code, Some(2), "{out}");
    assert!(
        out.contains("plan signing  REFUSED") && out.contains("--plan-key"),
        "{out}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
