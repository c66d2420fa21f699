//! One projected Levenberg–Marquardt iteration of [`solve_bounded`](super::solve_bounded),
//! on the stack:
//!
//! ```text
//! A = JᵀJ,  g = Jᵀr,  D_j = max of A_jj over the solve,   free: neither fixed nor pinned
//! (A + λ D) δ = −g  on the free variables,   θ' = clamp(θ + δ, lo, hi),   p = θ' − θ
//! ρ = (f(θ) − f(θ')) / (−gᵀp − ½ pᵀAp),   accept when ρ > 10⁻⁴;   λ ← λ max(1/3, 1 − (2ρ − 1)³)
//! ```
//!
//! with `λ ← λ ν, ν ← 2ν` after a rejected step or a failed factorisation (Nielsen).
//!
//! Contract: θ only ever moves to an accepted trial point, so it stays in the box and its cost
//! never rises; each trial point counts one iteration.

use super::{cholesky_solve, half_norm2, normal_equations, LeastSquares, LsqSettings, LsqStatus};
use super::{LsqWorkspace, MAX_PARAMS};

/// The state of one solve, on the stack: the normal equations at θ, the running scaling `D`,
/// the free variables, the damped system, the trial point and the damping.
pub(super) struct Lm<'a> {
    lo: &'a [f64],
    hi: &'a [f64],
    settings: &'a LsqSettings,
    n: usize,
    a: [f64; MAX_PARAMS * MAX_PARAMS],
    g: [f64; MAX_PARAMS],
    scale: [f64; MAX_PARAMS],
    free: [usize; MAX_PARAMS],
    n_free: usize,
    mat: [f64; MAX_PARAMS * MAX_PARAMS],
    step: [f64; MAX_PARAMS],
    trial: [f64; MAX_PARAMS],
    lambda: f64,
    nu: f64,
    pub(super) iterations: usize,
    /// `½‖r(θ)‖²`.
    pub(super) cost: f64,
}

impl<'a> Lm<'a> {
    /// The state at the start point (`n` unknowns, cost `cost`) in the box `[lo, hi]`.
    pub(super) fn new(
        n: usize,
        cost: f64,
        lo: &'a [f64],
        hi: &'a [f64],
        settings: &'a LsqSettings,
    ) -> Self {
        Self {
            lo,
            hi,
            settings,
            n,
            a: [0.0; MAX_PARAMS * MAX_PARAMS],
            g: [0.0; MAX_PARAMS],
            scale: [0.0f64; MAX_PARAMS],
            free: [0usize; MAX_PARAMS],
            n_free: 0,
            mat: [0.0; MAX_PARAMS * MAX_PARAMS],
            step: [0.0; MAX_PARAMS],
            trial: [0.0; MAX_PARAMS],
            lambda: settings.initial_lambda,
            nu: 2.0,
            iterations: 0,
            cost,
        }
    }

    /// The normal equations at θ, the scaling and the active set; the status when the solve is
    /// over there (nothing free, or the gradient test met).
    pub(super) fn linearise(&mut self, theta: &[f64], ws: &LsqWorkspace) -> Option<LsqStatus> {
        let (n, lo, hi, settings) = (self.n, self.lo, self.hi, self.settings);
        normal_equations(&ws.jac, &ws.r, n, &mut self.a, &mut self.g);
        let rnorm = (2.0 * self.cost).sqrt();
        self.n_free = 0;
        let mut grad_small = true;
        for j in 0..n {
            let ajj = self.a[j * n + j];
            self.scale[j] = self.scale[j].max(ajj);
            let pinned = lo[j] == hi[j]
                || (theta[j] <= lo[j] && self.g[j] > 0.0)
                || (theta[j] >= hi[j] && self.g[j] < 0.0);
            if pinned {
                continue;
            }
            self.free[self.n_free] = j;
            self.n_free += 1;
            if self.g[j].abs() > settings.gtol * ajj.sqrt() * rnorm {
                grad_small = false;
            }
        }
        if self.n_free == 0 {
            return Some(LsqStatus::AllActive);
        }
        if grad_small || self.cost == 0.0 {
            return Some(LsqStatus::Gradient);
        }
        None
    }

