//! Skill estimation (paper eqs. 7–8, method §2).
//!
//! For skill `i`, a window of operator samples `(t_k, h_k)` with `t_c − t_w ≤ t_k ≤ t_c` and
//! `τ_k = t_k − t_c ≤ 0`, solve
//!
//! ```text
//! θ̂_i = argmin_θ  Σ_k w_k ‖u(τ_k; θ) − h_k‖²  +  ‖θ − θ̄_i‖²_{W_R}
//!        s.t.     θ_min ≤ θ ≤ θ_max,   α_c = α*   (when the caller ties the heading)
//! ```
//!
//! with `w_k = Δt_k = t_k − t_{k−1}` (the first sample takes its successor's spacing), optionally
//! times a recency factor `exp(τ_k / τ_r)`. `θ̄_i` is the skill's previous solution propagated to
//! the new `t_c` by [`model::propagate`]: `s` is re-zeroed every cycle, so without propagation
//! the regulariser would drag the phase and heading back by one cycle's worth each time.
//! `W_R = diag(weight_j / scale_j²)`, so the weights read "cost of one typical scale of change",
//! in the units of the data term (m²/s).
//!
//! The problem is solved by [`lsq::solve_bounded`] (7 unknowns for wave and cycloid, 4 for the
//! line, `2N` + `n` residuals). Sinusoid fitting is multimodal in frequency, so:
//! - **cold start** (no previous solution, the caller says `cold`, or time went backwards):
//!   no regulariser (the paper relaxes it on the first cycle); seeds from the window's
//!   dominant oscillations (a small periodogram, see `seed`) through
//!   [`SkillPattern::seeds`], ranked by their initial cost, the best few polished by LM, the
//!   lowest cost kept;
//! - **warm start** from `θ̄_i`, with a guard against a warm fit stuck in a wrong basin: when its
//!   mean squared residual jumps by [`RestartPolicy::worsening_ratio`] over the previous cycle's,
//!   or (at most every [`RestartPolicy::interval`] cycles) it explains less than
//!   `1 − poor_fit` of the window's energy, the cold search runs too and replaces the warm fit if
//!   it lowers the data cost by [`RestartPolicy::improvement`].
//!
//! The window is first averaged onto a fixed grid (`grid_hz`, [`grid`]): a fit costs the same
//! whatever the operator's sample rate. Every solution is canonicalised
//! ([`model::canonicalize`]).
//!
//! Contract: windows are validated (finite, strictly increasing times, no sample after `t_c`,
//! plausible speeds, enough samples and span after trimming to `t_w`); bad input is a
//! [`CoreError`] and leaves the estimator's state untouched. Deterministic: the same sequence of
//! calls gives the same results.

mod all;
mod config;
mod grid;
mod seed;
#[cfg(test)]
pub(crate) mod synth;
#[cfg(test)]
mod tests;

pub use all::{estimate_all, Searches};
pub use config::{EstimatorConfig, RegularizationWeights, RestartPolicy};
pub(crate) use seed::dominant_oscillations;

use crate::error::{finite, CoreError, CoreResult};
use crate::lsq::{solve_bounded, LeastSquares, LsqSettings, LsqWorkspace};
use crate::model::{
    self, command, command_jacobian, n_theta, ALPHA, MAX_THETA, PHI0, PHI1, RHO, V0,
};
use crate::skill::{SeedHint, Skill, SkillPattern};
use std::f64::consts::TAU;

/// One operator sample: time (s) and joystick board velocity `h` (m/s).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sample {
    /// Time stamp (s), in the operator's clock.
    pub t: f64,
    /// Commanded board velocity (m/s).
    pub h: [f64; 2],
}

/// Typical magnitudes of `v0, α_c, φ0, φ1`, which turn the regularisation weights into `W_R`.
const PATH_SCALES: [f64; 4] = [0.05, 0.5, 5.0, 50.0];

