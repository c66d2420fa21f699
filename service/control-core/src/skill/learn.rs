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
//! 4. the steady stretches: where the path enters or leaves a turn, or turns tightly, the
//!    period average cuts the corner, so those samples are left out;
//! 5. the offsets `d = R(−α)(x − U)` as Fourier series in `φ`: the rate `f` by a 1-D search
//!    near `1/(v̄ T)` on the longest stretch, the order by the Bayesian information criterion;
//! 6. the polar form `Σ, Ω` of those series (`polar`), normalised to a peak `|Σ| = 1`.
//!
//! An operator's amplitude and rate drift; that is not part of the pattern. So each period's
//! amplitude and phase are fitted to the first shape, the shape is fitted again to the aligned
//! periods, and the result is scored on the demonstration itself with the amplitude and phase
//! re-fitted once per period (as the estimator re-fits `A, f, β` every cycle): the RMS distance
//! between `x` and the model's path, and the share of the pattern's variance it explains. The
//! distance with one amplitude and phase for the whole demonstration is reported too.
//! Recordings that are too short, hold no periodic pattern, turn throughout, or that the shape
//! cannot explain are refused with a [`LearnError`] that says which.
//!
//! Contract: pure and deterministic; samples are untrusted (finite, strictly increasing times,
//! spanning at most [`MAX_DEMONSTRATION_S`]).

mod adapt;
mod cartesian;
mod polar;
mod signal;
#[cfg(test)]
mod tests;

use std::f64::consts::TAU;

use thiserror::Error;

use super::file::{FitSummary, SkillBounds, SkillFile};
use super::periodic::{Fourier, MAX_ORDER};
use crate::error::{in_range, CoreError};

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
    #[error("the demonstration is too short: {got:.1} {unit}, at least {need:.1} needed")]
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
            unit: "s of motion",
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
    let fit = Stretches::fit(&path[first..first + under.len()], &under, period_s, opts)?;
    let explained = 1.0 - fit.model_sq / (fit.pattern_ms * fit.n as f64);
    if explained < opts.min_explained {
        return Err(LearnError::TooNoisy {
            explained: 100.0 * explained,
            need: 100.0 * opts.min_explained,
        });
    }
    let (shape, amplitude, f, n) = (fit.shape, fit.amplitude, fit.f, fit.n as f64);
    let (model_sq, fixed_sq, v0) = (fit.model_sq, fit.fixed_sq, fit.v0);
    Ok(SkillFile {
        name: name.to_owned(),
        amplitude_m: amplitude,
        frequency_per_m: f,
        bounds: SkillBounds {
            amplitude_m: [0.0, (4.0 * amplitude).max(0.3)],
            frequency_per_m: [f / 10.0, 10.0 * f],
        },
        shape,
        fit: Some(FitSummary {
            path_rms_m: (model_sq / n).sqrt(),
            path_rms_fixed_m: (fixed_sq / n).sqrt(),
            explained,
            periods,
            duration_s: duration,
            fitted_s: n * signal::DT,
            v0_mps: v0,
        }),
    })
}

/// A stretch is steady enough for the period average when, over one period either side, the
/// underlying heading turns by less than the first (rad: a mean curvature below about 3 /m
/// for a 20 cm pattern) and its rate of turn changes by less than the second (rad).
const MAX_TURN: (f64, f64) = (1.2, 0.35);
/// Shortest straight stretch that is fitted (periods).
const MIN_STRETCH_PERIODS: f64 = 1.0;

/// The pattern fitted on the straight stretches of a demonstration.
struct Stretches {
    shape: Fourier,
    amplitude: f64,
    f: f64,
    v0: f64,
    /// Samples fitted, their mean square offset, and the model's and the per-stretch fit's
    /// sums of squares (m²).
    n: usize,
    pattern_ms: f64,
    model_sq: f64,
    fixed_sq: f64,
}

