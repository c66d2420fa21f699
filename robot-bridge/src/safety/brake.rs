//! One joint in discrete time under jerk, acceleration, velocity and position limits: the
//! braking policy and the feasibility test that the safety filter rests on.
//!
//! # The model
//!
//! The commanded state of a joint after cycle `k` is `s_k = (q_k, v_k, a_k)` with the per-cycle
//! differences `v_k = (q_k − q_{k−1})/T` and `a_k = (v_k − v_{k−1})/T`; a cycle chooses the next
//! acceleration `x = a_{k+1}` and [`Axis1::advance`] integrates `v_{k+1} = v_k + T x`,
//! `q_{k+1} = q_k + T v_{k+1}` (the one integrator used everywhere, so that a simulated path and
//! the commanded one agree bit for bit). The jerk is `(x − a_k)/T`.
//!
//! # The braking policy `β`
//!
//! With the motion's direction taken positive (`v > 0`, or `v = 0` and `a > 0`), `β` picks the
//! smallest `x` in the cycle's box `[max(a − JT, −A), min(a + JT, A)]` whose *terminal
//! velocity* is not negative:
//!
//! ```text
//! g(x) = v + T x + T Σ_{m ≥ 1, x + mJT < 0} (x + mJT)
//!      = v + T x (k + 1) + J T² k (k + 1)/2,     k = #{m ≥ 1 : x + mJT < 0},
//! ```
//!
//! the velocity once the acceleration `x` has been ramped back to zero at the jerk limit. `g`
//! is continuous, piecewise linear and increasing, so its root is found in closed form on the
//! right piece. `β` is time-optimal braking (full deceleration, ramped in and out at the jerk
//! limit) that ends at rest without reversing; at rest it stays (`x = 0`).
//!
//! # Feasibility
//!
//! [`Axis1::feasible`] runs `β` from a state until rest and reports the first bound it breaks
//! (velocity `|v| ≤ V`, position `|q| ≤ B`). Because `β` is a feedback law of the
//! state, the path of `β` from `s_{k+1} = advance(s_k, β(s_k))` is the tail of the path from
//! `s_k`: **if `s_k` is feasible, so is the successor under `β`**. The filter therefore keeps
//! every commanded state feasible by choosing, each cycle, an `x` inside the box whose successor
//! is feasible — the wanted one if it is, else the point nearest to it on the segment towards
//! `β(s_k)` found by bisection. Acceleration and jerk hold by the box, velocity and position by
//! feasibility, forever, whatever is asked. A start outside the bound (at rest) may only move
//! inwards.
//!
//! [`Axis1::overshoots`] is the same test in coordinates relative to a moving goal (the plan):
//! whether braking the relative motion at an approach deceleration would cross the goal.
//!
//! Contract: pure, no allocation, bounded loops ([`MAX_BRAKE_CYCLES`]); never panics; NaN
//! inputs come out as infeasible.

/// Longest braking path simulated (cycles); a state that does not come to rest within it counts
/// as infeasible (at 1 ms and the LWR's limits a full stop takes under 150 cycles).
pub const MAX_BRAKE_CYCLES: usize = 4000;
/// Below these a state counts as at rest (rad/s, rad/s²): [`Axis1::advance`] snaps to it, so
/// that braking ends exactly at rest in spite of rounding.
const REST_V: f64 = 1e-12;
const REST_A: f64 = 1e-9;
/// Rounding allowed on the position bound (rad).
const POSITION_TOL: f64 = 1e-12;

/// One joint's commanded state: position (rad), per-cycle velocity (rad/s) and acceleration
/// (rad/s²).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    pub q: f64,
    pub v: f64,
    pub a: f64,
}

/// The bound a braking path broke first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Violation {
    /// `|v| > V` on the way (or no rest within [`MAX_BRAKE_CYCLES`]).
    Velocity,
    /// `|q| > B` on the way.
    Position,
}

/// One joint's limits at one cycle time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Axis1 {
    /// Cycle time `T` (s).
    pub t: f64,
    /// Position bound `B` (limit minus margin, rad).
    pub bound: f64,
    pub vel: f64,
    pub acc: f64,
    pub jerk: f64,
}

impl Axis1 {
    /// The state after one cycle with acceleration `x` (see the module docs).
    pub fn advance(&self, s: Motion, x: f64) -> Motion {
        let v = s.v + self.t * x;
        if v.abs() < REST_V && x.abs() < REST_A {
            return Motion {
                q: s.q,
                v: 0.0,
                a: 0.0,
            };
        }
        Motion {
            q: s.q + self.t * v,
            v,
            a: x,
        }
    }

    /// The accelerations reachable in one cycle from acceleration `a` with the jerk limit,
    /// inside `±acc` (the box's edge nearest to `a` when `a` lies beyond `±acc` by more than
    /// one jerk step).
    pub fn reachable(&self, a: f64, acc: f64) -> (f64, f64) {
        let dj = self.jerk * self.t;
        let lo = (a - dj).max(-acc).min(a + dj);
        let hi = (a + dj).min(acc).max(a - dj);
        (lo, hi)
    }

