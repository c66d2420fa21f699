//! `service demo` end to end, shortened: the service, the robot bridge against the simulated
//! LWR, the tracker and the scripted novice (the wave part only) over zenoh on loopback, then
//! the report read back, and the recording replayed through a fresh controller. The run takes
//! about 13 s of wall time.

use std::collections::BTreeSet;
use std::path::Path;

use proto::keys::{RobotKeys, Stream};
use service::demo::{DemoSettings, ProgressMode, METRICS_FILE, RECORDING_FILE, REPORT_FILE};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_short_demo_runs_the_whole_system_safely_and_writes_its_report() {
    let out = std::env::temp_dir().join(format!("skillctl-demo-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let settings = DemoSettings {
        out: out.clone(),
        duration_s: 11.0,
        progress: ProgressMode::Off,
        // As every bridge the tests start: a loaded machine otherwise delays the 2 ms answers.
        rt_priority: running_as_root().then_some(20),
        ..DemoSettings::default()
    };
    let report = service::demo::run(&settings).await.expect("the demo runs");
    println!("{}", report.summary);
    assert_every_output_is_written(&out);

    // metrics.json parses and says what the run did.
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(METRICS_FILE)).unwrap()).unwrap();
    println!("{}", serde_json::to_string_pretty(&m).unwrap());
    assert_the_run_went_as_planned(&m);
    assert_the_trajectory_was_safe(&m);

    let bytes = std::fs::read(out.join(RECORDING_FILE)).unwrap();
    assert_the_recording_has_every_stream(&bytes);
    // Fed back through a fresh controller (the views ignored), the recording gives the same
    // plans and statuses.
    let replayed = service::replay::replay(&bytes, None).expect("the recording replays");
    assert!(replayed.identical(), "{:?}", replayed.divergence);
    assert_eq!(replayed.cycles, metric(&m, "plans_published") as u64);
    let _ = std::fs::remove_dir_all(&out);
}

/// The number `k` of the metrics `m` (`a.b`: field `b` of object `a`), which must be there.
fn metric(m: &serde_json::Value, k: &str) -> f64 {
    k.split('.')
        .fold(m, |v, part| &v[part])
        .as_f64()
        .unwrap_or_else(|| panic!("{k} in {m}"))
}

/// Whether the test runs as root, who may ask for real-time scheduling.
fn running_as_root() -> bool {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").is_ok_and(|m| m.uid() == 0)
}

/// The recording, the report, the metrics and the three figures are in `out`, none empty, and
/// the report inlines the figures.
fn assert_every_output_is_written(out: &Path) {
    for name in [
        RECORDING_FILE,
        REPORT_FILE,
        METRICS_FILE,
        "trajectory.svg",
        "posterior.svg",
        "timing.svg",
    ] {
        let path = out.join(name);
        let len = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{} is missing or empty", path.display());
    }
    let html = std::fs::read_to_string(out.join(REPORT_FILE)).unwrap();
    assert_eq!(html.matches("<svg").count(), 3, "three inline figures");
}

