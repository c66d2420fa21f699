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
//!   plan, when admissible, or whichever violates less).
//!
//! Contract: pure and deterministic — time comes in as arguments, stage timing comes through
//! the caller's [`StageLaps`], bad input is a [`CoreError`] (the state is then unchanged).

use crate::constraints::Environment;
use crate::error::{finite, CoreError, CoreResult};
use crate::estimate::{
    estimate_all, EstimatorConfig, Sample, Searches, SkillEstimate, SkillEstimator,
};
use crate::identify::{Identification, Identifier, IdentifierConfig};
use crate::intervention::minimal_intervention;
use crate::model::{self, ALPHA};
use crate::optimize::{
    ActiveCounts, HorizonPlan, OptimizerConfig, PlanStatus, TrajectoryOptimizer,
};
use crate::skill::Skill;
use crate::trajectory::sample_hermite;

mod limits;
mod pause;
mod shared;
pub use limits::{PlanLimits, ACCELERATION_TIME_S};
use pause::PauseClock;

/// The assistance an operator has chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Assist {
    /// Skill-based shared control.
    Shared,
    /// The minimal-intervention baseline.
    MinimalIntervention,
    /// Direct control, no constraints.
    Direct,
}

/// What produced a plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    Direct,
    Shared,
    MinimalIntervention,
    Hold,
}

/// Why the controller holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HoldReason {
    /// No operator sample yet.
    NoInput,
    /// The newest sample is older than `stale_after`.
    InputStale,
    /// The deadman / enable button is released.
    DeadmanReleased,
    /// The stick has been inside the dead band for `release_after`.
    StickReleased,
    /// The shell asked for a hold (e.g. tracker data stale).
    External,
    /// Neither the assistance nor its fallback produced a plan.
    NoPlan,
}

impl HoldReason {
    /// A short, stable name for status and logs.
    pub fn as_str(self) -> &'static str {
        match self {
            HoldReason::NoInput => "no input",
            HoldReason::InputStale => "input stale",
            HoldReason::DeadmanReleased => "deadman released",
            HoldReason::StickReleased => "stick released",
            HoldReason::External => "external",
            HoldReason::NoPlan => "no plan",
        }
    }
}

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

/// Settings of the MPC step.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcConfig {
    /// Assistance once a full window is there.
    pub assist: Assist,
    /// Plan during the warm-up, the first `t_w` of fresh input (`Shared` is not allowed: there
    /// is no window yet). Unset: direct control when `assist` is direct (the paper's DC from
    /// the first sample), minimal intervention otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warmup: Option<Assist>,
    /// Hold when the newest sample is older than this (s).
    pub stale_after: f64,
    /// Commands slower than this (m/s) count as "stick released".
    pub dead_band: f64,
    /// Hold after the stick has been released this long (s).
    pub release_after: f64,
    /// Deceleration of a hold (m/s²); raised if needed to stop within the horizon.
    pub hold_deceleration: f64,
    /// Tie the estimated heading `α_c` to the previous plan's, propagated (the paper's choice).
    /// Off by default: when the plan has to bend away from where the operator pushes (into a
    /// boundary), the tie makes every later fit start from the bent heading, the fits lose the
    /// operator's motion (curvatures at their bounds, wrong frequencies) and the plan runs away
    /// from the operator's intent; without it each cycle's plan starts from the operator's own
    /// heading and the optimiser bends it again (measured in the board test of `mpc::tests`).
    pub tie_heading: bool,
    /// Every position constraint is tightened by this much (m) before planning. The optimiser
    /// meets the constraints on the grid; between grid points the executed (interpolated) motion
    /// can bulge out by ~0.1 mm, and the next plan starts there. The margin keeps the motion
    /// itself inside the true constraints.
    pub safety_margin: f64,
    /// Skill estimation.
    pub estimation: EstimatorConfig,
    /// Skill identification.
    pub identification: IdentifierConfig,
    /// Trajectory optimisation (also the horizon grid of every mode).
    pub optimization: OptimizerConfig,
    /// Speed and acceleration limits of the assisted plans (SC and MI).
    pub plan_limits: PlanLimits,
    /// A still stick for at least this long (s) is an operator's pause: it is cut out of the
    /// estimation clock, and estimation resumes after it without a warm-up (`pause`); 0 restarts
    /// estimation after every hold instead.
    pub pause_min: f64,
    /// Shared control imposes the identified skill only while its posterior is at least this;
    /// below, the cycle plans minimal intervention (0 always imposes it). The default 0.8: on
    /// the population benchmark it lowered the p90 of the local pattern fidelity (SC over DC)
    /// from 5.0 to 3.8 for the cycloid and from 3.4 to 3.2 for the wave, medians unchanged.
    pub min_confidence: f64,
}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            assist: Assist::Shared,
            warmup: None,
            stale_after: 0.25,
            dead_band: 0.005,
            release_after: 0.5,
            hold_deceleration: 0.5,
            safety_margin: 0.002,
            tie_heading: false,
            estimation: EstimatorConfig::default(),
            identification: IdentifierConfig::default(),
            optimization: OptimizerConfig::default(),
            plan_limits: PlanLimits::default(),
            min_confidence: 0.8,
            pause_min: 0.2,
        }
    }
}

