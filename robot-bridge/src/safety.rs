//! The safety layer: whatever is asked, the joint positions sent to the robot stay inside the
//! position limits (with a margin), and their per-cycle velocity, acceleration and jerk stay
//! inside the velocity, acceleration and jerk limits — in every cycle, including the switches
//! between tracking, stopping and holding.
//!
//! # Limits
//!
//! Per joint, with cycle time `T`, bound `B = pos − margin`, velocity limit `V`, acceleration
//! limit `A`, jerk limit `J`, and the commanded state `(q_k, v_k, a_k)` (per-cycle differences),
//! every cycle keeps
//!
//! ```text
//! |q_{k+1}| ≤ B,   |v_{k+1}| ≤ V,   |a_{k+1}| ≤ A,   |a_{k+1} − a_k| ≤ J T.
//! ```
//!
//! Acceleration and jerk hold because the next acceleration is chosen inside the cycle's box;
//! velocity and position because every commanded state can still brake to rest inside them at
//! the full limits, jerk-limited ([`brake`]: the braking test and why the property is kept
//! forever). A wanted acceleration whose successor fails the test is moved towards the braking
//! one by bisection until it passes.
//!
//! # Default jerk limits
//!
//! `shared/docs/fri-lwr.md` gives no jerk limits for the LWR, so the default is derived from its
//! acceleration limits: `J = A / τ_J` with [`DEFAULT_JERK_RAMP_S`] `τ_J = 10 ms`, i.e. full
//! acceleration is built up over no less than 5 cycles at 2 ms. With the controller's
//! acceleration row: 2094 rad/s³ (A1, A2), 2793 (E1, A3), 4363 (A4), 7679 (A5, A6) — against
//! the 44 000–75 000 rad/s³ of one-cycle acceleration jumps of a layer without one. For scale,
//! libfranka's `rate_limiting.h` allows 7500 rad/s³ on joints of 15 rad/s² (`τ_J` = 2 ms); `τ_J` here is
//! five times gentler. It is not gentler still because the service's plans do not model jerk:
//! a plan that needs more than the limit is followed late, and late on a fast wave means off the
//! plan. With `τ_J = 50 ms` the demo's wave left the board by up to 3.8 cm (37 violating
//! cycles in 11 s), with 20 ms by 2 cycles, with 10 ms by none (`service/tests/demo.rs`, the
//! 40 s demo). A stop from full speed takes `V/A + τ_J`.
//!
//! # What is wanted
//!
//! The wanted next acceleration comes from a [`Demand`]:
//!
//! * `Track { q, qd }` (a plan point for the commanded cycle): with the target `g` clamped into
//!   `[−B, B]`, the errors `e_i = q_i − g_i` of the last three cycles against the plan's
//!   targets, and the pole `p = exp(−T/τ)` (`τ` = `tracking_time_constant_s`),
//!
//!   ```text
//!   q_{k+1} = g_{k+1} + 3p e_k − 3p² e_{k−1} + p³ e_{k−2}
//!   ```
//!
//!   so the error obeys `(z − p)³ e = 0`: exact once on the plan, a triple real pole (no
//!   overshoot from rest) off it. Far from the plan the step is further limited so that braking
//!   the motion relative to the plan at `approach_fraction · A` would not cross it
//!   ([`brake::Axis1::overshoots`]): a new plan that jumps is joined without overshoot. The
//!   plan's past targets are its own consecutive samples; after a stop, or when a sample jumps
//!   by more than [`JUMP_FRACTION`] of `V` from the velocity the history implies, the history
//!   restarts at constant velocity `clamp(qd, ±V)` (zero where the target was clamped);
//! * `Stop`: brake to rest with `stop_fraction · A` (ramped at `J`), then hold.
//!
//! A `Track` demand with a non-finite element is treated as `Stop` (and reported).
//!
//! Contract: pure and deterministic (time is the fixed cycle `T`); configuration errors are a
//! [`CoreError`]; no demand can make the output leave the limits or become non-finite; no
//! allocation (the braking test is a bounded loop).

