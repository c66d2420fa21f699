//! Cartesian limits on every assisted plan, so that a misread skill cannot drive the robot
//! faster, or shake it harder, than the operator asked.
//!
//! ```text
//! ‖u(t_j)‖ ≤ v_lim = min(v_max, k · max_k ‖h_k‖ + v_floor)      h_k: the window's commands
//! ‖u(t_{j+1}) − u(t_j)‖ / (t_{j+1} − t_j) ≤ a_max
//! ```
//!
//! Both are rows of the environment's speed limit (`SpeedLimit::v_max`, `a_max`), so the
//! trajectory optimiser and minimal intervention enforce them as constraints, like the board.
//! `v_max` is the absolute limit (the service ties it to `limits.max_speed`, the fastest command
//! it accepts); the operator-relative term `k · max ‖h‖` keeps a plan to the operator's own
//! pace: the fitted model reproduces the commands, so only a wrong skill or a wrong fit needs
//! more. Direct control is the operator's own command and is not limited.
//!
//! Contract: pure; [`PlanLimits::validate`] checks the settings.

use crate::constraints::Environment;
use crate::error::{CoreError, CoreResult};
use crate::estimate::Sample;

/// Time to reach the speed limit at the acceleration limit (s): `a_max = v_max / this` by
/// default. 0.05 s allows the 20 m/s² a 6 cm loop at 3 Hz needs at 1 m/s, and bounds a wrong
/// plan's jerk to what the fastest joystick pattern would do.
pub const ACCELERATION_TIME_S: f64 = 0.05;

/// The plan limits. See the module docs.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanLimits {
    /// Absolute speed limit `v_max` of a plan (m/s).
    pub max_speed: f64,
    /// Acceleration limit `a_max` (m/s²).
    pub max_acceleration: f64,
    /// `k`: plan speed at most this multiple of the window's fastest command…
    pub operator_speed_factor: f64,
    /// … plus `v_floor` (m/s), so a slow start can still be planned.
    pub operator_speed_floor: f64,
}

impl PlanLimits {
    /// The limits for an absolute speed limit `max_speed`, the acceleration tied to it.
    pub fn tied_to(max_speed: f64) -> Self {
        Self {
            max_speed,
            max_acceleration: max_speed / ACCELERATION_TIME_S,
            operator_speed_factor: 1.25,
            operator_speed_floor: 0.05,
        }
    }

    /// Checks the settings.
    pub fn validate(&self) -> CoreResult<()> {
        for (what, v) in [
            ("plan_limits.max_speed", self.max_speed),
            ("plan_limits.max_acceleration", self.max_acceleration),
            (
                "plan_limits.operator_speed_factor",
                self.operator_speed_factor,
            ),
            (
                "plan_limits.operator_speed_floor",
                self.operator_speed_floor,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(CoreError::InvalidConfig(format!(
                    "{what} must be positive and finite, got {v}"
                )));
            }
        }
        Ok(())
    }

    /// The plan speed limit for a window of commands (m/s).
    pub fn speed_limit(&self, samples: &[Sample]) -> f64 {
        // The largest `hypot`, computed only for the samples whose squared norm is within 1e-12
        // of the largest: the others are slower by far more than either's rounding, so the
        // result is the same to the bit at a fraction of the cost (a 2 s window at 500 Hz).
        let squared = |s: &Sample| s.h[0] * s.h[0] + s.h[1] * s.h[1];
        let top = samples.iter().map(squared).fold(0.0, f64::max);
        let fastest = samples
            .iter()
            .filter(|s| {
                let q = squared(s);
                q >= top * (1.0 - 1e-12) || q.is_nan()
            })
            .map(|s| s.h[0].hypot(s.h[1]))
            .fold(0.0, f64::max);
        self.max_speed
            .min(self.operator_speed_factor * fastest + self.operator_speed_floor)
    }

    /// `env` with these limits added to its own (the tighter of both applies).
    pub fn apply(&self, mut env: Environment, samples: &[Sample]) -> Environment {
        let v = self.speed_limit(samples);
        env.speed.v_max = Some(env.speed.v_max.map_or(v, |e| e.min(v)));
        let a = self.max_acceleration;
        env.speed.a_max = Some(env.speed.a_max.map_or(a, |e| e.min(a)));
        env
    }
}

impl Default for PlanLimits {
    /// Tied to 1 m/s, the service's default `limits.max_speed`.
    fn default() -> Self {
        Self::tied_to(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limit_follows_the_operator_up_to_the_absolute_one() {
        let l = PlanLimits::tied_to(0.5);
        assert_eq!(l.max_acceleration, 0.5 / ACCELERATION_TIME_S);
        let window = |v: f64| {
            vec![
                Sample {
                    t: 0.0,
                    h: [v, 0.0],
                },
                Sample {
                    t: 0.02,
                    h: [0.0, -v / 2.0],
                },
            ]
        };
        assert!((l.speed_limit(&window(0.1)) - (1.25 * 0.1 + 0.05)).abs() < 1e-12);
        assert_eq!(l.speed_limit(&window(2.0)), 0.5);
        let mut env = Environment::unconstrained();
        env.speed.v_max = Some(0.1);
        let env = l.apply(env, &window(0.2));
        assert_eq!(env.speed.v_max, Some(0.1));
        assert_eq!(env.speed.a_max, Some(l.max_acceleration));
        assert!(PlanLimits {
            max_speed: 0.0,
            ..l
        }
        .validate()
        .is_err());
    }
}
