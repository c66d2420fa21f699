//! One call of the SQP from its chosen start: iterate, accept or reject steps, and answer.
//!
//! ```text
//! merit  φ(z) = f(z) + μ Σ_i max(0, g_i(z)),   μ ≥ 2 max λ_i  (the QP's multipliers)
//! accept z + d  when  φ(z + d) ≤ φ(z) − 10⁻⁴ · pred  or it is feasible with φ(z + d) ≤ φ(z),
//! pred = φ(z) − (f(z + d) + μ Σ_i max(0, g_i + ∇g_i·d));   restoring: accept what is feasible
//! or lowers the violation by 10 %
//! ```
//!
//! A rejected step gets one second-order correction, then the trust radius shrinks to half the
//! step; an accepted one updates the curvature (after optimality steps), the incumbent and, when
//! the step reached 90 % of the radius, doubles it. An infeasible problem stops when two steps
//! in a row lower the violation by less than 0.1 %.
//!
//! Contract: at most the caller's QP budget of QPs; the answer is the last iterate unless it did
//! not converge and a feasible incumbent beats it.

use super::subproblem::{dot_row, scaled_norm, step, update_curvature};
use super::{feasible, offer, Incumbent, Nlp, Objective, Outcome, Rows, SqpResult};
use super::{SqpSettings, Workspace};
use std::ops::ControlFlow;

/// The state of one SQP call between iterations.
pub(super) struct Iterate<'a> {
    pub(super) obj: &'a Objective<'a>,
    pub(super) settings: &'a SqpSettings,
    pub(super) free: &'a [usize],
    pub(super) n: usize,
    pub(super) n_rows: usize,
    /// `feasibility_tol`.
    pub(super) tol: f64,
    pub(super) z: Vec<f64>,
    /// The rows at `z`, with their Jacobian.
    pub(super) rows: Rows,
    pub(super) trial_rows: Rows,
    /// The merit's penalty on the violation.
    pub(super) mu: f64,
    pub(super) best_feasible: Option<Incumbent>,
    pub(super) trust: f64,
    pub(super) iterations: usize,
    pub(super) qp_solves: usize,
    pub(super) outcome: Outcome,
    /// Size of the last accepted optimality step (in scales).
    pub(super) last_step: f64,
    /// Steps in a row that did not lower the violation of an infeasible iterate.
    pub(super) stalled: usize,
}

