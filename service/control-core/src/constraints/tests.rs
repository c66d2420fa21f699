use super::*;
use proptest::prelude::*;

fn edge(a: [f64; 2], b: [f64; 2], side: Side) -> MovingEdge {
    MovingEdge {
        a,
        b,
        stamp: 0.0,
        velocity: [0.0, 0.0],
        angular_velocity: 0.0,
        side,
        margin: 0.01,
    }
}

/// `full_env`'s obstacles by kind.
fn half_plane(env: &mut Environment) -> &mut HalfPlane {
    match &mut env.obstacles[0] {
        Obstacle::HalfPlane(h) => h,
        o => panic!("{o:?}"),
    }
}

fn circle(env: &mut Environment) -> &mut Circle {
    match &mut env.obstacles[1] {
        Obstacle::Circle(c) => c,
        o => panic!("{o:?}"),
    }
}

fn moving_edge(env: &mut Environment) -> &mut MovingEdge {
    match &mut env.obstacles[2] {
        Obstacle::Edge(e) => e,
        o => panic!("{o:?}"),
    }
}

fn full_env() -> Environment {
    Environment {
        board: Some(Board {
            min: [-0.5, -0.4],
            max: [0.5, 0.4],
        }),
        obstacles: vec![
            Obstacle::HalfPlane(HalfPlane {
                normal: [0.6, 0.8],
                offset: 0.3,
            }),
            Obstacle::Circle(Circle {
                centre: [0.1, 0.1],
                radius: 0.05,
                velocity: [0.02, -0.01],
                stamp: 1.0,
            }),
            edge([-0.2, 0.0], [0.2, 0.1], Side::Left).into(),
        ],
        speed: SpeedLimit {
            v_max: Some(0.3),
            per_axis: Some([0.25, 0.2]),
            a_max: None,
        },
    }
}

/// Central-difference check of one scalar function's gradient.
fn check_gradient(f: impl Fn([f64; 2]) -> f64, x: [f64; 2], grad: [f64; 2]) -> Result<(), String> {
    let h = 1e-7;
    for i in 0..2 {
        let (mut p, mut m) = (x, x);
        p[i] += h;
        m[i] -= h;
        let fd = (f(p) - f(m)) / (2.0 * h);
        if (fd - grad[i]).abs() > 1e-6 {
            return Err(format!("axis {i}: fd {fd} vs grad {}", grad[i]));
        }
    }
    Ok(())
}

/// Whether `x` lies within `eps` of the set where the edge's signed distance is not smooth
/// (the segment itself and its line's extension beyond the ends).
fn near_edge_kink(e: &MovingEdge, x: [f64; 2], t: f64, eps: f64) -> bool {
    let (a, b) = e.at(t);
    let ab = sub(b, a);
    let len = ab[0].hypot(ab[1]);
    let tangent = [ab[0] / len, ab[1] / len];
    let ax = sub(x, a);
    let across = (tangent[0] * ax[1] - tangent[1] * ax[0]).abs();
    let along = dot(ax, tangent);
    across < eps || (along - 0.0).abs() < eps || (along - len).abs() < eps
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Edge constraints: gradient equals central differences, for random moving edges and times.
    #[test]
    fn edge_gradient_matches_finite_differences(
        ax in -1.0f64..1.0, ay in -1.0f64..1.0, len in 0.05f64..1.0, dir in -3.2f64..3.2,
        vx in -0.5f64..0.5, vy in -0.5f64..0.5, w in -2.0f64..2.0, t in -1.0f64..2.0,
        px in -1.5f64..1.5, py in -1.5f64..1.5, left in proptest::bool::ANY,
    ) {
        let e = MovingEdge {
            a: [ax, ay],
            b: [ax + len * dir.cos(), ay + len * dir.sin()],
            stamp: 0.3,
            velocity: [vx, vy],
            angular_velocity: w,
            side: if left { Side::Left } else { Side::Right },
            margin: 0.02,
        };
        let x = [px, py];
        prop_assume!(!near_edge_kink(&e, x, t, 1e-4));
        let (grad, _) = e.constraint(x, t);
        check_gradient(|y| e.constraint(y, t).1, x, grad).map_err(TestCaseError::fail)?;
    }

    /// Board, half-plane, circle and speed gradients equal central differences.
    #[test]
    fn other_gradients_match_finite_differences(
        px in -1.0f64..1.0, py in -1.0f64..1.0, t in 0.0f64..3.0,
    ) {
        let mut env = full_env();
        let x = [px, py];
        let mut rows = Vec::new();
        env.position_constraints(x, t, &mut rows);
        let c = circle(&mut env).centre_at(t);
        prop_assume!(sub(x, c)[0].hypot(sub(x, c)[1]) > 1e-4);
        prop_assume!(!near_edge_kink(moving_edge(&mut env), x, t, 1e-4));
        for (k, row) in rows.iter().enumerate() {
            let g = |y: [f64; 2]| {
                let mut r = Vec::new();
                env.position_constraints(y, t, &mut r);
                r[k].g
            };
            check_gradient(g, x, row.grad).map_err(|m| TestCaseError::fail(format!("row {k}: {m}")))?;
        }
        let u = [px * 0.4, py * 0.4];
        prop_assume!(u[0].hypot(u[1]) > 1e-4);
        let mut rows = Vec::new();
        env.speed_constraints(u, &mut rows);
        prop_assert_eq!(rows.len(), env.n_speed_rows());
        for (k, row) in rows.iter().enumerate() {
            let g = |y: [f64; 2]| {
                let mut r = Vec::new();
                env.speed_constraints(y, &mut r);
                r[k].g
            };
            check_gradient(g, u, row.grad).map_err(|m| TestCaseError::fail(format!("speed {k}: {m}")))?;
        }
    }

    /// Extrapolation is rigid: the length is kept and the midpoint moves with the velocity.
    #[test]
    fn edge_extrapolation_is_rigid(
        vx in -0.5f64..0.5, vy in -0.5f64..0.5, w in -2.0f64..2.0, t in -1.0f64..2.0,
    ) {
        let mut e = edge([0.1, -0.2], [0.4, 0.2], Side::Right);
        e.velocity = [vx, vy];
        e.angular_velocity = w;
        e.stamp = 0.5;
        let (a, b) = e.at(t);
        let l0 = 0.5;
        prop_assert!((sub(b, a)[0].hypot(sub(b, a)[1]) - l0).abs() < 1e-12);
        let mid = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
        prop_assert!((mid[0] - (0.25 + vx * (t - 0.5))).abs() < 1e-12);
        prop_assert!((mid[1] - (0.0 + vy * (t - 0.5))).abs() < 1e-12);
        let turned = (sub(b, a)[1]).atan2(sub(b, a)[0]) - (0.4f64).atan2(0.3);
        prop_assert!((crate::skill::wrap_angle(turned - w * (t - 0.5))).abs() < 1e-9);
    }
}

