//! Learning a periodic skill from one demonstration.
//!
//! Given joystick commands `h(t_k)` of an operator performing a pattern along some path, find
//! a [`Fourier`] shape, its rate `f` and amplitude `A` such that the model of method §1,
//!
//! ```text
//! x(t) ≈ U(s(t)) + A Σ(φ) (cos(α(s) + Ω(φ)), sin(α(s) + Ω(φ))),    φ = 2π f s(t)
//! ```
//!
//! explains the integrated path `x = ∫ h dt`. Steps (each in a submodule):
//! 1. resample to a 10 ms grid and cut pauses out of the clock (the pattern stops with the
//!    stick);
//! 2. the pattern's period `T` from the autocorrelation of `h`;
//! 3. the underlying path `U`: the average of `x` over one period, which removes any
//!    `T`-periodic pattern whatever its shape, with its heading `α` and arc length `s`;
//! 4. the offsets `d = R(−α)(x − U)` as Fourier series in `φ`: the rate `f` by a 1-D search
//!    near `1/(v̄ T)`, the order by the Bayesian information criterion;
//! 5. the polar form `Σ, Ω` of those series (`polar`), normalised to a peak `|Σ| = 1`.
//!
//! The result is scored on the demonstration itself: the RMS distance between `x` and the
//! model's path, and the share of the pattern's variance it explains. Recordings that are too
//! short, hold no periodic pattern, or that the shape cannot explain are refused with a
//! [`LearnError`] that says which.
//!
//! Contract: pure and deterministic; samples are untrusted (finite, strictly increasing times).

mod cartesian;
mod polar;
mod signal;
#[cfg(test)]
mod tests;

use std::f64::consts::TAU;

use thiserror::Error;

use super::file::{FitSummary, SkillBounds, SkillFile};
use super::periodic::{PhaseShape, MAX_ORDER};
use crate::error::CoreError;

/// Thresholds of the learner.
#[derive(Clone, Debug, PartialEq)]
pub struct LearnOptions {
    /// Shortest demonstration, pauses excluded (s).
    pub min_duration_s: f64,
    /// Fewest pattern periods.
    pub min_periods: f64,
    /// Least autocorrelation of the command at its period.
    pub min_periodicity: f64,
    /// Least RMS offset of the pattern from its underlying path (m).
    pub min_pattern_rms_m: f64,
    /// Least share of the pattern's variance the learned shape must explain.
    pub min_explained: f64,
    /// Most harmonics of the Cartesian fit.
    pub max_order: usize,
}

impl Default for LearnOptions {
    fn default() -> Self {
        Self {
            min_duration_s: 4.0,
            min_periods: 3.0,
            min_periodicity: 0.3,
            min_pattern_rms_m: 0.002,
            min_explained: 0.85,
            max_order: 10,
        }
    }
}

/// Why a demonstration was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LearnError {
    /// The samples themselves are unusable.
    #[error("bad samples: {0}")]
    Input(#[from] CoreError),
    /// Too little motion to learn from.
    #[error(
        "the demonstration is too short: {got:.1} {unit} of motion, at least {need:.1} needed"
    )]
    TooShort {
        got: f64,
        need: f64,
        unit: &'static str,
    },
    /// Nothing repeats.
    #[error("no periodic pattern: {0}")]
    NotPeriodic(String),
    /// A pattern repeats, but the shape explains too little of it.
    #[error("too noisy: the learned shape explains {explained:.0} % of the pattern, at least {need:.0} % needed")]
    TooNoisy { explained: f64, need: f64 },
}

