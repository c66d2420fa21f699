//! The minimal-intervention baseline (method §5; Broad et al., Rubagotti et al. in the paper).
//!
//! Predict the operator's command as constant, `ĥ(t) = h_c`, and change it as little as the
//! environment requires over the horizon:
//!
//! ```text
//! min_{u_0..u_{M−1}} Σ_j ‖u_j − h_c‖²
//!   s.t.  x_0 = x_c,  x_{j+1} = x_j + Δt u_j,              Δt = T_f / M
//!         g(x_{j+1}, t_c + (j+1)Δt) ≤ 0                     position rows of ẽ
//!         g(u_j) ≤ 0                                        speed rows
//! ```
//!
//! Board, half-plane and per-axis speed rows are linear in `u` and hold exactly in every QP;
//! circles, edges and the speed norm are handled by the same SQP as the trajectory optimiser
//! (linearised at the iterate, ℓ1 merit, elastic fallback). It keeps the robot safe but knows
//! nothing of the pattern: it is the foil for shared control.
//!
//! Contract: with no active constraint the plan is the constant command (bit for bit, no QP);
//! otherwise the same statuses as [`crate::optimize`]: feasible to `1e-6` on the grid, or a
//! flagged best effort. An SQP from the command that ends inadmissible is run once more with
//! standing still (`u = 0`) as a start, and the less violating answer is kept.
//! `velocities[j]` is the command on `[t_j, t_{j+1})`; the last entry repeats `u_{M−1}`. Errors
//! only for bad input.

use crate::constraints::{ConstraintValue, Environment};
use crate::error::{all_finite, finite, CoreResult};
use crate::optimize::sqp::{self, Nlp, Objective, Rows, Workspace};
use crate::optimize::{
    ActiveCounts, HorizonPlan, OptimizerConfig, PlanStatus, PLAN_FEASIBILITY_TOL,
};

/// Typical command magnitude (m/s), the trust-region scale of every `u_j` component.
const COMMAND_SCALE: f64 = 0.1;

/// The stacked commands' constraint rows.
struct CommandRows<'a> {
    env: &'a Environment,
    x_c: [f64; 2],
    t_c: f64,
    dt: f64,
    steps: usize,
    buf: Vec<ConstraintValue>,
}

impl Nlp for CommandRows<'_> {
    fn n(&self) -> usize {
        2 * self.steps
    }

    fn eval(&mut self, u: &[f64], with_jac: bool, rows: &mut Rows) {
        let n = u.len();
        rows.clear();
        let mut x = self.x_c;
        for j in 0..self.steps {
            let uj = [u[2 * j], u[2 * j + 1]];
            x = [x[0] + self.dt * uj[0], x[1] + self.dt * uj[1]];
            self.buf.clear();
            let t = self.t_c + (j + 1) as f64 * self.dt;
            self.env.position_constraints(x, t, &mut self.buf);
            let n_pos = self.buf.len();
            self.env.speed_constraints(uj, &mut self.buf);
            for (r, c) in self.buf.iter().enumerate() {
                rows.g.push(c.g);
                rows.kind.push(c.kind);
                if with_jac {
                    let start = rows.grad.len();
                    rows.grad.resize(start + n, 0.0);
                    let row = &mut rows.grad[start..];
                    if r < n_pos {
                        // x_{j+1} depends on u_0..u_j, each with weight Δt.
                        for i in 0..=j {
                            row[2 * i] = self.dt * c.grad[0];
                            row[2 * i + 1] = self.dt * c.grad[1];
                        }
                    } else {
                        row[2 * j] = c.grad[0];
                        row[2 * j + 1] = c.grad[1];
                    }
                }
            }
        }
    }
}