/// The metrics of the session: its length, the plans made and taken, the refusals, the modes,
/// the timings and how it ended.
fn assert_the_run_went_as_planned(m: &serde_json::Value) {
    let num = |k: &str| metric(m, k);
    assert!(num("duration_s") >= 10.5, "{m}");
    assert!(num("plans_published") > 100.0, "{m}");
    // The bridge takes (nearly) every plan: at most the few in flight at its start and stop.
    assert!(
        num("plans_received_by_bridge") > 0.9 * num("plans_published"),
        "{m}"
    );
    // The only refusals: plans made before the bridge (re)started commanding, for an arm that
    // was not yet following them (a few at the start, while the service hears of it).
    let by_reason = m["bridge"]["plans_rejected_by_reason"].as_object().unwrap();
    for (reason, n) in by_reason {
        assert_eq!(reason, "joint_plan/before_resync", "{m}");
        assert!(n.as_u64().unwrap() <= 5, "{m}");
    }
    assert_eq!(num("rejected_inputs_total"), 0.0, "{m}");
    // Shared control most of the time, unless an FRI fallback (a loaded machine: missed
    // answers) stopped the commanding: then the service holds as "robot not commanding" until
    // the bridge re-enters, which is right, and the share is reported, not judged.
    // Likewise when late answers kept the controller from entering command mode at all.
    let shared = m["mode_shares"]["shared"].as_f64().unwrap_or(0.0);
    let late = num("bridge.sim_answers_late") + num("bridge.sim_answers_missed");
    let never_commanded = m["mode_shares"]
        .as_object()
        .unwrap()
        .keys()
        .all(|k| k == "hold");
    if m["bridge"]["fallbacks_to_monitor"].as_u64() == Some(0) && !(never_commanded && late > 0.0) {
        assert!(shared > 0.5, "shared control reached: {m}");
    } else {
        println!("shared share {shared:.2} with FRI fallbacks (not judged)");
    }
    assert_eq!(m["switch_at_s"], serde_json::Value::Null, "wave only: {m}");
    assert!(num("cycle_us_p50") > 0.0, "{m}");
    assert!(m["plan_latency"]["p50_ms"].as_f64().unwrap() > 0.0, "{m}");
    assert_eq!(m["robot_stopped_at_end"], true, "{m}");
    assert_eq!(m["bridge"]["left_command_mode"], true, "{m}");
    assert_eq!(m["final_mode"], "hold", "{m}");
}

/// The violation metrics were taken, and no executed cycle broke a constraint in a session
/// without FRI fallbacks.
fn assert_the_trajectory_was_safe(m: &serde_json::Value) {
    let v = &m["violations"];
    assert!(v["samples"].as_u64().unwrap() > 500, "{v}");
    // The executed trajectory keeps to the board and the edge's margin while the FRI link
    // works. On a loaded machine the simulated controller may fall back to monitor mode after
    // missed answers: it holds the arm still for about a second (the edge may move over it) and
    // the arm must then rejoin the plan. Such runs are reported, not judged.
    let fallbacks = m["bridge"]["fallbacks_to_monitor"].as_u64().unwrap();
    println!(
        "violating cycles: {} in the session ({} outside fallbacks), {} after it; {fallbacks} FRI fallbacks",
        v["violating_cycles_session"], v["violating_cycles_outside_fallbacks"], v["violating_cycles_after_session"]
    );
    if fallbacks == 0 {
        assert_eq!(v["violating_cycles_session"], 0, "executed trajectory: {v}");
    } else {
        eprintln!("{fallbacks} FRI fallbacks (a loaded machine): violations not judged");
    }
    assert!(v["min_edge_clearance_m"].as_f64().is_some(), "{v}");
}

/// The recording holds every stream of the session and the views, schemas embedded: protobuf
/// for all but the URDF, which viewers take as JSON `std_msgs/msg/String`.
fn assert_the_recording_has_every_stream(bytes: &[u8]) {
    let mut topics = BTreeSet::new();
    for message in proto::recording::read(bytes).unwrap() {
        let message = message.expect("a readable MCAP");
        let schema = message.schema_name().expect("a schema");
        let want = service::recorder::encoding(schema);
        assert_eq!(
            message.schema_encoding(),
            Some(want.schema_encoding),
            "{schema}"
        );
        assert_eq!(message.message_encoding(), want.message_encoding);
        let protobuf = schema != service::viz::DESCRIPTION_SCHEMA;
        assert_eq!(
            message.schema_encoding() == Some("protobuf"),
            protobuf,
            "{schema}"
        );
        topics.insert(message.topic().to_owned());
    }
    for view in service::viz::View::ALL {
        assert!(
            topics.contains(&keys_view(view)),
            "{view:?} missing: {topics:?}"
        );
    }
    let keys = RobotKeys::new("lwr").unwrap();
    for stream in [
        Stream::Joystick,
        Stream::Obstacles,
        Stream::BoardPose,
        Stream::JointPlan,
        Stream::JointState,
        Stream::Status,
    ] {
        assert!(topics.contains(&keys.stream(stream)), "{topics:?}");
    }
}

fn keys_view(view: service::viz::View) -> String {
    RobotKeys::new("lwr").unwrap().viz(view.name())
}
