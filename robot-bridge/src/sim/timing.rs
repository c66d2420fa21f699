//! The controller's view of the remote's timing: sliding-window statistics and quality.
//!
//! Over the last `W` cycles, with `A` the cycles answered in time and `ℓ_i` their latencies
//! (answer arrival − measurement send time, matched by the reflected sequence counter),
//!
//! ```text
//! answerRate = |A| / n      missRate = 1 − answerRate      (n = cycles in the window, ≤ W)
//! latency    = mean_{i∈A} ℓ_i                   jitter = sqrt(mean_{i∈A} (ℓ_i − latency)²)
//! ```
//!
//! and `missCounter` counts every missed cycle since the interface opened. Quality is the highest
//! level of [`QualityThresholds`] whose answer-rate, latency and jitter bounds all hold; it is
//! `UNACCEPTABLE` while the window holds fewer than `min_samples` cycles or the current run of
//! consecutive misses exceeds `max_consecutive_misses` (the controller bridges shorter runs by
//! extrapolating).

use std::collections::VecDeque;

use control_core::{CoreError, CoreResult};

use crate::fri::{InterfaceStatistics, Quality};

/// Bounds of one quality level. Latency and jitter are in cycles (fractions of the cycle time).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QualityLevel {
    pub min_answer_rate: f64,
    pub max_latency_cycles: f64,
    pub max_jitter_cycles: f64,
}

/// How the controller grades timing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QualityThresholds {
    pub perfect: QualityLevel,
    pub ok: QualityLevel,
    pub bad: QualityLevel,
    /// Cycles the window must hold before any quality above `UNACCEPTABLE` is reported.
    pub min_samples: usize,
    /// Longest run of missed answers bridged by extrapolation; one more is `UNACCEPTABLE`.
    pub max_consecutive_misses: u32,
}

impl Default for QualityThresholds {
    fn default() -> Self {
        let level = |rate, lat, jit| QualityLevel {
            min_answer_rate: rate,
            max_latency_cycles: lat,
            max_jitter_cycles: jit,
        };
        Self {
            perfect: level(0.99, 0.25, 0.05),
            ok: level(0.95, 0.5, 0.15),
            bad: level(0.80, 0.8, 0.3),
            min_samples: 10,
            max_consecutive_misses: 2,
        }
    }
}

impl QualityThresholds {
    /// Checks that the levels are finite, ordered (perfect ⊆ ok ⊆ bad) and the rates in `[0, 1]`.
    pub fn validate(&self) -> CoreResult<()> {
        let levels = [self.perfect, self.ok, self.bad];
        for l in levels {
            let xs = [l.min_answer_rate, l.max_latency_cycles, l.max_jitter_cycles];
            if !xs.iter().all(|x| x.is_finite()) {
                return Err(CoreError::NonFinite {
                    what: "quality threshold",
                });
            }
            if !(0.0..=1.0).contains(&l.min_answer_rate)
                || l.max_latency_cycles < 0.0
                || l.max_jitter_cycles < 0.0
            {
                return Err(CoreError::InvalidConfig(
                    "quality level: answer rate in [0, 1], non-negative latency and jitter".into(),
                ));
            }
        }
        let nested = |a: QualityLevel, b: QualityLevel| {
            a.min_answer_rate >= b.min_answer_rate
                && a.max_latency_cycles <= b.max_latency_cycles
                && a.max_jitter_cycles <= b.max_jitter_cycles
        };
        if !nested(self.perfect, self.ok) || !nested(self.ok, self.bad) {
            return Err(CoreError::InvalidConfig(
                "quality levels must be nested: perfect stricter than ok stricter than bad".into(),
            ));
        }
        if self.min_samples == 0 {
            return Err(CoreError::InvalidConfig("min_samples must be >= 1".into()));
        }
        Ok(())
    }
}

/// Sliding window of per-cycle outcomes (`Some(latency)` if answered in time).
#[derive(Clone, Debug)]
pub(crate) struct Timing {
    window: VecDeque<Option<f64>>,
    capacity: usize,
    miss_counter: u32,
    consecutive_misses: u32,
}

/// The window's statistics in `f64` (seconds).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TimingStatistics {
    pub samples: usize,
    pub answer_rate: f64,
    pub latency: f64,
    pub jitter: f64,
    pub miss_rate: f64,
    pub miss_counter: u32,
    pub consecutive_misses: u32,
}

impl TimingStatistics {
    /// The wire form.
    pub fn to_wire(&self) -> InterfaceStatistics {
        InterfaceStatistics {
            answer_rate: self.answer_rate as f32,
            latency: self.latency as f32,
            jitter: self.jitter as f32,
            miss_rate: self.miss_rate as f32,
            miss_counter: self.miss_counter,
        }
    }

