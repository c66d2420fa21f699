//! The safety layer: whatever is asked, the joint positions sent to the robot stay inside the
//! position limits (with a margin), and their per-cycle velocity and acceleration stay inside the
//! velocity and acceleration limits.
//!
//! Per joint, with cycle time `T`, bound `B = pos − margin`, velocity limit `V`, acceleration
//! limit `A`, and the commanded state `(q_k, v_k)` (`v_k = (q_k − q_{k−1})/T`), each cycle picks
//!
//! ```text
//! v_{k+1} = clamp(v_des, L, U),   q_{k+1} = q_k + T v_{k+1},
//! L = max(v_k − A T, −V, −b(B + q_k)),   U = min(v_k + A T, V, b(B − q_k)),
//! b(d) = sqrt(A² T² + 2 A d) − A T   (0 for d ≤ 0),
//! ```
//!
//! so that `|q_{k+1} − q_k| ≤ V T` and `|q_{k+1} − 2 q_k + q_{k−1}| ≤ A T²`. The braking bound
//! `b(d)` is the largest velocity `v` with `v T + v²/(2A) ≤ d`: after moving at `v` for one cycle
//! the joint can still stop, decelerating at `A`, before the bound (the discrete stopping distance
//! from `v` is at most `v²/(2A)`). The interval `[L, U]` is never empty: if it held in the last
//! cycle, then `v = v_k − A T` satisfies the braking bound now, since
//! `(v_k − AT) T + (v_k − AT)²/(2A) = v_k²/(2A) − AT²/2 ≤ B − q_k`.
//!
//! The wanted velocity `v_des` comes from a [`Demand`]:
//!
//! * `Track { q, qd }` (a plan point for the commanded cycle): with the target clamped into
//!   `[−B, B]`, feed-forward `v_ff = clamp(qd, ±V)` (zero where the target was clamped) and the
//!   remaining error `e = q − q_k − T v_ff`,
//!   `v_des = v_ff + sign(e) · min(|e|/T, sqrt(2 a_approach |e|))`: dead-beat once on the plan,
//!   and a bounded-deceleration approach when far from it (a new plan that jumps is joined
//!   smoothly, without overshoot), with `a_approach = approach_fraction · A`;
//! * `Stop`: decelerate at `stop_fraction · A` to rest, then hold.
//!
//! A `Track` demand with a non-finite element is treated as `Stop` (and reported).
//!
//! Contract: pure and deterministic (time is the fixed cycle `T`); configuration errors are a
//! [`CoreError`]; no demand can make the output leave the limits or become non-finite.

use control_core::lwr::{JointLimits, DEFAULT_POSITION_MARGIN, N_JOINTS};
use control_core::{CoreError, CoreResult};

/// Joint vector.
pub type Joints = [f64; N_JOINTS];

/// Configuration of the safety layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyConfig {
    /// Limits enforced (the conservative velocity row and the controller's accelerations by
    /// default).
    pub limits: JointLimits,
    /// Distance kept inside the position limits (rad), in `[0, 10°]`.
    pub position_margin: f64,
    /// Cycle time `T` (s), in `[0.001, 0.1]`.
    pub cycle_time: f64,
    /// Fraction of the acceleration limits used to stop, in `(0, 1]`.
    pub stop_fraction: f64,
    /// Fraction of the acceleration limits used to join a plan from afar, in `(0, 1]`.
    pub approach_fraction: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            limits: JointLimits::conservative(),
            position_margin: DEFAULT_POSITION_MARGIN,
            cycle_time: 0.002,
            stop_fraction: 0.5,
            approach_fraction: 0.5,
        }
    }
}

impl SafetyConfig {
    /// Checks every field's range (see the field docs).
    pub fn validate(&self) -> CoreResult<()> {
        use control_core::error::in_range;
        self.limits.validate()?;
        in_range(
            "position_margin",
            self.position_margin,
            0.0,
            10f64.to_radians(),
        )?;
        in_range("cycle_time", self.cycle_time, 0.001, 0.1)?;
        in_range("stop_fraction", self.stop_fraction, 1e-3, 1.0)?;
        in_range("approach_fraction", self.approach_fraction, 1e-3, 1.0)?;
        if let Some(j) = (0..N_JOINTS).find(|&j| self.limits.pos[j] <= self.position_margin) {
            return Err(CoreError::InvalidConfig(format!(
                "joint {j}: the position margin leaves no room"
            )));
        }
        Ok(())
    }

