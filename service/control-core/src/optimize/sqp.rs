//! A small SQP for `min Σ_k w_k (z_k − ẑ_k)²  s.t.  g_i(z) ≤ 0,  lo ≤ z ≤ hi`.
//!
//! Shared by the trajectory optimiser (z = θ) and the minimal-intervention baseline
//! (z = the stacked commands). Each iteration linearises the rows at `z`,
//!
//! ```text
//! min_d ½ dᵀ(2W)d + 2W(z − ẑ)·d   s.t.  g_i(z) + ∇g_i(z)·d ≤ −b   (i in the working set)
//!                                      max(lo − z, −Δ s) ≤ d ≤ min(hi − z, Δ s)
//! ```
//!
//! (`b` a tiny back-off, `Δ` a trust radius in units of the scales `s`, infinite until a step is
//! rejected) and solves it with Clarabel. Variables with `lo = hi` are fixed and left out of the
//! QP. Only rows that are violated or within `activation_margin` of active enter the working set;
//! rows that a trial step violates are added and the QP is re-solved from the same iterate
//! (constraint generation), so the QP stays small. Steps are accepted on the ℓ1 merit
//! `f(z) + μ Σ max(0, g_i)`, with one second-order correction before the trust radius shrinks.
//! An infeasible QP is replaced by its elastic version (one slack per row, penalty
//! `elastic_penalty`), so a best-effort iterate always comes back. The SQP stops when the
//! iterate satisfies every row to `feasibility_tol` and the last step was below `step_tol`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use crate::constraints::ConstraintKind;
use crate::error::{CoreError, CoreResult};

