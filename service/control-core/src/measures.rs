//! Fit measures `F_h` and `F_x` of a whole trial (paper eqs. 11–12, method §8).
//!
//! ```text
//! F_h = (1/T) min_θ Σ_k ‖u(s(t_k); θ) − h_k‖²        F_x = (1/T) min_{θ, x_0} Σ_k ‖x(s(t_k); θ, x_0) − x_k‖²
//! ```
//!
//! over the samples of one trial, `T = t_N − t_0`, for a given skill. As in the paper, `s_c = 0`
//! (here: `s = v0 (t − t_0)`, the trial's first sample is the reference) and the curvature is
//! held at `φ0 = φ1 = 0` (the task's underlying path is straight); everything else is free within
//! the model's bounds: `v0, α_c, ρ`, and for `F_x` also the position `x_0 = x(t_0)`, which with
//! `φ = 0` fixes the straight line's start point `U_c = x_0 − S(0)`. Lower is better; the units
//! are m²/s³ for `F_h` and m²/s for `F_x`.
//!
//! Sinusoid fits are multimodal, so both use the cold-start machinery of estimation: seeds from
//! the record's dominant oscillations (of `h`, or of the finite-difference velocity of `x`),
//! ranked by initial cost, the best few polished, the lowest kept. Over a long trial whose
//! pattern drifts, that can still end in a local minimum (a cycloid fitted at half its radius);
//! [`polish_measure_x`] solves from a given start, such as another path's optimum over the same
//! times, so that paths compared with each other can be given the same chances.
//!
//! Contract: validates its input (equal lengths, at least [`MIN_SAMPLES`], finite, strictly
//! increasing times) and returns a [`CoreError`] otherwise. Deterministic.

use crate::error::{all_finite, CoreError, CoreResult};
use crate::estimate::{dominant_oscillations, WindowFit};
use crate::lsq::{solve_bounded, LeastSquares, LsqSettings, LsqWorkspace};
use crate::model::{self, evaluate_path, n_theta, PathBounds, PathEval, ALPHA, PHI0, PHI1, V0};
use crate::skill::{SeedHint, SkillPattern};
use std::cell::RefCell;
use std::f64::consts::TAU;

/// Fewest samples a trial must hold.
pub const MIN_SAMPLES: usize = 5;

/// Settings of the fit measures.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeasureConfig {
    /// Solver settings (each start).
    pub lsq: LsqSettings,
    /// Iterations each seed gets before only the best is finished.
    pub screen_iterations: usize,
    /// Bounds of `v0` (the curvature bounds are overridden by `φ = 0`).
    pub path_bounds: PathBounds,
    /// Temporal frequency range (Hz) searched for seeds.
    pub frequency_range: (f64, f64),
    /// Periodogram peaks used as seeds.
    pub n_frequencies: usize,
    /// Seeds polished (the best by initial cost).
    pub max_starts: usize,
}

impl Default for MeasureConfig {
    fn default() -> Self {
        Self {
            lsq: LsqSettings {
                max_iterations: 200,
                gtol: 1e-10,
                xtol: 1e-10,
                ftol: 1e-12,
                ..LsqSettings::default()
            },
            screen_iterations: 15,
            path_bounds: PathBounds::default(),
            frequency_range: (0.1, 4.0),
            n_frequencies: 4,
            max_starts: 6,
        }
    }
}

impl MeasureConfig {
    /// Checks that the configuration can work.
    pub fn validate(&self) -> CoreResult<()> {
        self.lsq.validate()?;
        let (lo, hi) = self.frequency_range;
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo < hi) {
            return Err(CoreError::InvalidConfig(
                "frequency_range must be an increasing pair of positive frequencies".into(),
            ));
        }
        let v0 = self.path_bounds.v0;
        if !(v0.0.is_finite() && v0.1.is_finite() && 0.0 < v0.0 && v0.0 < v0.1) {
            return Err(CoreError::InvalidConfig(
                "path_bounds.v0 must satisfy 0 < min < max".into(),
            ));
        }
        if self.n_frequencies == 0 || self.max_starts == 0 || self.screen_iterations == 0 {
            return Err(CoreError::InvalidConfig(
                "n_frequencies, max_starts and screen_iterations must be at least 1".into(),
            ));
        }
        Ok(())
    }
}

