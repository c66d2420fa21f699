//! Release timing of the optimiser in closed loop (ignored tests; figures, not asserts).
//!
//! Run with `cargo test -p control-core --release optimize_timing -- --ignored --nocapture`.
//!
//! - `corner`: a robot heading into a board corner with a drifting edge, reset every second.
//! - `service`: what the service benchmark does: an operator draws a wave, then a cycloid
//!   (`v0 = 0.12` m/s, amplitude 0.05 m, 1 Hz and 0.7 Hz), steering its underlying path around an
//!   ellipse whose pattern touches the 0.6 × 0.4 m board repeatedly, while a straight edge sweeps
//!   across the board (peak 0.08 m/s). 50 Hz; the plan is followed exactly; `θ̂` is the operator's
//!   motion with the heading of the previous plan (method §2), the warm start the previous `θ*`
//!   propagated, none on the cycle after the skill switch.

use std::f64::consts::TAU;
use std::time::Instant;

use super::qp::{self, QpData};
use super::*;
use crate::constraints::{Board, MovingEdge, Obstacle, Side};
use crate::model::{propagate, RHO};
use crate::skill::{Cycloid, Wave};

const DT: f64 = 0.02;

#[derive(Default)]
struct Stats {
    /// Time of every call (µs).
    all_us: Vec<f64>,
    /// Time, QP solves and SQP iterations of the constrained calls.
    active_us: Vec<f64>,
    qps: Vec<f64>,
    iters: Vec<f64>,
    infeasible: usize,
    /// Largest violation of the executed path against the true environment (m).
    executed_violation: f64,
    /// Against a tightly converged solve from the plan: relative cost excess, plan distance (m).
    cost_excess: Vec<f64>,
    plan_gap: Vec<f64>,
    /// The same over the first 0.2 s of the plan, what the robot executes before replanning.
    near_gap: Vec<f64>,
}

fn pct(v: &[f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.partial_cmp(b).unwrap());
    s[((s.len() - 1) as f64 * p).round() as usize]
}

impl Stats {
    fn record(&mut self, us: f64, plan: &HorizonPlan) {
        self.all_us.push(us);
        if plan.status != PlanStatus::Unconstrained {
            self.active_us.push(us);
            self.qps.push(plan.qp_solves as f64);
            self.iters.push(plan.sqp_iterations as f64);
        }
        if plan.status == PlanStatus::Infeasible {
            self.infeasible += 1;
        }
    }

    fn print(&self, label: &str) {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        println!(
            "{label:<34} active {:>4}/{:<4} infeasible {:>3}  all p50 {:>5.0} p99 {:>5.0} | active p50 {:>5.0} p99 {:>5.0} max {:>6.0} us | QPs mean {:>5.2} p50 {:>3} p99 {:>3} max {:>3} | it mean {:.2} | executed viol {:.1e}",
            self.active_us.len(),
            self.all_us.len(),
            self.infeasible,
            pct(&self.all_us, 0.5),
            pct(&self.all_us, 0.99),
            pct(&self.active_us, 0.5),
            pct(&self.active_us, 0.99),
            pct(&self.active_us, 1.0),
            mean(&self.qps),
            pct(&self.qps, 0.5),
            pct(&self.qps, 0.99),
            pct(&self.qps, 1.0),
            mean(&self.iters),
            self.executed_violation,
        );
        if !self.cost_excess.is_empty() {
            println!(
                "{:<34} vs converged: cost excess p50 {:.1e} p99 {:.1e}, plan gap p50 {:.1e} p99 {:.1e} max {:.1e} m, first 0.2 s p99 {:.1e} max {:.1e} m",
                "",
                pct(&self.cost_excess, 0.5),
                pct(&self.cost_excess, 0.99),
                pct(&self.plan_gap, 0.5),
                pct(&self.plan_gap, 0.99),
                pct(&self.plan_gap, 1.0),
                pct(&self.near_gap, 0.99),
                pct(&self.near_gap, 1.0),
            );
        }
    }
}

/// Times one call.
fn timed(f: impl FnOnce() -> CoreResult<OptimizedPlan>) -> (OptimizedPlan, f64) {
    let t0 = Instant::now();
    let out = f().unwrap();
    (out, t0.elapsed().as_secs_f64() * 1e6)
}

