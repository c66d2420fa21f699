use super::*;
use crate::constraints::{Board, ConstraintKind, MovingEdge, Obstacle, Side};
use crate::error::CoreError;
use crate::model::{propagate, RHO};
use crate::skill::{Cycloid, Wave};

fn wave_theta() -> Vec<f64> {
    vec![0.15, 0.0, 0.0, 0.0, 0.05, 5.0, 0.3]
}

fn cycloid_theta() -> Vec<f64> {
    vec![0.15, 0.0, 0.0, 0.0, 0.03, 10.0, 0.3]
}

/// The two patterns with their `θ̂`.
fn wave_and_cycloid() -> [(&'static dyn SkillPattern, Vec<f64>); 2] {
    [(&Wave, wave_theta()), (&Cycloid, cycloid_theta())]
}

/// The board `[−1, x_max] × [−1, 1]` and nothing else (also the minimal-intervention tests').
pub(crate) fn board(x_max: f64) -> Environment {
    Environment {
        board: Some(Board {
            min: [-1.0, -1.0],
            max: [x_max, 1.0],
        }),
        ..Environment::default()
    }
}

/// A straight edge at x = 0.3 sweeping towards the robot (−x) at `speed`; robot side is x < edge.
fn sweeping_edge(speed: f64, stamp: f64) -> MovingEdge {
    MovingEdge {
        a: [0.3, -0.6],
        b: [0.3, 0.6],
        stamp,
        velocity: [-speed, 0.0],
        angular_velocity: 0.1,
        side: Side::Left,
        margin: 0.01,
    }
}

/// Every grid point j = 1..M satisfies every row of `env` to 1e-6, recomputed independently.
fn assert_plan_admissible(plan: &HorizonPlan, env: &Environment) {
    for j in 1..plan.times.len() {
        let t = plan.t_c + plan.times[j];
        let vx = env.position_violation(plan.positions[j], t);
        let vu = env.speed_violation(plan.velocities[j]);
        assert!(
            vx <= 1e-6 && vu <= 1e-6,
            "point {j}: position {vx:e}, speed {vu:e}"
        );
    }
}

fn assert_pattern_kept(theta: &[f64], hat: &[f64]) {
    let (a, a_hat) = (theta[RHO], hat[RHO]);
    let (f, f_hat) = (theta[RHO + 1], hat[RHO + 1]);
    assert!(
        (a - a_hat).abs() <= 0.1 * a_hat.abs(),
        "amplitude {a} vs {a_hat}"
    );
    assert!(
        (f - f_hat).abs() <= 0.1 * f_hat.abs(),
        "frequency {f} vs {f_hat}"
    );
}

/// A feasible plan, admissible on the grid, that keeps the pattern of `hat`.
fn assert_bent_keeping_the_pattern(
    skill: &dyn SkillPattern,
    out: &OptimizedPlan,
    env: &Environment,
    hat: &[f64],
) {
    assert_eq!(
        out.plan.status,
        PlanStatus::Feasible,
        "{}: {:?}",
        skill.name(),
        out.plan
    );
    assert_plan_admissible(&out.plan, env);
    assert_pattern_kept(&out.theta, hat);
}

fn optimizer() -> TrajectoryOptimizer {
    TrajectoryOptimizer::new(OptimizerConfig::default()).unwrap()
}

#[test]
fn nothing_active_returns_theta_hat_bitwise_without_qp() {
    let mut opt = optimizer();
    let hat = wave_theta();
    let mut env = board(1.0);
    let mut edge = sweeping_edge(0.0, 0.0);
    edge.a[0] = 0.9;
    edge.b[0] = 0.9;
    env.obstacles.push(Obstacle::Edge(edge));
    let out = opt.optimize(&Wave, &hat, [0.0, 0.0], 5.0, &env).unwrap();
    assert_eq!(out.plan.status, PlanStatus::Unconstrained);
    assert_eq!(out.plan.qp_solves, 0);
    assert_eq!(out.plan.sqp_iterations, 0);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&out.theta), bits(&hat));
    assert_eq!(out.plan.positions[0], [0.0, 0.0]);
    assert_eq!(out.plan.times.len(), 26);
    assert_eq!(out.plan.active.total(), 0);
}

