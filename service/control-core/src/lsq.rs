//! Bounded nonlinear least squares by projected Levenberg–Marquardt.
//!
//! Solves
//!
//! ```text
//! min_θ  ½ ‖r(θ)‖²   s.t.  lo ≤ θ ≤ hi        (θ ∈ ℝⁿ, r ∈ ℝᵐ, bounds may be ±∞, lo = hi fixes θ_j)
//! ```
//!
//! for small `n` (at most [`MAX_PARAMS`]) and the exact Jacobian `J = ∂r/∂θ` supplied by the caller
//! through [`LeastSquares`]. Skill estimation and the fit measures share it.
//!
//! Each iteration forms the normal equations `A = JᵀJ`, `g = Jᵀr` and an active set: a variable
//! is frozen when it is fixed (`lo = hi`) or sits on a bound that its gradient pushes it
//! through (`θ_j = lo_j, g_j > 0` or `θ_j = hi_j, g_j < 0`). On the free variables it solves
//! `(A + λ D) δ = −g` by Cholesky (`D` = the running maximum of `diag A`, Moré's scaling, so the
//! step is invariant to the units of θ), projects `θ + δ` onto the box, and accepts the projected
//! step `p` when the gain ratio `(f(θ) − f(θ + p)) / (−gᵀp − ½ pᵀAp)` is positive enough, with
//! Nielsen's update of `λ`. The residual and Jacobian are evaluated together at every trial point,
//! which pays because near a solution nearly every trial is accepted.
//!
//! Contract: the start point is projected onto the box; the returned θ is feasible and its cost
//! is never above the start's. Non-finite residuals at the start are an error; at a trial point
//! they count as a rejected step. No allocation once the [`LsqWorkspace`] has grown to the
//! problem's size.

use crate::error::{all_finite, CoreError, CoreResult};

mod lm;

use lm::Lm;

/// Largest number of unknowns the solver accepts (the normal equations live on the stack).
pub const MAX_PARAMS: usize = 16;

/// A residual vector `r(θ)` with its exact Jacobian.
pub trait LeastSquares {
    /// Number of residuals `m`.
    fn n_residuals(&self) -> usize;
    /// Writes `r(θ)` into `r` (length `m`) and, when given, `∂r/∂θ` into `jac`, row-major
    /// (`jac[i * n + j] = ∂r_i/∂θ_j`, `n = θ.len()`).
    fn evaluate(&self, theta: &[f64], r: &mut [f64], jac: Option<&mut [f64]>);
}

/// Sorts starting points by their initial cost `‖r(θ)‖²`, cheapest first (a non-finite cost
/// counts as infinite). `r` is a work buffer, resized as needed.
pub fn rank_starts(
    problem: &dyn LeastSquares,
    starts: Vec<Vec<f64>>,
    r: &mut Vec<f64>,
) -> Vec<(f64, Vec<f64>)> {
    r.resize(problem.n_residuals(), 0.0);
    let mut scored: Vec<(f64, Vec<f64>)> = starts
        .into_iter()
        .map(|th| {
            problem.evaluate(&th, r, None);
            let c: f64 = r.iter().map(|x| x * x).sum();
            (if c.is_finite() { c } else { f64::INFINITY }, th)
        })
        .collect();
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    scored
}

/// Stopping rules and damping of the solver.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LsqSettings {
    /// Largest number of trial points (each one residual-and-Jacobian evaluation).
    pub max_iterations: usize,
    /// Stop when every free `|g_j| ≤ gtol · ‖J_j‖ ‖r‖` (the residual is nearly orthogonal to
    /// every free column: MINPACK's scale-free gradient test).
    pub gtol: f64,
    /// Stop when every step component `|p_j| ≤ xtol · (|θ_j| + xtol)`.
    pub xtol: f64,
    /// Stop when an accepted step lowers the cost, and was predicted to lower it, by less than
    /// `ftol · cost`.
    pub ftol: f64,
    /// Initial damping `λ` (relative to the scaling `D`).
    pub initial_lambda: f64,
}

impl Default for LsqSettings {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            gtol: 1e-8,
            xtol: 1e-8,
            ftol: 1e-10,
            initial_lambda: 1e-3,
        }
    }
}