pub mod brake;
#[cfg(test)]
mod tests;

use control_core::lwr::{JointLimits, DEFAULT_POSITION_MARGIN, N_JOINTS};
use control_core::{CoreError, CoreResult};

use brake::{Axis1, Motion, Violation};

/// Joint vector.
pub type Joints = [f64; N_JOINTS];

/// Time over which the default jerk limit builds up the full acceleration (s); see the module
/// docs for why.
pub const DEFAULT_JERK_RAMP_S: f64 = 0.01;
/// A plan sample whose implied velocity differs from the history's by more than this fraction
/// of the velocity limit restarts the plan history (a new plan that jumps).
pub const JUMP_FRACTION: f64 = 0.1;
/// Bisection steps towards the braking acceleration when the wanted one is refused.
const BISECTION_STEPS: usize = 10;

/// The default jerk limits of `limits` (rad/s³): `acc / DEFAULT_JERK_RAMP_S`.
pub fn default_jerk(limits: &JointLimits) -> Joints {
    limits.acc.map(|a| a / DEFAULT_JERK_RAMP_S)
}

/// Configuration of the safety layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyConfig {
    /// Limits enforced (the conservative velocity row and the controller's accelerations by
    /// default).
    pub limits: JointLimits,
    /// Jerk limits (rad/s³), finite and in `[1, 10⁷]`; by default [`default_jerk`].
    pub jerk: Joints,
    /// Distance kept inside the position limits (rad), in `[0, 10°]`.
    pub position_margin: f64,
    /// Cycle time `T` (s), in `[0.001, 0.1]`.
    pub cycle_time: f64,
    /// Fraction of the acceleration limits used to stop, in `(0, 1]`.
    pub stop_fraction: f64,
    /// Fraction of the acceleration limits used to join a plan from afar, in `(0, 1]`.
    pub approach_fraction: f64,
    /// Time constant `τ` of the return to the plan (s), in `[0.1 ms, 1 s]`.
    pub tracking_time_constant_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            limits: JointLimits::conservative(),
            jerk: default_jerk(&JointLimits::conservative()),
            position_margin: DEFAULT_POSITION_MARGIN,
            cycle_time: crate::fri::DEFAULT_CYCLE_S,
            stop_fraction: 0.5,
            approach_fraction: 0.5,
            tracking_time_constant_s: 0.01,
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
        in_range(
            "tracking_time_constant_s",
            self.tracking_time_constant_s,
            1e-4,
            1.0,
        )?;
        for &j in &self.jerk {
            in_range("jerk", j, 1.0, 1e7)?;
        }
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

    /// Joint `j`'s limits at the cycle time.
    fn axis(&self, j: usize) -> Axis1 {
        Axis1 {
            t: self.cycle_time,
            bound: self.bound(j),
            vel: self.limits.vel[j],
            acc: self.limits.acc[j],
            jerk: self.jerk[j],
        }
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
    /// Their per-cycle velocity (rad/s) and acceleration (rad/s²).
    pub v: Joints,
    pub a: Joints,
    /// A `Track` demand had a non-finite element and was treated as `Stop`.
    pub rejected_non_finite: bool,
    /// A target lay outside the position bound and was clamped.
    pub clamped_target: bool,
    /// A bound changed the wanted acceleration (by more than rounding).
    pub limited: bool,
    /// Which bound that was, for some joint: the velocity limit, the acceleration limit, the
    /// braking distance to the position bound, the jerk limit (several when joints differ).
    pub velocity_limited: bool,
    pub acceleration_limited: bool,
    pub braking_limited: bool,
    pub jerk_limited: bool,
    /// Every joint is at rest.
    pub at_rest: bool,
}