    /// The braking policy `β` with deceleration limit `acc` (see the module docs).
    pub fn brake(&self, s: Motion, acc: f64) -> f64 {
        let dir = if s.v > 0.0 || (s.v == 0.0 && s.a > 0.0) {
            1.0
        } else if s.v < 0.0 || s.a < 0.0 {
            -1.0
        } else {
            return 0.0;
        };
        let (v, a) = (dir * s.v, dir * s.a);
        let (lo, hi) = self.reachable(a, acc);
        let x = if self.terminal_velocity(v, lo) >= 0.0 {
            lo
        } else if self.terminal_velocity(v, hi) <= 0.0 {
            hi
        } else {
            self.root(v, lo, hi)
        };
        dir * x
    }

    /// `g(x)` of the module docs.
    fn terminal_velocity(&self, v: f64, x: f64) -> f64 {
        let dj = self.jerk * self.t;
        if x >= 0.0 {
            return v + self.t * x;
        }
        let k = ((-x / dj).ceil() - 1.0).max(0.0);
        v + self.t * x * (k + 1.0) + self.t * dj * k * (k + 1.0) / 2.0
    }

    /// The root of `g` in `[lo, hi]` where `g(lo) < 0 < g(hi)`: on the piece with `k` terms,
    /// `x_k = −v/(T(k+1)) − JT k/2`; the piece is guessed from the continuous profile
    /// (`x ≈ −√(2Jv)`), its neighbours tried, and bisection is the last resort.
    fn root(&self, v: f64, lo: f64, hi: f64) -> f64 {
        let dj = self.jerk * self.t;
        let guess = ((2.0 * self.jerk * v).sqrt() / dj).floor();
        let k0 = if guess.is_finite() {
            guess.max(0.0)
        } else {
            0.0
        };
        for k in [k0, k0 - 1.0, k0 + 1.0, k0 - 2.0, k0 + 2.0] {
            if k < 0.0 {
                continue;
            }
            let x = -v / (self.t * (k + 1.0)) - dj * k / 2.0;
            let slack = 1e-9 * dj;
            if x >= -(k + 1.0) * dj - slack && x <= -k * dj + slack {
                return x.clamp(lo, hi);
            }
        }
        let (mut l, mut h) = (lo, hi);
        for _ in 0..60 {
            let m = 0.5 * (l + h);
            if self.terminal_velocity(v, m) < 0.0 {
                l = m;
            } else {
                h = m;
            }
        }
        h
    }

    /// Whether braking with `β` (full acceleration) from `s` keeps the velocity limit and
    /// `|q| ≤ bound` until rest (see the module docs). The filter passes `B`, or the distance
    /// of the position *before* the step when that lies outside `B` (a start outside the bound
    /// may only move inwards): never the successor's own, which would let a step outwards pass.
    pub fn feasible(&self, s: Motion, bound: f64) -> Result<(), Violation> {
        if !(s.q.is_finite() && s.v.is_finite() && s.a.is_finite()) {
            return Err(Violation::Velocity);
        }
        let bound = bound + POSITION_TOL;
        let vmax = self.vel * (1.0 + 1e-12);
        let (peak, reach) = self.envelope(s, self.acc);
        if peak <= self.vel * (1.0 - 1e-9) && s.q.abs() + reach <= bound {
            return Ok(()); // clearly inside: no need to follow the path
        }
        let mut s = s;
        for _ in 0..MAX_BRAKE_CYCLES {
            if s.v.abs() > vmax {
                return Err(Violation::Velocity);
            }
            if s.q.abs() > bound {
                return Err(Violation::Position);
            }
            if s.v == 0.0 && s.a == 0.0 {
                return Ok(());
            }
            s = self.advance(s, self.brake(s, self.acc));
        }
        Err(Violation::Velocity)
    }

    /// Bounds on braking with `β` (deceleration `acc`) from `s`: the largest speed on the way
    /// and the longest distance travelled. The speed grows at most by what the acceleration
    /// along the motion adds while it ramps down (`a²/2J`, plus one cycle's `aT` for the
    /// discrete ramp); the stop takes at most the ramp to `−acc`, the deceleration from that
    /// speed, the ramp back, and three cycles of rounding; the distance is at most speed × time.
    fn envelope(&self, s: Motion, acc: f64) -> (f64, f64) {
        let along = if s.v * s.a > 0.0 || s.v == 0.0 {
            s.a.abs()
        } else {
            0.0
        };
        let peak = s.v.abs() + along * along / (2.0 * self.jerk) + along * self.t;
        let time = (s.a.abs() + acc) / self.jerk + peak / acc + acc / self.jerk + 3.0 * self.t;
        (peak, peak * time)
    }

