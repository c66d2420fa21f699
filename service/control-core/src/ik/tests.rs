use super::step::damped_normal_solve;
use super::*;
use crate::lwr::{Jacobian, DEFAULT_POSITION_MARGIN};
use crate::testing::with;
use nalgebra::{Matrix3, Matrix6, Quaternion, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn solver() -> IkSolver {
    IkSolver::new(LwrModel::default(), IkConfig::default()).unwrap()
}

/// A boustrophedon grid over the whole demo board, edges included (`n1` columns, `n2` rows).
fn board_grid(n1: usize, n2: usize) -> Vec<[f64; 2]> {
    let [h1, h2] = DEMO_BOARD_HALF_EXTENTS;
    let mut points = Vec::with_capacity(n1 * n2);
    for j in 0..n2 {
        let x2 = -h2 + 2.0 * h2 * j as f64 / (n2 - 1) as f64;
        for i in 0..n1 {
            let i = if j % 2 == 0 { i } else { n1 - 1 - i };
            points.push([-h1 + 2.0 * h1 * i as f64 / (n1 - 1) as f64, x2]);
        }
    }
    points
}

/// The same grid walked column by column.
fn board_grid_by_columns(n1: usize, n2: usize) -> Vec<[f64; 2]> {
    let rows = board_grid(n2, n1);
    let scale = [
        DEMO_BOARD_HALF_EXTENTS[0] / DEMO_BOARD_HALF_EXTENTS[1],
        DEMO_BOARD_HALF_EXTENTS[1] / DEMO_BOARD_HALF_EXTENTS[0],
    ];
    rows.iter()
        .map(|p| [p[1] * scale[0], p[0] * scale[1]])
        .collect()
}

fn smallest_singular_value(j: &Jacobian) -> f64 {
    (j * j.transpose())
        .symmetric_eigenvalues()
        .min()
        .max(0.0)
        .sqrt()
}

/// Independent check of a solution: public FK against the target, and the strict limit box.
fn assert_reaches(q: &[f64; N_JOINTS], target: &Isometry3<f64>, what: &str) {
    let pose = LwrModel::default().fk(q).unwrap();
    let dp = (pose.translation.vector - target.translation.vector).norm();
    let dr = pose.rotation.angle_to(&target.rotation);
    assert!(dp < 1e-4, "{what}: position error {dp} m");
    assert!(dr < 1e-4, "{what}: orientation error {dr} rad");
    assert!(
        JointLimits::conservative().within_position_limits(q, DEFAULT_POSITION_MARGIN),
        "{what}: {q:?} outside the limits minus the margin"
    );
}

#[test]
fn demo_board_axes_and_tool_targets() {
    let f = BoardFrame::demo();
    assert_eq!(
        f,
        BoardFrame::from_pose(DEMO_BOARD_POSITION, DEMO_BOARD_QUATERNION).unwrap()
    );
    assert!((f.e1() - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-15);
    assert!((f.e2() - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-15);
    assert!((f.normal() - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-15);
    let x = [0.12, -0.07];
    let t = f.tool_target(x, 0.05).unwrap();
    let expected = f.origin() + 0.12 * f.e1() - 0.07 * f.e2() + 0.05 * f.normal();
    assert!((t.translation.vector - expected).norm() < 1e-15);
    // Tool axis against the normal, tool x along e1, right-handed.
    assert!((t.rotation * Vector3::z() + f.normal()).norm() < 1e-15);
    assert!((t.rotation * Vector3::x() - f.e1()).norm() < 1e-15);
    let (back, height) = f.board_coordinates(&t.translation.vector);
    assert!((back[0] - x[0]).abs() < 1e-15 && (back[1] - x[1]).abs() < 1e-15);
    assert!((height - 0.05).abs() < 1e-15);
    // The preferred posture serves the board's centre.
    let centre = f.tool_target([0.0, 0.0], DEMO_STANDOFF).unwrap();
    let pose = LwrModel::default().fk(&DEMO_PREFERRED_POSTURE).unwrap();
    assert!((pose.translation.vector - centre.translation.vector).norm() < 1e-4);
    assert!(pose.rotation.angle_to(&centre.rotation) < 1e-3);
}

#[test]
fn board_frame_checks_the_quaternion() {
    let p = [0.5, 0.1, 0.2];
    let slightly_off = BoardFrame::from_pose(p, [1.0005, 0.0, 0.0, 0.0]).unwrap();
    assert!((slightly_off.rotation().coords.norm() - 1.0).abs() < 1e-15);
    match BoardFrame::from_pose(p, [0.0, 0.0, 0.0, 1.01]) {
        Err(CoreError::NonUnitQuaternion { norm }) => assert!((norm - 1.01).abs() < 1e-12),
        other => panic!("expected NonUnitQuaternion, got {other:?}"),
    }
    assert!(matches!(
        BoardFrame::from_pose(p, [0.0; 4]),
        Err(CoreError::NonUnitQuaternion { .. })
    ));
    assert!(matches!(
        BoardFrame::from_pose(p, [f64::NAN, 0.0, 0.0, 0.0]),
        Err(CoreError::NonFinite { .. })
    ));
    assert!(matches!(
        BoardFrame::from_pose([0.0, f64::INFINITY, 0.0], [1.0, 0.0, 0.0, 0.0]),
        Err(CoreError::NonFinite { .. })
    ));
    let f = BoardFrame::demo();
    assert!(matches!(
        f.tool_target([f64::NAN, 0.0], 0.05),
        Err(CoreError::NonFinite { .. })
    ));
    assert!(matches!(
        f.tool_target([0.0, 0.0], f64::NAN),
        Err(CoreError::NonFinite { .. })
    ));
}

#[test]
fn config_is_validated() {
    IkConfig::default().validate().unwrap();
    let bad = [
        with(|c: &mut IkConfig| c.damping = 0.0),
        with(|c: &mut IkConfig| c.damping = f64::NAN),
        with(|c: &mut IkConfig| c.max_iterations = 0),
        with(|c: &mut IkConfig| c.position_tolerance = 1e-2),
        with(|c: &mut IkConfig| c.orientation_tolerance = -1.0),
        with(|c: &mut IkConfig| c.nullspace_gain = 2.0),
        with(|c: &mut IkConfig| c.limit_margin = -0.1),
        with(|c: &mut IkConfig| c.limit_zone = 0.0),
        with(|c: &mut IkConfig| c.max_step = f64::INFINITY),
        with(|c: &mut IkConfig| c.max_nullspace_step = 0.5),
    ];
    for cfg in bad {
        assert!(cfg.validate().is_err(), "{cfg:?}");
        assert!(IkSolver::new(LwrModel::default(), cfg).is_err());
    }
    let mut beyond = IkConfig::default();
    beyond.preferred_posture[3] = 119.8f64.to_radians();
    assert!(matches!(
        beyond.validate(),
        Err(CoreError::InvalidConfig(_))
    ));
    beyond.preferred_posture[3] = f64::NAN;
    assert!(matches!(
        beyond.validate(),
        Err(CoreError::NonFinite { .. })
    ));
}

/// The whole board, streamed row by row and column by column (2 cm steps) from the preferred
/// posture: every point reached, inside the limits, and no jumps between neighbours.
#[test]
fn demo_board_streams_reach_every_point() {
    let s = solver();
    let f = BoardFrame::demo();
    let limits = JointLimits::conservative();
    for (name, points) in [
        ("rows", board_grid(31, 21)),
        ("columns", board_grid_by_columns(31, 21)),
    ] {
        let mut q = DEMO_PREFERRED_POSTURE;
        let (mut headroom, mut sigma, mut a5, mut worst_jump) =
            (f64::INFINITY, f64::INFINITY, f64::INFINITY, 0.0f64);
        let (mut iterations, mut most_iterations) = (0, 0);
        for (k, x) in points.iter().enumerate() {
            let target = f.tool_target(*x, DEMO_STANDOFF).unwrap();
            let sol = s.solve(&target, &q).unwrap();
            assert_reaches(&sol.q, &target, &format!("{name} point {k} {x:?}"));
            assert!(sol.position_error <= s.config().position_tolerance);
            assert!(sol.orientation_error <= s.config().orientation_tolerance);
            if k > 0 {
                let jump = (0..N_JOINTS)
                    .map(|i| (sol.q[i] - q[i]).abs())
                    .fold(0.0, f64::max);
                worst_jump = worst_jump.max(jump);
            }
            q = sol.q;
            headroom = limits
                .position_headroom(&q)
                .iter()
                .fold(headroom, |m, &h| m.min(h));
            sigma = sigma.min(smallest_singular_value(
                &s.model().fk_jacobian(&q).unwrap().1,
            ));
            a5 = a5.min(q[5].abs());
            iterations += sol.iterations;
            most_iterations = most_iterations.max(sol.iterations);
        }
        println!(
            "demo board by {name}: {} points, headroom >= {:.1} deg, |A5| >= {:.1} deg, \
             sigma_min >= {sigma:.3}, largest joint step {:.2} deg, iterations mean {:.2} max {most_iterations}",
            points.len(),
            headroom.to_degrees(),
            a5.to_degrees(),
            worst_jump.to_degrees(),
            iterations as f64 / points.len() as f64,
        );
        assert!(headroom > 20f64.to_radians(), "{name}: headroom {headroom}");
        assert!(
            worst_jump < 0.15,
            "{name}: a 2 cm step moved a joint by {worst_jump} rad"
        );
    }
}

/// An operator's wave across the board, re-planned every 20 ms as a 26-point horizon, each
/// horizon solved by `solve_path` seeded with the previous cycle's first solution.
#[test]
fn horizons_solved_as_streams() {
    let s = solver();
    let f = BoardFrame::demo();
    let mut seed = DEMO_PREFERRED_POSTURE;
    for cycle in 0..150 {
        let t0 = 0.02 * cycle as f64;
        let horizon = wave_horizon(t0);
        let path = s.solve_path(&f, &horizon, DEMO_STANDOFF, &seed).unwrap();
        assert_eq!(path.len(), horizon.len());
        for (q, x) in path.iter().zip(&horizon) {
            assert_reaches(
                q,
                &f.tool_target(*x, DEMO_STANDOFF).unwrap(),
                &format!("cycle {cycle}"),
            );
        }
        seed = path[0];
    }
    assert!(s
        .solve_path(&f, &[], DEMO_STANDOFF, &seed)
        .unwrap()
        .is_empty());
}

/// The demo operator: a wave (amplitude 5 cm, 0.1 m/s) sweeping the board right to left and
/// back; the horizon is 1 s long, 26 points 40 ms apart, starting at time `t0`.
fn wave_horizon(t0: f64) -> Vec<[f64; 2]> {
    (0..26)
        .map(|j| {
            let t = t0 + 0.04 * j as f64;
            let sweep = 0.25 * (0.4 * t).cos(); // 0.1 m/s at its fastest
            [sweep, 0.05 * (2.0 * std::f64::consts::PI * 0.5 * t).sin()]
        })
        .collect()
}

/// Random reachable targets (FK of random postures) from nearby seeds and from random seeds.
#[test]
fn random_reachable_targets() {
    let s = IkSolver::new(
        LwrModel::default(),
        with(|c: &mut IkConfig| c.max_iterations = 300),
    )
    .unwrap();
    let limits = JointLimits::conservative();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let random_posture = |rng: &mut ChaCha8Rng, shrink: f64| -> [f64; N_JOINTS] {
        std::array::from_fn(|i| rng.random_range(-1.0..1.0) * (limits.pos[i] - shrink))
    };
    let trials = 500;
    let (mut near_ok, mut far_ok) = (0, 0);
    for trial in 0..trials {
        let truth = random_posture(&mut rng, 10f64.to_radians());
        let target = s.model().fk(&truth).unwrap();
        let near: [f64; N_JOINTS] = std::array::from_fn(|i| {
            (truth[i] + rng.random_range(-0.3..0.3)).clamp(-limits.pos[i], limits.pos[i])
        });
        let far = random_posture(&mut rng, 0.0);
        for (seed, ok) in [(near, &mut near_ok), (far, &mut far_ok)] {
            match s.solve(&target, &seed) {
                Ok(sol) => {
                    assert_reaches(&sol.q, &target, &format!("trial {trial}"));
                    *ok += 1;
                }
                Err(CoreError::IkNotConverged {
                    position_error_m,
                    orientation_error_rad,
                }) => assert!(position_error_m.is_finite() && orientation_error_rad.is_finite()),
                Err(e) => panic!("unexpected error {e}"),
            }
        }
    }
    println!(
        "random reachable targets: {near_ok}/{trials} from seeds within 0.3 rad, {far_ok}/{trials} from random seeds"
    );
    assert!(near_ok as f64 >= 0.95 * trials as f64, "{near_ok}/{trials}");
    assert!(far_ok as f64 >= 0.5 * trials as f64, "{far_ok}/{trials}");
}

#[test]
fn joint_limits_hold_even_when_the_target_needs_more() {
    // A target whose only nearby solution has the elbow beyond its limit minus the margin.
    let s = solver();
    let mut q = DEMO_PREFERRED_POSTURE;
    q[3] = 119.9f64.to_radians();
    let target = s.model().fk(&q).unwrap();
    match s.solve(&target, &DEMO_PREFERRED_POSTURE) {
        Ok(sol) => assert_reaches(&sol.q, &target, "elbow at its limit"),
        Err(CoreError::IkNotConverged {
            position_error_m, ..
        }) => {
            assert!(position_error_m > s.config().position_tolerance)
        }
        Err(e) => panic!("unexpected error {e}"),
    }
    // A seed inside the hard limits but within the margin is moved inside first.
    let mut seed = DEMO_PREFERRED_POSTURE;
    seed[6] = -169.9f64.to_radians();
    let centre = BoardFrame::demo()
        .tool_target([0.0, 0.0], DEMO_STANDOFF)
        .unwrap();
    let sol = s.solve(&centre, &seed).unwrap();
    assert_reaches(&sol.q, &centre, "seed within the margin");
    // A seed beyond the hard limits is refused.
    seed[6] = -171f64.to_radians();
    assert!(matches!(
        s.solve(&centre, &seed),
        Err(CoreError::OutOfRange { .. })
    ));
}

#[test]
fn null_space_moves_the_elbow_towards_the_preferred_posture() {
    // Same tool pose, elbow swung sideways (E1 = 0.6 rad): walking a short stroke, the
    // redundancy brings E1 back while the tool stays on its targets.
    let f = BoardFrame::demo();
    let swung = IkConfig {
        preferred_posture: [
            0.0,
            -0.9618,
            0.6,
            1.5683,
            0.0,
            0.9593,
            -std::f64::consts::FRAC_PI_2,
        ],
        nullspace_gain: 0.2,
        max_nullspace_step: 0.05,
        ..IkConfig::default()
    };
    let centre = f.tool_target([0.0, 0.0], DEMO_STANDOFF).unwrap();
    let mut q = IkSolver::new(LwrModel::default(), swung)
        .unwrap()
        .solve(&centre, &swung.preferred_posture)
        .unwrap()
        .q;
    assert!(q[2] > 0.2, "setup: E1 = {}", q[2]);
    let e1_start = q[2];
    let run = |gain: f64, mut q: [f64; N_JOINTS]| {
        let s = IkSolver::new(
            LwrModel::default(),
            with(|c: &mut IkConfig| c.nullspace_gain = gain),
        )
        .unwrap();
        for k in 0..200 {
            let x = [
                0.1 * (0.05 * k as f64).sin(),
                0.05 * (0.03 * k as f64).sin(),
            ];
            let target = f.tool_target(x, DEMO_STANDOFF).unwrap();
            q = s.solve(&target, &q).unwrap().q;
            assert_reaches(&q, &target, "stroke");
        }
        q
    };
    let driven = run(IkConfig::default().nullspace_gain, q);
    let undriven = run(0.0, q);
    println!(
        "E1 after a 200-point stroke: {:.3} rad from {e1_start:.3} with the drive, {:.3} without",
        driven[2], undriven[2]
    );
    assert!(driven[2].abs() < 0.1, "E1 = {}", driven[2]);
    assert!(driven[2].abs() < 0.5 * undriven[2].abs());
    // A joint seeded deep in its limit zone is pushed out of it along the way.
    q = DEMO_PREFERRED_POSTURE;
    q[6] = -160f64.to_radians();
    let near_limit = run(IkConfig::default().nullspace_gain, q);
    assert!(
        near_limit[6] > -150f64.to_radians(),
        "A6 = {}",
        near_limit[6].to_degrees()
    );
}

#[test]
fn bad_input_is_a_typed_error() {
    let s = solver();
    let good = BoardFrame::demo()
        .tool_target([0.0, 0.0], DEMO_STANDOFF)
        .unwrap();
    let seed = DEMO_PREFERRED_POSTURE;
    let nan_position = Isometry3::from_parts(Translation3::new(f64::NAN, 0.0, 0.5), good.rotation);
    assert!(matches!(
        s.solve(&nan_position, &seed),
        Err(CoreError::NonFinite { .. })
    ));
    let nan_rotation = Isometry3::from_parts(
        good.translation,
        UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, 0.0, 0.0, 0.0)),
    );
    assert!(matches!(
        s.solve(&nan_rotation, &seed),
        Err(CoreError::NonFinite { .. })
    ));
    let scaled = Isometry3::from_parts(
        good.translation,
        UnitQuaternion::new_unchecked(good.rotation.into_inner() * 1.1),
    );
    assert!(matches!(
        s.solve(&scaled, &seed),
        Err(CoreError::NonUnitQuaternion { .. })
    ));
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut q = seed;
        q[2] = bad;
        assert!(matches!(
            s.solve(&good, &q),
            Err(CoreError::NonFinite { .. })
        ));
        for points in [&[[0.0, 0.0]][..], &[]] {
            assert!(matches!(
                s.solve_path(&BoardFrame::demo(), points, DEMO_STANDOFF, &q),
                Err(CoreError::NonFinite { .. })
            ));
        }
    }
    let f = BoardFrame::demo();
    assert!(matches!(
        s.solve_path(&f, &[[0.0, 0.0], [f64::NAN, 0.0]], DEMO_STANDOFF, &seed),
        Err(CoreError::NonFinite { .. })
    ));
    assert!(matches!(
        s.solve_path(&f, &[[0.0, 0.0]], f64::INFINITY, &seed),
        Err(CoreError::NonFinite { .. })
    ));
    // Out of reach: the error says how far it got.
    let far = Isometry3::from_parts(Translation3::new(2.0, 0.0, 0.3), good.rotation);
    match s.solve(&far, &seed) {
        Err(CoreError::IkNotConverged {
            position_error_m, ..
        }) => assert!(position_error_m > 0.9),
        other => panic!("expected IkNotConverged, got {other:?}"),
    }
    assert!(s
        .solve_path(&f, &[[0.0, 0.0], [3.0, 0.0]], DEMO_STANDOFF, &seed)
        .is_err());
}

#[test]
fn rotation_log_is_exact_near_zero_and_pi() {
    for angle in [
        0.0,
        1e-9,
        1e-4,
        0.5,
        3.0,
        std::f64::consts::PI - 1e-7,
        std::f64::consts::PI,
    ] {
        let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
        let r = UnitQuaternion::from_scaled_axis(axis * angle).to_rotation_matrix();
        let v = rotation_log(r.matrix());
        assert!(
            (v.norm() - angle).abs() < 1e-9,
            "angle {angle}: {}",
            v.norm()
        );
        if angle > 1e-6 {
            assert!((v.normalize() - axis).norm() < 1e-6 || (v.normalize() + axis).norm() < 1e-6);
        }
    }
}

/// Time to solve a 26-point horizon seeded from the previous cycle's solution (release only:
/// `cargo test -p control-core --release horizon_timing -- --ignored --nocapture`).
#[test]
#[ignore]
fn horizon_timing() {
    let s = solver();
    let f = BoardFrame::demo();
    let cycles = 2_000;
    let horizons: Vec<_> = (0..cycles).map(|c| wave_horizon(0.02 * c as f64)).collect();
    let mut seed = s
        .solve_path(&f, &horizons[0], DEMO_STANDOFF, &DEMO_PREFERRED_POSTURE)
        .unwrap()[0];
    let mut times = Vec::with_capacity(cycles);
    let mut iterations = 0usize;
    for h in &horizons {
        let start = std::time::Instant::now();
        let path = s.solve_path(&f, h, DEMO_STANDOFF, &seed).unwrap();
        times.push(start.elapsed().as_secs_f64() * 1e6);
        seed = path[0];
        let mut q = seed;
        for x in h.iter().skip(1) {
            let sol = s
                .solve(&f.tool_target(*x, DEMO_STANDOFF).unwrap(), &q)
                .unwrap();
            iterations += sol.iterations;
            q = sol.q;
        }
    }
    times.sort_by(f64::total_cmp);
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    let pct = |p: f64| times[((times.len() - 1) as f64 * p) as usize];
    println!(
        "26-point horizon IK: min {:.1} us, mean {mean:.1} us, median {:.1} us, p99 {:.1} us, max {:.1} us; \
         {:.2} steps per point",
        pct(0.0),
        pct(0.5),
        pct(0.99),
        pct(1.0),
        iterations as f64 / (cycles * 25) as f64
    );
}

#[test]
fn damped_normal_solve_matches_nalgebra() {
    let j = LwrModel::default()
        .jacobian(&[0.3, -0.8, 0.2, 1.4, -0.5, 0.9, -1.2])
        .unwrap();
    let b = Vector6::new(0.1, -0.2, 0.3, 0.01, -0.02, 0.5);
    let a: Matrix6<f64> = j * j.transpose() + Matrix6::from_diagonal_element(1e-4);
    let expected = a.cholesky().unwrap().solve(&b);
    let got = damped_normal_solve(&j, 1e-4, &b).unwrap();
    assert!((got - expected).norm() < 1e-9 * expected.norm());
    assert!(damped_normal_solve(&(j * f64::NAN), 1e-4, &b).is_none());
}

/// Rotation vector `θ a` of a rotation matrix, robust near 0 and π (through its quaternion).
fn rotation_log(r: &Matrix3<f64>) -> Vector3<f64> {
    let q = to_quaternion(r);
    let (w, v) = if q.w >= 0.0 {
        (q.w, q.imag())
    } else {
        (-q.w, -q.imag())
    };
    let s = v.norm();
    if s < 1e-12 {
        // θ/s → 2 as θ → 0.
        return 2.0 * v;
    }
    v * (2.0 * s.atan2(w) / s)
}
