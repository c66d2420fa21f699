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
