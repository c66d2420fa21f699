//! The misfit watch: the chosen skill's own evidence against its recent level, so that shared
//! control stops imposing a skill the operator has left before identification has switched.
//!
//! ```text
//! b_t = b_{t−1} + (1 − exp(−δt / τ_b)) (ℓ_t − b_{t−1})        the level of the chosen ℓ
//! misfit starts  ⇔  ℓ_t < b_{t−1} − Δ                        (b is then held)
//! misfit ends    ⇔  ℓ_t ≥ b − Δ/2,  or the chosen skill changes,  or it has lasted T_m
//! ```
//!
//! `ℓ_t` is the chosen skill's evidence this cycle ([`crate::identify`]: the profile
//! log-likelihood of the window's residuals). When the operator changes skill, the old skill's
//! fit loses tens of nats within a few cycles, while the identifier's posterior, which
//! accumulates the evidence of every skill against the others, takes 0.3–0.6 s to move. In a
//! misfit cycle the controller plans minimal intervention (it follows the stick within the
//! constraints), as it does below the confidence gate. The level is held while the misfit
//! lasts, so the old skill is not imposed again before identification has moved on; a fit that
//! recovers ends it, and after `T_m` (a skill whose fit stays worse, as in a turn it fits less
//! well) the level starts afresh from the current `ℓ`. A gap in the estimation clock longer
//! than `τ_b` starts it afresh too.
//!
//! An operator who lets go of the stick makes every fit collapse just as a switch does. That is
//! a pause (`pause`), and shared control holds the pattern through its onset, so no misfit
//! starts while the stick slows: while the mean command speed of the newest [`RECENT_S`] is
//! below [`SLOWING_RATIO`] of the whole window's.
//!
//! The defaults were chosen on the population benchmark (`service eval`, 72 operators), against
//! the watch off: the p90 of the local pattern fidelity (SC over DC) fell from 2.78 to 2.25 for
//! the wave and from 3.86 to 2.61 for the cycloid, medians, `F_x` and identification unchanged,
//! confident cycles that planned minimal intervention away from switches 1329 → 1294; the tremor
//! left (SC over DC, median) rose from 0.84 to 0.90, the stick's own tremor in the cycles that
//! follow it instead of the old skill. `Δ = 8` lost `F_x` on the wave (0.036 → 0.041), and a
//! guard at half the speed over 0.1 s let pause onsets through (tremor 0.99).
//!
//! Contract: pure and deterministic; [`MisfitConfig::validate`] checks the settings.

use crate::error::{CoreError, CoreResult};
use crate::estimate::Sample;

/// The newest part of the window whose speed tells a stick being let go (s): two samples at
/// 50 Hz, since the fits collapse within two cycles of a release.
pub(crate) const RECENT_S: f64 = 0.04;
/// The stick is slowing below this fraction of the window's mean speed.
pub(crate) const SLOWING_RATIO: f64 = 0.85;

/// Whether the stick is slowing: the mean speed of the samples of the newest [`RECENT_S`] is
/// below [`SLOWING_RATIO`] of the window's. A cycloid's slow part of the loop counts too; it
/// only delays a misfit by part of a period.
pub(crate) fn slowing(samples: &[Sample]) -> bool {
    let Some(newest) = samples.last() else {
        return false;
    };
    let speed = |s: &Sample| s.h[0].hypot(s.h[1]);
    let mean = |s: &[Sample]| s.iter().map(speed).sum::<f64>() / s.len().max(1) as f64;
    let recent = samples.partition_point(|s| s.t < newest.t - RECENT_S);
    mean(&samples[recent..]) < SLOWING_RATIO * mean(samples)
}

/// Settings of the watch. `drop = 0` turns it off.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MisfitConfig {
    /// `Δ`: how far (nats) the chosen skill's evidence must fall below its level.
    pub drop: f64,
    /// `τ_b` (s): the time constant of the level.
    pub level_time_s: f64,
    /// `T_m` (s): the longest misfit.
    pub longest_s: f64,
    /// Whether a misfit cuts the estimation window at its onset ([`super::cut`]).
    pub cut_window: bool,
    /// `m` (s): the cut is this long before the onset.
    pub cut_margin_s: f64,
    /// `w_min` (s): the least window a cut leaves.
    pub cut_min_s: f64,
}

impl Default for MisfitConfig {
    fn default() -> Self {
        Self {
            drop: 12.0,
            level_time_s: 1.0,
            longest_s: 1.0,
            cut_window: true,
            cut_margin_s: 0.0,
            cut_min_s: 0.4,
        }
    }
}

impl MisfitConfig {
    /// Checks that the settings can work.
    pub fn validate(&self) -> CoreResult<()> {
        if !(self.drop.is_finite() && self.drop >= 0.0) {
            return Err(CoreError::InvalidConfig(format!(
                "misfit.drop must be non-negative, got {}",
                self.drop
            )));
        }
        if !(self.cut_margin_s.is_finite() && self.cut_margin_s >= 0.0) {
            return Err(CoreError::InvalidConfig(format!(
                "misfit.cut_margin_s must be non-negative, got {}",
                self.cut_margin_s
            )));
        }
        for (name, v) in [
            ("misfit.level_time_s", self.level_time_s),
            ("misfit.longest_s", self.longest_s),
            ("misfit.cut_min_s", self.cut_min_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(CoreError::InvalidConfig(format!(
                    "{name} must be positive, got {v}"
                )));
            }
        }
        Ok(())
    }
}

/// The watch's state: the chosen skill's level, and since when a misfit has lasted.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct MisfitWatch {
    level: Option<Level>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Level {
    skill: usize,
    b: f64,
    at: f64,
    misfit_since: Option<f64>,
}

