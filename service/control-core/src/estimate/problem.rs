//! The estimation problem as least squares, and one Levenberg–Marquardt solve of it:
//!
//! ```text
//! r = [ √w_k (u(τ_k; θ) − h_k) ]_k  ++  [ √W_R,j (θ_j − θ̄_j) ]_j      (the prior part only warm)
//! θ̂ = argmin ½‖r‖²  s.t.  lo ≤ θ ≤ hi        by lsq::solve_bounded
//! ```
//!
//! Contract: [`WindowFit`] evaluates `r` and its exact Jacobian on the estimator's loaded window;
//! a solve reports the data and regularisation parts of the cost separately and leaves the
//! estimator's state as it was (its workspace is reused).

use super::{SkillEstimator, Solved};
use crate::error::CoreResult;
use crate::lsq::{solve_bounded, LeastSquares, LsqSettings};
use crate::model::{command, command_jacobian, MAX_THETA};
use crate::skill::SkillPattern;

/// Residuals of the estimation problem: `√w_k (u(τ_k) − h_k)` per component, then
/// `√W_R,j (θ_j − θ̄_j)` when there is a prior.
pub(crate) struct WindowFit<'a> {
    pub skill: &'a dyn SkillPattern,
    pub tau: &'a [f64],
    pub h: &'a [[f64; 2]],
    pub sqrt_w: &'a [f64],
    pub prior: Option<(&'a [f64], &'a [f64])>,
}

impl LeastSquares for WindowFit<'_> {
    fn n_residuals(&self) -> usize {
        2 * self.tau.len() + self.prior.map_or(0, |(p, _)| p.len())
    }

    fn evaluate(&self, theta: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) {
        let n = theta.len();
        let n_data = 2 * self.tau.len();
        match jac {
            Some(jac) => {
                let mut du = [[0.0; 2]; MAX_THETA];
                for (k, ((&tau, hk), &sw)) in
                    self.tau.iter().zip(self.h).zip(self.sqrt_w).enumerate()
                {
                    let u = command_jacobian(self.skill, theta, tau, &mut du);
                    let (row0, rest) = jac[2 * k * n..(2 * k + 2) * n].split_at_mut(n);
                    for j in 0..n {
                        row0[j] = sw * du[j][0];
                        rest[j] = sw * du[j][1];
                    }
                    r[2 * k] = sw * (u[0] - hk[0]);
                    r[2 * k + 1] = sw * (u[1] - hk[1]);
                }
                if let Some((bar, sq)) = self.prior {
                    let block = &mut jac[n_data * n..];
                    block.fill(0.0);
                    for j in 0..n {
                        block[j * n + j] = sq[j];
                        r[n_data + j] = sq[j] * (theta[j] - bar[j]);
                    }
                }
            }
            None => {
                for (k, ((&tau, hk), &sw)) in
                    self.tau.iter().zip(self.h).zip(self.sqrt_w).enumerate()
                {
                    let u = command(self.skill, theta, tau);
                    r[2 * k] = sw * (u[0] - hk[0]);
                    r[2 * k + 1] = sw * (u[1] - hk[1]);
                }
                if let Some((bar, sq)) = self.prior {
                    for j in 0..n {
                        r[n_data + j] = sq[j] * (theta[j] - bar[j]);
                    }
                }
            }
        }
    }
}

impl SkillEstimator {
    pub(super) fn problem<'a>(&'a self, prior: Option<&'a [f64]>) -> WindowFit<'a> {
        WindowFit {
            skill: self.skill.as_ref(),
            tau: &self.tau,
            h: &self.h,
            sqrt_w: &self.sqrt_w,
            prior: prior.map(|p| (p, self.reg_sqrt.as_slice())),
        }
    }

    /// One LM solve from `start` with at most `budget` trial points, regularised towards `prior`
    /// if given.
    pub(super) fn solve_from(
        &mut self,
        start: &[f64],
        prior: Option<&[f64]>,
        lo: &[f64],
        hi: &[f64],
        budget: usize,
    ) -> CoreResult<Solved> {
        let mut theta = start.to_vec();
        let mut ws = std::mem::take(&mut self.ws);
        let settings = LsqSettings {
            max_iterations: budget,
            ..self.cfg.lsq
        };
        let result = solve_bounded(&self.problem(prior), &mut theta, lo, hi, &settings, &mut ws);
        let n_data = 2 * self.tau.len();
        let split = result.map(|report| {
            let (data, reg) = ws.residuals().split_at(n_data);
            let sq = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
            (report, sq(data), sq(reg))
        });
        self.ws = ws;
        let (report, data_cost, reg_cost) = split?;
        Ok(Solved {
            theta,
            data_cost,
            reg_cost,
            iterations: report.iterations,
            converged: report.converged(),
        })
    }
}
