//! A small SQP for `min Σ_k w_k (z_k − ẑ_k)²  s.t.  g_i(z) ≤ 0,  lo ≤ z ≤ hi`.
//!
//! Shared by the trajectory optimiser (z = θ) and the minimal-intervention baseline
//! (z = the stacked commands). Each iteration linearises every row at `z`,
//!
//! ```text
//! min_d ½ dᵀBd + 2W(z − ẑ)·d   s.t.  g_i(z) + ∇g_i(z)·d ≤ −b   (every row i)
//!                                   max(lo − z, −Δ s) ≤ d ≤ min(hi − z, Δ s)
//! ```
//!
//! (`B` a damped-BFGS model of the Lagrangian's Hessian, kept across calls and kept well
//! conditioned; `b` a tiny back-off; `Δ` a trust radius in units of the scales `s`) and solves it
//! with the dense dual active-set solver of [`super::qp`] in the scaled variables `d / s`.
//! Variables with `lo = hi` are fixed and left out. While the iterate is infeasible the cost's
//! pull `2W(z − ẑ)` is dropped (a restoration step: the nearest linearised-feasible point), so
//! an admissible iterate comes first; then steps are accepted on the ℓ1 merit
//! `f(z) + μ Σ max(0, g_i)`, with one second-order correction before the trust radius shrinks.
//! An infeasible QP is replaced by its ℓ∞-elastic version (one slack bounding every row's
//! violation, penalty `elastic_penalty`), so a best-effort iterate always comes back; Clarabel
//! solves the ℓ1-elastic QP only if the dense solver fails numerically.
//!
//! Work is bounded by a count, not a clock: at most `qp_budget` QPs per call, so a cycle's cost
//! is deterministic. The SQP stops when the iterate satisfies every row to `feasibility_tol` and
//! the last optimality step was below `step_tol`. When the budget runs out first it returns the
//! cheapest feasible iterate it has seen (the starts included) or, if none, its last iterate,
//! whose violation flags it. Run every cycle from the previous solution, this is a real-time
//! iteration: what one cycle leaves unfinished, the next continues.

use super::curvature::Curvature;
use super::qp::{
    cholesky, elastic_linf, solve_clarabel, ClarabelOptions, DenseQp, DenseStatus, QpData,
    QpSolution,
};
use crate::constraints::ConstraintKind;
use crate::error::{CoreError, CoreResult};

/// Settings of the SQP and of its QPs.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SqpSettings {
    /// Most SQP iterations (accepted or rejected steps) from one start.
    pub max_iterations: usize,
    /// Most QP solves per call, over every start (the per-cycle work budget).
    pub max_qp_solves: usize,
    /// An iterate is feasible when every `g_i ≤ feasibility_tol`.
    pub feasibility_tol: f64,
    /// Linearised rows are imposed as `≤ −backoff`, so rounding cannot push the plan out.
    pub backoff: f64,
    /// Rows with `g ≥ −activation_margin` at the iterate enter the elastic QP.
    pub activation_margin: f64,
    /// Stop when a feasible iterate was reached by a step below this (∞-norm, in scales).
    pub step_tol: f64,
    /// While the iterate is infeasible, take restoration steps (the QP without the cost's
    /// gradient: the nearest linearised-feasible point) before optimality steps.
    pub restore_first: bool,
    /// Initial trust radius (∞-norm, in scales); `∞` until a step is rejected.
    pub initial_trust: f64,
    /// Penalty on the slack of the elastic QP (per metre of violation).
    pub elastic_penalty: f64,
    /// Keep the curvature model across calls (else every call starts from `B = 2W`).
    pub keep_curvature: bool,
    /// Clarabel (elastic and fallback QPs): most interior-point iterations.
    pub qp_max_iter: u32,
    /// Clarabel: gap and feasibility tolerance.
    pub qp_tol: f64,
    /// Clarabel: equilibrate the data.
    pub qp_equilibrate: bool,
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 20,
            max_qp_solves: 12,
            feasibility_tol: 1e-7,
            backoff: 1e-7,
            activation_margin: 0.01,
            step_tol: 1e-3,
            restore_first: true,
            initial_trust: f64::INFINITY,
            elastic_penalty: 1e6,
            keep_curvature: true,
            qp_max_iter: 50,
            qp_tol: 1e-8,
            qp_equilibrate: true,
        }
    }
}

