//! Skill files: a learned (or hand-written) periodic skill as data.
//!
//! ```toml
//! name = "figure8"
//! amplitude_m = 0.04          # peak offset it was learned at (m)
//! frequency_per_m = 5.0       # rate it was learned at (cycles per metre of path)
//! [bounds]
//! amplitude_m = [0.0, 0.3]    # what the estimator may rescale A to
//! frequency_per_m = [1.0, 30.0]
//! [shape]                     # a periodic::Fourier: Σ(φ), Ω(φ) − winding·φ
//! winding = 0
//! sigma = { mean = 0.0, cos = [0.0], sin = [1.0] }
//! omega = { mean = 1.5708, cos = [0.8], sin = [0.0] }
//! [fit]                       # optional: how well the shape explained its demonstration
//! ```
//!
//! Contract: [`SkillFile::parse`] and [`SkillFile::validate`] refuse, naming the field, any
//! file with a missing or unknown field, a number that is not finite, bounds that are unbounded
//! or empty, a learned point outside its bounds, or a shape with zero amplitude. Pure: the
//! caller reads the file.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::periodic::{Fourier, PhaseSkill};
use super::{builtin_skill, Skill};
use crate::error::{CoreError, CoreResult};

/// What the estimator may rescale a learned skill to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkillBounds {
    /// Peak offset `A` (m), `[lo, hi]`.
    pub amplitude_m: [f64; 2],
    /// Rate `f` (cycles per metre), `[lo, hi]`.
    pub frequency_per_m: [f64; 2],
}

/// How well a learned shape explained the demonstration it was learned from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitSummary {
    /// RMS distance between the demonstrated path and the model's, with the amplitude and
    /// phase re-fitted once per period (m).
    pub path_rms_m: f64,
    /// The same with one amplitude and phase for the whole demonstration (m).
    pub path_rms_fixed_m: f64,
    /// Share of the pattern's variance the shape explains (1 = all).
    pub explained: f64,
    /// Pattern periods in the demonstration.
    pub periods: f64,
    /// Duration of the demonstration, pauses excluded (s).
    pub duration_s: f64,
    /// The part of it on straight enough stretches, which the shape was fitted to (s).
    #[serde(default)]
    pub fitted_s: f64,
    /// Speed along the underlying path (m/s).
    pub v0_mps: f64,
}

/// A skill file. See the module docs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkillFile {
    /// The skill's name in configuration, status and identification.
    pub name: String,
    /// Peak offset it was learned at (m).
    pub amplitude_m: f64,
    /// Rate it was learned at (cycles per metre of underlying path).
    pub frequency_per_m: f64,
    /// Rescaling bounds.
    pub bounds: SkillBounds,
    /// The pattern over one period.
    pub shape: Fourier,
    /// The learner's report, if learned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<FitSummary>,
}

fn invalid(msg: String) -> CoreError {
    CoreError::InvalidConfig(msg)
}

impl SkillFile {
    /// Parses and validates a skill file's text.
    pub fn parse(text: &str) -> CoreResult<Self> {
        let file: Self = toml::from_str(text).map_err(|e| invalid(e.message().to_owned()))?;
        file.validate()?;
        Ok(file)
    }

    /// The file as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks every field; see the module's contract.
    pub fn validate(&self) -> CoreResult<()> {
        let name = self.name.as_str();
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(invalid(format!(
                "name = {name:?}: use letters, digits, `-` and `_`"
            )));
        }
        if builtin_skill(name).is_some() {
            return Err(invalid(format!("name = {name:?} is a built-in skill's")));
        }
        for (field, [lo, hi], min) in [
            ("bounds.amplitude_m", self.bounds.amplitude_m, 0.0),
            (
                "bounds.frequency_per_m",
                self.bounds.frequency_per_m,
                f64::MIN_POSITIVE,
            ),
        ] {
            if !(lo.is_finite() && hi.is_finite()) {
                return Err(invalid(format!("{field} = [{lo}, {hi}] is unbounded")));
            }
            if lo < min || lo >= hi {
                return Err(invalid(format!(
                    "{field} = [{lo}, {hi}] must be increasing and {}",
                    if min == 0.0 {
                        "non-negative"
                    } else {
                        "positive"
                    }
                )));
            }
        }
        for (field, value, [lo, hi]) in [
            ("amplitude_m", self.amplitude_m, self.bounds.amplitude_m),
            (
                "frequency_per_m",
                self.frequency_per_m,
                self.bounds.frequency_per_m,
            ),
        ] {
            if !value.is_finite() {
                return Err(invalid(format!("{field} is not finite")));
            }
            if value <= 0.0 || value < lo || value > hi {
                return Err(invalid(format!(
                    "{field} = {value} must be positive and within bounds.{field} = [{lo}, {hi}]"
                )));
            }
        }
        self.shape.validate("shape")?;
        if (self.shape.peak() - 1.0).abs() > 0.05 {
            return Err(invalid(format!(
                "shape.sigma peaks at {:.3}; a shape's peak |Σ| must be 1 (the amplitude is amplitude_m)",
                self.shape.peak()
            )));
        }
        Ok(())
    }

    /// The skill, for the estimator and everything after it.
    pub fn skill(&self) -> CoreResult<Skill> {
        self.validate()?;
        let b = &self.bounds;
        let skill = PhaseSkill::new(
            &self.name,
            self.shape.clone(),
            (b.amplitude_m[0], b.amplitude_m[1]),
            (b.frequency_per_m[0], b.frequency_per_m[1]),
            (self.amplitude_m, self.frequency_per_m),
        )?;
        Ok(Arc::new(skill))
    }
}

#[cfg(test)]
mod tests;
