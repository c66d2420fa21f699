use super::trace::{judge, stream_start};
use operator_client::tracker::TrackerScene;

#[test]
fn the_stream_start_ignores_skipped_grid_points() {
    // seq 1..=4 at 50 Hz from t = 10, the third sample skipped a grid point (late).
    let stamps = [(10.0005, 1), (10.0204, 2), (10.0603, 3), (10.0802, 4)];
    let t0 = stream_start(stamps.into_iter(), 50.0).unwrap();
    assert!((t0 - 10.0004).abs() < 1e-9, "{t0}");
}

#[test]
fn the_world_judges_the_board_and_the_edge() {
    let scene = TrackerScene::default();
    // Centre of the board, edge far left: fine.
    let (v, edge, board) = judge(&scene, [0.0, 0.0], 0.0);
    assert_eq!(v, 0.0);
    assert!(edge.unwrap() > 0.1 && board.unwrap() > 0.1);
    // Off the board on the right.
    let (v, _, board) = judge(&scene, [0.4, 0.0], 0.0);
    assert!(v > 0.1 && board.unwrap() < 0.0);
    // Left of the edge (behind it) at the start of its sweep.
    let x0 = scene.scenario.edge_sweep.0;
    let (v, edge, _) = judge(&scene, [x0 - 0.02, 0.0], 0.0);
    assert!(v > 0.02 && edge.unwrap() < 0.0);
}

#[test]
fn a_session_lost_to_late_fri_answers_says_how_to_keep_them_in_time() {
    use super::{timing_hint, BridgeFigures};
    use std::collections::BTreeMap;
    let shares = |modes: &[&str]| -> BTreeMap<String, f64> {
        modes
            .iter()
            .map(|m| (m.to_string(), 1.0 / modes.len() as f64))
            .collect()
    };
    let late = BridgeFigures {
        sim_cycles: 5000,
        sim_answers_late: 40,
        sim_answers_missed: 18,
        ..BridgeFigures::default()
    };
    // Never in command mode: only hold.
    let hint = timing_hint(&late, &shares(&["hold"]), None).expect("a hint");
    assert!(hint.contains("never entered command mode") && hint.contains("58 of its 5000"));
    assert!(hint.contains("--rt-priority"), "{hint}");
    // Fell back during the session.
    let fell = BridgeFigures {
        fallbacks_to_monitor: 2,
        ..late.clone()
    };
    let hint = timing_hint(&fell, &shares(&["hold", "shared"]), None).expect("a hint");
    assert!(hint.contains("fell back to monitor mode 2 times"), "{hint}");
    let once = BridgeFigures {
        fallbacks_to_monitor: 1,
        ..late.clone()
    };
    let hint = timing_hint(&once, &shares(&["hold", "shared"]), None).expect("a hint");
    assert!(hint.contains("fell back to monitor mode once"), "{hint}");
    // No hint: real-time asked for, no late answers, or late answers that cost nothing.
    assert_eq!(timing_hint(&fell, &shares(&["hold"]), Some(20)), None);
    let on_time = BridgeFigures {
        sim_cycles: 5000,
        ..BridgeFigures::default()
    };
    assert_eq!(timing_hint(&on_time, &shares(&["hold"]), None), None);
    assert_eq!(timing_hint(&late, &shares(&["hold", "shared"]), None), None);
}