/// A fit measure and the fit behind it.
#[derive(Clone, Debug, PartialEq)]
pub struct FitMeasure {
    /// `F_h` or `F_x`.
    pub value: f64,
    /// The minimising `θ` (canonical, `φ0 = φ1 = 0`, `s` measured from `t_0`).
    pub theta: Vec<f64>,
    /// For `F_x`, the fitted `x(t_0)`; `None` for `F_h`.
    pub start: Option<[f64; 2]>,
    /// Trial duration `T` (s).
    pub duration: f64,
    /// Whether the kept solve met a stopping test.
    pub converged: bool,
}

fn validate_trial(times: &[f64], values: &[[f64; 2]], what: &'static str) -> CoreResult<f64> {
    if values.len() != times.len() {
        return Err(CoreError::WrongLength {
            what,
            got: values.len(),
            expected: times.len(),
        });
    }
    if times.len() < MIN_SAMPLES {
        return Err(CoreError::TooFewSamples {
            what: "trial",
            got: times.len(),
            need: MIN_SAMPLES,
        });
    }
    all_finite("trial times", times)?;
    if values
        .iter()
        .any(|v| !(v[0].is_finite() && v[1].is_finite()))
    {
        return Err(CoreError::NonFinite { what });
    }
    if let Some(k) = (1..times.len()).find(|&k| times[k] <= times[k - 1]) {
        return Err(CoreError::NotIncreasing {
            what: "trial times",
            index: k,
        });
    }
    Ok(times[times.len() - 1] - times[0])
}

/// Bounds with `φ0 = φ1 = 0` when `straight` (else the configured ones), plus `extra` free
/// unknowns.
fn fit_bounds(
    skill: &dyn SkillPattern,
    cfg: &MeasureConfig,
    extra: usize,
    straight: bool,
) -> (Vec<f64>, Vec<f64>) {
    let (mut lo, mut hi) = model::theta_bounds(skill, &cfg.path_bounds);
    if straight {
        for j in [PHI0, PHI1] {
            lo[j] = 0.0;
            hi[j] = 0.0;
        }
    }
    lo.extend(std::iter::repeat_n(f64::NEG_INFINITY, extra));
    hi.extend(std::iter::repeat_n(f64::INFINITY, extra));
    (lo, hi)
}

/// Seeds `θ` (with `tail` appended) from the dominant oscillations of the velocity record `v`.
fn seeds(
    skill: &dyn SkillPattern,
    tau: &[f64],
    v: &[[f64; 2]],
    cfg: &MeasureConfig,
    lo: &[f64],
    hi: &[f64],
    tail: &[f64],
) -> Vec<Vec<f64>> {
    let w: Vec<f64> = (0..tau.len())
        .map(|k| {
            if k == 0 {
                tau[1] - tau[0]
            } else {
                tau[k] - tau[k - 1]
            }
        })
        .collect();
    let mut out = Vec::new();
    for p in dominant_oscillations(tau, v, &w, cfg.frequency_range, cfg.n_frequencies) {
        let v0 = p.drift[0].hypot(p.drift[1]).clamp(lo[V0], hi[V0]);
        let hint = SeedHint {
            amplitude: p.amplitude / (TAU * p.nu),
            frequencies: vec![p.nu / v0],
        };
        for rho in skill.seeds(&hint) {
            let mut th = vec![0.0; n_theta(skill)];
            th[V0] = v0;
            th[ALPHA] = p.drift[1].atan2(p.drift[0]);
            th[4..].copy_from_slice(&rho[..skill.n_params()]);
            th.extend_from_slice(tail);
            for j in 0..th.len() {
                th[j] = th[j].clamp(lo[j], hi[j]);
            }
            out.push(th);
        }
    }
    out
}