#[test]
fn signed_distance_has_the_side_and_is_continuous_at_the_ends() {
    let e = edge([0.0, 0.0], [1.0, 0.0], Side::Left);
    // In front, behind, beyond an end.
    assert!((e.signed_distance([0.5, 0.3], 0.0).0 - 0.3).abs() < 1e-15);
    assert!((e.signed_distance([0.5, -0.3], 0.0).0 + 0.3).abs() < 1e-15);
    assert!((e.signed_distance([1.3, 0.4], 0.0).0 - 0.5).abs() < 1e-15);
    assert!((e.signed_distance([-0.3, -0.4], 0.0).0 + 0.5).abs() < 1e-15);
    // A point far behind is infeasible, not merely far away.
    let (_, g) = e.constraint([0.5, -10.0], 0.0);
    assert!(g > 9.0);
    // Continuity across the end perpendiculars, on both sides.
    for y in [-0.2, 0.2] {
        for end in [0.0, 1.0] {
            let (l, gl) = e.signed_distance([end - 1e-9, y], 0.0);
            let (r, gr) = e.signed_distance([end + 1e-9, y], 0.0);
            assert!((l - r).abs() < 1e-8);
            assert!((gl[0] - gr[0]).abs() < 1e-7 && (gl[1] - gr[1]).abs() < 1e-7);
        }
    }
    // Right side flips the sign.
    let r = edge([0.0, 0.0], [1.0, 0.0], Side::Right);
    assert!((r.signed_distance([0.5, -0.3], 0.0).0 - 0.3).abs() < 1e-15);
}

#[test]
fn moving_circle_and_edge_are_evaluated_at_the_given_time() {
    let c = Circle {
        centre: [0.0, 0.0],
        radius: 0.1,
        velocity: [0.1, 0.0],
        stamp: 2.0,
    };
    assert!((c.constraint([0.1, 0.0], 3.0).1 - 0.1).abs() < 1e-15);
    let mut e = edge([0.0, -1.0], [0.0, 1.0], Side::Right);
    e.velocity = [0.2, 0.0];
    e.margin = 0.0;
    // The edge sweeps +x; at t = 1 it sits at x = 0.2, so x = 0.1 is behind it... on the left.
    assert!(e.constraint([0.1, 0.0], 1.0).1 > 0.0);
    assert!(e.constraint([0.3, 0.0], 1.0).1 < 0.0);
}

/// The `what` of the error `env.validate()` returns, if it is `OutOfRange`.
fn out_of_range(env: &Environment) -> Option<&'static str> {
    match env.validate() {
        Err(CoreError::OutOfRange { what, .. }) => Some(what),
        _ => None,
    }
}

#[test]
fn validation_rejects_bad_input_with_typed_errors() {
    assert_eq!(full_env().validate(), Ok(()));
    assert_eq!(Environment::unconstrained().validate(), Ok(()));

    let mut env = full_env();
    let e = moving_edge(&mut env);
    e.b = e.a;
    assert_eq!(env.validate(), Err(CoreError::ZeroLengthEdge));

    let mut env = full_env();
    moving_edge(&mut env).a[1] = f64::NAN;
    assert!(matches!(env.validate(), Err(CoreError::NonFinite { .. })));

    let mut env = full_env();
    half_plane(&mut env).normal = [1.0, 1.0];
    assert_eq!(out_of_range(&env), Some("half-plane normal norm"));

    let mut env = full_env();
    circle(&mut env).radius = -0.1;
    assert_eq!(out_of_range(&env), Some("circle radius"));

    let mut env = full_env();
    moving_edge(&mut env).margin = -0.01;
    assert_eq!(out_of_range(&env), Some("edge margin"));

    let mut env = full_env();
    env.board = Some(Board {
        min: [0.0, 0.0],
        max: [0.0, 1.0],
    });
    assert!(matches!(env.validate(), Err(CoreError::OutOfRange { .. })));

    let mut env = full_env();
    env.board.as_mut().unwrap().max[1] = f64::INFINITY;
    assert!(matches!(env.validate(), Err(CoreError::NonFinite { .. })));

    let mut env = full_env();
    env.speed.v_max = Some(0.0);
    assert!(matches!(env.validate(), Err(CoreError::OutOfRange { .. })));

    let mut env = full_env();
    circle(&mut env).velocity[0] = f64::INFINITY;
    assert!(matches!(env.validate(), Err(CoreError::NonFinite { .. })));
}