/// Settings of the SQP and of its Clarabel QPs.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SqpSettings {
    /// Most SQP iterations (accepted or rejected steps).
    pub max_iterations: usize,
    /// Most QP solves per call (including re-solves and corrections).
    pub max_qp_solves: usize,
    /// An iterate is feasible when every `g_i ≤ feasibility_tol`.
    pub feasibility_tol: f64,
    /// Linearised rows are imposed as `≤ −backoff`, so rounding cannot push the plan out.
    pub backoff: f64,
    /// Rows with `g ≥ −activation_margin` at the iterate enter the QP.
    pub activation_margin: f64,
    /// A bound within this many scales of the iterate enters the QP.
    pub bound_margin: f64,
    /// Stop when a feasible iterate was reached by a step below this (∞-norm, in scales).
    pub step_tol: f64,
    /// ℓ1 penalty on the slacks of the elastic QP.
    pub elastic_penalty: f64,
    /// Clarabel: most interior-point iterations.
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
            max_qp_solves: 60,
            feasibility_tol: 1e-7,
            backoff: 1e-7,
            activation_margin: 0.01,
            bound_margin: 0.5,
            step_tol: 1e-3,
            elastic_penalty: 1e6,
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
        let non_negative = [self.backoff, self.activation_margin, self.bound_margin];
        if non_negative.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return bad("back-off and margins must be non-negative and finite");
        }
        if self.feasibility_tol >= 1e-6 {
            return bad("feasibility_tol must be below the 1e-6 plan guarantee");
        }
        Ok(())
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
    fn cost(&self, z: &[f64]) -> f64 {
        (0..z.len())
            .map(|k| self.weights[k] * (z[k] - self.target[k]).powi(2))
            .sum()
    }

    fn bound_violation(&self, z: &[f64]) -> f64 {
        (0..z.len()).fold(0.0, |m: f64, k| {
            m.max(self.lo[k] - z[k]).max(z[k] - self.hi[k])
        })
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

/// What one QP returned.
enum QpResult {
    /// The step, and the multiplier of every working row (zero elsewhere).
    Step {
        d: Vec<f64>,
        duals: Vec<f64>,
    },
    Failed,
}

/// A quasi-Newton model `B ≈ ∇²L` of the Lagrangian over the free variables (dense, symmetric,
/// positive definite), kept across calls: consecutive cycles solve nearly the same problem, so
/// the curvature learned in one cycle speeds up the next.
#[derive(Clone, Debug, Default)]
pub(crate) struct Curvature {
    free: Vec<usize>,
    b: Vec<f64>,
}

impl Curvature {
    fn reset_if_needed(&mut self, free: &[usize], weights: &[f64]) {
        let nf = free.len();
        if self.free != free || self.b.len() != nf * nf || self.b.iter().any(|v| !v.is_finite()) {
            self.free = free.to_vec();
            self.b = vec![0.0; nf * nf];
            for (p, &k) in free.iter().enumerate() {
                self.b[p * nf + p] = 2.0 * weights[k];
            }
        }
    }

    /// Powell-damped BFGS update with step `s` and Lagrangian-gradient change `y` (free coords).
    fn update(&mut self, s: &[f64], y: &[f64]) {
        let nf = s.len();
        let bs: Vec<f64> = (0..nf)
            .map(|r| (0..nf).map(|c| self.b[c * nf + r] * s[c]).sum())
            .collect();
        let sbs: f64 = s.iter().zip(&bs).map(|(a, b)| a * b).sum();
        let sy: f64 = s.iter().zip(y).map(|(a, b)| a * b).sum();
        // Also rejects NaN: only a positive curvature along s can be updated.
        if sbs.is_nan() || sbs <= 1e-300 {
            return;
        }
        let theta = if sy >= 0.2 * sbs {
            1.0
        } else {
            0.8 * sbs / (sbs - sy)
        };
        let r: Vec<f64> = (0..nf)
            .map(|i| theta * y[i] + (1.0 - theta) * bs[i])
            .collect();
        let sr: f64 = s.iter().zip(&r).map(|(a, b)| a * b).sum();
        if sr.is_nan() || sr <= 1e-300 {
            return;
        }
        for c in 0..nf {
            for rr in 0..nf {
                self.b[c * nf + rr] += r[rr] * r[c] / sr - bs[rr] * bs[c] / sbs;
            }
        }
    }
}

/// Runs the SQP from the best of `starts` (or returns the target if it is feasible).
pub(crate) fn solve(
    nlp: &mut dyn Nlp,
    obj: &Objective<'_>,
    starts: &[&[f64]],
    settings: &SqpSettings,
    curvature: &mut Curvature,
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
    curvature.reset_if_needed(&free, obj.weights);

    // Pick the start with the smallest merit (feasibility first), projected onto the box.
    let mut mu = 1.0;
    let mut z = Vec::new();
    let mut best_merit = f64::INFINITY;
    for start in std::iter::once(obj.target).chain(starts.iter().copied()) {
        let cand: Vec<f64> = (0..n)
            .map(|k| start[k].clamp(obj.lo[k], obj.hi[k]))
            .collect();
        nlp.eval(&cand, false, &mut rows);
        let merit = obj.cost(&cand) + 1e3 * mu * rows.l1_violation();
        if merit < best_merit {
            best_merit = merit;
            z = cand;
        }
    }
    nlp.eval(&z, true, &mut rows);
    let n_rows = rows.g.len();
    let mut working: Vec<bool> = rows
        .g
        .iter()
        .map(|&g| g >= -settings.activation_margin)
        .collect();
    let mut bound_working = vec![false; n];
    for &k in &free {
        let near = settings.bound_margin * obj.scales[k];
        bound_working[k] = z[k] - obj.lo[k] <= near || obj.hi[k] - z[k] <= near;
    }

    let mut trust = f64::INFINITY;
    let mut iterations = 0;
    let mut qp_solves = 0;
    let mut outcome = Outcome::BestEffort;
    let mut trial_rows = Rows::default();
    let mut last_step = f64::INFINITY;
    let mut stalled = 0;

    while iterations < settings.max_iterations && qp_solves < settings.max_qp_solves {
        let viol = rows.max_violation();
        if viol <= settings.feasibility_tol && last_step <= settings.step_tol {
            outcome = Outcome::Converged;
            break;
        }
        iterations += 1;
        // Solve, adding rows the trial violates until none is missing.
        let mut accepted = false;
        let mut step = None;
        loop {
            let qp = build_and_solve(
                obj,
                &curvature.b,
                &free,
                &z,
                &rows,
                &working,
                &bound_working,
                trust,
                None,
                settings,
            );
            qp_solves += 1;
            let QpResult::Step { d, duals } = qp else {
                break;
            };
            let max_dual = duals.iter().fold(0.0, |m: f64, &v| m.max(v));
            mu = f64::max(mu, 2.0 * max_dual);
            let trial: Vec<f64> = (0..n).map(|k| z[k] + d[k]).collect();
            nlp.eval(&trial, true, &mut trial_rows);
            let mut grew = false;
            for (w, &g) in working.iter_mut().zip(&trial_rows.g) {
                if !*w && g > -settings.backoff {
                    *w = true;
                    grew = true;
                }
            }
            for &k in &free {
                if !bound_working[k] && (trial[k] < obj.lo[k] || trial[k] > obj.hi[k]) {
                    bound_working[k] = true;
                    grew = true;
                }
            }
            if grew && qp_solves < settings.max_qp_solves {
                continue;
            }
            step = Some((d, trial, duals));
            break;
        }
        let Some((d, trial, duals)) = step else {
            break;
        };
        let step_norm = scaled_norm(&d, obj.scales, &free);
        // KKT: a feasible iterate whose QP step is negligible is a solution. Take the step if it
        // stays feasible (it only moves towards the back-off), else stay.
        if step_norm <= settings.step_tol && rows.max_violation() <= settings.feasibility_tol {
            if trial_rows.max_violation() <= settings.feasibility_tol
                && obj.bound_violation(&trial) <= 0.0
            {
                z = trial;
                std::mem::swap(&mut rows, &mut trial_rows);
            }
            outcome = Outcome::Converged;
            break;
        }
        let viol_before = rows.l1_violation();
        let merit_z = obj.cost(&z) + mu * viol_before;
        let model_viol: f64 = (0..n_rows)
            .filter(|&i| working[i])
            .map(|i| (rows.g[i] + dot_row(&rows.grad[i * n..(i + 1) * n], &d)).max(0.0))
            .sum();
        let predicted = merit_z - (obj.cost(&trial) + mu * model_viol);
        let accept = |tr: &Rows, zt: &[f64]| {
            let merit_t = obj.cost(zt) + mu * tr.l1_violation();
            merit_t <= merit_z - 1e-4 * predicted.max(0.0)
                || tr.max_violation() <= settings.feasibility_tol && merit_t <= merit_z
        };
        if accept(&trial_rows, &trial) {
            accepted = true;
            update_curvature(
                curvature,
                obj,
                &free,
                &z,
                &trial,
                &rows,
                &trial_rows,
                &duals,
            );
            z = trial;
            std::mem::swap(&mut rows, &mut trial_rows);
            last_step = step_norm;
        } else if qp_solves < settings.max_qp_solves {
            // Second-order correction: re-linearise the constant term at the trial point.
            let rhs: Vec<f64> = (0..n_rows)
                .map(|i| trial_rows.g[i] - dot_row(&rows.grad[i * n..(i + 1) * n], &d))
                .collect();
            let qp = build_and_solve(
                obj,
                &curvature.b,
                &free,
                &z,
                &rows,
                &working,
                &bound_working,
                trust,
                Some(&rhs),
                settings,
            );
            qp_solves += 1;
            if let QpResult::Step { d: d2, .. } = qp {
                let trial2: Vec<f64> = (0..n).map(|k| z[k] + d2[k]).collect();
                nlp.eval(&trial2, true, &mut trial_rows);
                if obj.bound_violation(&trial2) <= 0.0 && accept(&trial_rows, &trial2) {
                    accepted = true;
                    update_curvature(
                        curvature,
                        obj,
                        &free,
                        &z,
                        &trial2,
                        &rows,
                        &trial_rows,
                        &duals,
                    );
                    last_step = scaled_norm(&d2, obj.scales, &free);
                    z = trial2;
                    std::mem::swap(&mut rows, &mut trial_rows);
                }
            }
        }
        if accepted {
            if trust.is_finite() && last_step >= 0.9 * trust {
                trust *= 2.0;
            }
            // An infeasible problem: stop once the violation no longer decreases.
            let viol_new = rows.l1_violation();
            if rows.max_violation() > settings.feasibility_tol && viol_before > 0.0 {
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
    if outcome != Outcome::Converged
        && rows.max_violation() <= settings.feasibility_tol
        && last_step <= settings.step_tol
    {
        outcome = Outcome::Converged;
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

/// BFGS update from `z` to `z_new` with the QP's multipliers.
#[allow(clippy::too_many_arguments)]
fn update_curvature(
    curvature: &mut Curvature,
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
    curvature.update(&s, &y);
}

fn dot_row(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn scaled_norm(d: &[f64], scales: &[f64], free: &[usize]) -> f64 {
    free.iter()
        .fold(0.0, |m: f64, &k| m.max((d[k] / scales[k]).abs()))
}

fn clarabel_settings(settings: &SqpSettings) -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        max_iter: settings.qp_max_iter,
        tol_gap_abs: settings.qp_tol,
        tol_gap_rel: settings.qp_tol,
        tol_feas: settings.qp_tol,
        equilibrate_enable: settings.qp_equilibrate,
        presolve_enable: false,
        direct_solve_method: "qdldl".to_string(),
        ..DefaultSettings::default()
    }
}

/// Builds the QP at `z` and solves it; falls back to the elastic QP when it is infeasible.
/// `rhs_override[i]` replaces `g_i(z)` as the constant of row `i` (second-order correction).
#[allow(clippy::too_many_arguments)]
fn build_and_solve(
    obj: &Objective<'_>,
    hess: &[f64],
    free: &[usize],
    z: &[f64],
    rows: &Rows,
    working: &[bool],
    bound_working: &[bool],
    trust: f64,
    rhs_override: Option<&[f64]>,
    settings: &SqpSettings,
) -> QpResult {
    let plain = solve_qp(
        obj,
        hess,
        free,
        z,
        rows,
        working,
        bound_working,
        trust,
        rhs_override,
        None,
        settings,
    );
    match plain {
        Some(r) => r,
        None => solve_qp(
            obj,
            hess,
            free,
            z,
            rows,
            working,
            bound_working,
            trust,
            rhs_override,
            Some(settings.elastic_penalty),
            settings,
        )
        .unwrap_or(QpResult::Failed),
    }
}

/// One Clarabel solve. `None` when the (plain) QP is infeasible or failed.
#[allow(clippy::too_many_arguments)]
fn solve_qp(
    obj: &Objective<'_>,
    hess: &[f64],
    free: &[usize],
    z: &[f64],
    rows: &Rows,
    working: &[bool],
    bound_working: &[bool],
    trust: f64,
    rhs_override: Option<&[f64]>,
    elastic: Option<f64>,
    settings: &SqpSettings,
) -> Option<QpResult> {
    let n = z.len();
    let nf = free.len();
    let active: Vec<usize> = (0..working.len()).filter(|&i| working[i]).collect();
    let n_slack = if elastic.is_some() { active.len() } else { 0 };
    let nv = nf + n_slack;

    // Bound / trust rows: (free position, sign, rhs) meaning sign·d_k ≤ rhs.
    let mut box_rows: Vec<(usize, f64, f64)> = Vec::new();
    for (p, &k) in free.iter().enumerate() {
        let reach = trust * obj.scales[k];
        if trust.is_finite() || bound_working[k] {
            let up = (obj.hi[k] - z[k]).max(0.0).min(reach);
            let down = (z[k] - obj.lo[k]).max(0.0).min(reach);
            if up.is_finite() {
                box_rows.push((p, 1.0, up));
            }
            if down.is_finite() {
                box_rows.push((p, -1.0, down));
            }
        }
    }
    let m_lin = active.len();
    let m = m_lin + n_slack + box_rows.len();

    // A in CSC, column by column: free variables, then slacks.
    let mut colptr = Vec::with_capacity(nv + 1);
    let mut rowval = Vec::with_capacity(m_lin * nf + 2 * n_slack + box_rows.len());
    let mut nzval = Vec::with_capacity(rowval.capacity());
    colptr.push(0);
    for (p, &k) in free.iter().enumerate() {
        for (r, &i) in active.iter().enumerate() {
            let v = rows.grad[i * n + k];
            if v != 0.0 {
                rowval.push(r);
                nzval.push(v);
            }
        }
        for (b, &(bp, sign, _)) in box_rows.iter().enumerate() {
            if bp == p {
                rowval.push(m_lin + n_slack + b);
                nzval.push(sign);
            }
        }
        colptr.push(rowval.len());
    }
    for s in 0..n_slack {
        rowval.push(s);
        nzval.push(-1.0);
        rowval.push(m_lin + s);
        nzval.push(-1.0);
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(m, nv, colptr, rowval, nzval);
    let mut b = Vec::with_capacity(m);
    for &i in &active {
        let g = rhs_override.map_or(rows.g[i], |r| r[i]);
        b.push(-g - settings.backoff);
    }
    b.extend(std::iter::repeat_n(0.0, n_slack));
    b.extend(box_rows.iter().map(|r| r.2));

    // P = B on the free variables (upper triangle, dense), zero on slacks.
    let mut pcol = Vec::with_capacity(nv + 1);
    let mut prow = Vec::with_capacity(nf * (nf + 1) / 2);
    let mut pval = Vec::with_capacity(nf * (nf + 1) / 2);
    pcol.push(0);
    for c in 0..nf {
        for r in 0..=c {
            prow.push(r);
            pval.push(hess[c * nf + r]);
        }
        pcol.push(prow.len());
    }
    for _ in 0..n_slack {
        pcol.push(prow.len());
    }
    let pm = CscMatrix::new(nv, nv, pcol, prow, pval);
    let mut q: Vec<f64> = free
        .iter()
        .map(|&k| 2.0 * obj.weights[k] * (z[k] - obj.target[k]))
        .collect();
    q.extend(std::iter::repeat_n(elastic.unwrap_or(0.0), n_slack));

    let cones = [SupportedConeT::NonnegativeConeT(m)];
    let mut solver =
        DefaultSolver::new(&pm, &q, &a, &b, &cones, clarabel_settings(settings)).ok()?;
    solver.solve();
    let sol = &solver.solution;
    let usable = matches!(
        sol.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ) || (elastic.is_some()
        && matches!(
            sol.status,
            SolverStatus::MaxIterations | SolverStatus::InsufficientProgress
        ));
    if !usable || sol.x.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mut d = vec![0.0; n];
    for (p, &k) in free.iter().enumerate() {
        d[k] = sol.x[p];
    }
    let mut duals = vec![0.0; working.len()];
    for (r, &i) in active.iter().enumerate() {
        duals[i] = sol.z[r].max(0.0);
    }
    Some(QpResult::Step { d, duals })
}
