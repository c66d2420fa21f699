//! The velocity profile: the timing law of a shared-control plan along its path (issue 16, the
//! paper's future work ii).
//!
//! The model moves along the *underlying* trajectory at a constant `v0`, `s = v0 τ`, so along
//! the pattern itself the speed is `v0 |x'(s)|`: a wave of amplitude `A` and rate `f` runs at
//! `v0` over its peaks and at `v0 √(1 + (2π f A)²)` between them, and a cycloid's speed swings
//! with every loop. Under [`VelocityProfile::Path`] a plan keeps the model's path and re-times
//! it, so that the robot moves along the pattern at a constant path speed `v_p`:
//!
//! ```text
//! ds/dt = v_p / |x'(s; θ_r)|,   s(0) = 0                       the timing law (retime)
//! v_p   = v0 L̄ (1 + clamp(k (ℓ* − ℓ) / P, ±LEAD_GAIN_CAP))      the speed (path_speed)
//! L̄     = (1/P) ∫₀ᴾ |x'₀(s)| ds
//! ```
//!
//! - `P` is the pattern's period along the path ([`SkillPattern::period`]) and `x'₀` the
//!   pattern laid on a straight path, so `v0 L̄` is the operator's own mean speed along it;
//! - `ℓ` is the robot's *lead*: how far along the path (m of `s`) the robot's phase is ahead of
//!   the operator's model. The plan is the operator's model re-zeroed at the robot,
//!   `θ_r = propagate(θ̂, ℓ / v0)`;
//! - `ℓ*` is the lead that motion at constant speed has at the operator's current phase on a
//!   straight path, chosen with zero mean over a period ([`PatternTiming::steady_lead`]).
//!   Pulling `ℓ` towards it (a share `k` of the error per period) locks the robot's phase to the operator's: the
//!   robot completes a period when the operator does, and does not drift ahead or behind.
//!
//! The timing law runs on the full model `θ_r`, curvature included, so the speed stays
//! constant in a turn too, where the pattern's outer side is longer than its inner side.
//!
//! Contract: pure arithmetic on its arguments. [`retime`] is the identity (model time equals
//! real time, rate 1) when `v0` or `v_p` is not positive and finite; [`pattern_timing`] is
//! `None` for patterns without a period. `|x'|` is floored at [`MIN_PATH_FACTOR`] (`L̄ ≥ 1`: over
//! a period on a straight path the pattern advances one period) so a cusp (a cycloid with
//! `2π f r = 1`) is crossed quickly rather than with an unbounded rate.

use crate::model::{state_derivative, V0};
use crate::skill::SkillPattern;

/// How a shared-control plan is timed along its path (`mpc.velocity_profile`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VelocityProfile {
    /// The paper's law: constant `v0` along the underlying trajectory; the speed along the
    /// pattern varies with its shape.
    #[default]
    Underlying,
    /// Constant speed along the executed pattern, at the operator's mean speed along it.
    Path,
}

/// Nodes per period for [`pattern_timing`]'s quadrature.
const NODES: usize = 64;
/// `k`: the share of the lead's error per period that the speed corrects.
pub const LEAD_GAIN: f64 = 0.5;
/// The lead's correction changes the path speed by at most this fraction.
pub const LEAD_GAIN_CAP: f64 = 0.1;
/// Floor on `|x'|` in the timing law.
pub const MIN_PATH_FACTOR: f64 = 0.05;
/// Longest integration step of the timing law (s): 50 per period of a 2 Hz pattern, where RK4
/// keeps the speed within 0.1 % (the tests), at half the cost of 5 ms steps.
const MAX_STEP_S: f64 = 0.01;

/// What the timing law needs of the pattern, from `ρ` alone (a straight underlying path).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatternTiming {
    /// The pattern's period along the path, `P` (m of `s`).
    pub period: f64,
    /// `L̄`: the mean of `|x'|` over a period (path length per unit of `s`, ≥ 1).
    pub mean_factor: f64,
    /// `ℓ*`: the zero-mean lead of constant-speed motion at `s = 0` (m of `s`, `|ℓ*| < P`).
    pub steady_lead: f64,
}

