//! The MPC step: a deterministic state machine over direct, shared, minimal-intervention and hold.
//!
//! Every cycle, given the operator's samples `(t_k, h_k)` (already in the service's clock), the
//! environment `ẽ` and the current time `t_now`, the step returns a board plan over absolute time
//! `[t_c, t_c + T_f]`, where `t_c` is the newest sample's time (method §6):
//!
//! ```text
//! shared (SC):  θ̂_i = estimate_i(window),  i* = identify(ε_1..ε_n),
//!               θ* = argmin ‖θ − θ̂_i*‖²_W  s.t.  x(s_j; θ) ∈ X(ẽ(t_c + t_j)),  u(s_j; θ) ∈ U,
//!               x*(t) = x(v0* (t − t_c); θ*)
//! minimal intervention (MI):  min Σ_j ‖u_j − h_c‖²  s.t. the same constraints
//! direct (DC):  x(t) = x_c + (t − t_c) h_c
//! hold:         decelerate from the current motion to a stop and stay
//! ```
//!
//! The plan always starts where the previous one is at its start time, so positions never jump
//! between cycles. Its start time is `t_c`, or later under latency: the robot goes on with the
//! previous plan until the new one reaches it ([`MpcInput::commit_until`], `t_s`), so the new plan
//! starts at `t_s` from the previous plan's state there, with the fits propagated from `t_c` to
//! `t_s` (`θ̂(t_s) = propagate(θ̂, t_s − t_c)`): what the robot executes is continuous, and the
//! optimiser plans what will actually be executed.
//!
//! States and transitions:
//! - **Hold** (the start state, and whenever the input is unusable): no samples, the newest sample
//!   older than `stale_after`, the deadman released (`enabled == false`), the stick inside the
//!   dead band for `release_after`, a hold requested by the shell (e.g. a stale tracker), or no
//!   valid plan. The hold plan brakes from the previous plan's state at `max(t_now, t_c)`,
//!   slowing down along the previous plan's path (which kept the constraints).
//! - **Warm-up**: for the first `t_w` of fresh input after a hold there is no full window yet; the
//!   plan is `warmup` (minimal intervention by default, which follows the stick but keeps the
//!   constraints; the paper used direct control). Estimators and identifier restart cold.
//! - **Active**: the configured assistance (`Assist`): SC, MI or DC. A shared-control cycle whose
//!   optimiser finds no admissible plan falls back to minimal intervention for that cycle (its
//!   plan, when admissible, or whichever violates less). A plan still not admissible is
//!   replaced by the hold's braking along the previous plan's path when that violates less
//!   (`HoldReason::NoAdmissiblePlan`); the phase stays active.
//!
//! Under `velocity_profile = "path"` the SC plan is re-timed to a constant speed along its path
//! (`profile`; [`crate::profile`] for the law): the model is the operator's, re-zeroed at the
//! robot's phase, `x*(t) = x(s(t); θ*)` with `ds/dt = v_p / |x'(s)|`.
//!
//! Contract: pure and deterministic — time comes in as arguments, stage timing comes through
//! the caller's [`StageLaps`], bad input is a [`CoreError`] (the state is then unchanged).

use crate::constraints::Environment;
use crate::error::{finite, CoreError, CoreResult};
use crate::estimate::{estimate_all, Sample, Searches, SkillEstimate, SkillEstimator};
use crate::identify::{Identification, Identifier};
use crate::intervention::minimal_intervention;
use crate::model::{self, ALPHA};
use crate::optimize::{PlanStatus, TrajectoryOptimizer};
use crate::skill::Skill;

mod config;
mod cut;
mod hold;
mod junction;
mod limits;
mod misfit;
mod output;
mod pause;
mod plan_window;
mod profile;
mod shared;
pub use config::{Assist, MpcConfig};
pub use limits::{PlanLimits, ACCELERATION_TIME_S};
pub use misfit::MisfitConfig;
use output::{from_horizon, rest_plan};
pub use output::{HoldReason, Mode, MpcOutput, PlanTiming, SkillFit};
use pause::PauseClock;
pub use plan_window::PlanWindowConfig;

