//! The estimation window: validated samples in `[t_c − t_w, t_c]`, averaged onto the grid and
//! weighted,
//!
//! ```text
//! τ_k = t_k − t_c,   w_k = Δt_k · exp(τ_k / τ_r)  (the recency factor when configured),
//! Δt_k = t_k − t_{k−1}  (the first sample takes its successor's spacing)
//! ```
//!
//! Contract: bad windows (non-finite, not strictly increasing, too fast, a sample after `t_c`,
//! too few samples or too short a span after trimming) are typed [`CoreError`]s.

use super::{grid, EstimatorConfig, Sample, SkillEstimator};
use crate::error::{CoreError, CoreResult};

/// A validated window trimmed to `[t_c − t_w, t_c]` and averaged onto the grid: what
/// [`SkillEstimator::load_window`] computes from the raw samples, made once for every estimator
/// of a cycle with the same [`window_settings`].
#[derive(Clone, Debug, Default)]
pub(crate) struct Gridded {
    t_c: f64,
    samples: Vec<Sample>,
}

impl Gridded {
    /// Validates `window` and grids it under `cfg`'s settings (the same checks and arithmetic
    /// as [`SkillEstimator::load_window`]).
    pub(super) fn new(window: &[Sample], t_c: f64, cfg: &EstimatorConfig) -> CoreResult<Self> {
        let mut samples = Vec::new();
        grid_window(window, t_c, cfg, &mut samples)?;
        Ok(Self { t_c, samples })
    }
}

/// What the gridded window depends on besides the samples and `t_c`: `(t_w, grid_hz,
/// max_speed)`.
pub(super) fn window_settings(cfg: &EstimatorConfig) -> (f64, f64, f64) {
    (cfg.window, cfg.grid_hz, cfg.max_speed)
}

/// Validates `window` (as [`validate_samples`], and no sample after `t_c`), keeps the samples in
/// `[t_c − t_w, t_c]` and averages them onto the grid ([`grid`]) into `out`.
fn grid_window(
    window: &[Sample],
    t_c: f64,
    cfg: &EstimatorConfig,
    out: &mut Vec<Sample>,
) -> CoreResult<()> {
    validate_samples(window, cfg.max_speed)?;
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
    let start = window.partition_point(|s| s.t < t_c - cfg.window - 1e-9);
    grid::onto_grid(&window[start..], t_c, 1.0 / cfg.grid_hz, out);
    Ok(())
}

impl SkillEstimator {
    /// Validates `window`, keeps the samples in `[t_c − t_w, t_c]` on the grid ([`grid`]) and
    /// fills `τ, h, w, √w`.
    pub(super) fn load_window(&mut self, window: &[Sample], t_c: f64) -> CoreResult<()> {
        let mut grid = std::mem::take(&mut self.grid);
        let loaded =
            grid_window(window, t_c, &self.cfg, &mut grid).and_then(|()| self.fill(&grid, t_c));
        self.grid = grid;
        loaded
    }

    /// [`SkillEstimator::load_window`] from a window gridded under its settings.
    pub(super) fn load_gridded(&mut self, gridded: &Gridded) -> CoreResult<()> {
        self.fill(&gridded.samples, gridded.t_c)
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
        // `hypot` only near the limit: the squared norm's rounding (1e-16) cannot decide a
        // verdict 1e-12 away, and a window holds a thousand samples at 500 Hz.
        if s.h[0] * s.h[0] + s.h[1] * s.h[1] <= max_speed * max_speed * (1.0 - 1e-12) {
            continue;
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
