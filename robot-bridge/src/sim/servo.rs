//! Joint servo of the simulated controller: critically damped second-order tracking with
//! velocity feed-forward, saturated at the controller's acceleration and velocity limits.
//!
//! Over one cycle the reference moves linearly from `r₀` to `r₁` in the nominal cycle time `T`
//! (the controller interpolates between commands), and per joint
//!
//! ```text
//! r(τ) = r₀ + (r₁ − r₀) min(τ/T, 1)       v_ff = (r₁ − r₀)/T while τ < T, else 0
//! q̈ = clamp(2ω (v_ff − q̇) + ω² (r(τ) − q), ±a_max)       q̇ ∈ [−v_max, v_max]
//! ```
//!
//! integrated by semi-implicit Euler in sub-steps of at most [`MAX_SUBSTEP`]. Without saturation
//! the tracking error `e = r − q` obeys `ë + 2ω ė + ω² e = 0` inside a segment, so a smooth
//! reference is followed with a lag of one interpolation segment only.

use crate::fri::LBR_MNJ;

use control_core::lwr::JointLimits;

/// Largest integration step (s); `ω · MAX_SUBSTEP ≤ 0.1` for the bandwidths that make sense.
pub const MAX_SUBSTEP: f64 = 2.5e-4;
/// Longest interval integrated step by step (s); after it the servo has settled for any
/// admissible bandwidth, so a longer gap between cycles is treated as rest at the reference.
const MAX_INTEGRATED: f64 = 1.0;

/// One cycle's reference: from `from` to `to` in `duration` seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Segment {
    pub from: [f64; LBR_MNJ],
    pub to: [f64; LBR_MNJ],
    pub duration: f64,
}

impl Segment {
    /// A reference at rest at `q`.
    pub fn hold(q: [f64; LBR_MNJ], duration: f64) -> Self {
        Self {
            from: q,
            to: q,
            duration,
        }
    }
}

/// Joint positions and velocities of the simulated arm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Servo {
    pub q: [f64; LBR_MNJ],
    pub qd: [f64; LBR_MNJ],
}

impl Servo {
    pub fn at_rest(q: [f64; LBR_MNJ]) -> Self {
        Self {
            q,
            qd: [0.0; LBR_MNJ],
        }
    }

    /// Advances the arm by `h` seconds along `seg` with bandwidth `omega` (rad/s).
    pub fn advance(&mut self, seg: &Segment, h: f64, omega: f64, limits: &JointLimits) {
        let span = h.min(MAX_INTEGRATED);
        // Both are finite and positive (checked by the caller), so the count is small and exact.
        let n = (span / MAX_SUBSTEP).ceil().max(1.0) as usize;
        let dt = span / n as f64;
        for step in 0..n {
            // The reference is taken at the start of the sub-step (explicit in the reference,
            // semi-implicit in the state), so every sub-step inside the segment sees its slope.
            let tau = step as f64 * dt;
            let frac = (tau / seg.duration).min(1.0);
            let moving = tau < seg.duration;
            for j in 0..LBR_MNJ {
                let r = seg.from[j] + (seg.to[j] - seg.from[j]) * frac;
                let v_ff = if moving {
                    (seg.to[j] - seg.from[j]) / seg.duration
                } else {
                    0.0
                };
                let a = 2.0 * omega * (v_ff - self.qd[j]) + omega * omega * (r - self.q[j]);
                let a = a.clamp(-limits.acc[j], limits.acc[j]);
                self.qd[j] = (self.qd[j] + dt * a).clamp(-limits.vel[j], limits.vel[j]);
                self.q[j] += dt * self.qd[j];
            }
        }
        if h > MAX_INTEGRATED {
            self.q = seg.to;
            self.qd = [0.0; LBR_MNJ];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step_response(step: f64) -> (Servo, f64) {
        let limits = JointLimits::controller();
        let mut s = Servo::at_rest([0.0; LBR_MNJ]);
        let seg = Segment::hold([step; LBR_MNJ], 0.002);
        let mut max_q: f64 = 0.0;
        for _ in 0..500 {
            s.advance(&seg, 0.002, 60.0, &limits);
            max_q = max_q.max(s.q[0]);
            for j in 0..LBR_MNJ {
                assert!(s.qd[j].abs() <= limits.vel[j] + 1e-12);
            }
        }
        (s, max_q)
    }

    #[test]
    fn small_step_is_critically_damped() {
        // ω² · 0.005 = 18 rad/s² < a_max: no saturation, so no overshoot.
        let (s, max_q) = step_response(0.005);
        assert!(max_q <= 0.005 + 1e-12, "overshoot: {max_q}");
        assert!((s.q[0] - 0.005).abs() < 1e-12 && s.qd[0].abs() < 1e-12);
    }

    #[test]
    fn large_step_saturates_and_settles() {
        // Saturated acceleration costs some overshoot (5 % here) but limits hold and it settles.
        let (s, max_q) = step_response(0.1);
        assert!(max_q < 0.11, "overshoot: {max_q}");
        for j in 0..LBR_MNJ {
            assert!((s.q[j] - 0.1).abs() < 1e-9 && s.qd[j].abs() < 1e-9);
        }
    }

    #[test]
    fn a_long_gap_ends_at_rest_on_the_reference() {
        let limits = JointLimits::controller();
        let mut s = Servo::at_rest([0.0; LBR_MNJ]);
        s.advance(&Segment::hold([0.3; LBR_MNJ], 0.002), 5.0, 60.0, &limits);
        assert_eq!(s.q, [0.3; LBR_MNJ]);
        assert_eq!(s.qd, [0.0; LBR_MNJ]);
    }
}