impl LsqSettings {
    /// Checks that the settings can work.
    pub fn validate(&self) -> CoreResult<()> {
        if self.max_iterations == 0 {
            return Err(CoreError::InvalidConfig(
                "lsq.max_iterations must be at least 1".into(),
            ));
        }
        for (what, v) in [
            ("lsq.gtol", self.gtol),
            ("lsq.xtol", self.xtol),
            ("lsq.ftol", self.ftol),
            ("lsq.initial_lambda", self.initial_lambda),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(CoreError::InvalidConfig(format!(
                    "{what} must be finite and non-negative, got {v}"
                )));
            }
        }
        if self.initial_lambda == 0.0 {
            return Err(CoreError::InvalidConfig(
                "lsq.initial_lambda must be positive".into(),
            ));
        }
        Ok(())
    }
}

/// Why the solver stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LsqStatus {
    /// The projected, scaled gradient is below `gtol` (includes a zero residual).
    Gradient,
    /// The last step was below `xtol`.
    Step,
    /// The last accepted step lowered the cost by less than `ftol`.
    Cost,
    /// No free variables remain (all fixed or pinned at bounds).
    AllActive,
    /// The iteration budget ran out.
    MaxIterations,
    /// The damping grew without finding a decrease (numerically stuck).
    Stalled,
}

/// Outcome of a solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LsqReport {
    /// `½ ‖r(θ)‖²` at the returned θ.
    pub cost: f64,
    /// Trial points evaluated (not counting the start).
    pub iterations: usize,
    /// Why it stopped.
    pub status: LsqStatus,
}

impl LsqReport {
    /// Whether a stopping test (rather than a budget or a stall) ended the solve.
    pub fn converged(&self) -> bool {
        !matches!(self.status, LsqStatus::MaxIterations | LsqStatus::Stalled)
    }
}

/// Buffers reused between solves.
#[derive(Clone, Debug, Default)]
pub struct LsqWorkspace {
    r: Vec<f64>,
    jac: Vec<f64>,
    r_trial: Vec<f64>,
    jac_trial: Vec<f64>,
}

impl LsqWorkspace {
    /// The residuals at the last returned θ (valid after a successful [`solve_bounded`]).
    pub fn residuals(&self) -> &[f64] {
        &self.r
    }

    fn resize(&mut self, m: usize, n: usize) {
        self.r.resize(m, 0.0);
        self.r_trial.resize(m, 0.0);
        self.jac.resize(m * n, 0.0);
        self.jac_trial.resize(m * n, 0.0);
    }
}

fn half_norm2(r: &[f64]) -> f64 {
    0.5 * r.iter().map(|x| x * x).sum::<f64>()
}

/// `A = JᵀJ` and `g = Jᵀr`, row by row over `J`. The whole square is accumulated, not the
/// triangle, in fixed-size arrays for each `n` the skills use: loops the compiler unrolls and
/// vectorises, three times as fast at `n = 7` as a triangle over slices, and bitwise the same
/// (each entry sums the same products in the same order).
fn normal_equations(jac: &[f64], r: &[f64], n: usize, a: &mut [f64], g: &mut [f64]) {
    macro_rules! fixed {
        ($($n:literal)*) => {
            match n {
                $($n => normal_equations_fixed::<$n>(jac, r, a, g),)*
                _ => normal_equations_any(jac, r, n, a, g),
            }
        };
    }
    fixed!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16)
}

fn normal_equations_fixed<const N: usize>(jac: &[f64], r: &[f64], a: &mut [f64], g: &mut [f64]) {
    let mut acc = [[0.0f64; N]; N];
    let mut grad = [0.0f64; N];
    for (row, &ri) in jac.chunks_exact(N).zip(r) {
        let row: &[f64; N] = row.try_into().expect("chunks of N");
        for j in 0..N {
            let rj = row[j];
            grad[j] += rj * ri;
            for k in 0..N {
                acc[j][k] += rj * row[k];
            }
        }
    }
    for (dst, src) in a.chunks_exact_mut(N).zip(&acc) {
        dst.copy_from_slice(src);
    }
    g[..N].copy_from_slice(&grad);
}

