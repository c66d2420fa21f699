//! The constraint rows of `θ` on the optimiser's checks (the start, the points inside the first
//! interval, the grid),
//!
//! ```text
//! g(x(t_j; θ), t_c + t_j) ≤ 0   (t_j > 0),    g(u(t_j; θ)) ≤ 0,
//! ‖u(t_{j+1}) − u(t_j)‖ / (t_{j+1} − t_j) ≤ a_max   (consecutive checks, when a_max is set)
//! ```
//!
//! with their gradients through the path's Jacobian (`∂x/∂θ`, `∂u/∂θ`, chain rule).
//!
//! Contract: the same rows in the same order at every `θ` (the SQP's [`Nlp`] contract).

use super::sqp::{Nlp, Rows};
use crate::constraints::{ConstraintKind, Environment};
use crate::model::{evaluate_path, n_theta, PathEval};
use crate::skill::SkillPattern;

/// The constraint rows of `θ` on the horizon grid.
pub(super) struct ThetaRows<'a> {
    pub(super) skill: &'a dyn SkillPattern,
    pub(super) env: &'a Environment,
    pub(super) x_c: [f64; 2],
    pub(super) t_c: f64,
    pub(super) grid: &'a [f64],
    pub(super) path: &'a mut PathEval,
    pub(super) buf: Vec<crate::constraints::ConstraintValue>,
}

impl Nlp for ThetaRows<'_> {
    fn n(&self) -> usize {
        n_theta(self.skill)
    }

    fn eval(&mut self, theta: &[f64], with_jac: bool, rows: &mut Rows) {
        let n = theta.len();
        evaluate_path(self.skill, theta, self.x_c, self.grid, with_jac, self.path);
        rows.clear();
        for j in 0..self.grid.len() {
            self.buf.clear();
            // At t = 0 the position is x_c whatever θ is: only the speed is a row there.
            if self.grid[j] > 0.0 {
                self.env.position_constraints(
                    self.path.x[j],
                    self.t_c + self.grid[j],
                    &mut self.buf,
                );
            }
            let n_pos = self.buf.len();
            self.env.speed_constraints(self.path.u[j], &mut self.buf);
            for (r, c) in self.buf.iter().enumerate() {
                rows.g.push(c.g);
                rows.kind.push(c.kind);
                if with_jac {
                    let jac = if r < n_pos {
                        self.path.dx_row(j)
                    } else {
                        self.path.du_row(j)
                    };
                    rows.grad
                        .extend((0..n).map(|k| c.grad[0] * jac[k][0] + c.grad[1] * jac[k][1]));
                }
            }
        }
        if let Some(a_max) = self.env.speed.a_max {
            self.acceleration_rows(a_max, n, with_jac, rows);
        }
    }
}

impl ThetaRows<'_> {
    /// `‖u_{j+1} − u_j‖ / (t_{j+1} − t_j) ≤ a_max` between consecutive points: the plan's
    /// acceleration, by difference on the grid (its gradient is the difference of the `u`
    /// rows, divided by the step).
    fn acceleration_rows(&self, a_max: f64, n: usize, with_jac: bool, rows: &mut Rows) {
        for j in 0..self.grid.len().saturating_sub(1) {
            let dt = self.grid[j + 1] - self.grid[j];
            if dt <= 0.0 {
                continue;
            }
            let (u0, u1) = (self.path.u[j], self.path.u[j + 1]);
            let a = [(u1[0] - u0[0]) / dt, (u1[1] - u0[1]) / dt];
            let norm = a[0].hypot(a[1]);
            rows.g.push(norm - a_max);
            rows.kind.push(ConstraintKind::Speed);
            if with_jac {
                let dir = if norm > 1e-12 {
                    [a[0] / norm, a[1] / norm]
                } else {
                    [0.0; 2]
                };
                let (r0, r1) = (self.path.du_row(j), self.path.du_row(j + 1));
                rows.grad.extend((0..n).map(|k| {
                    (dir[0] * (r1[k][0] - r0[k][0]) + dir[1] * (r1[k][1] - r0[k][1])) / dt
                }));
            }
        }
    }
}