/// The safety filter's state: the last commanded motion and the plan's last three targets.
#[derive(Clone, Debug)]
pub struct SafetyFilter {
    config: SafetyConfig,
    motion: [Motion; N_JOINTS],
    /// Per joint, the targets `g_k, g_{k−1}, g_{k−2}` of the last three cycles.
    history: [[f64; 3]; N_JOINTS],
    /// The last cycle tracked (the history continues).
    tracking: bool,
}

impl SafetyFilter {
    /// A filter at rest at `q` (e.g. the controller's position when commanding starts). `q` may
    /// lie outside the bound (the filter then only lets it move inwards) but must be finite.
    pub fn new(config: SafetyConfig, q: Joints) -> CoreResult<Self> {
        config.validate()?;
        control_core::error::all_finite("safety filter start", &q)?;
        Ok(Self {
            config,
            motion: q.map(|q| Motion { q, v: 0.0, a: 0.0 }),
            history: [[0.0; 3]; N_JOINTS],
            tracking: false,
        })
    }

    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }
    /// The last commanded positions.
    pub fn q(&self) -> Joints {
        self.motion.map(|m| m.q)
    }
    /// The last commanded per-cycle velocities.
    pub fn v(&self) -> Joints {
        self.motion.map(|m| m.v)
    }
    /// The last commanded per-cycle accelerations.
    pub fn a(&self) -> Joints {
        self.motion.map(|m| m.a)
    }

    /// Restarts at rest at `q`; a non-finite `q` is refused and the state kept.
    pub fn reset(&mut self, q: Joints) -> CoreResult<()> {
        control_core::error::all_finite("safety filter start", &q)?;
        self.motion = q.map(|q| Motion { q, v: 0.0, a: 0.0 });
        self.tracking = false;
        Ok(())
    }

    /// One cycle (see the module docs).
    pub fn step(&mut self, demand: &Demand) -> SafetyStep {
        let finite = |x: &Joints| x.iter().all(|v| v.is_finite());
        let (demand, rejected_non_finite) = match demand {
            Demand::Track { q, qd } if !(finite(q) && finite(qd)) => (Demand::Stop, true),
            d => (*d, false),
        };
        let mut out = SafetyStep {
            q: [0.0; N_JOINTS],
            v: [0.0; N_JOINTS],
            a: [0.0; N_JOINTS],
            rejected_non_finite,
            clamped_target: false,
            limited: false,
            velocity_limited: false,
            acceleration_limited: false,
            braking_limited: false,
            jerk_limited: false,
            at_rest: true,
        };
        let c = self.config;
        for j in 0..N_JOINTS {
            let ax = c.axis(j);
            let s = self.motion[j];
            let wanted = match demand {
                Demand::Track { q, qd } => {
                    let goal = q[j].clamp(-ax.bound, ax.bound);
                    let clamped = goal != q[j];
                    out.clamped_target |= clamped;
                    let v_ff = if clamped {
                        0.0
                    } else {
                        qd[j].clamp(-ax.vel, ax.vel)
                    };
                    self.track(j, &ax, goal, v_ff)
                }
                Demand::Stop => ax.brake(s, c.stop_fraction * ax.acc),
            };
            let x = limit(&ax, s, wanted, &mut out);
            let next = ax.advance(s, x);
            self.motion[j] = next;
            out.q[j] = next.q;
            out.v[j] = next.v;
            out.a[j] = next.a;
            out.at_rest &= next.v == 0.0 && next.a == 0.0;
        }
        self.tracking = matches!(demand, Demand::Track { .. });
        out
    }

    /// The wanted acceleration of joint `j` towards `goal` (see the module docs); moves the
    /// plan history on.
    fn track(&mut self, j: usize, ax: &Axis1, goal: f64, v_ff: f64) -> f64 {
        let t = ax.t;
        let h = &mut self.history[j];
        let implied = (goal - h[0]) / t;
        // (A NaN implied velocity cannot occur: the goal and the history are finite.)
        if !self.tracking || (implied - v_ff).abs() > JUMP_FRACTION * ax.vel {
            *h = [
                goal - v_ff * t,
                goal - 2.0 * v_ff * t,
                goal - 3.0 * v_ff * t,
            ];
        }
        let s = self.motion[j];
        // The commanded positions of the last three cycles, from the state.
        let q1 = s.q - s.v * t;
        let q2 = q1 - (s.v - s.a * t) * t;
        let (e0, e1, e2) = (s.q - h[0], q1 - h[1], q2 - h[2]);
        let p = (-t / self.config.tracking_time_constant_s).exp();
        let q_next = goal + 3.0 * p * e0 - 3.0 * p * p * e1 + p * p * p * e2;
        let linear = ((q_next - s.q) / t - s.v) / t;

        // The plan's motion over the last and the coming cycle, and the errors against it.
        let rv0 = (h[0] - h[1]) / t;
        let rv1 = (goal - h[0]) / t;
        let ra0 = (rv0 - (h[1] - h[2]) / t) / t;
        let ra1 = (rv1 - rv0) / t;
        *h = [goal, h[0], h[1]];
        let a_app = self.config.approach_fraction * ax.acc;
        let error_after = |x: f64| {
            let n = ax.advance(s, x);
            Motion {
                q: n.q - goal,
                v: n.v - rv1,
                a: n.a - ra1,
            }
        };
        let (lo, hi) = ax.reachable(s.a, ax.acc);
        let wanted = linear.clamp(lo, hi);
        if !ax.overshoots(error_after(wanted), a_app) {
            return linear;
        }
        let error_now = Motion {
            q: e0,
            v: s.v - rv0,
            a: s.a - ra0,
        };
        let braking = (ax.brake(error_now, a_app) + ra1).clamp(lo, hi);
        if ax.overshoots(error_after(braking), a_app) {
            return braking;
        }
        let (mut ok, mut bad) = (braking, wanted);
        for _ in 0..BISECTION_STEPS {
            let mid = 0.5 * (ok + bad);
            if ax.overshoots(error_after(mid), a_app) {
                bad = mid;
            } else {
                ok = mid;
            }
        }
        ok
    }
}

