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
//! A re-timed plan ([`crate::profile`]) evaluates the model at model times `τ̃_j` while the
//! checks stand for real times `t_j`: obstacles are placed at `t_c + t_j`, and the real velocity
//! is the model's times the rate `dτ̃/dt` (held fixed over the solve), so the speed and
//! acceleration rows limit what the robot does.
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
    /// Model times of the checks (the real ones unless the plan is re-timed).
    pub(super) grid: &'a [f64],
    /// Real times of the checks, after `t_c`.
    pub(super) real: &'a [f64],
    /// `dτ̃/dt` at each check (1 unless re-timed).
    pub(super) rate: &'a [f64],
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
            if self.real[j] > 0.0 {
                self.env.position_constraints(
                    self.path.x[j],
                    self.t_c + self.real[j],
                    &mut self.buf,
                );
            }
            let n_pos = self.buf.len();
            let r = self.rate[j];
            let u = self.path.u[j];
            self.env
                .speed_constraints([u[0] * r, u[1] * r], &mut self.buf);
            for (row, c) in self.buf.iter().enumerate() {
                rows.g.push(c.g);
                rows.kind.push(c.kind);
                if with_jac {
                    let (jac, scale) = if row < n_pos {
                        (self.path.dx_row(j), 1.0)
                    } else {
                        (self.path.du_row(j), r)
                    };
                    rows.grad.extend(
                        (0..n).map(|k| scale * (c.grad[0] * jac[k][0] + c.grad[1] * jac[k][1])),
                    );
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
            let dt = self.real[j + 1] - self.real[j];
            if dt <= 0.0 {
                continue;
            }
            let (r0, r1) = (self.rate[j], self.rate[j + 1]);
            let (u0, u1) = (self.path.u[j], self.path.u[j + 1]);
            let a = [
                (r1 * u1[0] - r0 * u0[0]) / dt,
                (r1 * u1[1] - r0 * u0[1]) / dt,
            ];
            let norm = a[0].hypot(a[1]);
            rows.g.push(norm - a_max);
            rows.kind.push(ConstraintKind::Speed);
            if with_jac {
                let dir = if norm > 1e-12 {
                    [a[0] / norm, a[1] / norm]
                } else {
                    [0.0; 2]
                };
                let (j0, j1) = (self.path.du_row(j), self.path.du_row(j + 1));
                rows.grad.extend((0..n).map(|k| {
                    (dir[0] * (r1 * j1[k][0] - r0 * j0[k][0])
                        + dir[1] * (r1 * j1[k][1] - r0 * j0[k][1]))
                        / dt
                }));
            }
        }
    }
}