/// A stage of the step, for the caller's timing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    Estimate,
    Identify,
    Optimize,
}

/// Receives a mark after each stage; the shell implements it with a clock. `()` ignores them.
pub trait StageLaps {
    /// Called when `stage` has just finished.
    fn lap(&mut self, stage: Stage);
}

impl StageLaps for () {
    fn lap(&mut self, _stage: Stage) {}
}

/// One cycle's input.
#[derive(Clone, Copy, Debug)]
pub struct MpcInput<'a> {
    /// Current time, service clock (s).
    pub now: f64,
    /// Operator samples in the service clock, strictly increasing, newest last. Passing more
    /// history than the window is fine.
    pub samples: &'a [Sample],
    /// The deadman / enable button is held on the newest sample.
    pub enabled: bool,
    /// A hold the shell asks for (tracker stale, operator lost control, ...).
    pub hold: bool,
    /// The environment, with obstacles stamped in the service clock.
    pub env: &'a Environment,
    /// The robot goes on executing the previous plan until this time (service clock): when this
    /// cycle's plan reaches it (now + compute + the robot's delay). The new plan then starts
    /// there, from where the previous plan is at that time, so replacing one plan by the next
    /// never jumps. `None`: the plan starts at the newest sample's time `t_c`.
    pub commit_until: Option<f64>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// Holding; `resume`: the start of the active phase before an operator's pause, which
    /// estimation continues from (see `pause`).
    Hold { resume: Option<f64> },
    /// Fresh input since `since` (s).
    Active { since: f64 },
}

/// The shared-control plan of the previous cycle, for heading tie and warm start.
#[derive(Clone, Debug)]
struct PreviousShared {
    skill: usize,
    t_c: f64,
    /// `θ*` in the operator's frame (re-zeroed at the operator's phase).
    theta_star: Vec<f64>,
    /// Set when the plan was re-timed (`velocity_profile = "path"`).
    robot: Option<profile::RobotPhase>,
}

/// The controller: estimators, identifier, optimiser and the state machine.
#[derive(Debug)]
pub struct MpcController {
    cfg: MpcConfig,
    skills: Vec<Skill>,
    estimators: Vec<SkillEstimator>,
    /// The estimators' cold searches (budget, background threads in flight).
    searches: Searches,
    identifier: Identifier,
    optimizer: TrajectoryOptimizer,
    phase: Phase,
    last: MpcOutput,
    /// The newest sample time the last fits were anchored at (`t_c`).
    anchor: f64,
    /// The operator's pauses, cut out of the estimation clock.
    pauses: PauseClock,
    /// The window in that clock (a buffer).
    virtual_window: Vec<Sample>,
    /// `anchor` in that clock.
    anchor_virtual: f64,
    shared: Option<PreviousShared>,
    /// The chosen skill's evidence against its recent level (`misfit`).
    misfit: misfit::MisfitWatch,
    /// The estimation window's cut after a misfit (`cut`).
    cut: cut::WindowCut,
    /// The plans' own fit, when configured (`plan_window`).
    plan_fits: plan_window::PlanFits,
    cold: bool,
}

impl MpcController {
    /// A controller at rest at board point `x0` at time `t0`.
    pub fn new(skills: Vec<Skill>, cfg: MpcConfig, x0: [f64; 2], t0: f64) -> CoreResult<Self> {
        cfg.validate()?;
        crate::error::all_finite("x0", &x0)?;
        finite("t0", t0)?;
        if skills.is_empty() {
            return Err(CoreError::InvalidConfig("no skills configured".into()));
        }
        let estimators = skills
            .iter()
            .map(|s| SkillEstimator::new(s.clone(), cfg.estimation.clone()))
            .collect::<CoreResult<Vec<_>>>()?;
        let identifier = Identifier::new(skills.len(), cfg.identification)?;
        let searches = Searches::for_config(&cfg.estimation);
        let optimizer = TrajectoryOptimizer::new(cfg.optimization.clone())?;
        let plan_fits = plan_window::PlanFits::new(&skills, &cfg.plan_window, &cfg.estimation)?;
        let last = rest_plan(x0, t0);
        Ok(Self {
            cfg,
            skills,
            estimators,
            searches,
            identifier,
            optimizer,
            phase: Phase::Hold { resume: None },
            pauses: PauseClock::default(),
            virtual_window: Vec::new(),
            anchor_virtual: t0,
            last,
            anchor: t0,
            shared: None,
            misfit: misfit::MisfitWatch::default(),
            cut: cut::WindowCut::default(),
            plan_fits,
            cold: true,
        })
    }