/// Ranks `starts` by initial cost, screens the best `max_starts`, finishes the best one.
fn multi_start(
    problem: &dyn LeastSquares,
    starts: Vec<Vec<f64>>,
    lo: &[f64],
    hi: &[f64],
    cfg: &MeasureConfig,
) -> CoreResult<(Vec<f64>, f64, bool)> {
    let mut r = Vec::new();
    let scored = crate::lsq::rank_starts(problem, starts, &mut r);
    let mut ws = LsqWorkspace::default();
    let screen = LsqSettings {
        max_iterations: cfg.screen_iterations,
        ..cfg.lsq
    };
    let mut best: Option<(Vec<f64>, f64)> = None;
    for (_, mut th) in scored.into_iter().take(cfg.max_starts) {
        let rep = solve_bounded(problem, &mut th, lo, hi, &screen, &mut ws)?;
        if best.as_ref().is_none_or(|b| rep.cost < b.1) {
            best = Some((th, rep.cost));
        }
    }
    let (mut th, _) =
        best.ok_or_else(|| CoreError::Solver("no seeds for the fit measure".into()))?;
    let rep = solve_bounded(problem, &mut th, lo, hi, &cfg.lsq, &mut ws)?;
    Ok((th, 2.0 * rep.cost, rep.converged()))
}

/// `F_h` of the commands `h` at `times` for `skill` (eq. 11).
pub fn fit_measure_h(
    skill: &dyn SkillPattern,
    times: &[f64],
    h: &[[f64; 2]],
    cfg: &MeasureConfig,
) -> CoreResult<FitMeasure> {
    cfg.validate()?;
    let duration = validate_trial(times, h, "trial commands")?;
    let tau: Vec<f64> = times.iter().map(|t| t - times[0]).collect();
    let ones = vec![1.0; tau.len()];
    let problem = WindowFit {
        skill,
        tau: &tau,
        h,
        sqrt_w: &ones,
        prior: None,
    };
    let (lo, hi) = fit_bounds(skill, cfg, 0, true);
    let starts = seeds(skill, &tau, h, cfg, &lo, &hi, &[]);
    let (mut theta, sum_sq, converged) = multi_start(&problem, starts, &lo, &hi, cfg)?;
    model::canonicalize(skill, &mut theta);
    Ok(FitMeasure {
        value: sum_sq / duration,
        theta,
        start: None,
        duration,
        converged,
    })
}

/// Residuals `x(τ_k; θ, x_0) − x_k`; the unknowns are `θ` followed by `x_0`.
struct PositionFit<'a> {
    skill: &'a dyn SkillPattern,
    tau: &'a [f64],
    x: &'a [[f64; 2]],
    eval: RefCell<PathEval>,
}

impl LeastSquares for PositionFit<'_> {
    fn n_residuals(&self) -> usize {
        2 * self.tau.len()
    }

    fn evaluate(&self, unknowns: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) {
        let nt = unknowns.len() - 2;
        let theta = &unknowns[..nt];
        let x0 = [unknowns[nt], unknowns[nt + 1]];
        let mut ev = self.eval.borrow_mut();
        evaluate_path(self.skill, theta, x0, self.tau, jac.is_some(), &mut ev);
        for (k, (xm, xk)) in ev.x.iter().zip(self.x).enumerate() {
            r[2 * k] = xm[0] - xk[0];
            r[2 * k + 1] = xm[1] - xk[1];
        }
        if let Some(jac) = jac {
            let n = unknowns.len();
            for k in 0..self.tau.len() {
                let row = ev.dx_row(k);
                for d in 0..2 {
                    let out = &mut jac[(2 * k + d) * n..(2 * k + d + 1) * n];
                    for j in 0..nt {
                        out[j] = row[j][d];
                    }
                    out[nt] = if d == 0 { 1.0 } else { 0.0 };
                    out[nt + 1] = if d == 1 { 1.0 } else { 0.0 };
                }
            }
        }
    }
}

