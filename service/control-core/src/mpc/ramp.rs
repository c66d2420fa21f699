//! A bumpless entry into minimal intervention: its target ramps from the motion the robot was
//! executing to the operator's command, instead of stepping to the command at once.
//!
//! ```text
//! r(τ) = (1 − w(τ)) v_prev(τ) + w(τ) h_c,    w(τ) = S((τ − t_m) / T_b),    S(x) = 3x² − 2x³ on [0, 1]
//! ```
//!
//! `t_m` is the start of the first minimal-intervention plan after another mode (shared control,
//! a hold, direct control), `v_prev` the velocity of the plan the robot was following then (kept
//! as it was), and `T_b` is `mpc.mode_blend_s`. Minimal intervention then minimises
//! `Σ_j ‖u_j − r(τ_j)‖²` (`τ_j` the middle of command `j`) under the same constraints, so only its
//! target moves: the plan is still admissible wherever the constant command's would be. The ramp
//! runs in absolute time, so the cycles inside it continue one ramp. Shared control leaving a
//! skill at a misfit or below the confidence gate otherwise steps from the pattern's velocity to
//! the stick's within one plan knot.
//!
//! Contract: pure; `T_b = 0` leaves the constant command.

use super::output::MpcOutput;

/// The ramp in progress: since `t_m`, from the plan `from`.
#[derive(Clone, Debug)]
pub(super) struct Ramp {
    t_m: f64,
    from: MpcOutput,
}

impl Ramp {
    /// A ramp starting at `t_m` from the plan the robot was following.
    pub(super) fn new(t_m: f64, from: MpcOutput) -> Self {
        Self { t_m, from }
    }

    /// Whether the ramp is over by `t` for a blend time `blend_s`.
    pub(super) fn over(&self, t: f64, blend_s: f64) -> bool {
        t >= self.t_m + blend_s
    }

    /// The target of the `steps` commands of length `dt` from `t_s` towards `h`.
    pub(super) fn target(
        &self,
        h: [f64; 2],
        t_s: f64,
        dt: f64,
        steps: usize,
        blend_s: f64,
    ) -> Vec<[f64; 2]> {
        (0..steps)
            .map(|j| {
                let tau = t_s + (j as f64 + 0.5) * dt;
                let x = ((tau - self.t_m) / blend_s).clamp(0.0, 1.0);
                let w = x * x * (3.0 - 2.0 * x);
                if w >= 1.0 {
                    return h;
                }
                let (_, v) = self.from.sample(tau);
                [(1.0 - w) * v[0] + w * h[0], (1.0 - w) * v[1] + w * h[1]]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::super::output::rest_plan;
    use super::*;

    /// From rest the target starts near zero, rises monotonically and is the command after `T_b`.
    #[test]
    fn from_rest_the_target_rises_smoothly_to_the_command() {
        let ramp = Ramp::new(1.0, rest_plan([0.0, 0.0], 1.0));
        let h = [0.2, -0.1];
        let r = ramp.target(h, 1.0, 0.02, 25, 0.15);
        assert!(r[0][0].abs() < 0.01 && r[0][1].abs() < 0.01, "{:?}", r[0]);
        for w in r.windows(2) {
            assert!(w[1][0] >= w[0][0] && w[1][1] <= w[0][1]);
        }
        assert_eq!(r[10], h);
        assert_eq!(r[24], h);
        assert!(!ramp.over(1.149, 0.15) && ramp.over(1.15, 0.15));
    }

    /// A later cycle continues the same ramp: its targets at the same times are the same.
    #[test]
    fn later_cycles_continue_one_ramp_in_absolute_time() {
        let ramp = Ramp::new(2.0, rest_plan([0.1, 0.1], 2.0));
        let h = [0.1, 0.0];
        let a = ramp.target(h, 2.0, 0.02, 25, 0.2);
        let b = ramp.target(h, 2.04, 0.02, 25, 0.2);
        for j in 0..20 {
            assert!((a[j + 2][0] - b[j][0]).abs() < 1e-15);
        }
    }
}