    /// The configured skills, in the order of `MpcOutput::skill` and `posterior`.
    pub fn skills(&self) -> &[Skill] {
        &self.skills
    }

    /// The configuration.
    pub fn config(&self) -> &MpcConfig {
        &self.cfg
    }

    /// The most recent output.
    pub fn last(&self) -> &MpcOutput {
        &self.last
    }

    /// One cycle. On error the controller's state is unchanged.
    pub fn step(&mut self, input: &MpcInput, laps: &mut dyn StageLaps) -> CoreResult<&MpcOutput> {
        finite("now", input.now)?;
        input.env.validate()?;
        let newest = input.samples.last().copied();
        if let Some(s) = newest {
            if !(s.t.is_finite() && s.h.iter().all(|h| h.is_finite())) {
                return Err(CoreError::NonFinite {
                    what: "newest sample",
                });
            }
        }
        let hold = self.hold_reason(input);
        self.pauses.observe(
            input.samples,
            self.cfg.dead_band,
            self.cfg.pause_min,
            self.cfg.estimation.window + 1.0,
        );
        let out = match (hold, newest) {
            (Some(reason), _) => {
                // An operator's pause: estimation resumes where it stopped (`pause`).
                let resume = match self.phase {
                    Phase::Active { since } if reason == HoldReason::StickReleased => Some(since),
                    Phase::Hold { resume } if reason == HoldReason::StickReleased => resume,
                    _ => None,
                };
                self.phase = Phase::Hold {
                    resume: resume.filter(|_| self.cfg.pause_min > 0.0),
                };
                self.hold_plan(input, reason)
            }
            (None, None) => {
                self.phase = Phase::Hold { resume: None };
                self.hold_plan(input, HoldReason::NoInput)
            }
            (None, Some(newest)) => {
                let since = match self.phase {
                    Phase::Active { since } => since,
                    Phase::Hold {
                        resume: Some(since),
                    } if self.pauses.any() => {
                        self.phase = Phase::Active { since };
                        since
                    }
                    Phase::Hold { .. } => {
                        // Fresh start: the window must not span the hold.
                        self.restart_estimation();
                        self.pauses.reset_at(newest.t);
                        let since = input
                            .samples
                            .iter()
                            .rev()
                            .take_while(|s| newest.t - s.t <= self.cfg.stale_after)
                            .last()
                            .map_or(newest.t, |s| s.t);
                        self.phase = Phase::Active { since };
                        since
                    }
                };
                let virtual_of = |t: f64| self.pauses.virtual_time(t).unwrap_or(t);
                let warm = virtual_of(newest.t) - virtual_of(since) < self.cfg.estimation.window;
                let mode = if warm {
                    self.cfg.warmup_mode()
                } else {
                    self.cfg.assist
                };
                let fresh: &[Sample] = {
                    let first = input.samples.partition_point(|s| s.t < since);
                    &input.samples[first..]
                };
                let env = self
                    .cfg
                    .plan_limits
                    .apply(input.env.tightened(self.cfg.safety_margin), fresh);
                let planned = self
                    .active_plan(mode, fresh, newest, input.commit_until, &env, laps)
                    .map(|out| self.continuous(out, &env));
                match planned {
                    Ok(out) if out.status == PlanStatus::Infeasible => {
                        self.admissible_or_brake(input, &env, out)
                    }
                    Ok(out) => out,
                    Err(_) => self.hold_plan(input, HoldReason::NoPlan),
                }
            }
        };
        self.last = out;
        Ok(&self.last)
    }