/// The result of one skill's estimation over one window.
#[derive(Clone, Debug, PartialEq)]
pub struct SkillEstimate {
    /// `θ̂`, canonical, `model::n_theta(skill)` long.
    pub theta: Vec<f64>,
    /// The data term `Σ_k w_k ‖u(τ_k; θ̂) − h_k‖²` (m²/s).
    pub data_cost: f64,
    /// The regulariser `‖θ̂ − θ̄‖²_{W_R}` (zero on a cold start).
    pub reg_cost: f64,
    /// `Σ_k w_k` (s): the data cost divided by it is the mean squared residual (m²/s²).
    pub weight_sum: f64,
    /// `Σ_k w_k ‖h_k‖²`: the window's energy, for relative fit quality.
    pub signal_energy: f64,
    /// Samples used (after trimming to the window).
    pub n_samples: usize,
    /// LM trial points, over all starts.
    pub iterations: usize,
    /// Whether the kept solve met a stopping test.
    pub converged: bool,
    /// Whether the cold search ran this cycle (cold start or warm guard).
    pub searched: bool,
    /// [`SkillPattern::is_degenerate`] at `θ̂`: the pattern is (nearly) no pattern.
    pub degenerate: bool,
}

impl SkillEstimate {
    /// Mean squared residual `data_cost / weight_sum` (m²/s²).
    pub fn mean_squared_residual(&self) -> f64 {
        self.data_cost / self.weight_sum
    }
}

/// Residuals of the estimation problem: `√w_k (u(τ_k) − h_k)` per component, then
/// `√W_R,j (θ_j − θ̄_j)` when there is a prior.
pub(crate) struct WindowFit<'a> {
    pub skill: &'a dyn SkillPattern,
    pub tau: &'a [f64],
    pub h: &'a [[f64; 2]],
    pub sqrt_w: &'a [f64],
    pub prior: Option<(&'a [f64], &'a [f64])>,
}

impl LeastSquares for WindowFit<'_> {
    fn n_residuals(&self) -> usize {
        2 * self.tau.len() + self.prior.map_or(0, |(p, _)| p.len())
    }

    fn evaluate(&self, theta: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) {
        let n = theta.len();
        let n_data = 2 * self.tau.len();
        match jac {
            Some(jac) => {
                let mut du = [[0.0; 2]; MAX_THETA];
                for (k, ((&tau, hk), &sw)) in
                    self.tau.iter().zip(self.h).zip(self.sqrt_w).enumerate()
                {
                    let u = command_jacobian(self.skill, theta, tau, &mut du);
                    let (row0, rest) = jac[2 * k * n..(2 * k + 2) * n].split_at_mut(n);
                    for j in 0..n {
                        row0[j] = sw * du[j][0];
                        rest[j] = sw * du[j][1];
                    }
                    r[2 * k] = sw * (u[0] - hk[0]);
                    r[2 * k + 1] = sw * (u[1] - hk[1]);
                }
                if let Some((bar, sq)) = self.prior {
                    let block = &mut jac[n_data * n..];
                    block.fill(0.0);
                    for j in 0..n {
                        block[j * n + j] = sq[j];
                        r[n_data + j] = sq[j] * (theta[j] - bar[j]);
                    }
                }
            }
            None => {
                for (k, ((&tau, hk), &sw)) in
                    self.tau.iter().zip(self.h).zip(self.sqrt_w).enumerate()
                {
                    let u = command(self.skill, theta, tau);
                    r[2 * k] = sw * (u[0] - hk[0]);
                    r[2 * k + 1] = sw * (u[1] - hk[1]);
                }
                if let Some((bar, sq)) = self.prior {
                    for j in 0..n {
                        r[n_data + j] = sq[j] * (theta[j] - bar[j]);
                    }
                }
            }
        }
    }
}

/// The previous solution, kept for warm starts.
#[derive(Clone, Debug)]
struct Previous {
    t_c: f64,
    theta: Vec<f64>,
    mean_squared_residual: f64,
}

/// Result of one LM solve from one start.
#[derive(Debug)]
struct Solved {
    theta: Vec<f64>,
    data_cost: f64,
    reg_cost: f64,
    iterations: usize,
    converged: bool,
}

/// The warm half of one cycle's estimate ([`SkillEstimator::begin`]), to be finished by
/// [`SkillEstimator::complete`] on the same estimator before its next `begin`.
#[derive(Debug)]
pub struct WarmFit {
    t_c: f64,
    heading: Option<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    signal_energy: f64,
    weight_sum: f64,
    /// The warm fit; `None` on a cold start.
    warm: Option<Solved>,
    /// A cold search is wanted: a cold start, or the warm-start guard fired.
    guard: bool,
}

