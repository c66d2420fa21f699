//! Skill identification: a posterior over skills with a switching prior (method §3).
//!
//! The paper picks `i* = argmin ε_i`. That compares data plus regulariser, favours the richest
//! model, and chatters on noisy input. Instead, each cycle's fits are turned into evidence and
//! filtered by an HMM whose hidden state is the skill being performed:
//!
//! ```text
//! σ̂²_i  = data_cost_i / Σ_k w_k  +  σ_floor²                       (mean squared residual)
//! n_eff = min(N, Σ_k w_k / τ_corr)                                 (effective samples per axis)
//! ℓ_i   = −n_eff ln σ̂²_i  −  c · (k_i / 2) ln(2 n_eff)               (profile log-likelihood, BIC)
//! γ     = g · min(1, δt / Σ_k w_k)                                  (tempering)
//! p_t(j) ∝ exp(γ ℓ_j) · Σ_i p_{t−1}(i) T_ij,   T_ii = 1 − q,  T_ij = q / (K − 1)
//! ```
//!
//! - `ℓ_i` is the Gaussian likelihood of the window's residuals at their ML variance (`2 n_eff`
//!   scalar residuals), with a BIC penalty on the skill's `k_i` parameters, so the line wins
//!   unless a pattern explains enough more. Tremor is coloured, so consecutive samples are not
//!   independent: `n_eff` counts one sample per correlation time `τ_corr`. The floor `σ_floor`
//!   keeps noiseless data from producing infinite evidence.
//! - Consecutive windows overlap in all but `δt` of data. Adding every window's `ℓ` would count
//!   each sample about `N` times; tempering by `γ = δt / Σw` counts it once. (Then the evidence
//!   rate `γ ℓ = −(δt/τ_corr) ln σ̂² − …` no longer depends on the window length.)
//! - A failed fit (`None`) gets no likelihood mass this cycle; the transition gives it back a
//!   little prior mass next cycle.
//! - A degenerate fit (a pattern of near-zero amplitude, the line in disguise) is scored as the
//!   fit it is: it explains no more than the line and pays for its extra parameters, so the
//!   line gains on it at the penalty's rate instead of its mass vanishing at once. A slow
//!   pattern's straight stretch or a brief lull in it then no longer wipes out its posterior
//!   (on the population benchmark: 1.90 → 1.62 false switches a minute, the same accuracy and
//!   delays; README "The operator population").
//! - Hysteresis: the chosen skill changes only when another skill's posterior reaches
//!   `switch_threshold`. The first cycle with evidence chooses the arg-max.
//!
//! Contract: deterministic; invalid input (non-finite or negative `δt`, wrong number of fits)
//! is a [`CoreError`] and leaves the state unchanged.

use crate::error::{CoreError, CoreResult};
use crate::estimate::SkillEstimate;

/// Settings of an [`Identifier`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IdentifierConfig {
    /// Probability `q` per cycle that the operator switches skill.
    pub switch_probability: f64,
    /// Posterior another skill needs to become the chosen one. The default 0.9 was chosen on
    /// the population benchmark's delay / false-switch frontier (`service eval`, detector.svg):
    /// against 0.7 it halves the false switches (4.0 → 1.9 per minute of steady skill) and
    /// raises settled accuracy (96.2 → 96.6 %) for 0.13 s more median delay (0.74 → 0.86 s).
    pub switch_threshold: f64,
    /// Residual RMS floor `σ_floor` (m/s).
    pub noise_floor: f64,
    /// Correlation time `τ_corr` of the residuals (s).
    pub correlation_time: f64,
    /// Weight `c` of the complexity penalty (1 = BIC, 0 = none).
    pub complexity_weight: f64,
    /// Gain `g` on the tempered evidence (1 counts each sample once; larger reacts faster and
    /// trusts overlapping windows more). The default 3 was tuned on the switch test: with 1 the
    /// recognition delay roughly doubles, with no fewer wrong choices on steady streams.
    pub evidence_gain: f64,
}

impl Default for IdentifierConfig {
    fn default() -> Self {
        Self {
            switch_probability: 0.01,
            switch_threshold: 0.9,
            noise_floor: 0.005,
            correlation_time: 0.1,
            complexity_weight: 1.0,
            evidence_gain: 3.0,
        }
    }
}