    /// Damped trial steps from θ until one is accepted (`None`: θ, the residuals, the Jacobian
    /// and the cost have moved there) or the solve is over (its status).
    pub(super) fn damped_steps(
        &mut self,
        problem: &dyn LeastSquares,
        theta: &mut [f64],
        ws: &mut LsqWorkspace,
    ) -> Option<LsqStatus> {
        let (n, settings) = (self.n, self.settings);
        loop {
            if self.iterations >= settings.max_iterations {
                return Some(LsqStatus::MaxIterations);
            }
            if self.lambda > 1e16 {
                return Some(LsqStatus::Stalled);
            }
            if !self.solve_damped() {
                self.lambda *= self.nu;
                self.nu *= 2.0;
                continue;
            }
            let Some(predicted) = self.project(theta) else {
                return Some(LsqStatus::Step);
            };
            self.iterations += 1;
            problem.evaluate(&self.trial[..n], &mut ws.r_trial, Some(&mut ws.jac_trial));
            let new_cost = half_norm2(&ws.r_trial);
            let ratio = if predicted > 0.0 {
                (self.cost - new_cost) / predicted
            } else {
                -1.0
            };
            if new_cost.is_finite() && ratio > 1e-4 && ws.jac_trial.iter().all(|x| x.is_finite()) {
                let decrease = self.cost - new_cost;
                theta.copy_from_slice(&self.trial[..n]);
                std::mem::swap(&mut ws.r, &mut ws.r_trial);
                std::mem::swap(&mut ws.jac, &mut ws.jac_trial);
                self.cost = new_cost;
                self.lambda *= (1.0 - (2.0 * ratio - 1.0).powi(3)).max(1.0 / 3.0);
                self.nu = 2.0;
                // MINPACK's test: both the actual and the predicted relative decrease are small.
                if decrease <= settings.ftol * self.cost && predicted <= settings.ftol * self.cost {
                    return Some(LsqStatus::Cost);
                }
                return None;
            }
            self.lambda *= self.nu;
            self.nu *= 2.0;
        }
    }

    /// Solves `(A + λ D) δ = −g` on the free variables into `step`; false when the damped
    /// matrix is not numerically positive definite.
    fn solve_damped(&mut self) -> bool {
        let (n, n_free) = (self.n, self.n_free);
        for (p, &j) in self.free[..n_free].iter().enumerate() {
            for (q, &k) in self.free[..n_free].iter().enumerate() {
                self.mat[p * n_free + q] = self.a[j * n + k];
            }
            // Guard against an all-zero column (a parameter the data cannot see).
            self.mat[p * n_free + p] += self.lambda * self.scale[j].max(1e-12 * (1.0 + self.cost));
            self.step[p] = -self.g[j];
        }
        cholesky_solve(&mut self.mat, &mut self.step, n_free)
    }

    /// Sets `trial` to `θ + δ` projected onto the box, and returns the decrease the model
    /// predicts for the projected step; `None` when that step is below `xtol`.
    fn project(&mut self, theta: &[f64]) -> Option<f64> {
        let (n, n_free, lo, hi, settings) = (self.n, self.n_free, self.lo, self.hi, self.settings);
        self.trial[..n].copy_from_slice(theta);
        for (p, &j) in self.free[..n_free].iter().enumerate() {
            self.trial[j] = (theta[j] + self.step[p]).clamp(lo[j], hi[j]);
        }
        // The projected step p = trial − θ and its predicted decrease under the model.
        let mut small = true;
        let mut gp = 0.0;
        let mut pap = 0.0;
        for &j in &self.free[..n_free] {
            let pj = self.trial[j] - theta[j];
            if pj.abs() > settings.xtol * (theta[j].abs() + settings.xtol) {
                small = false;
            }
            gp += self.g[j] * pj;
            for &k in &self.free[..n_free] {
                pap += pj * self.a[j * n + k] * (self.trial[k] - theta[k]);
            }
        }
        if small {
            return None;
        }
        Some(-gp - 0.5 * pap)
    }
}
