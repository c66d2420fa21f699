//! The settings of the MPC step: the assistance an operator chose and [`MpcConfig`], with its
//! defaults and [`MpcConfig::validate`].
//!
//! Contract: `validate` checks every setting (its own and those of estimation, identification,
//! the plan limits and the optimiser) and returns [`CoreError::InvalidConfig`] or the nested
//! module's error for the first one out of range; nothing here panics.

use super::{MisfitConfig, PlanLimits, PlanWindowConfig};
use crate::error::{CoreError, CoreResult};
use crate::estimate::EstimatorConfig;
use crate::identify::IdentifierConfig;
use crate::optimize::OptimizerConfig;
use crate::profile::VelocityProfile;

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
    /// The timing law of shared-control plans: the paper's constant `v0` along the underlying
    /// path, or a constant speed along the pattern itself ([`crate::profile`]).
    pub velocity_profile: VelocityProfile,
    /// The misfit watch ([`super::misfit`]): minimal intervention while the chosen skill's own
    /// evidence has fallen far below its recent level.
    pub misfit: MisfitConfig,
    /// Time (s) over which each shared-control or minimal-intervention plan is bent to leave
    /// its start with the previous plan's velocity ([`super::junction`]); 0 leaves the step.
    pub junction_s: f64,
    /// A longer window for the chosen skill's fit that plans bend ([`super::plan_window`]);
    /// off by default.
    pub plan_window: PlanWindowConfig,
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
            velocity_profile: VelocityProfile::default(),
            misfit: MisfitConfig::default(),
            junction_s: 0.0,
            plan_window: PlanWindowConfig::default(),
        }
    }
}

impl MpcConfig {
    /// How much of the operator's recent samples (s) a caller must keep for the controller:
    /// the longest window any fit reads, and half a second to spare.
    pub fn history_s(&self) -> f64 {
        self.longest_window_s() + 0.5
    }

    /// The longest window any fit reads (s): estimation's, or the plans' own when longer.
    pub fn longest_window_s(&self) -> f64 {
        self.estimation.window.max(self.plan_window.window_s)
    }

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
        self.misfit.validate()?;
        self.plan_window.validate(self.estimation.window)?;
        if !(self.pause_min.is_finite() && self.pause_min >= 0.0) {
            return Err(CoreError::InvalidConfig(format!(
                "pause_min must be non-negative, got {}",
                self.pause_min
            )));
        }
        if !(self.junction_s.is_finite() && (0.0..=1.0).contains(&self.junction_s)) {
            return Err(CoreError::InvalidConfig(format!(
                "junction_s must lie in [0, 1] s, got {}",
                self.junction_s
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
