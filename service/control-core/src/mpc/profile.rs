//! The velocity profile in the shared-control cycle ([`crate::profile`]): under
//! `velocity_profile = "path"` the cycle plans the operator's model re-zeroed at the robot's own
//! phase and re-times it to a constant path speed.
//!
//! The robot's lead `ℓ` over the operator's model is state: each cycle it advances by how far
//! along its path the robot's previous plan has moved (`v0* τ̃`, at the plan's model time
//! `τ̃`) less how far the operator's model has (`v̂0 Δt`). Two pulls keep it near the steady
//! lead `ℓ*`: the path speed (`profile::path_speed`, at most 10 %), and a nudge of the lead
//! itself, a tenth of the error per cycle but at most [`MAX_NUDGE`] of path. The nudge turns the
//! plan a little at a time where the paper's law re-anchors the robot's phase to the operator's
//! every cycle; without it, a plan the optimiser slows down (bending around the board) would let
//! the lead drift until it had to jump. It is set to `ℓ*` (a relock, a jump in phase) whenever
//! there is no previous re-timed plan of the same skill (the first cycle, a switch, a
//! minimal-intervention cycle), or if it still strays half a period.
//! Contract: pure; `None` (plan under the underlying law) for patterns without a period or an
//! operator at rest.

use super::*;
use crate::model::{RHO, V0};
use crate::profile::{path_speed, pattern_timing, retime, VelocityProfile};
use crate::skill::SkillPattern;

/// Slowest operator (m/s) whose plan is re-timed; below, the underlying law.
const MIN_SPEED: f64 = 1e-3;
/// Share of the lead's error nudged away per cycle.
const NUDGE_GAIN: f64 = 0.1;
/// Largest nudge of the lead in one cycle (m of path).
pub(super) const MAX_NUDGE: f64 = 5e-4;

/// Where a re-timed plan put the robot: its `θ*` (re-zeroed at the robot) and its timing.
#[derive(Clone, Debug)]
pub(super) struct RobotPhase {
    pub(super) theta_star: Vec<f64>,
    pub(super) timing: PlanTiming,
}

/// This cycle's re-timing: its timing (lead, path speed, …), `θ̂` re-zeroed at the robot and
/// the warm start there (the previous plan carried on along its own timing).
pub(super) struct Retimed {
    pub(super) timing: PlanTiming,
    pub(super) theta: Vec<f64>,
    pub(super) warm: Option<Vec<f64>>,
}

impl MpcController {
    /// The re-timing of a plan of skill `chosen` from `θ̂` at `t_s`, if the profile asks for one.
    pub(super) fn retimed(
        &self,
        chosen: usize,
        skill: &dyn SkillPattern,
        theta_hat: &[f64],
        t_s: f64,
    ) -> Option<Retimed> {
        if self.cfg.velocity_profile != VelocityProfile::Path {
            return None;
        }
        let v0 = theta_hat[V0];
        if !(v0.is_finite() && v0 > MIN_SPEED) {
            return None;
        }
        let timing = pattern_timing(skill, &theta_hat[RHO..])?;
        let previous = self
            .shared
            .as_ref()
            .filter(|p| p.skill == chosen)
            .and_then(|p| Some((p.t_c, p.robot.as_ref()?)));
        let (lead, warm) = match previous {
            Some((t_p, robot)) => {
                let dt = (t_s - t_p).max(0.0);
                let (mut model, mut rate) = (Vec::new(), Vec::new());
                retime(
                    skill,
                    &robot.theta_star,
                    robot.timing.path_speed,
                    &[dt],
                    &mut model,
                    &mut rate,
                );
                let tau = model[0];
                let lead = robot.timing.lead + robot.theta_star[V0] * tau - v0 * dt;
                (lead, Some(model::propagate(skill, &robot.theta_star, tau)))
            }
            None => (f64::NAN, None),
        };
        let error = timing.steady_lead - lead;
        let relocked = error.is_nan() || error.abs() > 0.5 * timing.period;
        let lead = if relocked {
            timing.steady_lead
        } else {
            lead + (NUDGE_GAIN * error).clamp(-MAX_NUDGE, MAX_NUDGE)
        };
        Some(Retimed {
            timing: PlanTiming {
                path_speed: path_speed(v0, &timing, lead),
                lead,
                steady_lead: timing.steady_lead,
                period: timing.period,
                relocked,
            },
            theta: model::propagate(skill, theta_hat, lead / v0),
            warm,
        })
    }
}
