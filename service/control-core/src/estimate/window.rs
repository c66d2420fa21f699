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

use super::{grid, Sample, SkillEstimator};
use crate::error::{CoreError, CoreResult};

impl SkillEstimator {
    /// Validates `window`, keeps the samples in `[t_c − t_w, t_c]` on the grid ([`grid`]) and
    /// fills `τ, h, w, √w`.
    pub(super) fn load_window(&mut self, window: &[Sample], t_c: f64) -> CoreResult<()> {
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