impl MisfitWatch {
    /// Updates the level with the chosen skill's evidence `l` at estimation time `t` and says
    /// whether this cycle is a misfit (none starts while `slowing`). Without evidence (a
    /// failed fit) nothing changes.
    pub fn update(
        &mut self,
        cfg: &MisfitConfig,
        chosen: usize,
        l: Option<f64>,
        t: f64,
        slowing: bool,
    ) -> bool {
        if cfg.drop <= 0.0 {
            return false;
        }
        let Some(l) = l.filter(|l| l.is_finite()) else {
            return self.level.is_some_and(|v| v.misfit_since.is_some());
        };
        let fresh = Level {
            skill: chosen,
            b: l,
            at: t,
            misfit_since: None,
        };
        let Some(mut v) = self
            .level
            .filter(|v| v.skill == chosen && t >= v.at && t - v.at <= cfg.level_time_s)
        else {
            self.level = Some(fresh);
            return false;
        };
        let misfit = match v.misfit_since {
            Some(since) if l < v.b - 0.5 * cfg.drop && t - since < cfg.longest_s => true,
            Some(since) if t - since >= cfg.longest_s => {
                self.level = Some(fresh);
                return false;
            }
            Some(_) => false,
            None => !slowing && l < v.b - cfg.drop,
        };
        if misfit {
            // The level is held: it is what the fit should come back to.
            v.misfit_since = v.misfit_since.or(Some(t));
            v.at = t;
        } else {
            let gain = 1.0 - (-(t - v.at) / cfg.level_time_s).exp();
            v = Level {
                b: v.b + gain * (l - v.b),
                at: t,
                misfit_since: None,
                ..v
            };
        }
        self.level = Some(v);
        misfit
    }

    /// Forgets the level (estimation restarted).
    pub fn reset(&mut self) {
        self.level = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CFG: MisfitConfig = MisfitConfig {
        drop: 8.0,
        level_time_s: 1.0,
        longest_s: 0.8,
        cut_window: false,
        cut_margin_s: 0.1,
        cut_min_s: 0.4,
    };

    #[test]
    fn a_sudden_fall_of_the_chosen_evidence_is_a_misfit_until_it_recovers_or_lasts_too_long() {
        let steady = |w: &mut MisfitWatch, t: &mut f64, l: f64, n: usize| {
            (0..n)
                .map(|_| {
                    let m = w.update(&CFG, 2, Some(l), *t, false);
                    *t += 0.02;
                    m
                })
                .collect::<Vec<bool>>()
        };
        let mut w = MisfitWatch::default();
        let mut t = 0.0;
        assert!(!steady(&mut w, &mut t, 30.0, 50).contains(&true));
        // The operator leaves the skill: ℓ falls by 24 nats and stays there. The misfit lasts
        // `longest_s` (the level is held, not followed down), then the level starts afresh.
        let m = steady(&mut w, &mut t, 6.0, 100);
        assert!(m[..40].iter().all(|&m| m), "{m:?}");
        assert!(!m[40..].contains(&true), "{m:?}");
        // A fall that recovers within the hold ends the misfit at once.
        let mut w = MisfitWatch::default();
        let mut t = 0.0;
        steady(&mut w, &mut t, 30.0, 50);
        assert!(steady(&mut w, &mut t, 10.0, 5).iter().all(|&m| m));
        assert!(!steady(&mut w, &mut t, 27.0, 5).contains(&true));
    }

    #[test]
    fn noise_below_the_drop_a_new_skill_and_a_gap_are_not_misfits() {
        let mut w = MisfitWatch::default();
        for k in 0..200 {
            let l = 30.0 + if k % 2 == 0 { 3.0 } else { -3.0 };
            assert!(!w.update(&CFG, 1, Some(l), k as f64 * 0.02, false));
        }
        assert!(
            !w.update(&CFG, 0, Some(5.0), 4.02, false),
            "a new skill starts its level"
        );
        assert!(
            !w.update(&CFG, 0, Some(-20.0), 6.0, false),
            "a gap longer than τ_b restarts it"
        );
        assert!(
            !w.update(&CFG, 0, None, 6.02, false),
            "no evidence, no verdict"
        );
        let off = MisfitConfig { drop: 0.0, ..CFG };
        assert!(!w.update(&off, 0, Some(-100.0), 6.04, false));
    }

    #[test]
    fn a_stick_being_let_go_is_no_misfit() {
        let mut w = MisfitWatch::default();
        for k in 0..50 {
            assert!(!w.update(&CFG, 2, Some(30.0), k as f64 * 0.02, false));
        }
        assert!(!w.update(&CFG, 2, Some(6.0), 1.0, true));
        assert!(w.update(&CFG, 2, Some(6.0), 1.02, false));
        assert!(
            w.update(&CFG, 2, None, 1.04, false),
            "a failed fit keeps the misfit"
        );
        let at = |t: f64, v: f64| Sample { t, h: [v, 0.0] };
        let moving: Vec<Sample> = (0..75).map(|k| at(k as f64 * 0.02, 0.2)).collect();
        assert!(!slowing(&moving));
        let mut released = moving.clone();
        released.extend((75..81).map(|k| at(k as f64 * 0.02, 0.01)));
        assert!(slowing(&released));
        assert!(!slowing(&[]));
    }

    #[test]
    fn bad_settings_are_refused() {
        assert!(MisfitConfig { drop: -1.0, ..CFG }.validate().is_err());
        assert!(MisfitConfig {
            drop: f64::NAN,
            ..CFG
        }
        .validate()
        .is_err());
        assert!(MisfitConfig {
            level_time_s: 0.0,
            ..CFG
        }
        .validate()
        .is_err());
        assert!(CFG.validate().is_ok());
    }
}