    /// Whether braking the motion relative to a goal, `e = (q − r, v − ṙ, a − r̈)`, at
    /// deceleration `acc` would carry the joint past the goal (by more than rounding), assuming
    /// the goal keeps its acceleration. At the goal, or moving away from it, nothing overshoots.
    pub fn overshoots(&self, e: Motion, acc: f64) -> bool {
        if e.q == 0.0 || !(e.q.is_finite() && e.v.is_finite() && e.a.is_finite()) {
            return false;
        }
        let side = e.q.signum();
        // Braking never reverses: moving away from the goal (or about to), it cannot cross it;
        // nor when the goal is beyond the longest braking path.
        let towards = -side * if e.v != 0.0 { e.v } else { e.a };
        if towards <= 0.0 || e.q.abs() > self.envelope(e, acc).1 {
            return false;
        }
        let tol = 1e-9 * (1.0 + e.q.abs());
        let mut s = e;
        for _ in 0..MAX_BRAKE_CYCLES {
            if side * s.q < -tol {
                return true;
            }
            if s.v == 0.0 && s.a == 0.0 {
                return false;
            }
            s = self.advance(s, self.brake(s, acc));
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis() -> Axis1 {
        Axis1 {
            t: 0.002,
            bound: 2.0,
            vel: 1.9,
            acc: 20.9,
            jerk: 419.0,
        }
    }

    /// Runs `β` to rest; returns the path.
    fn brake_path(ax: &Axis1, mut s: Motion) -> Vec<Motion> {
        let mut path = vec![s];
        while !(s.v == 0.0 && s.a == 0.0) && path.len() < MAX_BRAKE_CYCLES {
            s = ax.advance(s, ax.brake(s, ax.acc));
            path.push(s);
        }
        path
    }

    #[test]
    fn braking_keeps_the_jerk_and_acceleration_limits_and_ends_at_rest_without_reversing() {
        let ax = axis();
        for (v, a) in [
            (1.9, 0.0),
            (1.0, 20.9),
            (-1.5, -3.0),
            (0.6, -20.0),
            (0.0, 5.0),
        ] {
            let path = brake_path(&ax, Motion { q: 0.0, v, a });
            let last = path.last().unwrap();
            assert_eq!((last.v, last.a), (0.0, 0.0), "{v} {a}: not at rest");
            for w in path.windows(2) {
                assert!((w[1].a - w[0].a).abs() <= ax.jerk * ax.t * (1.0 + 1e-9));
                assert!(w[1].a.abs() <= ax.acc * (1.0 + 1e-12));
                // The velocity never changes sign against the motion (beyond rounding).
                assert!(w[1].v * v.signum() >= -1e-12, "{v} {a}: reversed");
            }
        }
    }

    #[test]
    fn full_braking_from_the_velocity_limit_takes_v_over_a_plus_a_over_j() {
        let ax = axis();
        let path = brake_path(
            &ax,
            Motion {
                q: 0.0,
                v: ax.vel,
                a: 0.0,
            },
        );
        let time = (path.len() - 1) as f64 * ax.t;
        let expected = ax.vel / ax.acc + ax.acc / ax.jerk;
        assert!((time - expected).abs() < 3.0 * ax.t, "{time} vs {expected}");
    }

    #[test]
    fn feasibility_is_kept_by_braking_and_names_the_bound() {
        let ax = axis();
        let near = Motion {
            q: 1.95,
            v: 1.9,
            a: 0.0,
        };
        let b = ax.bound;
        assert_eq!(ax.feasible(near, b), Err(Violation::Position));
        let fast = Motion {
            q: 0.0,
            v: 1.85,
            a: 20.0,
        };
        assert_eq!(ax.feasible(fast, b), Err(Violation::Velocity));
        let ok = Motion {
            q: 1.0,
            v: 1.0,
            a: 0.0,
        };
        assert!(ax.feasible(ok, b).is_ok());
        let mut s = ok;
        for _ in 0..200 {
            s = ax.advance(s, ax.brake(s, ax.acc));
            assert!(ax.feasible(s, b).is_ok());
        }
        assert!(ax.feasible(Motion { q: f64::NAN, ..ok }, b).is_err());
    }

    #[test]
    fn overshoot_is_seen_only_towards_the_goal() {
        let ax = axis();
        // 0.01 rad before the goal at 1 rad/s towards it: cannot stop (needs ~0.05 rad).
        let e = Motion {
            q: -0.01,
            v: 1.0,
            a: 0.0,
        };
        assert!(ax.overshoots(e, ax.acc));
        assert!(!ax.overshoots(Motion { v: -1.0, ..e }, ax.acc));
        assert!(!ax.overshoots(
            Motion {
                q: -1.0,
                v: 0.5,
                a: 0.0
            },
            ax.acc
        ));
    }
}
