//! The hold plan of [`MpcController`]: brake from the previous plan's motion to a stop along the
//! previous plan's path, and stay.
//!
//! ```text
//! v_h = ‖v(t_h)‖,  a = max(hold_deceleration, v_h / T_f),  τ_j = min(t_j, v_h / a)
//! x_j = path(v_h τ_j − ½ a τ_j²),   u_j = path'(…) · max(v_h − a τ_j, 0)
//! ```
//!
//! with `path(d)` the previous plan's path by arc length from `x(t_h)` (straight on past its
//! end). The same braking replaces a plan the optimiser could not make admissible whenever it
//! violates the constraints less (`admissible_or_brake`). Contract: pure and total; the plan
//! starts where the previous plan is at `t_h`.

use super::junction::violation;
use super::*;

impl MpcController {
    /// Brakes from the previous plan's motion at `max(now, t_c)` (or when the plan reaches the
    /// robot, if later) and stays. The braking follows the previous plan's path, which kept the
    /// constraints, slowing down along it; a straight line along the current velocity would run
    /// off the board or into an edge wherever the path turns.
    pub(super) fn hold_plan(&mut self, input: &MpcInput, reason: HoldReason) -> MpcOutput {
        self.shared = None;
        self.brake_plan(input, reason)
    }

    /// A plan the optimiser could not make admissible, or the braking plan in its place when
    /// that violates `env` less (positions and speeds on its knots, the same measure for both).
    /// A best effort is not bounded: it can run into a keep-out zone or over an edge, where the
    /// previous plan's path, which kept the constraints, brakes short of them. The controller
    /// stays active, so the next cycle plans afresh from the braking plan's slower state; the
    /// shared plan's θ* stays the warm start, as after a minimal-intervention fallback.
    pub(super) fn admissible_or_brake(
        &mut self,
        input: &MpcInput,
        env: &Environment,
        best_effort: MpcOutput,
    ) -> MpcOutput {
        let brake = self.brake_plan(input, HoldReason::NoAdmissiblePlan);
        let braking = violation(env, &brake);
        if braking >= violation(env, &best_effort) {
            return best_effort;
        }
        if let Some(p) = self.shared.as_mut() {
            // The robot brakes: its phase is no longer the re-timed plan's.
            p.robot = None;
        }
        MpcOutput {
            posterior: best_effort.posterior,
            identified: best_effort.identified,
            evidence: best_effort.evidence,
            confidence: best_effort.confidence,
            fits: best_effort.fits,
            theta_hat: best_effort.theta_hat,
            max_violation: braking,
            ..brake
        }
    }

    fn brake_plan(&self, input: &MpcInput, reason: HoldReason) -> MpcOutput {
        let t_h = self.plan_start(input.now, input.commit_until);
        let (p, v) = self.current_state(t_h);
        let horizon = self.cfg.optimization.horizon;
        let speed = v[0].hypot(v[1]);
        let decel = self.cfg.hold_deceleration.max(speed / horizon);
        let stop = if speed > 0.0 { speed / decel } else { 0.0 };
        let path = PathTrace::of(&self.last, t_h, p, v);
        let grid = self.cfg.optimization.grid();
        let mut out = rest_plan(p, t_h);
        out.times = grid.iter().map(|&t| t_h + t).collect();
        out.positions.clear();
        out.velocities.clear();
        for &t in &grid {
            let tau = t.min(stop);
            let travelled = speed * tau - 0.5 * decel * tau * tau;
            let remaining = (speed - decel * tau).max(0.0);
            let (x, dir) = path.at(travelled);
            out.positions.push(x);
            out.velocities
                .push([dir[0] * remaining, dir[1] * remaining]);
        }
        out.mode = Mode::Hold;
        out.hold_reason = Some(reason);
        out
    }
}

/// The previous plan's path from a time on, by arc length: where a braking robot goes.
struct PathTrace {
    /// Points along the path and their arc length from the first.
    points: Vec<([f64; 2], f64)>,
    /// Direction to go on in past the path's end.
    end_direction: [f64; 2],
}

impl PathTrace {
    /// Samples per plan, enough to follow a pattern's turns within a fraction of a millimetre.
    const SAMPLES: usize = 200;

    fn of(plan: &MpcOutput, from: f64, p: [f64; 2], v: [f64; 2]) -> Self {
        let end = plan.times.last().copied().unwrap_or(from).max(from);
        let mut points = vec![(p, 0.0)];
        let mut last_dir = unit(v);
        if end > from {
            for i in 1..=Self::SAMPLES {
                let t = from + (end - from) * i as f64 / Self::SAMPLES as f64;
                let (x, _) = plan.sample(t);
                let (prev, s) = *points.last().expect("starts with p");
                let step = (x[0] - prev[0]).hypot(x[1] - prev[1]);
                if step > 1e-12 {
                    last_dir = [(x[0] - prev[0]) / step, (x[1] - prev[1]) / step];
                    points.push((x, s + step));
                }
            }
        }
        Self {
            points,
            end_direction: last_dir,
        }
    }

    /// The point at arc length `d` and the path's direction there (straight on past the end).
    fn at(&self, d: f64) -> ([f64; 2], [f64; 2]) {
        // Within a nanometre of the end is the end: consecutive holds then rest on the very same
        // point (the braking distance and the previous path's length agree only to rounding).
        let (last, s_last) = *self.points.last().expect("non-empty");
        if (d - s_last).abs() <= 1e-9 {
            return (last, self.end_direction);
        }
        let k = self.points.partition_point(|&(_, s)| s < d);
        if k == 0 {
            let dir = match self.points.get(1) {
                Some(&(x, s)) => [
                    (x[0] - self.points[0].0[0]) / s,
                    (x[1] - self.points[0].0[1]) / s,
                ],
                None => self.end_direction,
            };
            return (self.points[0].0, dir);
        }
        if k == self.points.len() {
            let (x, s) = *self.points.last().expect("non-empty");
            let e = self.end_direction;
            return ([x[0] + e[0] * (d - s), x[1] + e[1] * (d - s)], e);
        }
        let ((a, sa), (b, sb)) = (self.points[k - 1], self.points[k]);
        let f = (d - sa) / (sb - sa);
        let dir = [(b[0] - a[0]) / (sb - sa), (b[1] - a[1]) / (sb - sa)];
        ([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])], dir)
    }
}

fn unit(v: [f64; 2]) -> [f64; 2] {
    let n = v[0].hypot(v[1]);
    if n > 0.0 {
        [v[0] / n, v[1] / n]
    } else {
        [0.0; 2]
    }
}