fn normal_equations_any(jac: &[f64], r: &[f64], n: usize, a: &mut [f64], g: &mut [f64]) {
    let a = &mut a[..n * n];
    let g = &mut g[..n];
    a.fill(0.0);
    g.fill(0.0);
    for (row, &ri) in jac.chunks_exact(n).zip(r) {
        for ((a_row, gj), &rj) in a.chunks_exact_mut(n).zip(g.iter_mut()).zip(row) {
            *gj += rj * ri;
            for (ajk, &rk) in a_row.iter_mut().zip(row) {
                *ajk += rj * rk;
            }
        }
    }
}

/// Solves `M x = b` in place (`b` becomes `x`) for a symmetric positive definite `M` (`p × p`,
/// row-major, destroyed). Returns false when `M` is not numerically positive definite.
pub(crate) fn cholesky_solve(m: &mut [f64], b: &mut [f64], p: usize) -> bool {
    for j in 0..p {
        let mut d = m[j * p + j];
        for k in 0..j {
            d -= m[j * p + k] * m[j * p + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        m[j * p + j] = d;
        for i in j + 1..p {
            let mut s = m[i * p + j];
            for k in 0..j {
                s -= m[i * p + k] * m[j * p + k];
            }
            m[i * p + j] = s / d;
        }
    }
    for i in 0..p {
        let mut s = b[i];
        for k in 0..i {
            s -= m[i * p + k] * b[k];
        }
        b[i] = s / m[i * p + i];
    }
    for i in (0..p).rev() {
        let mut s = b[i];
        for k in i + 1..p {
            s -= m[k * p + i] * b[k];
        }
        b[i] = s / m[i * p + i];
    }
    true
}

fn check_bounds(n: usize, lo: &[f64], hi: &[f64]) -> CoreResult<()> {
    for (what, b) in [("lsq lower bounds", lo), ("lsq upper bounds", hi)] {
        if b.len() != n {
            return Err(CoreError::WrongLength {
                what,
                got: b.len(),
                expected: n,
            });
        }
        if b.iter().any(|x| x.is_nan()) {
            return Err(CoreError::NonFinite { what });
        }
    }
    if lo.iter().zip(hi).any(|(l, h)| l > h) {
        return Err(CoreError::InvalidConfig(
            "lsq: a lower bound exceeds its upper bound".into(),
        ));
    }
    Ok(())
}

/// Minimises `½‖r(θ)‖²` over the box `[lo, hi]`, starting from (the projection of) `theta`,
/// which is overwritten with the solution. See the module docs.
pub fn solve_bounded(
    problem: &dyn LeastSquares,
    theta: &mut [f64],
    lo: &[f64],
    hi: &[f64],
    settings: &LsqSettings,
    ws: &mut LsqWorkspace,
) -> CoreResult<LsqReport> {
    let n = theta.len();
    if n == 0 || n > MAX_PARAMS {
        return Err(CoreError::WrongLength {
            what: "lsq unknowns",
            got: n,
            expected: n.clamp(1, MAX_PARAMS),
        });
    }
    check_bounds(n, lo, hi)?;
    all_finite("lsq start point", theta)?;
    let m = problem.n_residuals();
    ws.resize(m, n);
    for j in 0..n {
        theta[j] = theta[j].clamp(lo[j], hi[j]);
    }
    problem.evaluate(theta, &mut ws.r, Some(&mut ws.jac));
    let cost = half_norm2(&ws.r);
    if !cost.is_finite() || ws.jac.iter().any(|x| !x.is_finite()) {
        return Err(CoreError::NonFinite {
            what: "residuals at the start point",
        });
    }
    let mut lm = Lm::new(n, cost, lo, hi, settings);
    let status = loop {
        if let Some(status) = lm.linearise(theta, ws) {
            break status;
        }
        if let Some(status) = lm.damped_steps(problem, theta, ws) {
            break status;
        }
    };
    Ok(LsqReport {
        cost: lm.cost,
        iterations: lm.iterations,
        status,
    })
}

#[cfg(test)]
mod tests;