/// The acceleration actually commanded for joint state `s` when `wanted` is wanted: inside the
/// jerk and acceleration box, with a successor that can still brake inside the velocity and
/// position bounds (see the module docs); records which bound acted in `out`.
fn limit(ax: &Axis1, s: Motion, wanted: f64, out: &mut SafetyStep) -> f64 {
    let wanted = if wanted.is_finite() {
        wanted
    } else {
        ax.brake(s, ax.acc)
    };
    let (lo, hi) = ax.reachable(s.a, ax.acc);
    let mut x = wanted.clamp(lo, hi);
    if x != wanted {
        let dj = ax.jerk * ax.t;
        let by_jerk = (x - (s.a - dj)).abs() <= 1e-12 || (x - (s.a + dj)).abs() <= 1e-12;
        out.jerk_limited |= by_jerk;
        out.acceleration_limited |= !by_jerk;
    }
    // Outside the bound (a start there), no step may go further out.
    let bound = ax.bound.max(s.q.abs());
    if let Err(why) = ax.feasible(ax.advance(s, x), bound) {
        let braking = ax.brake(s, ax.acc);
        x = if ax.feasible(ax.advance(s, braking), bound).is_err() {
            // Only a start outside the bounds or rounding gets here: brake as hard as allowed.
            braking
        } else {
            let (mut ok, mut bad) = (braking, x);
            for _ in 0..BISECTION_STEPS {
                let mid = 0.5 * (ok + bad);
                if ax.feasible(ax.advance(s, mid), bound).is_ok() {
                    ok = mid;
                } else {
                    bad = mid;
                }
            }
            ok
        };
        match why {
            Violation::Velocity => out.velocity_limited = true,
            Violation::Position => out.braking_limited = true,
        }
    }
    if (x - wanted).abs() > 1e-12 * (1.0 + wanted.abs()) {
        out.limited = true;
    }
    x
}