/// The robot's position after following `theta` from `x` for one cycle.
fn follow(skill: &dyn SkillPattern, theta: &[f64], x: [f64; 2]) -> [f64; 2] {
    let mut ev = PathEval::default();
    evaluate_path(skill, theta, x, &[DT], false, &mut ev);
    ev.x[0]
}

fn corner(config: &OptimizerConfig, warm_start: bool) -> Vec<Stats> {
    let mut out = Vec::new();
    for (skill, hat0) in [
        (
            &Wave as &dyn SkillPattern,
            vec![0.15, 0.0, 0.0, 0.0, 0.05, 5.0, 0.3],
        ),
        (&Cycloid, vec![0.15, 0.0, 0.0, 0.0, 0.03, 10.0, 0.3]),
    ] {
        let mut stats = Stats::default();
        let mut opt = TrajectoryOptimizer::new(config.clone()).unwrap();
        let mut hat = hat0.clone();
        hat[ALPHA] = 0.4;
        let mut x = [0.0, -0.1];
        let mut prev: Option<Vec<f64>> = None;
        for cycle in 0..1000 {
            let t_c = cycle as f64 * DT;
            let mut env = Environment {
                board: Some(Board {
                    min: [-1.0, -1.0],
                    max: [0.14, 0.3],
                }),
                ..Environment::default()
            };
            // An edge that drifts back and forth across the path.
            let phase = (t_c * 0.7).sin();
            env.obstacles.push(Obstacle::Edge(MovingEdge {
                a: [-0.6, 0.1 + 0.05 * phase],
                b: [0.6, 0.05 + 0.05 * phase],
                stamp: t_c,
                velocity: [0.0, -0.035 * (t_c * 0.7).cos()],
                angular_velocity: 0.05,
                side: Side::Right,
                margin: 0.01,
            }));
            let warm = if warm_start { prev.as_deref() } else { None };
            let (res, us) = timed(|| opt.optimize_warm(skill, &hat, x, t_c, &env, warm));
            stats.record(us, &res.plan);
            x = follow(skill, &res.theta, x);
            let next = propagate(skill, &res.theta, DT);
            hat = propagate(skill, &hat, DT);
            hat[ALPHA] = next[ALPHA];
            // Keep the operator's heading pointing into the corner so constraints stay active.
            if cycle % 50 == 0 {
                x = [0.0, -0.1];
                hat = hat0.clone();
                hat[ALPHA] = 0.4;
                prev = None;
            } else {
                prev = Some(next);
            }
        }
        out.push(stats);
    }
    out
}

/// The x of the sweeping edge at time `t`, and its speed.
fn edge_x(t: f64) -> (f64, f64) {
    let (amp, period) = (0.21, 16.0);
    let w = TAU / period;
    (0.32 - amp * (1.0 - (w * t).cos()), -amp * w * (w * t).sin())
}

fn service_env(t: f64) -> Environment {
    let (ex, vx) = edge_x(t);
    Environment {
        board: Some(Board {
            min: [-0.3, -0.2],
            max: [0.3, 0.2],
        }),
        obstacles: vec![Obstacle::Edge(MovingEdge {
            a: [ex, -0.3],
            b: [ex, 0.3],
            stamp: t,
            velocity: [vx, 0.0],
            angular_velocity: 0.0,
            // Up the board, the allowed side is to the left: x < edge.
            side: Side::Left,
            margin: 0.01,
        })],
        ..Environment::default()
    }
}