impl SqpSettings {
    /// Checks every setting's range.
    pub fn validate(&self) -> CoreResult<()> {
        let bad = |m: &str| Err(CoreError::InvalidConfig(format!("sqp: {m}")));
        if self.max_iterations == 0 || self.max_qp_solves == 0 || self.qp_max_iter == 0 {
            return bad("iteration limits must be positive");
        }
        let positive = [
            self.feasibility_tol,
            self.step_tol,
            self.elastic_penalty,
            self.qp_tol,
        ];
        if positive.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return bad("tolerances and the elastic penalty must be positive and finite");
        }
        if self.initial_trust.is_nan() || self.initial_trust <= 0.0 {
            return bad("the initial trust radius must be positive");
        }
        let non_negative = [self.backoff, self.activation_margin];
        if non_negative.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return bad("back-off and margins must be non-negative and finite");
        }
        if self.feasibility_tol >= 1e-6 {
            return bad("feasibility_tol must be below the 1e-6 plan guarantee");
        }
        Ok(())
    }

    fn clarabel(&self) -> ClarabelOptions {
        ClarabelOptions {
            max_iter: self.qp_max_iter,
            tol: self.qp_tol,
            equilibrate: self.qp_equilibrate,
        }
    }
}

/// Constraint rows evaluated at one point: `g[i]`, and row-major gradients `grad[i * n + k]`.
#[derive(Clone, Debug, Default)]
pub(crate) struct Rows {
    pub g: Vec<f64>,
    pub grad: Vec<f64>,
    pub kind: Vec<ConstraintKind>,
}

impl Rows {
    pub fn clear(&mut self) {
        self.g.clear();
        self.grad.clear();
        self.kind.clear();
    }

    /// Largest `max(0, g_i)`.
    pub fn max_violation(&self) -> f64 {
        self.g.iter().fold(0.0, |m, &g| m.max(g))
    }

    fn l1_violation(&self) -> f64 {
        self.g.iter().map(|g| g.max(0.0)).sum()
    }
}

/// The constraint side of a problem: evaluates every row (always the same rows, in order).
pub(crate) trait Nlp {
    fn n(&self) -> usize;
    fn eval(&mut self, z: &[f64], with_jac: bool, rows: &mut Rows);
}

/// The cost and box of a problem.
pub(crate) struct Objective<'a> {
    pub target: &'a [f64],
    pub weights: &'a [f64],
    pub lo: &'a [f64],
    pub hi: &'a [f64],
    pub scales: &'a [f64],
}

impl Objective<'_> {
    pub fn cost(&self, z: &[f64]) -> f64 {
        (0..z.len())
            .map(|k| self.weights[k] * (z[k] - self.target[k]).powi(2))
            .sum()
    }

    pub fn bound_violation(&self, z: &[f64]) -> f64 {
        (0..z.len()).fold(0.0, |m: f64, k| {
            m.max(self.lo[k] - z[k]).max(z[k] - self.hi[k])
        })
    }

    /// `z` clamped into the box.
    pub fn project(&self, z: &[f64]) -> Vec<f64> {
        (0..z.len())
            .map(|k| z[k].clamp(self.lo[k], self.hi[k]))
            .collect()
    }
}

/// How an SQP call ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Outcome {
    /// The target itself satisfies everything; no QP was solved.
    Unconstrained,
    /// A feasible KKT point (to the tolerances).
    Converged,
    /// Limits reached or no feasible point found: the best iterate.
    BestEffort,
}

#[derive(Clone, Debug)]
pub(crate) struct SqpResult {
    pub z: Vec<f64>,
    pub rows: Rows,
    pub outcome: Outcome,
    pub iterations: usize,
    pub qp_solves: usize,
    /// Largest row or bound violation at `z`.
    pub max_violation: f64,
}

/// Reusable buffers and the curvature model of one SQP user.
#[derive(Clone, Debug, Default)]
pub(crate) struct Workspace {
    pub curvature: Curvature,
    dense: DenseQp,
    qp: QpData,
    sol: QpSolution,
    selected: Vec<usize>,
    selected_f: Vec<f64>,
    elastic: QpData,
}

/// A candidate answer: the cheapest feasible iterate, or the smallest-merit one.
struct Incumbent {
    z: Vec<f64>,
    rows: Rows,
    cost: f64,
}