/// What a cold search on another thread needs besides the estimator's copy.
#[derive(Debug)]
struct SearchJob {
    t_c: f64,
    heading: Option<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    weight_sum: f64,
    /// The data cost of the warm fit it competes with; `None` on a cold start.
    warm_cost: Option<f64>,
}

/// A background search's answer ([`SkillEstimator::adopt`]).
#[derive(Debug)]
pub struct Found {
    t_c: f64,
    theta: Vec<f64>,
    mean_squared_residual: f64,
    /// Whether it beat the warm fit (always, on a cold start).
    replaces: bool,
}

impl WarmFit {
    fn search_job(&self) -> SearchJob {
        SearchJob {
            t_c: self.t_c,
            heading: self.heading,
            lo: self.lo.clone(),
            hi: self.hi.clone(),
            weight_sum: self.weight_sum,
            warm_cost: self.warm.as_ref().map(|w| w.data_cost),
        }
    }

    /// Whether a cold search should follow (a cold start, or the warm-start guard fired).
    pub fn wants_search(&self) -> bool {
        self.guard
    }

    /// Whether there is no warm fit to fall back on (a cold start).
    pub fn is_cold(&self) -> bool {
        self.warm.is_none()
    }
}

/// Estimates one skill's parameters window after window, keeping the previous solution for
/// warm starts and regularisation. See the module docs.
#[derive(Clone, Debug)]
pub struct SkillEstimator {
    skill: Skill,
    cfg: EstimatorConfig,
    lo: Vec<f64>,
    hi: Vec<f64>,
    reg_sqrt: Vec<f64>,
    prev: Option<Previous>,
    cycles_since_search: usize,
    /// Cycles in a row its wanted search waited for the budget ([`estimate_all`]).
    deferred: usize,
    // Window buffers, reused every cycle.
    grid: Vec<Sample>,
    tau: Vec<f64>,
    h: Vec<[f64; 2]>,
    sqrt_w: Vec<f64>,
    w: Vec<f64>,
    r: Vec<f64>,
    ws: LsqWorkspace,
}

impl SkillEstimator {
    /// An estimator for `skill`; fails if `cfg` does not validate.
    pub fn new(skill: Skill, cfg: EstimatorConfig) -> CoreResult<Self> {
        cfg.validate()?;
        let (lo, hi) = model::theta_bounds(skill.as_ref(), &cfg.path_bounds);
        let rw = &cfg.regularization;
        let mut reg_sqrt: Vec<f64> = [rw.v0, rw.alpha, rw.phi0, rw.phi1]
            .iter()
            .zip(PATH_SCALES)
            .map(|(w, s)| w.sqrt() / s)
            .collect();
        reg_sqrt.extend(skill.scales().iter().map(|s| rw.rho.sqrt() / s));
        Ok(Self {
            skill,
            cfg,
            lo,
            hi,
            reg_sqrt,
            prev: None,
            cycles_since_search: 0,
            deferred: 0,
            grid: Vec::new(),
            tau: Vec::new(),
            h: Vec::new(),
            sqrt_w: Vec::new(),
            w: Vec::new(),
            r: Vec::new(),
            ws: LsqWorkspace::default(),
        })
    }

    /// The skill this estimator fits.
    pub fn skill(&self) -> &Skill {
        &self.skill
    }

    /// The configuration.
    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// The last solution and its `t_c`, if any.
    pub fn previous(&self) -> Option<(f64, &[f64])> {
        self.prev.as_ref().map(|p| (p.t_c, p.theta.as_slice()))
    }

    /// Forgets the previous solution: the next estimate is a cold start.
    pub fn reset(&mut self) {
        self.prev = None;
        self.cycles_since_search = 0;
        self.deferred = 0;
    }

    /// Estimates `θ̂` over the samples of `window` in `[t_c − t_w, t_c]`. `heading`, when given,
    /// fixes `α_c`; `cold` forces a cold start (e.g. after a skill switch). See the module docs.
    pub fn estimate(
        &mut self,
        window: &[Sample],
        t_c: f64,
        heading: Option<f64>,
        cold: bool,
    ) -> CoreResult<SkillEstimate> {
        let fit = self.begin(window, t_c, heading, cold)?;
        self.complete(fit, true)
    }

