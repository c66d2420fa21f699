//! What one MPC cycle returns: the board plan over absolute time with its [`Mode`], the
//! [`HoldReason`] of a hold, and what estimation, identification and optimisation found.
//!
//! ```text
//! x(t), u(t) on times[0] = t_c ≤ t ≤ t_c + T_f,   Hermite between points, held at the ends
//! ```
//!
//! Contract: [`MpcOutput::sample`] is pure and total (any `t`, NaN included, gives a point of
//! the plan); the private constructors build a resting plan and convert an optimiser's
//! [`HorizonPlan`] (relative times) into absolute time.

use crate::optimize::{ActiveCounts, HorizonPlan, PlanStatus};
use crate::trajectory::sample_hermite;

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
    /// The optimiser found no admissible plan this cycle, and braking along the previous plan's
    /// path violates the constraints less than its best effort; the next cycle plans afresh.
    NoAdmissiblePlan,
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
            HoldReason::NoAdmissiblePlan => "no admissible plan",
        }
    }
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
    /// The identifier's evidence `(ℓ_i, δt / Σw)` per skill (SC; see
    /// [`Identifier::filter`](crate::identify::Identifier::filter)).
    pub evidence: Vec<Option<[f64; 2]>>,
    /// Posterior of the identified skill (SC; 0 before any choice and in the other modes).
    pub confidence: f64,
    /// The chosen skill's fit has just collapsed (the misfit watch, `misfit`): the cycle plans
    /// minimal intervention until identification moves on.
    pub misfit: bool,
    /// Each skill's fit (SC; `None` for a failed fit).
    pub fits: Vec<Option<SkillFit>>,
    /// `θ̂` and `θ*` of the chosen skill (SC).
    pub theta_hat: Option<Vec<f64>>,
    pub theta_star: Option<Vec<f64>>,
    /// The re-timing of a shared plan under `velocity_profile = "path"`.
    pub timing: Option<PlanTiming>,
}

/// How a shared plan was re-timed (`crate::profile`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlanTiming {
    /// The plan's constant path speed `v_p` (m/s).
    pub path_speed: f64,
    /// The robot's lead `ℓ` over the operator's model, and the steady lead `ℓ*` (m of path).
    pub lead: f64,
    pub steady_lead: f64,
    /// The pattern's period `P` (m of path).
    pub period: f64,
    /// The lead was set to `ℓ*` this cycle: the first re-timed plan after another kind of
    /// cycle, or a lead that had strayed half a period (a jump in the robot's phase).
    pub relocked: bool,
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

/// A plan that stays at `x` from `t`.
pub(super) fn rest_plan(x: [f64; 2], t: f64) -> MpcOutput {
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
        misfit: false,
        fits: Vec::new(),
        theta_hat: None,
        theta_star: None,
        timing: None,
    }
}

pub(super) fn from_horizon(mode: Mode, plan: &HorizonPlan) -> MpcOutput {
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
