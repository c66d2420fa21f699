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
//! whatever the operator's sample rate, and [`estimate_all`] validates and grids it once for
//! every skill, not once per skill. Every solution is canonicalised
//! ([`model::canonicalize`]).
//!
//! Contract: windows are validated (finite, strictly increasing times, no sample after `t_c`,
//! plausible speeds, enough samples and span after trimming to `t_w`); bad input is a
//! [`CoreError`] and leaves the estimator's state untouched. Deterministic: the same sequence of
//! calls gives the same results.
//!
//! [`SkillPattern::seeds`]: crate::skill::SkillPattern::seeds

mod all;
mod config;
mod grid;
mod problem;
mod search;
mod seed;
#[cfg(test)]
pub(crate) mod synth;
#[cfg(test)]
mod tests;
mod window;

pub use all::{estimate_all, Searches};
pub use config::{EstimatorConfig, RegularizationWeights, RestartPolicy};
pub(crate) use problem::WindowFit;
pub use search::Found;
pub(crate) use seed::dominant_oscillations;
pub use window::validate_samples;

use crate::error::{finite, CoreError, CoreResult};
use crate::lsq::LsqWorkspace;
use crate::model::{self, ALPHA, RHO};
use crate::skill::Skill;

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
    ///
    /// [`SkillPattern::is_degenerate`]: crate::skill::SkillPattern::is_degenerate
    pub degenerate: bool,
}

impl SkillEstimate {
    /// Mean squared residual `data_cost / weight_sum` (m²/s²).
    pub fn mean_squared_residual(&self) -> f64 {
        self.data_cost / self.weight_sum
    }
}

/// The samples a fit starts from: as received, or validated and gridded once for every
/// estimator of the cycle ([`estimate_all`]), with the error the validation found.
pub(crate) enum Window<'a> {
    Raw(&'a [Sample]),
    Gridded(&'a CoreResult<window::Gridded>),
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

impl WarmFit {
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

    /// Makes `theta` at `t_c` (with its mean squared residual, m²/s²) the previous solution,
    /// which the next estimate starts warm from and is regularised towards.
    pub fn seed(&mut self, t_c: f64, theta: &[f64], mean_squared_residual: f64) -> CoreResult<()> {
        model::validate_theta(self.skill.as_ref(), theta)?;
        crate::error::finite("seed t_c", t_c)?;
        crate::error::finite("seed mean squared residual", mean_squared_residual)?;
        self.prev = Some(Previous {
            t_c,
            theta: theta.to_vec(),
            mean_squared_residual,
        });
        self.cycles_since_search = 0;
        Ok(())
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
        self.begin_on(Window::Raw(window), t_c, heading, cold)
    }

    /// [`SkillEstimator::begin`] on a raw window, or on one already gridded for this estimator.
    pub(crate) fn begin_on(
        &mut self,
        window: Window<'_>,
        t_c: f64,
        heading: Option<f64>,
        cold: bool,
    ) -> CoreResult<WarmFit> {
        finite("t_c", t_c)?;
        if let Some(a) = heading {
            finite("heading", a)?;
        }
        match window {
            Window::Raw(samples) => self.load_window(samples, t_c)?,
            Window::Gridded(Ok(gridded)) => self.load_gridded(gridded)?,
            Window::Gridded(Err(error)) => return Err(error.clone()),
        }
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
}
