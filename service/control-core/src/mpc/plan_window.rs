//! A longer memory for the plans than for identification (opt-in).
//!
//! ```text
//! identification:  θ̂_i on the estimation window W (1.5 s)          for every skill i
//! the plan:        θ̂_p on W_p ≥ W with recency r_p, for the chosen skill only,
//!                  warm from its own last fit, or from θ̂_chosen when it was not chosen last cycle
//! ```
//!
//! Shared control bends `θ̂_p` instead of `θ̂_chosen`. A fit over a longer window imposes a
//! steadier pattern (its size and rate average over more of the operator's own drift), at the
//! cost of following turns and drift later. The window cut after a misfit ([`super::cut`])
//! applies to both windows, so the old skill does not linger in the longer one after a switch.
//! Measured on the operator population (README, "The operator population"): with 2.5 s and a
//! 0.8 s recency, `F_x` under shared control fell by a further 11 % (wave) and 12 % (cycloid),
//! and the fidelity p90 rose. Off by default (`window_s = 0`).
//!
//! Its time counts in the cycle's optimisation stage. Callers keep [`super::MpcConfig::history_s`]
//! of samples, which covers `W_p`.
//!
//! Contract: pure and deterministic; a failed plan fit falls back to the identification fit.

use crate::error::{CoreError, CoreResult};
use crate::estimate::{
    estimate_all, EstimatorConfig, Sample, Searches, SkillEstimate, SkillEstimator,
};
use crate::skill::Skill;

/// Settings of the plans' own fit.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanWindowConfig {
    /// `W_p` (s): the plans' window; 0 (the default) plans from the identification fits.
    pub window_s: f64,
    /// `r_p` (s): its recency time constant.
    pub recency_s: f64,
}

impl Default for PlanWindowConfig {
    fn default() -> Self {
        Self {
            window_s: 0.0,
            recency_s: 0.8,
        }
    }
}

impl PlanWindowConfig {
    /// Whether plans have their own fit.
    pub fn enabled(&self) -> bool {
        self.window_s > 0.0
    }

    /// Checks the settings against the estimation window `window` (s).
    pub fn validate(&self, window: f64) -> CoreResult<()> {
        let ok = self.window_s == 0.0 || (self.window_s.is_finite() && self.window_s >= window);
        if !ok || self.window_s > 10.0 {
            return Err(CoreError::InvalidConfig(format!(
                "plan_window.window_s must be 0 (off) or between the estimation window ({window} s) \
                 and 10 s, got {}",
                self.window_s
            )));
        }
        if !(self.recency_s.is_finite() && self.recency_s > 0.0) {
            return Err(CoreError::InvalidConfig(format!(
                "plan_window.recency_s must be positive, got {}",
                self.recency_s
            )));
        }
        Ok(())
    }

    /// The estimation settings of the plans' fit: `base` with this window and recency.
    fn estimation(&self, base: &EstimatorConfig) -> EstimatorConfig {
        EstimatorConfig {
            window: self.window_s,
            recency: Some(self.recency_s),
            ..base.clone()
        }
    }
}

/// The plans' estimators (one per skill; only the chosen one's is kept warm) and the chosen
/// one's cold searches, in the background as identification's (without them the fit stays in
/// the basin it was seeded in: measured, the cycloid's `F_x` gain was lost).
#[derive(Debug)]
pub(crate) struct PlanFits {
    estimators: Vec<SkillEstimator>,
    searches: Searches,
    /// The skill whose estimator fitted last cycle.
    warm: Option<usize>,
}

impl PlanFits {
    /// The plans' estimators of `skills`; none (every fit `None`) when `cfg` is off.
    pub fn new(
        skills: &[Skill],
        cfg: &PlanWindowConfig,
        base: &EstimatorConfig,
    ) -> CoreResult<Self> {
        let mut out = Self {
            estimators: Vec::new(),
            searches: Searches::for_config(base),
            warm: None,
        };
        if cfg.enabled() {
            let est = cfg.estimation(base);
            out.estimators = skills
                .iter()
                .map(|s| SkillEstimator::new(s.clone(), est.clone()))
                .collect::<CoreResult<Vec<_>>>()?;
        }
        Ok(out)
    }

    /// The plan's fit of skill `chosen` on `window` at `t_c` (the estimation clock), warm from
    /// its last one, or from `identified` (the identification fit) when `chosen` did not fit
    /// last cycle; `None` when off or when the fit fails.
    pub fn fit(
        &mut self,
        chosen: usize,
        identified: &SkillEstimate,
        window: &[Sample],
        t_c: f64,
        heading: Option<f64>,
    ) -> Option<SkillEstimate> {
        let e = self.estimators.get_mut(chosen)?;
        if self.warm != Some(chosen) {
            // Another skill's search may be in flight for the one slot searches are kept in.
            self.searches.clear();
            e.seed(t_c, &identified.theta, identified.mean_squared_residual())
                .ok()?;
        }
        let out = estimate_all(
            std::slice::from_mut(e),
            &mut self.searches,
            window,
            t_c,
            heading,
            false,
        )
        .pop()
        .and_then(Result::ok);
        self.warm = out.as_ref().map(|_| chosen);
        out
    }

    /// A cycle that imposed no skill: the next plan fit starts from the identification fit.
    pub fn idle(&mut self) {
        self.warm = None;
    }

    /// Forgets every fit (estimation restarted).
    pub fn reset(&mut self) {
        self.warm = None;
        self.searches.clear();
        for e in &mut self.estimators {
            e.reset();
        }
    }
}