    /// The first half of [`SkillEstimator::estimate`]: loads the window and runs the warm fit,
    /// without changing the estimator's state. [`WarmFit::wants_search`] says whether a cold
    /// search should follow; [`SkillEstimator::complete`] finishes, with or without it.
    pub fn begin(
        &mut self,
        window: &[Sample],
        t_c: f64,
        heading: Option<f64>,
        cold: bool,
    ) -> CoreResult<WarmFit> {
        finite("t_c", t_c)?;
        if let Some(a) = heading {
            finite("heading", a)?;
        }
        self.load_window(window, t_c)?;
        let signal_energy: f64 = self
            .h
            .iter()
            .zip(&self.w)
            .map(|(h, w)| w * (h[0] * h[0] + h[1] * h[1]))
            .sum();
        let weight_sum: f64 = self.w.iter().sum();
        let (mut lo, mut hi) = (self.lo.clone(), self.hi.clone());
        if let Some(a) = heading {
            lo[ALPHA] = a;
            hi[ALPHA] = a;
        }
        let prior = match (&self.prev, cold) {
            (Some(p), false) if t_c >= p.t_c => {
                let mut bar = model::propagate(self.skill.as_ref(), &p.theta, t_c - p.t_c);
                if let Some(a) = heading {
                    bar[ALPHA] = a;
                }
                Some((bar, p.mean_squared_residual))
            }
            _ => None,
        };
        let (warm, guard) = match prior {
            Some((bar, prev_msr)) => {
                let warm = self.solve_from(&bar, Some(&bar), &lo, &hi, self.cfg.warm_iterations)?;
                let msr = warm.data_cost / weight_sum;
                let floor = self.cfg.restart.noise_floor.powi(2);
                let worsened = msr > self.cfg.restart.worsening_ratio * prev_msr.max(floor);
                let poor = warm.data_cost > self.cfg.restart.poor_fit * signal_energy
                    && msr > floor
                    && self.cycles_since_search + 1 >= self.cfg.restart.interval;
                (Some(warm), worsened || poor)
            }
            None => (None, true),
        };
        Ok(WarmFit {
            t_c,
            heading,
            lo,
            hi,
            signal_energy,
            weight_sum,
            warm,
            guard,
        })
    }

    /// Finishes what [`SkillEstimator::begin`] started on this estimator: the cold search if it
    /// is wanted and `search` allows it (it replaces the warm fit when it lowers the data cost by
    /// [`RestartPolicy::improvement`]), then the solution is kept for the next cycle. A cold
    /// start that may not search is [`CoreError::Deferred`], and the state stays as it was.
    pub fn complete(&mut self, fit: WarmFit, search: bool) -> CoreResult<SkillEstimate> {
        let WarmFit {
            t_c,
            heading,
            lo,
            hi,
            signal_energy,
            weight_sum,
            warm,
            guard,
        } = fit;
        let mut iterations = warm.as_ref().map_or(0, |w| w.iterations);
        let searched = guard && search;
        let best = match warm {
            Some(warm) if !searched => warm,
            None if !searched => {
                return Err(CoreError::Deferred {
                    what: "cold-start search",
                })
            }
            warm => {
                let found = self.search(&lo, &hi, heading)?;
                iterations += found.iterations;
                match warm {
                    Some(w)
                        if found.data_cost
                            >= (1.0 - self.cfg.restart.improvement) * w.data_cost =>
                    {
                        w
                    }
                    _ => found,
                }
            }
        };
        let Solved {
            mut theta,
            data_cost,
            reg_cost,
            converged,
            ..
        } = best;
        model::canonicalize(self.skill.as_ref(), &mut theta);
        self.cycles_since_search = if searched {
            0
        } else {
            self.cycles_since_search + 1
        };
        self.prev = Some(Previous {
            t_c,
            theta: theta.clone(),
            mean_squared_residual: data_cost / weight_sum,
        });
        Ok(SkillEstimate {
            degenerate: self.skill.is_degenerate(&theta[RHO..]),
            theta,
            data_cost,
            reg_cost,
            weight_sum,
            signal_energy,
            n_samples: self.tau.len(),
            iterations,
            converged,
            searched,
        })
    }

