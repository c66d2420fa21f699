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
use super::qp::{ClarabelOptions, DenseQp, QpData, QpSolution};
use crate::error::{CoreError, CoreResult};

mod iterate;
mod problem;
mod subproblem;

use iterate::Iterate;
pub(crate) use problem::{Nlp, Objective, Rows};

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

impl SqpResult {
    /// The less violating of `self` and `again` (a second run of the same problem from another
    /// start), carrying the work of both; `self` on a tie.
    pub fn or_less_violating(self, again: SqpResult) -> SqpResult {
        let (iterations, qp_solves) = (
            self.iterations + again.iterations,
            self.qp_solves + again.qp_solves,
        );
        let mut best = if again.max_violation < self.max_violation {
            again
        } else {
            self
        };
        best.iterations = iterations;
        best.qp_solves = qp_solves;
        best
    }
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
    let mu = 1.0;
    let (z, best_feasible) = pick_start(nlp, obj, starts, tol, mu, &mut rows);
    let sqp = Iterate {
        obj,
        settings,
        free: &free,
        n,
        n_rows: rows.g.len(),
        tol,
        z,
        rows,
        trial_rows: Rows::default(),
        mu,
        best_feasible,
        trust: settings.initial_trust,
        iterations: 0,
        qp_solves: 0,
        outcome: Outcome::BestEffort,
        last_step: f64::INFINITY,
        stalled: 0,
    };
    sqp.run(nlp, ws, qp_budget)
}

/// Every row holds to `tol`.
fn feasible(r: &Rows, tol: f64) -> bool {
    r.max_violation() <= tol
}

/// Keeps `z` as the incumbent if it is cheaper than the one in `best` (`z` must be feasible).
fn offer(best: &mut Option<Incumbent>, z: &[f64], rows: &Rows, cost: f64) {
    if best.as_ref().is_none_or(|b| cost < b.cost) {
        *best = Some(Incumbent {
            z: z.to_vec(),
            rows: rows.clone(),
            cost,
        });
    }
}

/// Picks the start with the smallest merit (feasibility first), projected onto the box, and
/// the cheapest feasible one among them. `rows` holds the target's rows on entry (their
/// Jacobian not needed unless the target is chosen) and the chosen start's, with their
/// Jacobian, on return.
fn pick_start(
    nlp: &mut dyn Nlp,
    obj: &Objective<'_>,
    starts: &[&[f64]],
    tol: f64,
    mu: f64,
    rows: &mut Rows,
) -> (Vec<f64>, Option<Incumbent>) {
    let mut best_feasible: Option<Incumbent> = None;
    let consider = |cand: &[f64], r: &Rows, best: &mut Option<Incumbent>| {
        let cost = obj.cost(cand);
        if feasible(r, tol) {
            offer(best, cand, r, cost);
        }
        cost + 1e3 * mu * r.l1_violation()
    };
    let target = obj.project(obj.target);
    let mut z = target.clone();
    let mut z_has_jac = false;
    if obj.bound_violation(obj.target) > 0.0 {
        nlp.eval(&target, false, rows);
    }
    let mut best_merit = consider(&target, rows, &mut best_feasible);
    let mut cand_rows = Rows::default();
    for start in starts {
        let cand = obj.project(start);
        nlp.eval(&cand, true, &mut cand_rows);
        let merit = consider(&cand, &cand_rows, &mut best_feasible);
        if merit < best_merit {
            best_merit = merit;
            z = cand;
            std::mem::swap(rows, &mut cand_rows);
            z_has_jac = true;
        }
    }
    if !z_has_jac {
        nlp.eval(&z, true, rows);
    }
    (z, best_feasible)
}
