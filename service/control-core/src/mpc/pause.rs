//! The estimation clock with the operator's pauses cut out.
//!
//! While the stick is released the operator's pattern stops where it is (the hand rests), and
//! it resumes from there. A window that holds a pause is explained by no skill, and restarting
//! estimation after it means a warm-up of `t_w` before shared control returns. Instead the
//! estimators run on a *virtual* time from which every completed pause is removed:
//!
//! ```text
//! pause i:   stick in the dead band from just after a_i (last moving sample) to b_i (first
//!            moving sample again), b_i − a_i ≥ min_pause
//! removed_i  = (b_i − a_i) − δ_i          δ_i: the sample spacing before a_i (kept as the gap)
//! v(t)       = t − Σ_{b_i ≤ t} removed_i  for t outside every pause; samples inside are dropped
//! ```
//!
//! `v` is increasing and continuous across a pause, so the fits' propagation
//! (`θ̄ ← propagate(θ, δv)`) advances the pattern only by the time it actually moved, and the
//! window after a pause is full of the pattern from before and after it.
//!
//! Contract: pure and deterministic; samples must arrive in increasing time (older ones than
//! the newest seen are ignored for detection). Nothing here panics.

use crate::estimate::Sample;

/// Pauses cut out of the estimation clock. See the module docs.
#[derive(Clone, Debug, Default)]
pub(super) struct PauseClock {
    /// `(a_i, b_i, Σ_{j ≤ i} removed_j)`, oldest first.
    pauses: Vec<(f64, f64, f64)>,
    /// Newest sample time looked at.
    seen: f64,
    /// Last moving sample before the current still run, and the spacing before it.
    last_moving: Option<(f64, f64)>,
    /// Whether the samples since `last_moving` are all still.
    still: bool,
    /// Time removed by the pauses already forgotten (they are older than any window).
    forgotten: f64,
}

impl PauseClock {
    /// Forgets every pause (a restart) and looks only at samples after `t` from now on.
    pub fn reset_at(&mut self, t: f64) {
        *self = Self {
            seen: t,
            ..Self::default()
        };
    }

    /// Looks at the samples newer than the last call for completed pauses; drops the pauses
    /// older than `keep_s` before the newest sample.
    pub fn observe(&mut self, samples: &[Sample], dead_band: f64, min_pause: f64, keep_s: f64) {
        let first = samples.partition_point(|s| s.t <= self.seen);
        for k in first..samples.len() {
            let s = samples[k];
            let moving = s.h[0].hypot(s.h[1]) >= dead_band;
            if moving {
                if let (true, Some((a, spacing))) = (self.still, self.last_moving) {
                    if s.t - a >= min_pause {
                        let total = self.pauses.last().map_or(self.forgotten, |p| p.2);
                        self.pauses
                            .push((a, s.t, total + (s.t - a - spacing).max(0.0)));
                    }
                }
                let spacing = if k > 0 { s.t - samples[k - 1].t } else { 0.0 };
                self.last_moving = Some((s.t, spacing));
                self.still = false;
            } else {
                self.still = true;
            }
            self.seen = s.t;
        }
        let horizon = self.seen - keep_s;
        let old = self.pauses.iter().take_while(|p| p.1 < horizon).count();
        if old > 0 {
            self.forgotten = self.pauses[old - 1].2;
            self.pauses.drain(..old);
        }
    }

    /// `v(t)`, or `None` inside a completed pause.
    pub fn virtual_time(&self, t: f64) -> Option<f64> {
        let i = self.pauses.partition_point(|p| p.1 <= t);
        if let Some(p) = self.pauses.get(i) {
            if t > p.0 {
                return None;
            }
        }
        let removed = if i == 0 {
            self.forgotten
        } else {
            self.pauses[i - 1].2
        };
        Some(t - removed)
    }

    /// The samples in virtual time (those inside a pause dropped), into `out`.
    pub fn map(&self, samples: &[Sample], out: &mut Vec<Sample>) {
        out.clear();
        out.extend(
            samples
                .iter()
                .filter_map(|s| self.virtual_time(s.t).map(|t| Sample { t, h: s.h })),
        );
    }

    /// Whether any pause lies in the clock.
    pub fn any(&self) -> bool {
        !self.pauses.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream(pause: (f64, f64)) -> Vec<Sample> {
        (0..200)
            .map(|k| {
                let t = k as f64 * 0.02;
                let still = t > pause.0 && t < pause.1;
                Sample {
                    t,
                    h: if still { [0.0; 2] } else { [0.1, 0.0] },
                }
            })
            .collect()
    }

    #[test]
    fn a_pause_is_cut_out_and_time_stays_continuous() {
        let s = stream((1.0, 2.0));
        let mut clock = PauseClock::default();
        // Fed cycle by cycle.
        for n in 1..=s.len() {
            clock.observe(&s[..n], 0.005, 0.2, 10.0);
        }
        let mut v = Vec::new();
        clock.map(&s, &mut v);
        // 1.0 is the last moving sample before, 2.0 the first after: 1.02 .. 1.98 dropped.
        assert_eq!(v.len(), s.len() - 49);
        for w in v.windows(2) {
            assert!((w[1].t - w[0].t - 0.02).abs() < 1e-9, "{w:?}");
        }
        assert!((v.last().unwrap().t - (3.98 - 0.98)).abs() < 1e-9);
        // A short stop is not a pause.
        let s = stream((1.0, 1.1));
        let mut clock = PauseClock::default();
        clock.observe(&s, 0.005, 0.2, 10.0);
        assert!(!clock.any());
    }
}