    /// The position bound `B_j = pos_j − margin`.
    pub fn bound(&self, j: usize) -> f64 {
        self.limits.pos[j] - self.position_margin
    }
}

/// What the caller wants this cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Demand {
    /// Follow a plan point (position and velocity for the commanded cycle).
    Track { q: Joints, qd: Joints },
    /// Decelerate to rest and hold.
    Stop,
}

/// The outcome of one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyStep {
    /// Joint positions to command (rad).
    pub q: Joints,
    /// Their per-cycle velocity (rad/s).
    pub v: Joints,
    /// A `Track` demand had a non-finite element and was treated as `Stop`.
    pub rejected_non_finite: bool,
    /// A target lay outside the position bound and was clamped.
    pub clamped_target: bool,
    /// A velocity, acceleration or braking bound changed the wanted velocity (by more than
    /// rounding).
    pub limited: bool,
    /// Which bound that was, for some joint: the velocity limit, the acceleration limit, the
    /// braking distance to the position bound (several when joints differ).
    pub velocity_limited: bool,
    pub acceleration_limited: bool,
    pub braking_limited: bool,
    /// Every joint is at rest.
    pub at_rest: bool,
}

/// The safety filter's state: the last commanded positions and their velocity.
#[derive(Clone, Debug)]
pub struct SafetyFilter {
    config: SafetyConfig,
    q: Joints,
    v: Joints,
}