/// `F_x` of the positions `x` at `times` for `skill` (eq. 12).
pub fn fit_measure_x(
    skill: &dyn SkillPattern,
    times: &[f64],
    x: &[[f64; 2]],
    cfg: &MeasureConfig,
) -> CoreResult<FitMeasure> {
    position_fit(skill, times, x, cfg, true, None)
}

/// The minimum of [`fit_measure_x`]'s problem that a local solve reaches from one start (`θ` with
/// `φ = 0`, clamped to the model's bounds, and `x(t_0)`): for example another path's optimum over
/// the same times. The global measure is the lower of this and [`fit_measure_x`].
pub fn polish_measure_x(
    skill: &dyn SkillPattern,
    times: &[f64],
    x: &[[f64; 2]],
    cfg: &MeasureConfig,
    theta: &[f64],
    x0: [f64; 2],
) -> CoreResult<FitMeasure> {
    if theta.len() != n_theta(skill) {
        return Err(CoreError::WrongLength {
            what: "polish_measure_x start",
            expected: n_theta(skill),
            got: theta.len(),
        });
    }
    all_finite("polish_measure_x start", theta)?;
    all_finite("polish_measure_x start", &x0)?;
    position_fit(skill, times, x, cfg, true, Some((theta, x0)))
}

/// [`fit_measure_x`] with a free clothoid under the pattern (`φ0, φ1` within
/// `cfg.path_bounds`): the pattern's fit to a short stretch of a path that turns, the local
/// pattern fidelity of an operator who steers.
pub fn local_fit_x(
    skill: &dyn SkillPattern,
    times: &[f64],
    x: &[[f64; 2]],
    cfg: &MeasureConfig,
) -> CoreResult<FitMeasure> {
    position_fit(skill, times, x, cfg, false, None)
}

/// The position fit: from the seeds of the record's oscillations (`start: None`), or one local
/// solve from `start` (`θ` with `φ = 0`, and `x(t_0)`, clamped to the bounds).
fn position_fit(
    skill: &dyn SkillPattern,
    times: &[f64],
    x: &[[f64; 2]],
    cfg: &MeasureConfig,
    straight: bool,
    start: Option<(&[f64], [f64; 2])>,
) -> CoreResult<FitMeasure> {
    cfg.validate()?;
    let duration = validate_trial(times, x, "trial positions")?;
    let tau: Vec<f64> = times.iter().map(|t| t - times[0]).collect();
    let problem = PositionFit {
        skill,
        tau: &tau,
        x,
        eval: RefCell::new(PathEval::default()),
    };
    let (lo, hi) = fit_bounds(skill, cfg, 2, straight);
    let (unknowns, sum_sq, converged) = match start {
        Some((theta, x0)) => {
            let mut u: Vec<f64> = theta.iter().chain(&x0).copied().collect();
            for (j, v) in u.iter_mut().enumerate() {
                *v = v.clamp(lo[j], hi[j]);
            }
            let mut ws = LsqWorkspace::default();
            let rep = solve_bounded(&problem, &mut u, &lo, &hi, &cfg.lsq, &mut ws)?;
            (u, 2.0 * rep.cost, rep.converged())
        }
        None => {
            // Central-difference velocities, only for seeding.
            let last = tau.len() - 1;
            let v: Vec<[f64; 2]> = (0..tau.len())
                .map(|k| {
                    let (a, b) = (k.saturating_sub(1), (k + 1).min(last));
                    let dt = tau[b] - tau[a];
                    [(x[b][0] - x[a][0]) / dt, (x[b][1] - x[a][1]) / dt]
                })
                .collect();
            let starts = seeds(skill, &tau, &v, cfg, &lo, &hi, &x[0]);
            multi_start(&problem, starts, &lo, &hi, cfg)?
        }
    };
    let nt = unknowns.len() - 2;
    let mut theta = unknowns[..nt].to_vec();
    model::canonicalize(skill, &mut theta);
    Ok(FitMeasure {
        value: sum_sq / duration,
        theta,
        start: Some([unknowns[nt], unknowns[nt + 1]]),
        duration,
        converged,
    })
}

#[cfg(test)]
mod tests;
