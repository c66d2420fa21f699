//! The optimiser's settings: the horizon grid, the cost weights, the bounds on the path part of
//! `θ` and the SQP's settings,
//!
//! ```text
//! t_j = j T_f / M  (j = 0..=M),    W_k = weight_k / scale_k²   (α_c: weight 0, it is fixed)
//! ```
//!
//! Contract: [`OptimizerConfig::validate`] checks every field (`0 < T_f ≤` [`MAX_HORIZON_S`],
//! `1 ≤ M ≤` [`MAX_STEPS`], positive finite weights and scales, ordered finite bounds, a positive
//! `v0` lower bound, the SQP's settings) and returns a typed error otherwise.

use super::SqpSettings;
use crate::error::{all_finite, finite, CoreError, CoreResult};
use crate::model::{n_theta, PathBounds, PHI0, PHI1, RHO, V0};
use crate::skill::SkillPattern;

/// Weights of the cost `‖θ − θ̂‖²_W`, as `weight / scale²` per parameter.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CostWeights {
    /// Weight and scale (m/s) of `v0`.
    pub v0: (f64, f64),
    /// Weight and scale (1/m) of `φ0`.
    pub phi0: (f64, f64),
    /// Weight and scale (1/m²) of `φ1`.
    pub phi1: (f64, f64),
    /// Weight of every skill parameter; its scale is the skill's [`SkillPattern::scales`].
    pub rho: f64,
}

impl Default for CostWeights {
    fn default() -> Self {
        Self {
            v0: (10.0, 0.05),
            phi0: (1.0, 5.0),
            phi1: (1.0, 50.0),
            rho: 100.0,
        }
    }
}

/// Configuration of the trajectory optimiser.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OptimizerConfig {
    /// Horizon length `T_f` (s).
    pub horizon: f64,
    /// Number of grid points `M` after the current one.
    pub steps: usize,
    /// Cost weights.
    pub weights: CostWeights,
    /// Bounds on the underlying-path part of `θ`.
    pub path_bounds: PathBounds,
    /// SQP and Clarabel settings.
    pub sqp: SqpSettings,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            horizon: 1.0,
            steps: 25,
            weights: CostWeights::default(),
            path_bounds: PathBounds::default(),
            sqp: SqpSettings::default(),
        }
    }
}

/// Longest horizon the optimiser accepts (s): a plan is a short look ahead, and absolute plan
/// times must stay representable after adding it to a UNIX stamp.
pub const MAX_HORIZON_S: f64 = 10.0;

/// Largest grid the optimiser accepts (keeps one cycle's work bounded).
pub const MAX_STEPS: usize = 1000;

impl OptimizerConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> CoreResult<()> {
        finite("horizon", self.horizon)?;
        if !(self.horizon > 0.0 && self.horizon <= MAX_HORIZON_S) {
            return Err(CoreError::OutOfRange {
                what: "horizon (s)",
                value: self.horizon,
                min: 0.0,
                max: MAX_HORIZON_S,
            });
        }
        if self.steps == 0 || self.steps > MAX_STEPS {
            return Err(CoreError::OutOfRange {
                what: "horizon steps",
                value: self.steps as f64,
                min: 1.0,
                max: MAX_STEPS as f64,
            });
        }
        let w = &self.weights;
        let pairs = [w.v0, w.phi0, w.phi1, (w.rho, 1.0)];
        if pairs
            .iter()
            .any(|&(a, b)| !(a.is_finite() && a > 0.0 && b.is_finite() && b > 0.0))
        {
            return Err(CoreError::InvalidConfig(
                "cost weights and scales must be positive and finite".into(),
            ));
        }
        let pb = &self.path_bounds;
        for (what, (lo, hi)) in [
            ("v0 bounds", pb.v0),
            ("phi0 bounds", pb.phi0),
            ("phi1 bounds", pb.phi1),
        ] {
            all_finite(what, &[lo, hi])?;
            if lo > hi {
                return Err(CoreError::InvalidConfig(format!("{what}: min > max")));
            }
        }
        if pb.v0.0 <= 0.0 {
            return Err(CoreError::InvalidConfig(
                "v0 lower bound must be positive".into(),
            ));
        }
        self.sqp.validate()
    }

    /// The grid `t_j = j T_f / M`, `j = 0..=M` (s after `t_c`).
    pub fn grid(&self) -> Vec<f64> {
        (0..=self.steps)
            .map(|j| j as f64 * self.horizon / self.steps as f64)
            .collect()
    }

    /// Diagonal of `W` and the per-parameter scales for a skill (`α_c` gets weight 0, it is fixed).
    pub fn weights_and_scales(&self, skill: &dyn SkillPattern) -> (Vec<f64>, Vec<f64>) {
        let w = &self.weights;
        let mut weights = vec![0.0; n_theta(skill)];
        let mut scales = vec![1.0; n_theta(skill)];
        for (k, (wk, sk)) in [(V0, w.v0), (PHI0, w.phi0), (PHI1, w.phi1)] {
            weights[k] = wk / (sk * sk);
            scales[k] = sk;
        }
        for (j, &s) in skill.scales().iter().enumerate() {
            weights[RHO + j] = w.rho / (s * s);
            scales[RHO + j] = s;
        }
        (weights, scales)
    }
}
