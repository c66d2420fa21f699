//! The window cut: after the misfit watch fires, estimation forgets what came before it.
//!
//! ```text
//! misfit starts at t_m (the chosen skill i):   c = t_m − m
//! window_t = { samples with t ≥ min(c, t − w_min) }      while  t − W < c
//! the cut ends  ⇔  the window has passed it (t − W ≥ c),  or the fit recovers
//!               (the misfit ends with i still chosen, before T_m),  or estimation restarts
//! ```
//!
//! A misfit is the chosen skill's own evidence falling sharply ([`super::misfit`]): most often
//! the operator has left the skill. Until the window (`W`, 1.5 s) has moved past that moment,
//! every fit also has to explain the old skill's samples, which none of the candidates does, so
//! the posterior drifts through the least committed skill (the line) before the new one wins.
//! Cut at the onset (less the margin `m`, for the cycles the watch takes to fire), the fits
//! see the new motion alone. At least `w_min` of window is kept, so that the fits have data;
//! a fit that recovers means the old skill is still being performed, and the full window
//! returns at once.
//!
//! Contract: pure and deterministic; times are the estimation clock's (pauses cut out).

use crate::estimate::Sample;

use super::misfit::MisfitConfig;

/// The cut's state between cycles.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct WindowCut {
    /// The cut `c` and the misfit that made it: its onset and the skill chosen then.
    cut: Option<(f64, f64, usize)>,
    /// Whether the last identified cycle was a misfit.
    was_misfit: bool,
}

impl WindowCut {
    /// Follows the watch: `misfit` is this cycle's verdict for the chosen skill `chosen` at
    /// estimation time `t`.
    pub fn observe(&mut self, cfg: &MisfitConfig, misfit: bool, chosen: usize, t: f64) {
        if !cfg.cut_window {
            return;
        }
        if misfit && !self.was_misfit {
            self.cut = Some((t - cfg.cut_margin_s, t, chosen));
        } else if !misfit && self.was_misfit {
            if let Some((_, onset, skill)) = self.cut {
                if skill == chosen && t - onset < cfg.longest_s {
                    self.cut = None;
                }
            }
        }
        self.was_misfit = misfit;
    }

    /// Drops the samples of `window` before the cut (keeping at least `cfg.cut_min_s` before
    /// `t`), and ends a cut the window `window_s` has passed.
    pub fn apply(&mut self, cfg: &MisfitConfig, window: &mut Vec<Sample>, t: f64, window_s: f64) {
        let Some((c, ..)) = self.cut else {
            return;
        };
        if t - window_s >= c || !cfg.cut_window {
            self.cut = None;
            return;
        }
        let from = c.min(t - cfg.cut_min_s);
        let first = window.partition_point(|s| s.t < from);
        window.drain(..first);
    }

    /// Forgets the cut (estimation restarted).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> MisfitConfig {
        MisfitConfig {
            cut_margin_s: 0.1,
            ..MisfitConfig::default()
        }
    }

    fn window(from: f64, to: f64) -> Vec<Sample> {
        let n = ((to - from) / 0.02).round() as usize;
        (0..=n)
            .map(|k| Sample {
                t: from + k as f64 * 0.02,
                h: [0.1, 0.0],
            })
            .collect()
    }

    #[test]
    fn a_misfit_cuts_the_window_until_the_window_has_passed_it() {
        let cfg = cfg();
        let mut cut = WindowCut::default();
        cut.observe(&cfg, false, 1, 10.0);
        let mut w = window(8.5, 10.0);
        cut.apply(&cfg, &mut w, 10.0, 1.5);
        assert_eq!(w.len(), 76, "no misfit, no cut");
        // The watch fires at 10.0: the next windows start at 9.9, but keep cut_min_s.
        cut.observe(&cfg, true, 1, 10.0);
        let mut w = window(8.52, 10.02);
        cut.apply(&cfg, &mut w, 10.02, 1.5);
        assert!(
            (w[0].t - (10.02 - cfg.cut_min_s)).abs() < 0.011,
            "{}",
            w[0].t
        );
        cut.observe(&cfg, true, 1, 10.02);
        // Identification moves on (another skill chosen): the cut stays.
        cut.observe(&cfg, false, 2, 10.5);
        let mut w = window(9.0, 10.5);
        cut.apply(&cfg, &mut w, 10.5, 1.5);
        assert!((w[0].t - 9.9).abs() < 1e-9, "{}", w[0].t);
        // 1.5 s after the cut the window has passed it, and the cut is over.
        let mut w = window(9.9, 11.4);
        cut.apply(&cfg, &mut w, 11.4, 1.5);
        assert_eq!(w.len(), 76);
        assert_eq!(
            cut,
            WindowCut {
                cut: None,
                was_misfit: false
            }
        );
    }

    #[test]
    fn a_fit_that_recovers_ends_the_cut_and_a_cut_needs_the_setting() {
        let cfg = cfg();
        let mut cut = WindowCut::default();
        cut.observe(&cfg, true, 0, 5.0);
        cut.observe(&cfg, false, 0, 5.2);
        let mut w = window(3.7, 5.2);
        cut.apply(&cfg, &mut w, 5.2, 1.5);
        assert_eq!(w.len(), 76, "recovered: the whole window");
        // Off when the setting says so.
        let off = MisfitConfig {
            cut_window: false,
            ..cfg
        };
        let mut cut = WindowCut::default();
        cut.observe(&off, true, 0, 5.0);
        let mut w = window(3.7, 5.2);
        cut.apply(&off, &mut w, 5.2, 1.5);
        assert_eq!(w.len(), 76);
    }
}