impl IdentifierConfig {
    /// Checks that the configuration can work.
    pub fn validate(&self) -> CoreResult<()> {
        let open01 = |what: &str, v: f64| {
            if v.is_finite() && v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(CoreError::InvalidConfig(format!(
                    "{what} must lie in (0, 1), got {v}"
                )))
            }
        };
        open01("switch_probability", self.switch_probability)?;
        open01("switch_threshold", self.switch_threshold)?;
        for (what, v, strict) in [
            ("noise_floor", self.noise_floor, true),
            ("correlation_time", self.correlation_time, true),
            ("complexity_weight", self.complexity_weight, false),
            ("evidence_gain", self.evidence_gain, true),
        ] {
            let ok = v.is_finite() && if strict { v > 0.0 } else { v >= 0.0 };
            if !ok {
                return Err(CoreError::InvalidConfig(format!(
                    "{what} must be finite and {}, got {v}",
                    if strict { "positive" } else { "non-negative" }
                )));
            }
        }
        Ok(())
    }
}

/// What the identifier concluded this cycle.
#[derive(Clone, Debug, PartialEq)]
pub struct Identification {
    /// Posterior probability of each skill (same order as the fits), summing to 1.
    pub posterior: Vec<f64>,
    /// Untempered window log-evidence `ℓ_i` (`None` for failed fits).
    pub log_evidence: Vec<Option<f64>>,
    /// `(ℓ_i, δt / Σw)` per skill, what [`Identifier::filter`] takes.
    pub evidence: Vec<Option<[f64; 2]>>,
    /// Index of the chosen skill; `None` until some cycle has brought evidence.
    pub chosen: Option<usize>,
    /// Whether `chosen` changed this cycle (not counting the first choice).
    pub switched: bool,
}

/// The HMM forward filter over skills. See the module docs.
#[derive(Clone, Debug)]
pub struct Identifier {
    cfg: IdentifierConfig,
    log_post: Vec<f64>,
    chosen: Option<usize>,
}

impl Identifier {
    /// An identifier over `n_skills ≥ 1` skills with a uniform prior.
    pub fn new(n_skills: usize, cfg: IdentifierConfig) -> CoreResult<Self> {
        cfg.validate()?;
        if n_skills == 0 {
            return Err(CoreError::InvalidConfig(
                "identifier needs at least one skill".into(),
            ));
        }
        Ok(Self {
            cfg,
            log_post: vec![-(n_skills as f64).ln(); n_skills],
            chosen: None,
        })
    }

    /// Back to the uniform prior, nothing chosen.
    pub fn reset(&mut self) {
        let k = self.log_post.len() as f64;
        self.log_post.fill(-k.ln());
        self.chosen = None;
    }

    /// The current posterior.
    pub fn posterior(&self) -> Vec<f64> {
        self.log_post.iter().map(|l| l.exp()).collect()
    }

    /// The chosen skill, if any.
    pub fn chosen(&self) -> Option<usize> {
        self.chosen
    }

    /// The window log-evidence `ℓ` of one fit (see the module docs), `None` when it carries none.
    pub fn log_evidence(&self, fit: &SkillEstimate) -> Option<f64> {
        if fit.weight_sum.is_nan() || fit.weight_sum <= 0.0 || fit.n_samples == 0 {
            return None;
        }
        let msr = fit.data_cost / fit.weight_sum + self.cfg.noise_floor.powi(2);
        let n_eff = (fit.weight_sum / self.cfg.correlation_time).min(fit.n_samples as f64);
        let k = fit.theta.len() as f64;
        let ell =
            -n_eff * msr.ln() - self.cfg.complexity_weight * 0.5 * k * (2.0 * n_eff).max(1.0).ln();
        ell.is_finite().then_some(ell)
    }

    /// One filter step with this cycle's fits (one per skill, `None` for a failed fit) after
    /// `dt` seconds of new data.
    pub fn update(
        &mut self,
        fits: &[Option<&SkillEstimate>],
        dt: f64,
    ) -> CoreResult<Identification> {
        let evidence = self.evidence(fits, dt)?;
        self.filter(&evidence)
    }