    /// The cold search of [`SkillEstimator::complete`] on a copy of the estimator made after
    /// [`SkillEstimator::begin`] (its buffers hold that window), for another thread.
    fn search_alone(mut self, job: SearchJob) -> CoreResult<Found> {
        let found = self.search(&job.lo, &job.hi, job.heading)?;
        let replaces = job
            .warm_cost
            .is_none_or(|w| found.data_cost < (1.0 - self.cfg.restart.improvement) * w);
        let mut theta = found.theta;
        model::canonicalize(self.skill.as_ref(), &mut theta);
        Ok(Found {
            t_c: job.t_c,
            theta,
            mean_squared_residual: found.data_cost / job.weight_sum,
            replaces,
        })
    }

    /// Takes a background search's answer: the search counts as done, and a solution that beat
    /// the warm fit of its cycle becomes the prior of the next warm fit.
    fn adopt(&mut self, found: Found) {
        self.cycles_since_search = 0;
        if found.replaces {
            self.prev = Some(Previous {
                t_c: found.t_c,
                theta: found.theta,
                mean_squared_residual: found.mean_squared_residual,
            });
        }
    }

    /// Validates `window`, keeps the samples in `[t_c − t_w, t_c]` on the grid ([`grid`]) and
    /// fills `τ, h, w, √w`.
    fn load_window(&mut self, window: &[Sample], t_c: f64) -> CoreResult<()> {
        validate_samples(window, self.cfg.max_speed)?;
        if let Some(last) = window.last() {
            if last.t > t_c {
                return Err(CoreError::OutOfRange {
                    what: "newest sample time (after t_c)",
                    value: last.t,
                    min: f64::NEG_INFINITY,
                    max: t_c,
                });
            }
        }
        let start = window.partition_point(|s| s.t < t_c - self.cfg.window - 1e-9);
        let mut grid = std::mem::take(&mut self.grid);
        grid::onto_grid(&window[start..], t_c, 1.0 / self.cfg.grid_hz, &mut grid);
        let filled = self.fill(&grid, t_c);
        self.grid = grid;
        filled
    }

    /// Checks the trimmed, gridded window's size and span and fills `τ, h, w, √w`.
    fn fill(&mut self, used: &[Sample], t_c: f64) -> CoreResult<()> {
        if used.len() < self.cfg.min_samples {
            return Err(CoreError::TooFewSamples {
                what: "estimation window",
                got: used.len(),
                need: self.cfg.min_samples,
            });
        }
        let span = used[used.len() - 1].t - used[0].t;
        if span < self.cfg.min_span {
            return Err(CoreError::OutOfRange {
                what: "estimation window span (s)",
                value: span,
                min: self.cfg.min_span,
                max: self.cfg.window,
            });
        }
        self.tau.clear();
        self.h.clear();
        self.w.clear();
        self.sqrt_w.clear();
        for (k, s) in used.iter().enumerate() {
            let dt = if k == 0 {
                used[1].t - used[0].t
            } else {
                s.t - used[k - 1].t
            };
            let tau = s.t - t_c;
            let w = dt * self.cfg.recency.map_or(1.0, |tr| (tau / tr).exp());
            self.tau.push(tau);
            self.h.push(s.h);
            self.w.push(w);
            self.sqrt_w.push(w.sqrt());
        }
        Ok(())
    }

    fn problem<'a>(&'a self, prior: Option<&'a [f64]>) -> WindowFit<'a> {
        WindowFit {
            skill: self.skill.as_ref(),
            tau: &self.tau,
            h: &self.h,
            sqrt_w: &self.sqrt_w,
            prior: prior.map(|p| (p, self.reg_sqrt.as_slice())),
        }
    }