    /// The quality these statistics earn (see the module docs).
    pub fn quality(&self, t: &QualityThresholds, cycle_time: f64) -> Quality {
        if self.samples < t.min_samples || self.consecutive_misses > t.max_consecutive_misses {
            return Quality::Unacceptable;
        }
        let meets = |l: &QualityLevel| {
            self.answer_rate >= l.min_answer_rate
                && self.latency <= l.max_latency_cycles * cycle_time
                && self.jitter <= l.max_jitter_cycles * cycle_time
        };
        if meets(&t.perfect) {
            Quality::Perfect
        } else if meets(&t.ok) {
            Quality::Ok
        } else if meets(&t.bad) {
            Quality::Bad
        } else {
            Quality::Unacceptable
        }
    }
}

impl Timing {
    pub(crate) fn new(capacity: usize) -> Self {
        Self {
            window: VecDeque::with_capacity(capacity),
            capacity,
            miss_counter: 0,
            consecutive_misses: 0,
        }
    }

    /// Records one cycle: `Some(latency)` if its measurement was answered in time.
    pub(crate) fn record(&mut self, answered: Option<f64>) {
        if self.window.len() == self.capacity {
            self.window.pop_front();
        }
        self.window.push_back(answered);
        if answered.is_some() {
            self.consecutive_misses = 0;
        } else {
            self.miss_counter = self.miss_counter.saturating_add(1);
            self.consecutive_misses = self.consecutive_misses.saturating_add(1);
        }
    }

    /// The window's statistics (no allocation: a real controller computes them every cycle).
    pub(crate) fn statistics(&self) -> TimingStatistics {
        let n = self.window.len();
        let answered = || self.window.iter().flatten().copied();
        let count = answered().count();
        let answer_rate = if n == 0 { 0.0 } else { count as f64 / n as f64 };
        let (latency, jitter) = if count == 0 {
            (0.0, 0.0)
        } else {
            let m = answered().sum::<f64>() / count as f64;
            let var = answered().map(|l| (l - m) * (l - m)).sum::<f64>() / count as f64;
            (m, var.sqrt())
        };
        TimingStatistics {
            samples: n,
            answer_rate,
            latency,
            jitter,
            miss_rate: if n == 0 { 0.0 } else { 1.0 - answer_rate },
            miss_counter: self.miss_counter,
            consecutive_misses: self.consecutive_misses,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 0.002;

    #[test]
    fn statistics_of_a_known_window() {
        let mut t = Timing::new(4);
        for a in [Some(0.0004), None, Some(0.0002), Some(0.0006), None] {
            t.record(a);
        }
        // Window holds the last four: None, 0.2 ms, 0.6 ms, None.
        let s = t.statistics();
        assert_eq!(s.samples, 4);
        assert_eq!(s.answer_rate, 0.5);
        assert_eq!(s.miss_rate, 0.5);
        assert!((s.latency - 0.0004).abs() < 1e-15);
        assert!((s.jitter - 0.0002).abs() < 1e-15);
        assert_eq!(s.miss_counter, 2);
        assert_eq!(s.consecutive_misses, 1);
    }

    #[test]
    fn quality_levels_from_timing() {
        let th = QualityThresholds::default();
        let grade = |answers: &[Option<f64>]| {
            let mut t = Timing::new(100);
            answers.iter().for_each(|a| t.record(*a));
            t.statistics().quality(&th, T)
        };
        assert_eq!(grade(&[Some(0.0003); 5]), Quality::Unacceptable); // too few samples
        assert_eq!(grade(&[Some(0.0003); 100]), Quality::Perfect);
        assert_eq!(grade(&[Some(0.0008); 100]), Quality::Ok); // latency 0.4 T
        assert_eq!(grade(&[Some(0.0015); 100]), Quality::Bad); // latency 0.75 T
        assert_eq!(grade(&[Some(0.0019); 100]), Quality::Unacceptable);
        let mut some_missing = vec![Some(0.0003); 100];
        some_missing[10..13].fill(None); // 97 % answered, runs of at most 3
        assert_eq!(grade(&some_missing), Quality::Ok);
        some_missing.push(None);
        some_missing.push(None);
        some_missing.push(None); // a run of three at the end exceeds the allowed two
        assert_eq!(grade(&some_missing), Quality::Unacceptable);
        let jittery: Vec<_> = (0..100)
            .map(|i| Some(if i % 2 == 0 { 0.0001 } else { 0.0005 }))
            .collect(); // mean 0.3 ms (0.15 T), jitter 0.2 ms (0.1 T)
        assert_eq!(grade(&jittery), Quality::Ok);
    }

    #[test]
    fn default_thresholds_validate_and_bad_ones_do_not() {
        assert!(QualityThresholds::default().validate().is_ok());
        let mut t = QualityThresholds::default();
        t.ok.min_answer_rate = 0.999;
        assert!(t.validate().is_err());
        let mut t = QualityThresholds::default();
        t.bad.max_jitter_cycles = f64::NAN;
        assert!(t.validate().is_err());
    }
}