/// The pattern's period, mean path factor and steady lead at `s = 0`, for the skill parameters
/// `rho`; `None` when the pattern has no period or its path has no length.
///
/// With `L(s) = ∫₀ˢ |x'₀|` and `G = L / L̄` (so `G(s + P) = G(s) + P`), motion at constant speed
/// puts the robot at `s_r` with `G(s_r) = s_o + c` when the operator is at `s_o`. Its lead
/// `s_r − s_o = c − (G(s_r) − s_r)` has zero mean over a period for `c = mean(G(s) − s)`; at
/// `s_o = 0` it is `ℓ* = G⁻¹(c)`.
pub fn pattern_timing(skill: &dyn SkillPattern, rho: &[f64]) -> Option<PatternTiming> {
    let period = skill.period(rho)?;
    if !(period.is_finite() && period > 0.0) {
        return None;
    }
    let mut theta = vec![1.0, 0.0, 0.0, 0.0];
    theta.extend_from_slice(rho);
    let h = period / NODES as f64;
    let speed = |k: usize| {
        let g = state_derivative(skill, &theta, k as f64 * h);
        g[0].hypot(g[1])
    };
    // Cumulative path length by the trapezoid rule, at the nodes 0..=NODES.
    let mut length = vec![0.0; NODES + 1];
    let mut q_prev = speed(0);
    for k in 1..=NODES {
        let q = speed(k);
        length[k] = length[k - 1] + 0.5 * h * (q_prev + q);
        q_prev = q;
    }
    let mean_factor = length[NODES] / period;
    if !(mean_factor.is_finite() && mean_factor > 0.0) {
        return None;
    }
    let g: Vec<f64> = length.iter().map(|l| l / mean_factor).collect();
    let c = (0..NODES).map(|k| g[k] - k as f64 * h).sum::<f64>() / NODES as f64;
    // G⁻¹(c) by interpolation between nodes; G runs from 0 to P over the table, so a negative
    // c is found one period on and brought back.
    let (target, back) = if c < 0.0 {
        (c + period, period)
    } else {
        (c, 0.0)
    };
    let k = g.partition_point(|&v| v <= target).clamp(1, NODES);
    let span = g[k] - g[k - 1];
    let frac = if span > 0.0 {
        (target - g[k - 1]) / span
    } else {
        0.0
    };
    Some(PatternTiming {
        period,
        mean_factor,
        steady_lead: (k as f64 - 1.0 + frac) * h - back,
    })
}

/// The path speed `v_p` for an operator at `v0` whose robot leads by `lead` (see the module
/// docs): the operator's mean speed along the pattern, corrected so that the lead returns to
/// its steady value over one period.
pub fn path_speed(v0: f64, timing: &PatternTiming, lead: f64) -> f64 {
    let correction = (LEAD_GAIN * (timing.steady_lead - lead) / timing.period)
        .clamp(-LEAD_GAIN_CAP, LEAD_GAIN_CAP);
    v0 * timing.mean_factor * (1.0 + correction)
}

/// The timing law `ds/dt = v_p / |x'(s; θ)|` at the real times `real` (ascending, from 0 on):
/// the model times `τ̃_j = s(t_j) / v0`, at which the model is where the robot is at `t_j`, and
/// the rates `dτ̃/dt` at them, so that the real velocity is `ẋ = u(τ̃) dτ̃/dt` for the model's
/// `u`. Integrated by RK4 with steps of at most 10 ms.
pub fn retime(
    skill: &dyn SkillPattern,
    theta: &[f64],
    v_p: f64,
    real: &[f64],
    model: &mut Vec<f64>,
    rate: &mut Vec<f64>,
) {
    model.clear();
    rate.clear();
    let v0 = theta[V0];
    let usable = |v: f64| v.is_finite() && v > 0.0;
    if !(usable(v0) && usable(v_p)) {
        model.extend_from_slice(real);
        rate.resize(real.len(), 1.0);
        return;
    }
    let ds_dt = |s: f64| {
        let g = state_derivative(skill, theta, s);
        v_p / g[0].hypot(g[1]).max(MIN_PATH_FACTOR)
    };
    let (mut t, mut s) = (0.0, 0.0);
    for &target in real {
        let span = (target - t).max(0.0);
        let steps = (span / MAX_STEP_S).ceil() as usize;
        let h = if steps > 0 { span / steps as f64 } else { 0.0 };
        for _ in 0..steps {
            let k1 = ds_dt(s);
            let k2 = ds_dt(s + 0.5 * h * k1);
            let k3 = ds_dt(s + 0.5 * h * k2);
            let k4 = ds_dt(s + h * k3);
            s += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        t = t.max(target);
        model.push(s / v0);
        rate.push(ds_dt(s) / v0);
    }
}

#[cfg(test)]
mod tests;