#[test]
fn board_boundary_bends_a_wave_and_a_cycloid() {
    for (skill, hat) in wave_and_cycloid() {
        let mut opt = optimizer();
        let x_max = if skill.name() == "wave" { 0.12 } else { 0.08 };
        let env = board(x_max);
        let out = opt.optimize(skill, &hat, [0.0, 0.0], 0.0, &env).unwrap();
        assert_bent_keeping_the_pattern(skill, &out, &env, &hat);
        assert_eq!(out.theta[ALPHA].to_bits(), hat[ALPHA].to_bits());
        assert!(out.plan.active.of(ConstraintKind::Board) > 0);
        // The path bent: the curvature changed, and the plan starts at x_c.
        assert!(
            out.theta[PHI0].abs() + out.theta[PHI1].abs() > 1.0,
            "{:?}",
            out.theta
        );
        assert_eq!(out.plan.positions[0], [0.0, 0.0]);
    }
}

#[test]
fn moving_edge_sweeping_towards_the_path_is_avoided() {
    for (skill, hat) in wave_and_cycloid() {
        let mut opt = optimizer();
        let t_c = 3.0;
        let mut env = board(1.0);
        env.obstacles.push(Obstacle::Edge(sweeping_edge(0.2, t_c)));
        // Without optimisation the pattern would cross the edge within the horizon.
        let mut naive = PathEval::default();
        let grid = opt.config().grid();
        evaluate_path(skill, &hat, [0.0, 0.0], &grid, false, &mut naive);
        let crossed =
            (1..grid.len()).any(|j| env.position_violation(naive.x[j], t_c + grid[j]) > 0.0);
        assert!(crossed, "scenario must be constrained");
        let out = opt.optimize(skill, &hat, [0.0, 0.0], t_c, &env).unwrap();
        assert_bent_keeping_the_pattern(skill, &out, &env, &hat);
        assert!(out.plan.active.of(ConstraintKind::Edge) > 0);
    }
}

#[test]
fn impossible_cases_return_a_flagged_best_effort_plan() {
    let mut opt = optimizer();
    let hat = wave_theta();
    // The current point is off the board.
    let env = board(-0.2);
    let out = opt.optimize(&Wave, &hat, [0.0, 0.0], 0.0, &env).unwrap();
    assert_eq!(out.plan.status, PlanStatus::Infeasible);
    assert!(out.plan.max_violation > 0.1);
    assert!(out.theta.iter().all(|v| v.is_finite()));
    // An edge lying on top of the robot, the robot behind it. The grid only constrains
    // t_j ≥ T_f/M, so without a speed limit a plan may dash across the edge before the first
    // grid point (~4 m/s) and be admissible; at 0.5 m/s it cannot.
    let mut env = board(1.0);
    env.speed.v_max = Some(0.5);
    env.obstacles.push(Obstacle::Edge(MovingEdge {
        a: [-0.5, 0.1],
        b: [0.5, 0.1],
        stamp: 0.0,
        velocity: [0.0, 0.1],
        angular_velocity: 0.0,
        side: Side::Left,
        margin: 0.01,
    }));
    let out = opt.optimize(&Wave, &hat, [0.0, 0.0], 0.0, &env).unwrap();
    assert_eq!(out.plan.status, PlanStatus::Infeasible);
    assert!(out.plan.max_violation > 0.0 && out.plan.max_violation.is_finite());
    assert_eq!(out.plan.positions.len(), 26);
}

#[test]
fn speed_limit_is_respected() {
    let mut opt = optimizer();
    let hat = wave_theta();
    let mut env = board(1.0);
    env.speed.v_max = Some(0.2);
    let out = opt.optimize(&Wave, &hat, [0.0, 0.0], 0.0, &env).unwrap();
    assert_eq!(out.plan.status, PlanStatus::Feasible, "{:?}", out.plan);
    assert_plan_admissible(&out.plan, &env);
    assert!(out.plan.active.of(ConstraintKind::Speed) > 0);
}