/// The minimal-intervention plan from `x_c` at `t_c` for the current command `h_c`, on the
/// horizon grid and with the SQP settings of `config`.
pub fn minimal_intervention(
    h_c: [f64; 2],
    x_c: [f64; 2],
    t_c: f64,
    env: &Environment,
    config: &OptimizerConfig,
) -> CoreResult<HorizonPlan> {
    all_finite("h_c", &h_c)?;
    all_finite("x_c", &x_c)?;
    finite("t_c", t_c)?;
    env.validate()?;
    config.validate()?;
    let steps = config.steps;
    let dt = config.horizon / steps as f64;
    let n = 2 * steps;
    let target: Vec<f64> = (0..n).map(|k| h_c[k % 2]).collect();
    let weights = vec![1.0; n];
    let lo = vec![f64::NEG_INFINITY; n];
    let hi = vec![f64::INFINITY; n];
    let scales = vec![COMMAND_SCALE; n];
    let obj = Objective {
        target: &target,
        weights: &weights,
        lo: &lo,
        hi: &hi,
        scales: &scales,
    };
    let mut nlp = CommandRows {
        env,
        x_c,
        t_c,
        dt,
        steps,
        buf: Vec::with_capacity(env.n_position_rows() + env.n_speed_rows()),
    };
    let mut work = Workspace::default();
    let budget = config.sqp.max_qp_solves;
    let mut res = sqp::solve(&mut nlp, &obj, &[], &config.sqp, &mut work, budget);
    if res.max_violation > PLAN_FEASIBILITY_TOL {
        // From the operator's command, the rows linearised deep inside a zone can keep every QP
        // infeasible (a robot in front of a zone, pushed into it). Standing still is admissible
        // wherever the start is, against static constraints, and the SQP keeps an admissible
        // start as its answer at worst: once more from there, with a budget of its own.
        let rest = vec![0.0; n];
        let again = sqp::solve(&mut nlp, &obj, &[&rest], &config.sqp, &mut work, budget);
        res = res.or_less_violating(again);
    }

    let mut positions = Vec::with_capacity(steps + 1);
    let mut velocities = Vec::with_capacity(steps + 1);
    let mut x = x_c;
    positions.push(x);
    for j in 0..steps {
        let u = [res.z[2 * j], res.z[2 * j + 1]];
        velocities.push(u);
        x = [x[0] + dt * u[0], x[1] + dt * u[1]];
        positions.push(x);
    }
    velocities.push(velocities[steps - 1]);
    Ok(HorizonPlan {
        t_c,
        times: (0..=steps).map(|j| j as f64 * dt).collect(),
        positions,
        velocities,
        status: PlanStatus::of(&res),
        sqp_iterations: res.iterations,
        qp_solves: res.qp_solves,
        max_violation: res.max_violation,
        active: ActiveCounts::from_rows(&res.rows),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::constraints::{Circle, ConstraintKind, MovingEdge, Obstacle, Side};
    use crate::error::CoreError;
    use crate::optimize::tests::board;

    fn admissible(plan: &HorizonPlan, env: &Environment) {
        for j in 1..plan.times.len() {
            let t = plan.t_c + plan.times[j];
            assert!(
                env.position_violation(plan.positions[j], t) <= 1e-6,
                "point {j}"
            );
            assert!(
                env.speed_violation(plan.velocities[j - 1]) <= 1e-6,
                "command {j}"
            );
        }
    }

    #[test]
    fn nothing_active_keeps_the_constant_command() {
        let cfg = OptimizerConfig::default();
        let env = board(1.0);
        let h = [0.1, -0.05];
        let plan = minimal_intervention(h, [0.0, 0.0], 2.0, &env, &cfg).unwrap();
        assert_eq!(plan.status, PlanStatus::Unconstrained);
        assert_eq!(plan.qp_solves, 0);
        assert!(plan
            .velocities
            .iter()
            .all(|u| u[0].to_bits() == h[0].to_bits() && u[1].to_bits() == h[1].to_bits()));
        assert_eq!(plan.positions.len(), cfg.steps + 1);
        let end = plan.positions[cfg.steps];
        assert!((end[0] - 0.1).abs() < 1e-12 && (end[1] + 0.05).abs() < 1e-12);
    }

    #[test]
    fn boundary_edge_circle_and_speed_are_respected() {
        let cfg = OptimizerConfig::default();
        let mut env = board(0.05);
        env.speed.v_max = Some(0.15);
        env.obstacles.push(Obstacle::Circle(Circle {
            centre: [0.0, 0.1],
            radius: 0.03,
            velocity: [0.0, 0.0],
            stamp: 0.0,
        }));
        env.obstacles.push(Obstacle::Edge(MovingEdge {
            a: [-0.5, -0.05],
            b: [0.5, -0.05],
            stamp: 0.0,
            velocity: [0.0, 0.05],
            angular_velocity: 0.0,
            side: Side::Left,
            margin: 0.01,
        }));
        let h = [0.12, 0.12];
        let plan = minimal_intervention(h, [0.0, 0.0], 0.0, &env, &cfg).unwrap();
        assert_eq!(plan.status, PlanStatus::Feasible, "{plan:?}");
        admissible(&plan, &env);
        assert!(plan.active.of(ConstraintKind::Board) > 0);
        // The command is changed only where needed: the first step is close to h_c.
        let u0 = plan.velocities[0];
        assert!(u0[0].hypot(u0[1]) <= 0.15 + 1e-6);
    }

    #[test]
    fn impossible_case_is_a_flagged_best_effort() {
        let cfg = OptimizerConfig::default();
        // Off the board, and too slow to get back onto it within the first step.
        let mut env = board(-0.3);
        env.speed.v_max = Some(0.2);
        let plan = minimal_intervention([0.1, 0.0], [0.0, 0.0], 0.0, &env, &cfg).unwrap();
        assert_eq!(plan.status, PlanStatus::Infeasible);
        assert!(plan.max_violation > 0.0 && plan.positions.iter().all(|p| p[0].is_finite()));
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let cfg = OptimizerConfig::default();
        let env = board(1.0);
        assert!(matches!(
            minimal_intervention([f64::NAN, 0.0], [0.0, 0.0], 0.0, &env, &cfg),
            Err(CoreError::NonFinite { .. })
        ));
        let mut bad = env.clone();
        bad.board.as_mut().unwrap().min[0] = 2.0;
        assert!(minimal_intervention([0.1, 0.0], [0.0, 0.0], 0.0, &bad, &cfg).is_err());
    }
}