/// Runs the SQP from the best of the target and `starts` (or returns the target if it is
/// feasible), solving at most `qp_budget` QPs.
pub(crate) fn solve(
    nlp: &mut dyn Nlp,
    obj: &Objective<'_>,
    starts: &[&[f64]],
    settings: &SqpSettings,
    ws: &mut Workspace,
    qp_budget: usize,
) -> SqpResult {
    let n = nlp.n();
    let mut rows = Rows::default();
    nlp.eval(obj.target, false, &mut rows);
    if rows.max_violation() <= 0.0 && obj.bound_violation(obj.target) <= 0.0 {
        return SqpResult {
            z: obj.target.to_vec(),
            rows,
            outcome: Outcome::Unconstrained,
            iterations: 0,
            qp_solves: 0,
            max_violation: 0.0,
        };
    }
    let free: Vec<usize> = (0..n).filter(|&k| obj.lo[k] < obj.hi[k]).collect();
    if settings.keep_curvature {
        ws.curvature.reset_if_needed(&free, obj.weights, obj.scales);
    } else {
        ws.curvature.reset(&free, obj.weights, obj.scales);
    }
    let tol = settings.feasibility_tol;
    let feasible = |r: &Rows| r.max_violation() <= tol;

    // Pick the start with the smallest merit (feasibility first), projected onto the box. The
    // target's rows are known already; the others are evaluated with their Jacobian, which the
    // chosen start needs.
    let mut mu = 1.0;
    let mut best_feasible: Option<Incumbent> = None;
    let consider = |cand: &[f64], r: &Rows, best: &mut Option<Incumbent>| {
        let cost = obj.cost(cand);
        if feasible(r) && best.as_ref().is_none_or(|b| cost < b.cost) {
            *best = Some(Incumbent {
                z: cand.to_vec(),
                rows: r.clone(),
                cost,
            });
        }
        cost + 1e3 * mu * r.l1_violation()
    };
    let target = obj.project(obj.target);
    let mut z = target.clone();
    let mut z_has_jac = false;
    if obj.bound_violation(obj.target) > 0.0 {
        nlp.eval(&target, false, &mut rows);
    }
    let mut best_merit = consider(&target, &rows, &mut best_feasible);
    let mut cand_rows = Rows::default();
    for start in starts {
        let cand = obj.project(start);
        nlp.eval(&cand, true, &mut cand_rows);
        let merit = consider(&cand, &cand_rows, &mut best_feasible);
        if merit < best_merit {
            best_merit = merit;
            z = cand;
            std::mem::swap(&mut rows, &mut cand_rows);
            z_has_jac = true;
        }
    }
    if !z_has_jac {
        nlp.eval(&z, true, &mut rows);
    }
    let n_rows = rows.g.len();

    let mut trust = settings.initial_trust;
    let mut iterations = 0;
    let mut qp_solves = 0;
    let mut outcome = Outcome::BestEffort;
    let mut trial_rows = Rows::default();
    // Size of the last accepted optimality step (in scales).
    let mut last_step = f64::INFINITY;
    let mut stalled = 0;

    while iterations < settings.max_iterations && qp_solves < qp_budget {
        if feasible(&rows) && last_step <= settings.step_tol {
            outcome = Outcome::Converged;
            break;
        }
        iterations += 1;
        // While infeasible, restore first: the nearest point of the linearised feasible set (the
        // cost's pull dropped). Its steps are short and accurate, and every feasible iterate is
        // an admissible answer should the budget run out.
        let restoring = settings.restore_first && !feasible(&rows);
        qp_solves += 1;
        let Some(d) = step(ws, obj, &free, &z, &rows, trust, None, restoring, settings) else {
            break;
        };
        let duals = ws.sol.duals.clone();
        if !restoring {
            let max_dual = duals.iter().fold(0.0, |m: f64, &v| m.max(v));
            mu = f64::max(mu, 2.0 * max_dual);
        }
        let trial: Vec<f64> = (0..n).map(|k| z[k] + d[k]).collect();
        nlp.eval(&trial, true, &mut trial_rows);
        let step_norm = scaled_norm(&d, obj.scales, &free);
        // KKT: a feasible iterate whose QP step is negligible is a solution. Take the step if it
        // stays feasible (it only moves towards the back-off), else stay.
        if step_norm <= settings.step_tol && feasible(&rows) {
            if feasible(&trial_rows) && obj.bound_violation(&trial) <= 0.0 {
                z = trial;
                std::mem::swap(&mut rows, &mut trial_rows);
            }
            outcome = Outcome::Converged;
            break;
        }
        let viol_before = rows.l1_violation();
        let merit_z = obj.cost(&z) + mu * viol_before;
        let model_viol: f64 = (0..n_rows)
            .map(|i| (rows.g[i] + dot_row(&rows.grad[i * n..(i + 1) * n], &d)).max(0.0))
            .sum();
        let predicted = merit_z - (obj.cost(&trial) + mu * model_viol);
        let accept = |tr: &Rows, zt: &[f64]| {
            if restoring {
                return feasible(tr) || tr.l1_violation() <= 0.9 * viol_before;
            }
            let merit_t = obj.cost(zt) + mu * tr.l1_violation();
            merit_t <= merit_z - 1e-4 * predicted.max(0.0) || feasible(tr) && merit_t <= merit_z
        };
        let mut accepted = None;
        if accept(&trial_rows, &trial) {
            accepted = Some((trial, step_norm));
        } else if qp_solves < qp_budget {
            // Second-order correction: re-linearise the constant term at the trial point.
            let rhs: Vec<f64> = (0..n_rows)
                .map(|i| trial_rows.g[i] - dot_row(&rows.grad[i * n..(i + 1) * n], &d))
                .collect();
            qp_solves += 1;
            if let Some(d2) = step(
                ws,
                obj,
                &free,
                &z,
                &rows,
                trust,
                Some(&rhs),
                restoring,
                settings,
            ) {
                let trial2: Vec<f64> = (0..n).map(|k| z[k] + d2[k]).collect();
                nlp.eval(&trial2, true, &mut trial_rows);
                if obj.bound_violation(&trial2) <= 0.0 && accept(&trial_rows, &trial2) {
                    accepted = Some((trial2, scaled_norm(&d2, obj.scales, &free)));
                }
            }
        }
        if let Some((z_new, norm)) = accepted {
            if restoring {
                // Not a sign of optimality: the next optimality step must be small to stop.
                last_step = f64::INFINITY;
            } else {
                last_step = norm;
                update_curvature(ws, obj, &free, &z, &z_new, &rows, &trial_rows, &duals);
            }
            z = z_new;
            std::mem::swap(&mut rows, &mut trial_rows);
            if feasible(&rows) {
                let cost = obj.cost(&z);
                if best_feasible.as_ref().is_none_or(|b| cost < b.cost) {
                    best_feasible = Some(Incumbent {
                        z: z.clone(),
                        rows: rows.clone(),
                        cost,
                    });
                }
            }
            if trust.is_finite() && norm >= 0.9 * trust {
                trust *= 2.0;
            }
            // An infeasible problem: stop once the violation no longer decreases.
            let viol_new = rows.l1_violation();
            if !feasible(&rows) && viol_before > 0.0 {
                if viol_new >= 0.999 * viol_before {
                    stalled += 1;
                    if stalled >= 2 {
                        break;
                    }
                } else {
                    stalled = 0;
                }
            } else {
                stalled = 0;
            }
        } else {
            trust = 0.5 * step_norm.min(trust);
            last_step = f64::INFINITY;
            if trust < 1e-9 {
                break;
            }
        }
    }
    if outcome != Outcome::Converged && feasible(&rows) && last_step <= settings.step_tol {
        outcome = Outcome::Converged;
    }
    // Out of budget: a feasible iterate beats an infeasible one, a cheaper feasible one beats
    // a dearer one.
    if outcome != Outcome::Converged {
        if let Some(best) = best_feasible {
            if !feasible(&rows) || best.cost < obj.cost(&z) {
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
        iterations,
        qp_solves,
        max_violation,
    }
}

/// Builds the QP at `z` in scaled free variables and solves it; returns the full step `d`.
/// The dense solver first; Clarabel's elastic QP when the QP is infeasible, its plain QP when
/// the dense solver fails numerically. `rhs_override[i]` replaces `g_i(z)` (second-order
/// correction).
#[allow(clippy::too_many_arguments)]
fn step(
    ws: &mut Workspace,
    obj: &Objective<'_>,
    free: &[usize],
    z: &[f64],
    rows: &Rows,
    trust: f64,
    rhs_override: Option<&[f64]>,
    restoring: bool,
    settings: &SqpSettings,
) -> Option<Vec<f64>> {
    let n = z.len();
    let nf = free.len();
    let m = rows.g.len();
    let qp = &mut ws.qp;
    qp.reset(nf, m);
    let b = &ws.curvature.b;
    for (p, &kp) in free.iter().enumerate() {
        for (q, &kq) in free.iter().enumerate() {
            qp.h[p * nf + q] = obj.scales[kp] * b[q * nf + p] * obj.scales[kq];
        }
        qp.c[p] = if restoring {
            0.0
        } else {
            obj.scales[kp] * 2.0 * obj.weights[kp] * (z[kp] - obj.target[kp])
        };
        let s = obj.scales[kp];
        qp.hi[p] = ((obj.hi[kp] - z[kp]) / s).max(0.0).min(trust);
        qp.lo[p] = ((obj.lo[kp] - z[kp]) / s).min(0.0).max(-trust);
    }
    for i in 0..m {
        let grad = &rows.grad[i * n..(i + 1) * n];
        for (p, &kp) in free.iter().enumerate() {
            qp.a[i * nf + p] = grad[kp] * obj.scales[kp];
        }
        let g = rhs_override.map_or(rows.g[i], |r| r[i]);
        qp.b[i] = -g - settings.backoff;
    }
    let mut status = ws.dense.solve(qp, &mut ws.sol);
    if status == DenseStatus::Numerical && !cholesky(&qp.h, nf, &mut ws.selected_f) {
        // The curvature model lost definiteness in the scaled space: restart it from 2W.
        ws.curvature.reset(free, obj.weights, obj.scales);
        for (p, &kp) in free.iter().enumerate() {
            qp.h[p * nf..(p + 1) * nf].fill(0.0);
            qp.h[p * nf + p] = obj.scales[kp] * obj.scales[kp] * 2.0 * obj.weights[kp];
        }
        status = ws.dense.solve(qp, &mut ws.sol);
    }
    let solved = match status {
        DenseStatus::Solved => Some(()),
        DenseStatus::Infeasible => {
            elastic_linf(qp, settings.elastic_penalty, &mut ws.elastic);
            let st = ws.dense.solve(&ws.elastic, &mut ws.sol);
            if st == DenseStatus::Solved {
                ws.sol.x.truncate(nf);
                Some(())
            } else {
                ws.selected.clear();
                ws.selected
                    .extend((0..m).filter(|&i| qp.b[i] <= settings.activation_margin));
                solve_clarabel(
                    qp,
                    &ws.selected,
                    Some(settings.elastic_penalty),
                    settings.clarabel(),
                    &mut ws.sol,
                )
            }
        }
        DenseStatus::Numerical => {
            ws.selected.clear();
            ws.selected
                .extend((0..m).filter(|&i| qp.b[i] <= settings.activation_margin));
            solve_clarabel(qp, &ws.selected, None, settings.clarabel(), &mut ws.sol).or_else(|| {
                solve_clarabel(
                    qp,
                    &ws.selected,
                    Some(settings.elastic_penalty),
                    settings.clarabel(),
                    &mut ws.sol,
                )
            })
        }
    };
    solved?;
    let mut d = vec![0.0; n];
    for (p, &k) in free.iter().enumerate() {
        d[k] = ws.sol.x[p] * obj.scales[k];
    }
    Some(d)
}

/// BFGS update from `z` to `z_new` with the QP's multipliers.
#[allow(clippy::too_many_arguments)]
fn update_curvature(
    ws: &mut Workspace,
    obj: &Objective<'_>,
    free: &[usize],
    z: &[f64],
    z_new: &[f64],
    rows: &Rows,
    new_rows: &Rows,
    duals: &[f64],
) {
    let n = z.len();
    let s: Vec<f64> = free.iter().map(|&k| z_new[k] - z[k]).collect();
    let y: Vec<f64> = free
        .iter()
        .map(|&k| {
            let mut y = 2.0 * obj.weights[k] * (z_new[k] - z[k]);
            for (i, &l) in duals.iter().enumerate() {
                if l != 0.0 {
                    y += l * (new_rows.grad[i * n + k] - rows.grad[i * n + k]);
                }
            }
            y
        })
        .collect();
    ws.curvature.update(&s, &y);
}

fn dot_row(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn scaled_norm(d: &[f64], scales: &[f64], free: &[usize]) -> f64 {
    free.iter()
        .fold(0.0, |m: f64, &k| m.max((d[k] / scales[k]).abs()))
}