#[test]
fn warm_start_from_the_propagated_solution_is_cheap() {
    let mut opt = optimizer();
    let env = board(0.12);
    let hat = wave_theta();
    let first = opt.optimize(&Wave, &hat, [0.0, 0.0], 0.0, &env).unwrap();
    let dt = 0.02;
    let x_next = {
        let mut ev = PathEval::default();
        evaluate_path(&Wave, &first.theta, [0.0, 0.0], &[dt], false, &mut ev);
        ev.x[0]
    };
    let mut hat_next = propagate(&Wave, &hat, dt);
    let warm = propagate(&Wave, &first.theta, dt);
    hat_next[ALPHA] = warm[ALPHA];
    let cold = opt.optimize(&Wave, &hat_next, x_next, dt, &env).unwrap();
    let hot = opt
        .optimize_warm(&Wave, &hat_next, x_next, dt, &env, Some(&warm))
        .unwrap();
    assert_eq!(hot.plan.status, PlanStatus::Feasible);
    assert_plan_admissible(&hot.plan, &env);
    assert!(
        hot.plan.qp_solves <= cold.plan.qp_solves,
        "{} vs {}",
        hot.plan.qp_solves,
        cold.plan.qp_solves
    );
    // Both land on the same optimum.
    for k in 0..hat.len() {
        assert!(
            (hot.theta[k] - cold.theta[k]).abs() < 1e-3 * (1.0 + cold.theta[k].abs()),
            "k={k}"
        );
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let mut opt = optimizer();
    let env = board(1.0);
    assert!(matches!(
        opt.optimize(&Wave, &[0.1, 0.0, 0.0], [0.0, 0.0], 0.0, &env),
        Err(CoreError::WrongLength { .. })
    ));
    let mut hat = wave_theta();
    hat[PHI0] = f64::NAN;
    assert!(matches!(
        opt.optimize(&Wave, &hat, [0.0, 0.0], 0.0, &env),
        Err(CoreError::NonFinite { .. })
    ));
    assert!(matches!(
        opt.optimize(&Wave, &wave_theta(), [f64::INFINITY, 0.0], 0.0, &env),
        Err(CoreError::NonFinite { .. })
    ));
    let mut bad_env = env.clone();
    bad_env.obstacles.push(Obstacle::Edge(MovingEdge {
        b: [0.3, -0.6],
        ..sweeping_edge(0.1, 0.0)
    }));
    assert_eq!(
        opt.optimize(&Wave, &wave_theta(), [0.0, 0.0], 0.0, &bad_env),
        Err(CoreError::ZeroLengthEdge)
    );
    let cfg = OptimizerConfig {
        steps: 0,
        ..OptimizerConfig::default()
    };
    assert!(TrajectoryOptimizer::new(cfg).is_err());
    let cfg = OptimizerConfig {
        horizon: -1.0,
        ..OptimizerConfig::default()
    };
    assert!(TrajectoryOptimizer::new(cfg).is_err());
    let mut cfg = OptimizerConfig::default();
    cfg.weights.rho = 0.0;
    assert!(cfg.validate().is_err());
    let mut cfg = OptimizerConfig::default();
    cfg.sqp.feasibility_tol = 1e-5;
    assert!(cfg.validate().is_err());
}

#[test]
fn the_qp_budget_bounds_the_work_and_keeps_the_best_admissible_iterate() {
    let env = board(0.12);
    let hat = wave_theta();
    let full = optimizer()
        .optimize(&Wave, &hat, [0.0, 0.0], 0.0, &env)
        .unwrap();
    assert_eq!(full.plan.status, PlanStatus::Feasible);
    let (w, _) = OptimizerConfig::default().weights_and_scales(&Wave);
    let cost = |th: &[f64]| -> f64 { (0..th.len()).map(|k| w[k] * (th[k] - hat[k]).powi(2)).sum() };
    let mut feasible_budgets = 0;
    for budget in 1..=full.plan.qp_solves {
        let mut config = OptimizerConfig::default();
        config.sqp.max_qp_solves = budget;
        let mut opt = TrajectoryOptimizer::new(config).unwrap();
        let out = opt.optimize(&Wave, &hat, [0.0, 0.0], 0.0, &env).unwrap();
        assert!(
            out.plan.qp_solves <= budget,
            "{} > {budget}",
            out.plan.qp_solves
        );
        match out.plan.status {
            PlanStatus::Feasible => {
                feasible_budgets += 1;
                assert_plan_admissible(&out.plan, &env);
                // Never better than the converged plan (to rounding).
                // Never better than the converged plan, to the SQP's tolerance.
                assert!(cost(&out.theta) >= cost(&full.theta) * (1.0 - 1e-4));
            }
            PlanStatus::Infeasible => assert!(out.plan.max_violation > PLAN_FEASIBILITY_TOL),
            PlanStatus::Unconstrained => panic!("the boundary is active"),
        }
    }
    // Restoration comes first: a single QP already gives an admissible plan here.
    assert_eq!(feasible_budgets, full.plan.qp_solves);
}