impl MpcConfig {
    /// The mode of the warm-up: `warmup`, or by default direct control for direct control and
    /// minimal intervention for the assisted modes.
    pub fn warmup_mode(&self) -> Assist {
        match (self.warmup, self.assist) {
            (Some(w), _) => w,
            (None, Assist::Direct) => Assist::Direct,
            (None, _) => Assist::MinimalIntervention,
        }
    }

    /// Checks every setting.
    pub fn validate(&self) -> CoreResult<()> {
        let positive = |what: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(CoreError::InvalidConfig(format!(
                    "{what} must be positive and finite, got {v}"
                )))
            }
        };
        positive("stale_after", self.stale_after)?;
        positive("release_after", self.release_after)?;
        positive("hold_deceleration", self.hold_deceleration)?;
        if !(self.safety_margin.is_finite() && self.safety_margin >= 0.0) {
            return Err(CoreError::InvalidConfig(format!(
                "safety_margin must be non-negative, got {}",
                self.safety_margin
            )));
        }
        if !(self.dead_band.is_finite() && self.dead_band >= 0.0) {
            return Err(CoreError::InvalidConfig(format!(
                "dead_band must be non-negative, got {}",
                self.dead_band
            )));
        }
        if self.warmup == Some(Assist::Shared) {
            return Err(CoreError::InvalidConfig(
                "warmup cannot be shared control: there is no window yet".into(),
            ));
        }
        self.estimation.validate()?;
        self.identification.validate()?;
        self.plan_limits.validate()?;
        if !(self.pause_min.is_finite() && self.pause_min >= 0.0) {
            return Err(CoreError::InvalidConfig(format!(
                "pause_min must be non-negative, got {}",
                self.pause_min
            )));
        }
        if !(0.0..1.0).contains(&self.min_confidence) {
            return Err(CoreError::InvalidConfig(format!(
                "min_confidence must lie in [0, 1), got {}",
                self.min_confidence
            )));
        }
        self.optimization.validate()
    }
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

/// A skill's fit this cycle.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SkillFit {
    /// `θ̂_i`.
    pub theta: Vec<f64>,
    /// The data term of the fit.
    pub data_cost: f64,
    /// LM iterations.
    pub iterations: usize,
}