impl SafetyFilter {
    /// A filter at rest at `q` (e.g. the controller's position when commanding starts). `q` may
    /// lie outside the bound (the filter then only lets it move inwards) but must be finite.
    pub fn new(config: SafetyConfig, q: Joints) -> CoreResult<Self> {
        config.validate()?;
        control_core::error::all_finite("safety filter start", &q)?;
        Ok(Self {
            config,
            q,
            v: [0.0; N_JOINTS],
        })
    }

    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }
    /// The last commanded positions.
    pub fn q(&self) -> Joints {
        self.q
    }
    /// The last commanded per-cycle velocities.
    pub fn v(&self) -> Joints {
        self.v
    }

    /// Restarts at rest at `q`; a non-finite `q` is refused and the state kept.
    pub fn reset(&mut self, q: Joints) -> CoreResult<()> {
        control_core::error::all_finite("safety filter start", &q)?;
        self.q = q;
        self.v = [0.0; N_JOINTS];
        Ok(())
    }

    /// One cycle (see the module docs).
    pub fn step(&mut self, demand: &Demand) -> SafetyStep {
        let finite = |x: &Joints| x.iter().all(|v| v.is_finite());
        let (demand, rejected_non_finite) = match demand {
            Demand::Track { q, qd } if !(finite(q) && finite(qd)) => (Demand::Stop, true),
            d => (*d, false),
        };
        let c = &self.config;
        let t = c.cycle_time;
        let (mut clamped_target, mut limited, mut at_rest) = (false, false, true);
        let (mut by_velocity, mut by_acceleration, mut by_braking) = (false, false, false);
        for j in 0..N_JOINTS {
            let (q, v) = (self.q[j], self.v[j]);
            let (bound, vmax, amax) = (c.bound(j), c.limits.vel[j], c.limits.acc[j]);
            let wanted = match demand {
                Demand::Track { q: target, qd } => {
                    let goal = target[j].clamp(-bound, bound);
                    let clamped = goal != target[j];
                    clamped_target |= clamped;
                    let v_ff = if clamped {
                        0.0
                    } else {
                        qd[j].clamp(-vmax, vmax)
                    };
                    let e = goal - q - t * v_ff;
                    let approach = (2.0 * c.approach_fraction * amax * e.abs()).sqrt();
                    v_ff + e.signum() * (e.abs() / t).min(approach)
                }
                Demand::Stop => {
                    let dv = c.stop_fraction * amax * t;
                    v - v.clamp(-dv, dv)
                }
            };
            let brake = |d: f64| {
                if d <= 0.0 {
                    0.0
                } else {
                    ((amax * t).powi(2) + 2.0 * amax * d).sqrt() - amax * t
                }
            };
            let (acc_lo, acc_hi) = (v - amax * t, v + amax * t);
            let (brake_lo, brake_hi) = (-brake(bound + q), brake(bound - q));
            let lower = acc_lo.max(-vmax).max(brake_lo);
            let upper = acc_hi.min(vmax).min(brake_hi);
            // Should rounding ever make the interval empty, the upper (braking) bound wins.
            let next = wanted.max(lower).min(upper);
            if (next - wanted).abs() > 1e-12 * (1.0 + wanted.abs()) {
                limited = true;
                // The bound that decided `next` (the first in the order acceleration,
                // velocity, braking when several coincide).
                let side = if next < wanted {
                    [acc_hi, vmax, brake_hi]
                } else {
                    [acc_lo, -vmax, brake_lo]
                };
                match side.iter().position(|&b| b == next) {
                    Some(0) => by_acceleration = true,
                    Some(1) => by_velocity = true,
                    _ => by_braking = true,
                }
            }
            self.v[j] = next;
            self.q[j] = q + t * next;
            at_rest &= next == 0.0;
        }
        SafetyStep {
            q: self.q,
            v: self.v,
            rejected_non_finite,
            clamped_target,
            limited,
            velocity_limited: by_velocity,
            acceleration_limited: by_acceleration,
            braking_limited: by_braking,
            at_rest,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 0.002;

    fn filter(q: Joints) -> SafetyFilter {
        SafetyFilter::new(SafetyConfig::default(), q).unwrap()
    }

    /// Runs `n` cycles and checks the per-cycle limits; returns the positions.
    #[allow(clippy::needless_range_loop)] // joint-wise checks read three arrays
    fn run(f: &mut SafetyFilter, n: usize, demand: impl Fn(usize) -> Demand) -> Vec<Joints> {
        let c = *f.config();
        let mut out = vec![f.q()];
        let mut v_prev = f.v();
        for k in 0..n {
            let s = f.step(&demand(k));
            for j in 0..N_JOINTS {
                let v = (s.q[j] - out.last().unwrap()[j]) / T;
                assert!(s.q[j].abs() <= c.bound(j) + 1e-12, "position, joint {j}");
                assert!(v.abs() <= c.limits.vel[j] * (1.0 + 1e-9), "velocity");
                assert!(
                    (v - v_prev[j]).abs() / T <= c.limits.acc[j] * (1.0 + 1e-6),
                    "acc"
                );
            }
            v_prev = s.v;
            out.push(s.q);
        }
        out
    }

    #[test]
    fn a_smooth_plan_is_followed_exactly() {
        let mut f = filter([0.0; N_JOINTS]);
        let plan = |k: usize| {
            let t = (k + 1) as f64 * T;
            Demand::Track {
                q: [0.3 * (t * 1.5).sin(); N_JOINTS],
                qd: [0.45 * (t * 1.5).cos(); N_JOINTS],
            }
        };
        // Starts at rest while the plan moves: after a short join, it is on the plan.
        let q = run(&mut f, 2000, plan);
        for (k, qk) in q.iter().enumerate().skip(200) {
            let t = k as f64 * T;
            assert!((qk[0] - 0.3 * (t * 1.5).sin()).abs() < 1e-9, "cycle {k}");
        }
    }

    #[test]
    fn a_far_target_is_joined_without_overshoot() {
        let mut f = filter([0.0; N_JOINTS]);
        let goal = [1.0; N_JOINTS];
        let q = run(&mut f, 3000, |_| Demand::Track {
            q: goal,
            qd: [0.0; N_JOINTS],
        });
        let peak = q.iter().map(|x| x[0]).fold(f64::MIN, f64::max);
        assert!(peak <= 1.0 + 1e-12, "overshoot {peak}");
        assert_eq!(q.last().unwrap(), &goal);
    }

    #[test]
    fn brakes_before_the_limit_and_stops_on_the_bound() {
        // Rush towards a target beyond the limit at full speed.
        let mut f = filter([0.0; N_JOINTS]);
        let q = run(&mut f, 5000, |_| Demand::Track {
            q: [10.0; N_JOINTS],
            qd: [10.0; N_JOINTS],
        });
        let c = SafetyConfig::default();
        for j in 0..N_JOINTS {
            assert!((q.last().unwrap()[j] - c.bound(j)).abs() < 1e-9);
        }
        assert!(f.v().iter().all(|v| *v == 0.0));
    }

    #[test]
    fn the_active_bound_is_named() {
        // Rush towards a target beyond the limit: first the acceleration bound, then the
        // velocity bound, then the braking distance to the position bound decide the step.
        let mut f = filter([0.0; N_JOINTS]);
        let demand = Demand::Track {
            q: [10.0; N_JOINTS],
            qd: [10.0; N_JOINTS],
        };
        let steps: Vec<SafetyStep> = (0..5000).map(|_| f.step(&demand)).collect();
        let first = |p: fn(&SafetyStep) -> bool| steps.iter().position(p).unwrap();
        let acc = first(|s| s.acceleration_limited);
        let vel = first(|s| s.velocity_limited);
        let brk = first(|s| s.braking_limited);
        assert_eq!(acc, 0);
        assert!(acc < vel && vel < brk, "{acc} {vel} {brk}");
        assert!(steps.iter().all(|s| s.clamped_target
            && s.limited == (s.velocity_limited || s.acceleration_limited || s.braking_limited)));
    }

    #[test]
    fn stop_decelerates_at_the_stop_fraction_and_holds() {
        let mut f = filter([0.0; N_JOINTS]);
        run(&mut f, 300, |k| Demand::Track {
            q: [(k + 1) as f64 * T; N_JOINTS],
            qd: [1.0; N_JOINTS],
        });
        let v0 = f.v()[0];
        assert!((v0 - 1.0).abs() < 1e-9);
        let c = SafetyConfig::default();
        let cycles = run(&mut f, 2000, |_| Demand::Stop)
            .windows(2)
            .take_while(|w| w[1][0] != w[0][0])
            .count();
        let expected = v0 / (c.stop_fraction * c.limits.acc[0] * T);
        assert!(
            (cycles as f64 - expected).abs() <= 1.0,
            "{cycles} vs {expected}"
        );
        let s = f.step(&Demand::Stop);
        assert!(s.at_rest);
    }

    #[test]
    fn non_finite_demands_stop_and_are_reported() {
        let mut f = filter([0.1; N_JOINTS]);
        let mut q = [0.5; N_JOINTS];
        q[3] = f64::NAN;
        let s = f.step(&Demand::Track {
            q,
            qd: [0.0; N_JOINTS],
        });
        assert!(s.rejected_non_finite && s.at_rest);
        assert_eq!(s.q, [0.1; N_JOINTS]);
        assert!(f.reset([f64::INFINITY; N_JOINTS]).is_err());
        assert_eq!(f.q(), [0.1; N_JOINTS]);
    }

    #[test]
    fn a_start_outside_the_bound_only_moves_inwards() {
        let c = SafetyConfig::default();
        let mut start = [0.0; N_JOINTS];
        start[1] = c.limits.pos[1] - 0.1 * c.position_margin;
        let mut f = filter(start);
        let s = f.step(&Demand::Track {
            q: [2.0; N_JOINTS],
            qd: [0.0; N_JOINTS],
        });
        assert!(s.q[1] <= start[1]);
    }

    #[test]
    fn bad_configurations_are_refused() {
        for c in [
            SafetyConfig {
                cycle_time: 0.0,
                ..SafetyConfig::default()
            },
            SafetyConfig {
                stop_fraction: f64::NAN,
                ..SafetyConfig::default()
            },
            SafetyConfig {
                position_margin: -1.0,
                ..SafetyConfig::default()
            },
        ] {
            assert!(SafetyFilter::new(c, [0.0; N_JOINTS]).is_err());
        }
    }
}