impl Stretches {
    /// Where the path turns, the period average cuts the corner and the offsets are not the
    /// pattern's: fit the rate and a first shape on the longest straight stretch, align every
    /// period of every straight stretch to it, and fit the shape again on all of them.
    fn fit(
        x: &[[f64; 2]],
        under: &[[f64; 2]],
        period_s: f64,
        opts: &LearnOptions,
    ) -> Result<Self, LearnError> {
        let (heading, arc) = signal::tangents(under);
        let offsets: Vec<[f64; 2]> = (0..under.len())
            .map(|i| {
                let (sn, cs) = heading[i].sin_cos();
                let d = [x[i][0] - under[i][0], x[i][1] - under[i][1]];
                [cs * d[0] + sn * d[1], -sn * d[0] + cs * d[1]]
            })
            .collect();
        let block = ((period_s / signal::DT).round() as usize).max(1);
        let runs = signal::steady_runs(
            &heading,
            block,
            MAX_TURN,
            (MIN_STRETCH_PERIODS * block as f64) as usize,
        );
        let longest = runs
            .iter()
            .max_by_key(|r| r.len())
            .cloned()
            .ok_or(LearnError::TooShort {
                got: 0.0,
                need: MIN_STRETCH_PERIODS,
                unit: "periods on a steady stretch (the path turns throughout)",
            })?;
        let idx: Vec<usize> = runs.iter().flat_map(|r| r.clone()).collect();
        let n = idx.len();
        let pattern_ms = idx
            .iter()
            .map(|&i| offsets[i][0].powi(2) + offsets[i][1].powi(2))
            .sum::<f64>()
            / n as f64;
        if pattern_ms.sqrt() < opts.min_pattern_rms_m {
            return Err(LearnError::NotPeriodic(format!(
                "the motion leaves its path by {:.1} mm RMS, at least {:.1} mm needed",
                1e3 * pattern_ms.sqrt(),
                1e3 * opts.min_pattern_rms_m
            )));
        }
        let length: f64 = runs.iter().map(|r| arc[r.end - 1] - arc[r.start]).sum();
        let v0 = length / (n.max(2) - runs.len().min(n - 1)) as f64 / signal::DT;
        let (arc_l, d_l) = (&arc[longest.clone()], &offsets[longest.clone()]);
        let f = cartesian::refine_rate(arc_l, d_l, 1.0 / (v0 * period_s));
        let phi = signal::phases(&arc, f);
        let max_order = opts.max_order.clamp(1, MAX_ORDER);
        let first = fit_shape(&phi[longest.clone()], d_l, max_order)?;
        // Per period of every stretch: amplitude and phase against the first shape.
        let adapt_all = |shape: &Fourier, block: Option<usize>| -> adapt::Local {
            let mut all = adapt::Local {
                amplitude: Vec::with_capacity(n),
                shift: Vec::with_capacity(n),
            };
            for r in &runs {
                let b = block.unwrap_or(r.len());
                let l = adapt::per_block(shape, &phi[r.clone()], &offsets[r.clone()], b);
                all.amplitude.extend(l.amplitude);
                all.shift.extend(l.shift);
            }
            all
        };
        let local = adapt_all(&first, Some(block));
        let mean_amp = local.amplitude.iter().sum::<f64>() / n as f64;
        let aligned_phi: Vec<f64> = idx
            .iter()
            .zip(&local.shift)
            .map(|(&i, d)| phi[i] + d)
            .collect();
        let aligned: Vec<[f64; 2]> = idx
            .iter()
            .zip(&local.amplitude)
            .map(|(&i, a)| {
                let k = if *a > 0.0 { mean_amp / a } else { 1.0 };
                [k * offsets[i][0], k * offsets[i][1]]
            })
            .collect();
        let (shape, amplitude) = fit_shape(&aligned_phi, &aligned, max_order)?.normalized();
        let (phi_c, d_c): (Vec<f64>, Vec<[f64; 2]>) =
            idx.iter().map(|&i| (phi[i], offsets[i])).unzip();
        let model_sq = adapt_all(&shape, Some(block)).rss(&shape, &phi_c, &d_c);
        let fixed_sq = adapt_all(&shape, None).rss(&shape, &phi_c, &d_c);
        Ok(Self {
            shape,
            amplitude,
            f,
            v0,
            n,
            pattern_ms,
            model_sq,
            fixed_sq,
        })
    }
}

/// The shape (not normalised) that best explains offsets `d` at phases `phi`.
fn fit_shape(phi: &[f64], d: &[[f64; 2]], max_order: usize) -> Result<Fourier, LearnError> {
    let cart = cartesian::select_order(phi, d, max_order)
        .ok_or_else(|| LearnError::NotPeriodic("the Fourier fit is singular".into()))?;
    polar_shape(&cart)
        .ok_or_else(|| LearnError::NotPeriodic("the pattern has no polar form".into()))
}

/// The polar shape with the fewest harmonics (from the Cartesian fit's order up) that stays
/// within 1 % of the pattern's peak of the Cartesian fit.
fn polar_shape(cart: &cartesian::CartesianFit) -> Option<Fourier> {
    let peak = (0..360)
        .map(|i| {
            let d = cart.at(TAU * i as f64 / 360.0);
            d[0].hypot(d[1])
        })
        .fold(0.0, f64::max);
    let mut best: Option<(f64, Fourier)> = None;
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

/// Longest demonstration learned from (s): the learner resamples it onto a 10 ms grid, so its
/// span sets the work and memory (a demonstration takes 20 s).
pub const MAX_DEMONSTRATION_S: f64 = 600.0;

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
    let span = times[times.len() - 1] - times[0];
    in_range("demonstration span (s)", span, 0.0, MAX_DEMONSTRATION_S).map(|_| ())
}