    /// One LM solve from `start` with at most `budget` trial points, regularised towards `prior`
    /// if given.
    fn solve_from(
        &mut self,
        start: &[f64],
        prior: Option<&[f64]>,
        lo: &[f64],
        hi: &[f64],
        budget: usize,
    ) -> CoreResult<Solved> {
        let mut theta = start.to_vec();
        let mut ws = std::mem::take(&mut self.ws);
        let settings = LsqSettings {
            max_iterations: budget,
            ..self.cfg.lsq
        };
        let result = solve_bounded(&self.problem(prior), &mut theta, lo, hi, &settings, &mut ws);
        let n_data = 2 * self.tau.len();
        let split = result.map(|report| {
            let (data, reg) = ws.residuals().split_at(n_data);
            let sq = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
            (report, sq(data), sq(reg))
        });
        self.ws = ws;
        let (report, data_cost, reg_cost) = split?;
        Ok(Solved {
            theta,
            data_cost,
            reg_cost,
            iterations: report.iterations,
            converged: report.converged(),
        })
    }

    /// Cold search: seeds from the periodogram ranked by initial data cost; the best few get
    /// `screen_iterations` of LM each, and the lowest of those is finished.
    fn search(&mut self, lo: &[f64], hi: &[f64], heading: Option<f64>) -> CoreResult<Solved> {
        let starts = self.cold_starts(lo, hi, heading);
        let mut best: Option<Solved> = None;
        let mut iterations = 0;
        for start in starts {
            let s = self.solve_from(&start, None, lo, hi, self.cfg.screen_iterations)?;
            iterations += s.iterations;
            if best.as_ref().is_none_or(|b| s.data_cost < b.data_cost) {
                best = Some(s);
            }
        }
        let mut best = best.ok_or_else(|| CoreError::Solver("no cold-start seeds".into()))?;
        if !best.converged {
            let start = std::mem::take(&mut best.theta);
            best = self.solve_from(&start, None, lo, hi, self.cfg.lsq.max_iterations)?;
            iterations += best.iterations;
        }
        best.iterations = iterations;
        Ok(best)
    }

    /// Candidate starts (projected onto the bounds), best `max_starts` by initial cost.
    fn cold_starts(&mut self, lo: &[f64], hi: &[f64], heading: Option<f64>) -> Vec<Vec<f64>> {
        let skill = self.skill.as_ref();
        let n = n_theta(skill);
        let m = skill.n_params();
        let peaks = dominant_oscillations(
            &self.tau,
            &self.h,
            &self.w,
            self.cfg.frequency_range,
            self.cfg.n_frequencies,
        );
        let mut candidates: Vec<Vec<f64>> = Vec::new();
        for p in &peaks {
            let v0 = p.drift[0].hypot(p.drift[1]);
            let mut path = [0.0; 4];
            path[V0] = v0.clamp(lo[V0], hi[V0]);
            path[ALPHA] = heading.unwrap_or_else(|| p.drift[1].atan2(p.drift[0]));
            path[PHI0] = 0.0f64.clamp(lo[PHI0], hi[PHI0]);
            path[PHI1] = 0.0f64.clamp(lo[PHI1], hi[PHI1]);
            let hint = SeedHint {
                amplitude: p.amplitude / (TAU * p.nu),
                frequencies: vec![p.nu / path[V0]],
            };
            for rho in skill.seeds(&hint) {
                let mut th = path.to_vec();
                th.extend_from_slice(&rho[..m]);
                for j in 0..n {
                    th[j] = th[j].clamp(lo[j], hi[j]);
                }
                candidates.push(th);
            }
        }
        let mut r = std::mem::take(&mut self.r);
        let scored = crate::lsq::rank_starts(&self.problem(None), candidates, &mut r);
        self.r = r;
        scored
            .into_iter()
            .take(self.cfg.max_starts)
            .map(|(_, th)| th)
            .collect()
    }
}

/// Checks samples: finite, strictly increasing times, speeds at most `max_speed`.
pub fn validate_samples(window: &[Sample], max_speed: f64) -> CoreResult<()> {
    for (k, s) in window.iter().enumerate() {
        if !(s.t.is_finite() && s.h[0].is_finite() && s.h[1].is_finite()) {
            return Err(CoreError::NonFinite { what: "sample" });
        }
        if k > 0 && s.t <= window[k - 1].t {
            return Err(CoreError::NotIncreasing {
                what: "samples",
                index: k,
            });
        }
        let speed = s.h[0].hypot(s.h[1]);
        if speed > max_speed {
            return Err(CoreError::OutOfRange {
                what: "sample speed (m/s)",
                value: speed,
                min: 0.0,
                max: max_speed,
            });
        }
    }
    Ok(())
}
