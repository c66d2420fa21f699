//! One damped-least-squares step of [`IkSolver`] with joint clamping and the null-space drive
//! (the maths in the parent module's docs):
//!
//! ```text
//! Δq = z + Jᵀ (J Jᵀ + λ² I)⁻¹ (e − J z),   joints that would cross a bound locked on it and the
//! step re-solved for the others,   then Δq scaled so that max |Δq_i| ≤ max_step
//! ```
//!
//! Contract: `q + Δq` stays inside the solver's box; a singular `J Jᵀ + λ² I` (only NaN can cause
//! one) gives a zero task step.

use nalgebra::{SVector, Vector6};

use super::IkSolver;
use crate::lwr::{Jacobian, N_JOINTS};

impl IkSolver {
    /// The null-space drive `z(q)`: towards the preferred posture, away from the limits.
    fn nullspace_drive(&self, q: &[f64; N_JOINTS]) -> SVector<f64, N_JOINTS> {
        let cfg = &self.config;
        let zone = cfg.limit_zone;
        let barrier = |d: f64| {
            if d < zone {
                zone * (zone / d.max(1e-6) - 1.0)
            } else {
                0.0
            }
        };
        SVector::from_fn(|i, _| {
            let toward_posture = cfg.preferred_posture[i] - q[i];
            let away_from_limits = barrier(q[i] - self.lower[i]) - barrier(self.upper[i] - q[i]);
            let z = cfg.nullspace_gain * (toward_posture + away_from_limits);
            z.clamp(-cfg.max_nullspace_step, cfg.max_nullspace_step)
        })
    }

    /// One clamped DLS step from `q` for the (already capped) task error `e`.
    pub(super) fn step(
        &self,
        q: &[f64; N_JOINTS],
        jac: &Jacobian,
        e: &Vector6<f64>,
        with_drive: bool,
    ) -> [f64; N_JOINTS] {
        let with_drive =
            with_drive && self.config.nullspace_gain > 0.0 && self.config.max_nullspace_step > 0.0;
        let drive = if with_drive {
            self.nullspace_drive(q)
        } else {
            SVector::zeros()
        };
        let damping2 = self.config.damping * self.config.damping;
        let mut locked = [false; N_JOINTS];
        let mut dq = [0.0; N_JOINTS];
        // Each pass either locks at least one more joint or ends, so N_JOINTS + 1 passes suffice.
        for _ in 0..=N_JOINTS {
            let mut j = *jac;
            let mut e_free = *e;
            let mut z = drive;
            for i in (0..N_JOINTS).filter(|&i| locked[i]) {
                e_free -= jac.column(i) * dq[i];
                j.column_mut(i).fill(0.0);
                z[i] = 0.0;
            }
            // Δq = z + Jᵀ (J Jᵀ + λ² I)⁻¹ (e − J z): the task step plus the drive through the
            // damped projector, with one factorisation and one solve.
            let free_step = match damped_normal_solve(&j, damping2, &(e_free - j * z)) {
                Some(y) => z + j.tr_mul(&y),
                None => SVector::zeros(),
            };
            let mut newly_locked = false;
            for i in 0..N_JOINTS {
                if locked[i] {
                    continue;
                }
                let next = q[i] + free_step[i];
                if next > self.upper[i] || next < self.lower[i] {
                    dq[i] = next.clamp(self.lower[i], self.upper[i]) - q[i];
                    locked[i] = true;
                    newly_locked = true;
                } else {
                    dq[i] = free_step[i];
                }
            }
            if !newly_locked {
                break;
            }
        }
        // Scaling towards zero keeps q + s Δq inside the box, which is convex and contains q.
        let largest = dq.iter().fold(0.0f64, |m, d| m.max(d.abs()));
        let scale = (self.config.max_step / largest.max(f64::MIN_POSITIVE)).min(1.0);
        dq.map(|d| d * scale)
    }
}

/// `(J Jᵀ + λ² I)⁻¹ b` by an unrolled Cholesky factorisation (`None` if not positive definite,
/// which only NaN can cause since `λ > 0`). Hand-written because it is the inner loop.
pub(super) fn damped_normal_solve(
    j: &Jacobian,
    damping2: f64,
    b: &Vector6<f64>,
) -> Option<Vector6<f64>> {
    // Lower triangle of A = J Jᵀ + λ² I, overwritten by its Cholesky factor L.
    let mut a = [[0.0; 6]; 6];
    for r in 0..6 {
        for c in 0..=r {
            a[r][c] = (0..N_JOINTS).map(|k| j[(r, k)] * j[(c, k)]).sum();
        }
        a[r][r] += damping2;
    }
    for c in 0..6 {
        let d = a[c][c] - (0..c).map(|k| a[c][k] * a[c][k]).sum::<f64>();
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        let d = d.sqrt();
        a[c][c] = d;
        for r in c + 1..6 {
            a[r][c] = (a[r][c] - (0..c).map(|k| a[r][k] * a[c][k]).sum::<f64>()) / d;
        }
    }
    // L y = b, then Lᵀ x = y.
    let mut x = [0.0; 6];
    for r in 0..6 {
        x[r] = (b[r] - (0..r).map(|k| a[r][k] * x[k]).sum::<f64>()) / a[r][r];
    }
    for r in (0..6).rev() {
        x[r] = (x[r] - (r + 1..6).map(|k| a[k][r] * x[k]).sum::<f64>()) / a[r][r];
    }
    Some(Vector6::from(x))
}