    fn hold_reason(&self, input: &MpcInput) -> Option<HoldReason> {
        let newest = match input.samples.last() {
            None => return Some(HoldReason::NoInput),
            Some(s) => s,
        };
        if input.hold {
            return Some(HoldReason::External);
        }
        if !input.enabled {
            return Some(HoldReason::DeadmanReleased);
        }
        if input.now - newest.t > self.cfg.stale_after {
            return Some(HoldReason::InputStale);
        }
        let released_since = newest.t - self.cfg.release_after;
        let moving = input
            .samples
            .iter()
            .rev()
            .take_while(|s| s.t >= released_since)
            .any(|s| s.h[0].hypot(s.h[1]) >= self.cfg.dead_band);
        let long_enough = input.samples[0].t <= released_since;
        if !moving && long_enough {
            return Some(HoldReason::StickReleased);
        }
        // Released and not yet moving again: stay held until the stick leaves the dead band.
        if matches!(self.phase, Phase::Hold { .. })
            && newest.h[0].hypot(newest.h[1]) < self.cfg.dead_band
        {
            return Some(HoldReason::StickReleased);
        }
        None
    }

    fn restart_estimation(&mut self) {
        for e in &mut self.estimators {
            e.reset();
        }
        self.searches.clear();
        self.identifier.reset();
        self.misfit.reset();
        self.cut.reset();
        self.plan_fits.reset();
        self.shared = None;
        self.cold = true;
    }

    /// Where the previous plan is at `t`.
    fn current_state(&self, t: f64) -> ([f64; 2], [f64; 2]) {
        self.last.sample(t)
    }

    /// When the plan starts: `t_c`, or when it reaches the robot if that is later (never before
    /// the previous plan's start, never more than a horizon after `t_c`).
    fn plan_start(&self, t_c: f64, commit_until: Option<f64>) -> f64 {
        let t_s = commit_until.filter(|c| c.is_finite()).unwrap_or(t_c);
        t_s.min(t_c + self.cfg.optimization.horizon)
            .max(t_c)
            .max(self.last.t_c)
    }

    fn active_plan(
        &mut self,
        mode: Assist,
        samples: &[Sample],
        newest: Sample,
        commit_until: Option<f64>,
        env: &Environment,
        laps: &mut dyn StageLaps,
    ) -> CoreResult<MpcOutput> {
        let t_c = newest.t.max(self.anchor);
        let t_s = self.plan_start(t_c, commit_until);
        let (x_s, _) = self.current_state(t_s);
        let grid = self.cfg.optimization.grid();
        let out = match mode {
            Assist::Direct => {
                self.shared = None;
                let times: Vec<f64> = grid.iter().map(|&t| t_s + t).collect();
                let positions = grid
                    .iter()
                    .map(|&t| [x_s[0] + t * newest.h[0], x_s[1] + t * newest.h[1]])
                    .collect();
                MpcOutput {
                    mode: Mode::Direct,
                    velocities: vec![newest.h; times.len()],
                    times,
                    positions,
                    ..rest_plan(x_s, t_s)
                }
            }
            Assist::MinimalIntervention => {
                self.shared = None;
                let plan = minimal_intervention(newest.h, x_s, t_s, env, &self.cfg.optimization)?;
                laps.lap(Stage::Optimize);
                from_horizon(Mode::MinimalIntervention, &plan)
            }
            Assist::Shared => self.shared_plan(samples, t_c, t_s, x_s, newest, env, laps)?,
        };
        self.anchor = t_c;
        Ok(out)
    }

    /// `out` bent to leave its start with the previous plan's velocity (`junction`), for
    /// shared control and minimal intervention when `junction_s > 0`.
    fn continuous(&self, mut out: MpcOutput, env: &Environment) -> MpcOutput {
        let assisted = matches!(out.mode, Mode::Shared | Mode::MinimalIntervention);
        if assisted && self.cfg.junction_s > 0.0 {
            if let Some(&t_s) = out.times.first() {
                let (_, v_prev) = self.last.sample(t_s);
                junction::smooth_start(&mut out, v_prev, self.cfg.junction_s, env);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests;