/// Operator: the underlying path steered around the ellipse `(x/0.24)² + (y/0.155)² = 1`
/// (counter-clockwise), the pattern drawn on top. Returns `φ0` for the operator's intent.
fn steer(skill: &dyn SkillPattern, theta: &[f64], x: [f64; 2], phi0: f64) -> f64 {
    let (a, b) = (0.24, 0.155);
    let jet = skill.eval(0.0, &theta[RHO..]);
    let psi = theta[ALPHA] + jet.omega[0];
    let u = [
        x[0] - jet.sigma[0] * psi.cos(),
        x[1] - jet.sigma[0] * psi.sin(),
    ];
    let ang = (u[1] / b).atan2(u[0] / a);
    let p = [a * ang.cos(), b * ang.sin()];
    let tangent = [-a * ang.sin(), b * ang.cos()];
    let tn = tangent[0].hypot(tangent[1]);
    let d = [
        tangent[0] / tn + 10.0 * (p[0] - u[0]),
        tangent[1] / tn + 10.0 * (p[1] - u[1]),
    ];
    let err = crate::skill::wrap_angle(d[1].atan2(d[0]) - theta[ALPHA]);
    let target = (err / (0.5 * theta[V0])).clamp(-15.0, 15.0);
    phi0 + 0.3 * (target - phi0)
}

/// Settings that converge fully, as the reference for plan quality.
fn converged_config(config: &OptimizerConfig) -> OptimizerConfig {
    let mut c = config.clone();
    c.sqp.step_tol = 1e-6;
    c.sqp.max_qp_solves = 200;
    c.sqp.max_iterations = 100;
    c
}

/// Runs the service scenario; with `quality`, also compares each plan with a converged solve.
fn service(config: &OptimizerConfig, warm_start: bool, cycles: usize, quality: bool) -> Vec<Stats> {
    let v0 = 0.12;
    let switch = cycles / 2;
    let mut opt = TrajectoryOptimizer::new(config.clone()).unwrap();
    let mut reference = TrajectoryOptimizer::new(converged_config(config)).unwrap();
    let mut stats = [Stats::default(), Stats::default()];
    let mut x = [-0.1, -0.155];
    let mut hat = vec![v0, 0.0, 0.0, 0.0, 0.05, 1.0 / v0, 0.0];
    let mut prev: Option<Vec<f64>> = None;
    for cycle in 0..cycles {
        let t_c = cycle as f64 * DT;
        let skill: &dyn SkillPattern = if cycle < switch { &Wave } else { &Cycloid };
        if cycle == switch {
            // The operator starts looping: 0.7 Hz, radius 0.05 m; no warm start for the new skill.
            hat[RHO..].copy_from_slice(&[0.05, 0.7 / v0, 0.0]);
            prev = None;
        }
        hat[PHI0] = steer(skill, &hat, x, hat[PHI0]);
        let env = service_env(t_c);
        let warm = if warm_start { prev.as_deref() } else { None };
        let (res, us) = timed(|| opt.optimize_warm(skill, &hat, x, t_c, &env, warm));
        let s = &mut stats[usize::from(cycle >= switch)];
        s.record(us, &res.plan);
        if quality && res.plan.status == PlanStatus::Feasible {
            let r = reference
                .optimize_warm(skill, &hat, x, t_c, &env, Some(&res.theta))
                .unwrap();
            if r.plan.status == PlanStatus::Feasible {
                let (w, _) = config.weights_and_scales(skill);
                let cost = |th: &[f64]| -> f64 {
                    (0..th.len()).map(|k| w[k] * (th[k] - hat[k]).powi(2)).sum()
                };
                let (c, c_ref) = (cost(&res.theta), cost(&r.theta));
                s.cost_excess.push((c - c_ref) / c_ref.max(1e-12));
                let gaps: Vec<f64> = res
                    .plan
                    .positions
                    .iter()
                    .zip(&r.plan.positions)
                    .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
                    .collect();
                s.plan_gap
                    .push(gaps.iter().fold(0.0, |m: f64, &g| m.max(g)));
                s.near_gap
                    .push(gaps[..=5].iter().fold(0.0, |m: f64, &g| m.max(g)));
            }
        }
        x = follow(skill, &res.theta, x);
        s.executed_violation = s
            .executed_violation
            .max(service_env(t_c + DT).position_violation(x, t_c + DT));
        let next = propagate(skill, &res.theta, DT);
        // The operator keeps its own pattern and speed; the heading is the plan's (method §2).
        let op = propagate(skill, &hat, DT);
        hat[RHO..].copy_from_slice(&op[RHO..]);
        hat[ALPHA] = next[ALPHA];
        prev = Some(next);
    }
    stats.into()
}

