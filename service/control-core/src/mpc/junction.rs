//! Velocity-continuous junctions between consecutive plans.
//!
//! Each plan starts where the previous one is at its start `t_s`, but with its own velocity: the
//! fits move a little every cycle, and a change of mode moves them a lot, so the robot's
//! velocity steps at every junction, which is high-frequency motion the operator never
//! commanded. With `mpc.junction_s = T > 0` the new plan is bent over its first `T` so that it
//! leaves `t_s` with the previous plan's velocity:
//!
//! ```text
//! x(t) ← x(t) + Δv φ(t − t_s),   Δv = v_prev(t_s) − v_new(t_s),
//! φ(τ) = τ (1 − τ/T)²  for 0 ≤ τ < T, else 0        φ(0) = 0, φ'(0) = 1, φ(T) = φ'(T) = 0
//! ```
//!
//! so positions stay continuous, velocities become so, and from `t_s + T` on the plan is the
//! optimiser's; the bend is at most `4 T |Δv| / 27`. The bent plan is kept only when it violates
//! the constraints no more than the plan did, on its knots and between the knots of the bent
//! stretch, so the correction cannot make an admissible plan inadmissible there.
//!
//! Contract: pure.

use super::output::MpcOutput;
use crate::constraints::Environment;

/// `plan` bent to leave its start with `v_prev`, over `t_bend` (see the module docs), when that
/// keeps it as admissible on `env`; otherwise `plan` as it was. Whether it was bent.
pub(super) fn smooth_start(
    plan: &mut MpcOutput,
    v_prev: [f64; 2],
    t_bend: f64,
    env: &Environment,
) -> bool {
    let Some(&t_s) = plan.times.first() else {
        return false;
    };
    if t_bend.is_nan() || t_bend <= 0.0 {
        return false;
    }
    let (_, v_new) = plan.sample(t_s);
    let dv = [v_prev[0] - v_new[0], v_prev[1] - v_new[1]];
    if dv == [0.0, 0.0] || !dv.iter().all(|d| d.is_finite()) {
        return false;
    }
    let mut bent = plan.clone();
    for ((&t, x), v) in bent
        .times
        .iter()
        .zip(&mut bent.positions)
        .zip(&mut bent.velocities)
    {
        let tau = (t - t_s) / t_bend;
        if !(0.0..1.0).contains(&tau) {
            continue;
        }
        let phi = t_bend * tau * (1.0 - tau) * (1.0 - tau);
        let dphi = (1.0 - tau) * (1.0 - 3.0 * tau);
        for d in 0..2 {
            x[d] += dv[d] * phi;
            v[d] += dv[d] * dphi;
        }
    }
    let inside = |p: &MpcOutput| bend_violation(env, p, t_s, t_bend);
    if violation(env, &bent) > violation(env, plan).max(0.0)
        || inside(&bent) > inside(plan).max(0.0)
    {
        return false;
    }
    *plan = bent;
    true
}

/// The worst position violation between the knots of the bent stretch `[t_s, t_s + t_bend]`
/// (a quarter, half and three quarters into each interval), where the robot goes on the
/// Hermite curve through the knots rather than through them alone.
fn bend_violation(env: &Environment, plan: &MpcOutput, t_s: f64, t_bend: f64) -> f64 {
    let mut worst: f64 = 0.0;
    for w in plan.times.windows(2).take_while(|w| w[0] < t_s + t_bend) {
        for f in [0.25, 0.5, 0.75] {
            let t = w[0] + f * (w[1] - w[0]);
            worst = worst.max(env.position_violation(plan.sample(t).0, t));
        }
    }
    worst
}

/// The largest violation of `env` on a plan's knots: its positions at their times, and its
/// speeds (also the hold's measure of which plan violates less).
pub(super) fn violation(env: &Environment, plan: &MpcOutput) -> f64 {
    let knots = plan.times.iter().zip(&plan.positions).zip(&plan.velocities);
    knots.fold(0.0, |worst, ((&t, &x), &u)| {
        worst
            .max(env.position_violation(x, t))
            .max(env.speed_violation(u))
    })
}

#[cfg(test)]
mod tests {
    use super::super::output::rest_plan;
    use super::*;
    use crate::constraints::Board;

    fn straight(v: [f64; 2]) -> MpcOutput {
        let mut p = rest_plan([0.0, 0.0], 1.0);
        p.times = (0..=25).map(|j| 1.0 + 0.02 * j as f64).collect();
        p.positions = p
            .times
            .iter()
            .map(|t| [(t - 1.0) * v[0], (t - 1.0) * v[1]])
            .collect();
        p.velocities = vec![v; 26];
        p
    }

    /// The bent plan starts at the same point with the previous velocity, bends by at most
    /// `4T|Δv|/27`, and is the plan again from `t_s + T` on.
    #[test]
    fn the_start_takes_the_previous_velocity_and_the_rest_is_unchanged() {
        let plan = straight([0.1, 0.0]);
        let mut bent = plan.clone();
        let env = Environment::unconstrained();
        assert!(smooth_start(&mut bent, [0.0, 0.1], 0.1, &env));
        assert_eq!(bent.positions[0], [0.0, 0.0]);
        assert!((bent.velocities[0][0] - 0.0).abs() < 1e-15);
        assert!((bent.velocities[0][1] - 0.1).abs() < 1e-15);
        let most = 4.0 * 0.1 * 0.1f64.hypot(0.1) / 27.0;
        for (a, b) in bent.positions.iter().zip(&plan.positions) {
            assert!((a[0] - b[0]).hypot(a[1] - b[1]) <= most + 1e-15);
        }
        assert_eq!(bent.positions[5..], plan.positions[5..]);
        assert_eq!(bent.velocities[5..], plan.velocities[5..]);
    }

    /// A bend that would leave the board is not made; nor is one with nothing to bend.
    #[test]
    fn a_bend_that_would_violate_more_is_refused() {
        let plan = straight([0.1, 0.0]);
        let mut env = Environment::unconstrained();
        env.board = Some(Board {
            min: [-0.5, -0.0001],
            max: [0.5, 0.5],
        });
        let mut bent = plan.clone();
        assert!(!smooth_start(&mut bent, [0.0, -0.1], 0.1, &env));
        assert_eq!(bent, plan);
        assert!(!smooth_start(&mut bent, [0.1, 0.0], 0.1, &env));
        assert!(!smooth_start(&mut bent, [0.0, 0.1], 0.0, &env));
    }
}
