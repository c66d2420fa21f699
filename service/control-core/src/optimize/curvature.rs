//! The SQP's quasi-Newton model `B ≈ ∇²L` of the Lagrangian over the free variables.

use super::qp::cholesky_with_floor;

/// Largest accepted conditioning of `B` in scaled variables, as the ratio of a squared Cholesky
/// pivot to the largest diagonal: beyond it the QP's factorisation loses the digits it needs.
const PIVOT_FLOOR: f64 = 1e-8;

/// Dense, symmetric, positive definite `B` (column-major, free coordinates), kept across calls:
/// consecutive cycles solve nearly the same problem, so the curvature learned in one cycle helps
/// the next. Updates that would lose positive definiteness (to rounding) are refused, so `B`
/// always factors.
#[derive(Clone, Debug, Default)]
pub(crate) struct Curvature {
    free: Vec<usize>,
    /// Scales of the free variables: `B` is judged in the scaled variables the QP uses.
    scales: Vec<f64>,
    pub(crate) b: Vec<f64>,
    scratch: Vec<f64>,
}

impl Curvature {
    /// Resets `B` to the cost's Hessian `2W` when the free set changed or `B` is unusable.
    pub fn reset_if_needed(&mut self, free: &[usize], weights: &[f64], scales: &[f64]) {
        let nf = free.len();
        if self.free != free || self.b.len() != nf * nf || self.b.iter().any(|v| !v.is_finite()) {
            self.reset(free, weights, scales);
        }
    }

    /// `B = 2W` on `free`.
    pub fn reset(&mut self, free: &[usize], weights: &[f64], scales: &[f64]) {
        let nf = free.len();
        self.free = free.to_vec();
        self.scales = free.iter().map(|&k| scales[k]).collect();
        self.b = vec![0.0; nf * nf];
        for (p, &k) in free.iter().enumerate() {
            self.b[p * nf + p] = 2.0 * weights[k];
        }
    }

    /// Powell-damped BFGS update with step `s` and Lagrangian-gradient change `y` (free coords).
    pub fn update(&mut self, s: &[f64], y: &[f64]) {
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
        let mut next = self.b.clone();
        for c in 0..nf {
            for rr in 0..nf {
                next[c * nf + rr] += r[rr] * r[c] / sr - bs[rr] * bs[c] / sbs;
            }
        }
        // Keep it exactly symmetric, and refuse an update that would make it (nearly) singular
        // in the scaled variables.
        for c in 0..nf {
            for rr in 0..c {
                let v = 0.5 * (next[c * nf + rr] + next[rr * nf + c]);
                next[c * nf + rr] = v;
                next[rr * nf + c] = v;
            }
        }
        let scaled: Vec<f64> = (0..nf * nf)
            .map(|i| next[i] * self.scales[i / nf] * self.scales[i % nf])
            .collect();
        if cholesky_with_floor(&scaled, nf, &mut self.scratch, PIVOT_FLOOR) {
            self.b = next;
        }
    }
}