fn report(label: &str, config: &OptimizerConfig) {
    for warm in [true, false] {
        let c = corner(config, warm);
        c[0].print(&format!("{label} corner wave warm={warm}"));
        c[1].print(&format!("{label} corner cycloid warm={warm}"));
    }
    for warm in [true, false] {
        let s = service(config, warm, 1000, warm);
        s[0].print(&format!("{label} service wave warm={warm}"));
        s[1].print(&format!("{label} service cycloid warm={warm}"));
    }
}

#[test]
#[ignore]
fn optimize_timing() {
    let base = OptimizerConfig::default();
    report("default", &base);
    type Tweak = fn(&mut SqpSettings);
    let variants: [(&str, Tweak); 3] = [
        ("no restoration", |s| s.restore_first = false),
        ("budget 30", |s| s.max_qp_solves = 30),
        ("B reset per call", |s| s.keep_curvature = false),
    ];
    for (label, tweak) in variants {
        let mut c = base.clone();
        tweak(&mut c.sqp);
        report(label, &c);
    }
}

/// One QP of the optimiser's shape: 6 scaled variables, 125 rows of which a few bind.
fn shaped_qp(rng: &mut impl rand::Rng) -> QpData {
    let (n, m) = (6, 125);
    let mut qp = QpData::default();
    qp.reset(n, m);
    qp.h.fill(0.0);
    for (k, w) in [20.0, 2.0, 2.0, 200.0, 200.0, 200.0]
        .into_iter()
        .enumerate()
    {
        qp.h[k * n + k] = w;
    }
    for v in qp.c.iter_mut() {
        *v = rng.random_range(-5.0..5.0);
    }
    for v in qp.a.iter_mut() {
        *v = rng.random_range(-0.05..0.05);
    }
    for (i, b) in qp.b.iter_mut().enumerate() {
        *b = if i % 25 == 3 {
            rng.random_range(-0.003..0.001)
        } else {
            rng.random_range(0.001..0.2)
        };
    }
    qp.lo.fill(f64::NEG_INFINITY);
    qp.hi.fill(f64::INFINITY);
    qp
}

/// Cost of one QP: the dense solver against Clarabel (all rows, and the 10 nearest rows).
#[test]
#[ignore]
fn qp_solver_timing() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let qps: Vec<QpData> = (0..300).map(|_| shaped_qp(&mut rng)).collect();
    let mut dense = qp::DenseQp::default();
    let mut sol = qp::QpSolution::default();
    let opts = qp::ClarabelOptions {
        max_iter: 50,
        tol: 1e-8,
        equilibrate: true,
    };
    let all: Vec<usize> = (0..125).collect();
    let near: Vec<usize> = (0..125).filter(|i| i % 25 == 3 || i % 25 == 4).collect();
    let time = |f: &mut dyn FnMut(&QpData)| {
        let t0 = Instant::now();
        for q in &qps {
            f(q);
        }
        t0.elapsed().as_secs_f64() * 1e6 / qps.len() as f64
    };
    let t_dense = time(&mut |q| {
        dense.solve(q, &mut sol);
    });
    let t_all = time(&mut |q| {
        qp::solve_clarabel(q, &all, None, opts, &mut sol);
    });
    let t_near = time(&mut |q| {
        qp::solve_clarabel(q, &near, None, opts, &mut sol);
    });
    println!(
        "per QP (6 variables, 125 rows): dense {t_dense:.1} us, Clarabel all rows {t_all:.1} us, Clarabel 10 rows {t_near:.1} us"
    );
}

/// The service scenario in closed loop, as a regression test: with the default budget every
/// plan is admissible (the SQP neither stalls nor loses its curvature model over the run) and
/// no call exceeds the budget.
#[test]
fn service_scenario_stays_feasible_within_budget() {
    let config = OptimizerConfig::default();
    for (skill, stats) in ["wave", "cycloid"]
        .iter()
        .zip(service(&config, true, 400, false))
    {
        assert_eq!(stats.infeasible, 0, "{skill}");
        assert!(
            stats.active_us.len() > 100,
            "{skill}: constraints must be active"
        );
        let most = stats.qps.iter().fold(0.0, |m: f64, &q| m.max(q));
        assert!(
            most <= config.sqp.max_qp_solves as f64,
            "{skill}: {most} QPs"
        );
    }
}