/// The board plan and everything the step found out on the way.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MpcOutput {
    /// What produced the plan.
    pub mode: Mode,
    /// Why it holds (only in [`Mode::Hold`]).
    pub hold_reason: Option<HoldReason>,
    /// Plan start `t_c` (s, service clock).
    pub t_c: f64,
    /// Absolute plan times (s), `times[0] = t_c`.
    pub times: Vec<f64>,
    /// Planned board positions (m).
    pub positions: Vec<[f64; 2]>,
    /// Planned board velocities (m/s).
    pub velocities: Vec<[f64; 2]>,
    /// Plan status from the optimiser (SC, MI), `Unconstrained` otherwise.
    pub status: PlanStatus,
    /// Largest constraint violation on the grid (SC, MI).
    pub max_violation: f64,
    /// Active constraint rows per kind (SC, MI).
    pub active: ActiveCounts,
    /// SQP iterations and QP solves (SC, MI).
    pub sqp_iterations: usize,
    pub qp_solves: usize,
    /// Chosen skill index (SC), into the controller's skill list.
    pub skill: Option<usize>,
    /// Posterior over skills (SC; empty otherwise).
    pub posterior: Vec<f64>,
    /// Whether the chosen skill changed this cycle.
    pub switched: bool,
    /// The identifier's choice (SC, also when the plan fell back to minimal intervention).
    pub identified: Option<usize>,
    /// The identifier's evidence `(ℓ_i, δt / Σw)` per skill (SC; see [`Identifier::filter`]).
    pub evidence: Vec<Option<[f64; 2]>>,
    /// Posterior of the identified skill (SC; 0 before any choice and in the other modes).
    pub confidence: f64,
    /// Each skill's fit (SC; `None` for a failed fit).
    pub fits: Vec<Option<SkillFit>>,
    /// `θ̂` and `θ*` of the chosen skill (SC).
    pub theta_hat: Option<Vec<f64>>,
    pub theta_star: Option<Vec<f64>>,
}

impl MpcOutput {
    /// Plan position and velocity at absolute time `t` (Hermite; holds at the ends).
    pub fn sample(&self, t: f64) -> ([f64; 2], [f64; 2]) {
        let (mut p, mut v) = ([0.0; 2], [0.0; 2]);
        sample_hermite(
            &self.times,
            &self.positions,
            &self.velocities,
            t,
            &mut p,
            &mut v,
        );
        (p, v)
    }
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
    theta_star: Vec<f64>,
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
        let budget = match cfg.estimation.searches_per_cycle {
            0 => usize::MAX,
            b => b,
        };
        let searches = if cfg.estimation.background_search {
            Searches::background(budget)
        } else {
            Searches::inline(budget)
        };
        let optimizer = TrajectoryOptimizer::new(cfg.optimization.clone())?;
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
                match self.active_plan(mode, fresh, newest, input.commit_until, &env, laps) {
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

    /// Brakes from the previous plan's motion at `max(now, t_c)` (or when the plan reaches the
    /// robot, if later) and stays. The braking follows the previous plan's path, which kept the
    /// constraints, slowing down along it; a straight line along the current velocity would run
    /// off the board or into an edge wherever the path turns.
    fn hold_plan(&mut self, input: &MpcInput, reason: HoldReason) -> MpcOutput {
        self.shared = None;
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

/// A plan that stays at `x` from `t`.
fn rest_plan(x: [f64; 2], t: f64) -> MpcOutput {
    MpcOutput {
        mode: Mode::Hold,
        hold_reason: Some(HoldReason::NoInput),
        t_c: t,
        times: vec![t],
        positions: vec![x],
        velocities: vec![[0.0; 2]],
        status: PlanStatus::Unconstrained,
        max_violation: 0.0,
        active: ActiveCounts::default(),
        sqp_iterations: 0,
        qp_solves: 0,
        skill: None,
        posterior: Vec::new(),
        switched: false,
        identified: None,
        evidence: Vec::new(),
        confidence: 0.0,
        fits: Vec::new(),
        theta_hat: None,
        theta_star: None,
    }
}

fn from_horizon(mode: Mode, plan: &HorizonPlan) -> MpcOutput {
    MpcOutput {
        mode,
        hold_reason: None,
        t_c: plan.t_c,
        times: plan.times.iter().map(|&t| plan.t_c + t).collect(),
        positions: plan.positions.clone(),
        velocities: plan.velocities.clone(),
        status: plan.status,
        max_violation: plan.max_violation,
        active: plan.active,
        sqp_iterations: plan.sqp_iterations,
        qp_solves: plan.qp_solves,
        ..rest_plan(plan.positions[0], plan.t_c)
    }
}

#[cfg(test)]
mod tests;