/// Learns a skill named `name` from commands `h` (m/s) at `times` (s). See the module docs.
pub fn learn(
    name: &str,
    times: &[f64],
    h: &[[f64; 2]],
    opts: &LearnOptions,
) -> Result<SkillFile, LearnError> {
    validate_samples(times, h)?;
    let grid = signal::resample_without_pauses(times, h);
    let duration = grid.len() as f64 * signal::DT;
    if duration < opts.min_duration_s {
        return Err(LearnError::TooShort {
            got: duration,
            need: opts.min_duration_s,
            unit: "s",
        });
    }
    let (period_s, periodicity) = signal::period(&grid)
        .ok_or_else(|| LearnError::NotPeriodic("the command never repeats".into()))?;
    if periodicity < opts.min_periodicity {
        return Err(LearnError::NotPeriodic(format!(
            "the command's autocorrelation at its best period ({period_s:.2} s) is {periodicity:.2}, at least {:.2} needed",
            opts.min_periodicity
        )));
    }
    let periods = duration / period_s;
    if periods < opts.min_periods {
        return Err(LearnError::TooShort {
            got: periods,
            need: opts.min_periods,
            unit: "periods",
        });
    }
    let path = signal::integrate(&grid);
    let (first, under) = signal::period_average(&path, period_s);
    let (heading, arc) = signal::tangents(&under);
    let x = &path[first..first + under.len()];
    let offsets: Vec<[f64; 2]> = (0..under.len())
        .map(|i| {
            let (sn, cs) = heading[i].sin_cos();
            let d = [x[i][0] - under[i][0], x[i][1] - under[i][1]];
            [cs * d[0] + sn * d[1], -sn * d[0] + cs * d[1]]
        })
        .collect();
    let pattern_ms = offsets
        .iter()
        .map(|d| d[0] * d[0] + d[1] * d[1])
        .sum::<f64>()
        / offsets.len() as f64;
    if pattern_ms.sqrt() < opts.min_pattern_rms_m {
        return Err(LearnError::NotPeriodic(format!(
            "the motion leaves its path by {:.1} mm RMS, at least {:.1} mm needed",
            1e3 * pattern_ms.sqrt(),
            1e3 * opts.min_pattern_rms_m
        )));
    }
    let length = arc.last().copied().unwrap_or(0.0);
    let v0 = length / (under.len().max(2) - 1) as f64 / signal::DT;
    let f = cartesian::refine_rate(&arc, &offsets, 1.0 / (v0 * period_s));
    let phi = signal::phases(&arc, f);
    let cart = cartesian::select_order(&phi, &offsets, opts.max_order.clamp(1, MAX_ORDER))
        .ok_or_else(|| LearnError::NotPeriodic("the Fourier fit is singular".into()))?;
    let shape = polar_shape(&cart)
        .ok_or_else(|| LearnError::NotPeriodic("the pattern has no polar form".into()))?;
    let (shape, amplitude) = shape.normalized();
    // Score the model's path against the demonstration, sample by sample.
    let model_sq: f64 = (0..under.len())
        .map(|i| {
            let (sg, om) = (shape.sigma(phi[i])[0], shape.omega(phi[i])[0]);
            let ang = heading[i] + om;
            let m = [
                under[i][0] + amplitude * sg * ang.cos(),
                under[i][1] + amplitude * sg * ang.sin(),
            ];
            (m[0] - x[i][0]).powi(2) + (m[1] - x[i][1]).powi(2)
        })
        .sum();
    let explained = 1.0 - model_sq / (pattern_ms * offsets.len() as f64);
    if explained < opts.min_explained {
        return Err(LearnError::TooNoisy {
            explained: 100.0 * explained,
            need: 100.0 * opts.min_explained,
        });
    }
    Ok(SkillFile {
        name: name.to_owned(),
        amplitude_m: amplitude,
        frequency_per_m: f,
        bounds: SkillBounds {
            amplitude_m: [0.0, (4.0 * amplitude).max(0.3)],
            frequency_per_m: [f / 5.0, 5.0 * f],
        },
        shape,
        fit: Some(FitSummary {
            path_rms_m: (model_sq / under.len() as f64).sqrt(),
            explained,
            periods,
            duration_s: duration,
            v0_mps: v0,
        }),
    })
}

/// The polar shape with the fewest harmonics (from the Cartesian fit's order up) that stays
/// within 1 % of the pattern's peak of the Cartesian fit.
fn polar_shape(cart: &cartesian::CartesianFit) -> Option<super::periodic::Fourier> {
    let peak = (0..360)
        .map(|i| {
            let d = cart.at(TAU * i as f64 / 360.0);
            d[0].hypot(d[1])
        })
        .fold(0.0, f64::max);
    let mut best: Option<(f64, super::periodic::Fourier)> = None;
    let mut order = cart.along.order();
    while order <= MAX_ORDER {
        if let Some((shape, rms)) = polar::to_polar(cart, order) {
            if best.as_ref().is_none_or(|(r, _)| rms < *r) {
                best = Some((rms, shape));
            }
            if rms <= 0.01 * peak {
                break;
            }
        }
        order += 2;
    }
    best.map(|(_, s)| s)
}

fn validate_samples(times: &[f64], h: &[[f64; 2]]) -> Result<(), CoreError> {
    if times.len() != h.len() {
        return Err(CoreError::WrongLength {
            what: "commands",
            got: h.len(),
            expected: times.len(),
        });
    }
    if times.len() < 10 {
        return Err(CoreError::TooFewSamples {
            what: "demonstration",
            got: times.len(),
            need: 10,
        });
    }
    for (i, (&t, v)) in times.iter().zip(h).enumerate() {
        if !(t.is_finite() && v[0].is_finite() && v[1].is_finite()) {
            return Err(CoreError::NonFinite {
                what: "demonstration sample",
            });
        }
        if i > 0 && t <= times[i - 1] {
            return Err(CoreError::NotIncreasing {
                what: "demonstration",
                index: i,
            });
        }
    }
    Ok(())
}
