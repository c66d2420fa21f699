//! The golden replay: a checked-in recording of `service demo` (4 s: the wave in shared
//! control around the moving edge, the holds before and after) fed back through today's
//! controller gives the recorded plans and statuses, every one. It fails when the controller's
//! behaviour changes; when that change is meant, record a new golden session and say so in the
//! commit:
//!
//! ```text
//! cargo run --release -p service -- demo --duration 4 --out /tmp/golden --quiet
//! cp /tmp/golden/session.mcap service/tests/data/golden-session.mcap
//! ```
//!
//! The library only (no zenoh): this is what `service replay` runs.

use service::replay::{replay, ReplayError};

const GOLDEN: &[u8] = include_bytes!("data/golden-session.mcap");

#[test]
fn the_golden_session_replays_identically() {
    let report = replay(GOLDEN, None).expect("the golden session replays");
    print!("{}", service::replay::render(&report));
    assert!(report.identical(), "{:?}", report.divergence);
    assert!(report.cycles > 300, "{} cycles", report.cycles);
    assert!(report.inputs > 1000, "{} inputs", report.inputs);
    assert!(report.config_changes.is_empty());
    assert_eq!(report.recorded, report.replayed);
    // The session holds what a replay must get right: shared control and active constraints.
    assert!(report.recorded.modes.get("shared").copied().unwrap_or(0) > 100);
    assert!(!report.recorded.constraint_cycles.is_empty());
    assert_eq!(report.board_deviation.max, 0.0);
}

#[test]
fn another_configuration_diverges_and_says_what_changed() {
    let report = replay(GOLDEN, Some("assist = \"minimal_intervention\"\n")).unwrap();
    let text = service::replay::render(&report);
    print!("{text}");
    assert_eq!(report.config_changes, ["assist", "mpc.assist"]);
    // The first difference may be in the plan's mode or in the status's recognition fields
    // (a minimal-intervention cycle reports no posterior), whichever the comparison meets first.
    let d = report.divergence.as_ref().expect("a divergence");
    assert!(
        d.what.contains("recorded") && d.what.contains("replayed"),
        "{d:?}"
    );
    assert_eq!(report.replayed.modes.get("shared"), None);
    assert!(report.replayed.modes["minimal_intervention"] > 100);
    assert!(report.board_deviation.mean() > 0.0);
    assert!(text.contains("what changed"), "{text}");
    // A change that keeps the mode shows up in the plans just the same.
    let window = replay(GOLDEN, Some("[mpc.estimation]\nwindow = 1.0\n")).unwrap();
    assert!(!window.identical());
    assert_eq!(window.config_changes, ["mpc.estimation.window"]);
}

#[test]
fn damaged_and_foreign_recordings_are_errors_not_panics() {
    assert!(matches!(
        replay(b"not an mcap", None),
        Err(ReplayError::Recording(_))
    ));
    // Cut anywhere, the file either replays a prefix or is refused; it never panics.
    for cut in [100, 4096, GOLDEN.len() / 3, GOLDEN.len() - 10] {
        let _ = replay(&GOLDEN[..cut], None);
    }
    // A readable MCAP without a journal.
    let mut buf = std::io::Cursor::new(Vec::new());
    let mut rec = service::recorder::recorder(&mut buf).unwrap();
    rec.record(&service::recorder::Record {
        topic: "skillctl/lwr/joystick".into(),
        message_name: "skillctl.v1.JoystickSample",
        log_time_ns: 1,
        publish_time_ns: 1,
        data: Vec::new(),
    })
    .unwrap();
    rec.finish().unwrap();
    assert_eq!(
        replay(buf.get_ref(), None),
        Err(ReplayError::NoJournal),
        "no journal"
    );
    // An override that is not a configuration.
    assert!(matches!(
        replay(GOLDEN, Some("rate_hz = \"fast\"")),
        Err(ReplayError::Config(_))
    ));
}