    /// Each fit's evidence this cycle: `(ℓ_i, δt / Σw)` (the window log-evidence and the
    /// untempered tempering rate), `None` for a fit that carries none. A trace of these lets a
    /// caller replay the filter with other settings ([`Identifier::filter`]).
    pub fn evidence(
        &self,
        fits: &[Option<&SkillEstimate>],
        dt: f64,
    ) -> CoreResult<Vec<Option<[f64; 2]>>> {
        if fits.len() != self.log_post.len() {
            return Err(CoreError::WrongLength {
                what: "skill fits",
                got: fits.len(),
                expected: self.log_post.len(),
            });
        }
        if !(dt.is_finite() && dt >= 0.0) {
            return Err(CoreError::OutOfRange {
                what: "identification dt (s)",
                value: dt,
                min: 0.0,
                max: f64::INFINITY,
            });
        }
        Ok(fits
            .iter()
            .map(|f| {
                f.and_then(|f| {
                    let rate = (dt / f.weight_sum).min(1.0);
                    self.log_evidence(f).map(|l| [l, rate])
                })
            })
            .collect())
    }

    /// One filter step with evidence from [`Identifier::evidence`].
    pub fn filter(&mut self, evidence: &[Option<[f64; 2]>]) -> CoreResult<Identification> {
        let k = self.log_post.len();
        if evidence.len() != k {
            return Err(CoreError::WrongLength {
                what: "skill evidence",
                got: evidence.len(),
                expected: k,
            });
        }
        if evidence
            .iter()
            .flatten()
            .any(|e| !e.iter().all(|v| v.is_finite()))
        {
            return Err(CoreError::NonFinite {
                what: "skill evidence",
            });
        }
        let gain = self.cfg.evidence_gain;
        // Prediction through the switching prior (in probabilities; they are normalised).
        let q = if k > 1 {
            self.cfg.switch_probability
        } else {
            0.0
        };
        let post: Vec<f64> = self.log_post.iter().map(|l| l.exp()).collect();
        let stay = 1.0 - q;
        let leak = if k > 1 { q / (k - 1) as f64 } else { 0.0 };
        let total: f64 = post.iter().sum();
        let any_evidence = evidence.iter().any(Option::is_some);
        let mut log_new: Vec<f64> = (0..k)
            .map(|j| {
                let prior = stay * post[j] + leak * (total - post[j]);
                let base = prior.max(f64::MIN_POSITIVE).ln();
                match (any_evidence, evidence[j]) {
                    (false, _) => base,
                    (true, Some([ell, rate])) => base + gain * rate * ell,
                    (true, None) => f64::NEG_INFINITY,
                }
            })
            .collect();
        let max = log_new.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let norm = max + log_new.iter().map(|l| (l - max).exp()).sum::<f64>().ln();
        for l in &mut log_new {
            *l -= norm;
        }
        self.log_post = log_new;

        let posterior = self.posterior();
        let argmax = (0..k)
            .max_by(|&a, &b| posterior[a].total_cmp(&posterior[b]).then(b.cmp(&a)))
            .unwrap_or(0);
        let mut switched = false;
        match self.chosen {
            None if any_evidence => self.chosen = Some(argmax),
            Some(c) if argmax != c && posterior[argmax] >= self.cfg.switch_threshold => {
                self.chosen = Some(argmax);
                switched = true;
            }
            _ => {}
        }
        Ok(Identification {
            posterior,
            log_evidence: evidence.iter().map(|e| e.map(|[l, _]| l)).collect(),
            evidence: evidence.to_vec(),
            chosen: self.chosen,
            switched,
        })
    }

    /// [`Identifier::update`] with the output of [`crate::estimate::estimate_all`].
    pub fn update_results(
        &mut self,
        fits: &[CoreResult<SkillEstimate>],
        dt: f64,
    ) -> CoreResult<Identification> {
        let refs: Vec<Option<&SkillEstimate>> = fits.iter().map(|f| f.as_ref().ok()).collect();
        self.update(&refs, dt)
    }
}

#[cfg(test)]
mod tests;