impl Iterate<'_> {
    /// Iterates until converged, out of iterations or QPs, or stopped, and returns the answer.
    pub(super) fn run(
        mut self,
        nlp: &mut dyn Nlp,
        ws: &mut Workspace,
        qp_budget: usize,
    ) -> SqpResult {
        while self.iterations < self.settings.max_iterations && self.qp_solves < qp_budget {
            if feasible(&self.rows, self.tol) && self.last_step <= self.settings.step_tol {
                self.outcome = Outcome::Converged;
                break;
            }
            if self.iteration(nlp, ws, qp_budget).is_break() {
                break;
            }
        }
        self.finish()
    }

    /// One iteration: the QP step from `z`, then the step taken, or the trust radius shrunk.
    /// Breaks when the SQP is to stop.
    fn iteration(
        &mut self,
        nlp: &mut dyn Nlp,
        ws: &mut Workspace,
        qp_budget: usize,
    ) -> ControlFlow<()> {
        let (n, obj, settings) = (self.n, self.obj, self.settings);
        self.iterations += 1;
        // While infeasible, restore first: the nearest point of the linearised feasible set (the
        // cost's pull dropped). Its steps are short and accurate, and every feasible iterate is
        // an admissible answer should the budget run out.
        let restoring = settings.restore_first && !feasible(&self.rows, self.tol);
        self.qp_solves += 1;
        let free = self.free;
        let Some(d) = step(
            ws, obj, free, &self.z, &self.rows, self.trust, None, restoring, settings,
        ) else {
            return ControlFlow::Break(());
        };
        let duals = ws.sol.duals.clone();
        if !restoring {
            let max_dual = duals.iter().fold(0.0, |m: f64, &v| m.max(v));
            self.mu = f64::max(self.mu, 2.0 * max_dual);
        }
        let trial: Vec<f64> = (0..n).map(|k| self.z[k] + d[k]).collect();
        nlp.eval(&trial, true, &mut self.trial_rows);
        let step_norm = scaled_norm(&d, obj.scales, free);
        // KKT: a feasible iterate whose QP step is negligible is a solution. Take the step if it
        // stays feasible (it only moves towards the back-off), else stay.
        if step_norm <= settings.step_tol && feasible(&self.rows, self.tol) {
            if feasible(&self.trial_rows, self.tol) && obj.bound_violation(&trial) <= 0.0 {
                self.z = trial;
                std::mem::swap(&mut self.rows, &mut self.trial_rows);
            }
            self.outcome = Outcome::Converged;
            return ControlFlow::Break(());
        }
        let viol_before = self.rows.l1_violation();
        let accepted = self.accepted_step(
            nlp,
            ws,
            &d,
            trial,
            step_norm,
            restoring,
            viol_before,
            qp_budget,
        );
        if let Some((z_new, norm)) = accepted {
            return self.advance(ws, z_new, norm, restoring, &duals, viol_before);
        }
        self.trust = 0.5 * step_norm.min(self.trust);
        self.last_step = f64::INFINITY;
        if self.trust < 1e-9 {
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    }

    /// The step to take with its size: the trial point `z + d` if the merit accepts it, else
    /// (budget permitting) the second-order correction if it is accepted; `None` rejects both.
    #[allow(clippy::too_many_arguments)]
    fn accepted_step(
        &mut self,
        nlp: &mut dyn Nlp,
        ws: &mut Workspace,
        d: &[f64],
        trial: Vec<f64>,
        step_norm: f64,
        restoring: bool,
        viol_before: f64,
        qp_budget: usize,
    ) -> Option<(Vec<f64>, f64)> {
        let (n, obj, mu, tol) = (self.n, self.obj, self.mu, self.tol);
        let rows = &self.rows;
        let merit_z = obj.cost(&self.z) + mu * viol_before;
        let model_viol: f64 = (0..self.n_rows)
            .map(|i| (rows.g[i] + dot_row(&rows.grad[i * n..(i + 1) * n], d)).max(0.0))
            .sum();
        let predicted = merit_z - (obj.cost(&trial) + mu * model_viol);
        let accept = |tr: &Rows, zt: &[f64]| {
            if restoring {
                return feasible(tr, tol) || tr.l1_violation() <= 0.9 * viol_before;
            }
            let merit_t = obj.cost(zt) + mu * tr.l1_violation();
            merit_t <= merit_z - 1e-4 * predicted.max(0.0)
                || feasible(tr, tol) && merit_t <= merit_z
        };
        if accept(&self.trial_rows, &trial) {
            return Some((trial, step_norm));
        }
        if self.qp_solves >= qp_budget {
            return None;
        }
        // Second-order correction: re-linearise the constant term at the trial point.
        let rhs: Vec<f64> = (0..self.n_rows)
            .map(|i| self.trial_rows.g[i] - dot_row(&rows.grad[i * n..(i + 1) * n], d))
            .collect();
        self.qp_solves += 1;
        let d2 = step(
            ws,
            obj,
            self.free,
            &self.z,
            &self.rows,
            self.trust,
            Some(&rhs),
            restoring,
            self.settings,
        )?;
        let trial2: Vec<f64> = (0..n).map(|k| self.z[k] + d2[k]).collect();
        nlp.eval(&trial2, true, &mut self.trial_rows);
        if obj.bound_violation(&trial2) <= 0.0 && accept(&self.trial_rows, &trial2) {
            return Some((trial2, scaled_norm(&d2, obj.scales, self.free)));
        }
        None
    }

    /// Moves to the accepted `z_new` (a step of size `norm`, whose rows are in `trial_rows`):
    /// the curvature update, the incumbent, the trust radius, and the stall test of an
    /// infeasible problem, which breaks.
    fn advance(
        &mut self,
        ws: &mut Workspace,
        z_new: Vec<f64>,
        norm: f64,
        restoring: bool,
        duals: &[f64],
        viol_before: f64,
    ) -> ControlFlow<()> {
        if restoring {
            // Not a sign of optimality: the next optimality step must be small to stop.
            self.last_step = f64::INFINITY;
        } else {
            self.last_step = norm;
            let (rows, new_rows) = (&self.rows, &self.trial_rows);
            update_curvature(
                ws, self.obj, self.free, &self.z, &z_new, rows, new_rows, duals,
            );
        }
        self.z = z_new;
        std::mem::swap(&mut self.rows, &mut self.trial_rows);
        if feasible(&self.rows, self.tol) {
            let cost = self.obj.cost(&self.z);
            offer(&mut self.best_feasible, &self.z, &self.rows, cost);
        }
        if self.trust.is_finite() && norm >= 0.9 * self.trust {
            self.trust *= 2.0;
        }
        // An infeasible problem: stop once the violation no longer decreases.
        let viol_new = self.rows.l1_violation();
        if !feasible(&self.rows, self.tol) && viol_before > 0.0 {
            if viol_new >= 0.999 * viol_before {
                self.stalled += 1;
                if self.stalled >= 2 {
                    return ControlFlow::Break(());
                }
            } else {
                self.stalled = 0;
            }
        } else {
            self.stalled = 0;
        }
        ControlFlow::Continue(())
    }

    /// The answer: the last iterate, or the cheapest feasible one seen when the SQP did not
    /// converge.
    fn finish(self) -> SqpResult {
        let (obj, tol) = (self.obj, self.tol);
        let (mut z, mut rows, mut outcome) = (self.z, self.rows, self.outcome);
        if outcome != Outcome::Converged
            && feasible(&rows, tol)
            && self.last_step <= self.settings.step_tol
        {
            outcome = Outcome::Converged;
        }
        // Out of budget: a feasible iterate beats an infeasible one, a cheaper feasible one beats
        // a dearer one.
        if outcome != Outcome::Converged {
            if let Some(best) = self.best_feasible {
                if !feasible(&rows, tol) || best.cost < obj.cost(&z) {
                    z = best.z;
                    rows = best.rows;
                }
            }
        }
        let max_violation = rows.max_violation().max(obj.bound_violation(&z));
        SqpResult {
            z,
            rows,
            outcome,
            iterations: self.iterations,
            qp_solves: self.qp_solves,
            max_violation,
        }
    }
}
