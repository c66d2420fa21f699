//! Commanding: the safety filter stepped once per controller cycle on the plan's demand at the
//! commanded time (`S^{n_k}(P(t_k + λT))`, see [`super`]), the counts of its interventions, the
//! activity and idle reason it leaves, and the resynchronisation whenever commanding starts.
//!
//! Contract: the target returned is the filter's, so inside the limits; the filter (re)starts
//! at rest at the controller's position, and the plans made before are dropped then.

use super::{Activity, BridgeCore, IdleReason};
use crate::plan::PlanPlayer;
use crate::safety::{Demand, Joints, SafetyConfig, SafetyFilter};

/// Why a `Stop` demand: the player has nothing to follow.
fn idle_reason(shutting_down: bool, awaiting: bool, player: &PlanPlayer) -> IdleReason {
    if shutting_down {
        IdleReason::ShuttingDown
    } else if awaiting && player.current().is_none() {
        IdleReason::Resynchronised
    } else if player.current().is_some() {
        IdleReason::PlanEnded
    } else if player.pending().is_some() {
        IdleReason::PlanPending
    } else {
        IdleReason::NoPlan
    }
}

impl BridgeCore {
    /// Steps the safety filter `cycles` times on the plan; returns the target.
    pub(super) fn command(
        &mut self,
        mirror: Joints,
        measured: Joints,
        t: f64,
        period: f64,
        cycles: u16,
    ) -> Option<Joints> {
        let fresh = self
            .filter
            .as_ref()
            .is_none_or(|f| f.config().cycle_time != period);
        if fresh {
            let safety = SafetyConfig {
                cycle_time: period,
                ..self.config.safety
            };
            // Both were validated (the period is in range, the mirror decoded as finite).
            self.filter = SafetyFilter::new(safety, mirror).ok();
            self.resync(t, measured);
        }
        let filter = self.filter.as_mut()?;
        let lead = self.config.lead_cycles * period;
        let mut last = None;
        let first_cycle = fresh;
        for i in 0..cycles {
            let t_cmd = t - f64::from(cycles - 1 - i) * period + lead;
            let demand = self.player.demand(t_cmd);
            self.awaiting_plan &= self.player.current().is_none();
            let step = filter.step(&demand);
            let c = &mut self.status.counters;
            c.commanded_cycles += 1;
            c.non_finite_demands += u64::from(step.rejected_non_finite);
            c.clamped_targets += u64::from(step.clamped_target);
            c.limited_cycles += u64::from(step.limited);
            c.velocity_limited_cycles += u64::from(step.velocity_limited);
            c.acceleration_limited_cycles += u64::from(step.acceleration_limited);
            c.braking_limited_cycles += u64::from(step.braking_limited);
            c.jerk_limited_cycles += u64::from(step.jerk_limited);
            let (activity, reason) = match demand {
                _ if step.rejected_non_finite => (Activity::Stopping, IdleReason::SafetyStop),
                Demand::Track { .. } => (Activity::Tracking, IdleReason::None),
                Demand::Stop => (
                    if step.at_rest {
                        Activity::Holding
                    } else {
                        Activity::Stopping
                    },
                    idle_reason(self.shutting_down, self.awaiting_plan, &self.player),
                ),
            };
            self.status.activity = activity;
            self.status.reason = reason;
            last = Some(step.q);
        }
        if first_cycle {
            self.status.resync_commanded = last.unwrap_or(mirror);
        }
        last
    }

    /// Commanding starts at robot time `t` with the arm measured at `measured`: the plans made
    /// before are dropped (they were made for an arm that may since have stopped or been
    /// moved); the filter starts at rest at the controller's position.
    fn resync(&mut self, t: f64, measured: Joints) {
        self.awaiting_plan = self.player.resync(t);
        let s = &mut self.status;
        s.counters.resyncs += 1;
        s.resynced_at_s = t;
        s.resync_measured = measured;
        s.plan_counters = self.player.counters();
    }
}
