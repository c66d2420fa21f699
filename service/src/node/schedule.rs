//! When the next cycle is due, from the loop's own times (pure: seconds since the loop started
//! are passed in, no clock is read here).
//!
//! Timer only (`Trigger::Timer`): cycle `k` is due at `k Δ`, `Δ = 1 / rate_hz`, with no drift;
//! a cycle that ends more than a period after the next deadline skips the deadlines it missed
//! and counts them as overruns.
//!
//! Driven by inputs (`Trigger::Samples`): an accepted operator sample makes a cycle due at once
//! (the loop decides what was accepted; this module only sees that an input came), but not
//! before `last + 1 / max_rate_hz`; without input the timer is due `Δ` after the last cycle's
//! start, or `(1 + TIMER_SLACK) Δ` after an input-driven one, so that an operator streaming at
//! the loop rate, with jitter, is not followed by a timer cycle just before each of its
//! samples. A cycle that ends more than a period after it was due counts the periods it
//! overran.

use crate::config::{CycleConfig, Trigger};

/// Extra fraction of a period the timer waits after an input-driven cycle.
pub const TIMER_SLACK: f64 = 0.25;

/// What started a cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cause {
    Timer,
    Input,
}

/// The loop's timetable.
#[derive(Clone, Debug)]
pub struct Schedule {
    trigger: Trigger,
    period: f64,
    min_gap: f64,
    /// Timer mode: the next deadline's index.
    k: u64,
    /// Start time and cause of the last cycle, and when it was due.
    last: Option<(f64, Cause, f64)>,
}

impl Schedule {
    /// A timetable for a loop at `rate_hz` (validated by the configuration: positive, finite).
    pub fn new(rate_hz: f64, cycle: &CycleConfig) -> Self {
        Self {
            trigger: cycle.trigger,
            period: 1.0 / rate_hz,
            min_gap: 1.0 / cycle.max_rate_hz.max(rate_hz),
            k: 0,
            last: None,
        }
    }

    /// Whether inputs start cycles (the shell then wakes the loop on each one).
    pub fn input_driven(&self) -> bool {
        self.trigger == Trigger::Samples
    }

    /// When the timer is next due (s since the loop started).
    pub fn timer_due(&self) -> f64 {
        match (self.trigger, self.last) {
            (Trigger::Timer, _) | (_, None) => self.k as f64 * self.period,
            (Trigger::Samples, Some((at, Cause::Timer, _))) => at + self.period,
            (Trigger::Samples, Some((at, Cause::Input, _))) => {
                at + (1.0 + TIMER_SLACK) * self.period
            }
        }
    }

    /// The earliest an input may start a cycle (s since the loop started).
    pub fn input_earliest(&self) -> f64 {
        self.last.map_or(0.0, |(at, _, _)| at + self.min_gap)
    }

    /// A cycle started at `at` for `cause`, due at `due`.
    pub fn started(&mut self, at: f64, cause: Cause, due: f64) {
        self.last = Some((at, cause, due));
    }

    /// The cycle that started last ended at `at`: the overruns it caused.
    pub fn finished(&mut self, at: f64) -> u64 {
        match self.trigger {
            Trigger::Timer => {
                self.k += 1;
                let late = at - self.k as f64 * self.period;
                if late > self.period {
                    let skipped = (late / self.period).floor() as u64;
                    self.k += skipped;
                    skipped
                } else {
                    0
                }
            }
            Trigger::Samples => {
                let due = self.last.map_or(at, |(_, _, due)| due);
                let late = at - due;
                if late > self.period {
                    (late / self.period).floor() as u64
                } else {
                    0
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(trigger: Trigger) -> CycleConfig {
        CycleConfig {
            trigger,
            max_rate_hz: 1000.0,
        }
    }

    #[test]
    fn the_timer_keeps_absolute_deadlines_and_skips_what_it_missed() {
        let mut s = Schedule::new(50.0, &cfg(Trigger::Timer));
        assert!(!s.input_driven());
        assert_eq!(s.timer_due(), 0.0);
        s.started(0.0, Cause::Timer, 0.0);
        assert_eq!(s.finished(0.005), 0);
        assert!((s.timer_due() - 0.02).abs() < 1e-12);
        // A cycle ending 50 ms late past its next deadline skips two.
        s.started(0.02, Cause::Timer, 0.02);
        assert_eq!(s.finished(0.04 + 0.05), 2);
        assert!((s.timer_due() - 0.08).abs() < 1e-12);
    }

    #[test]
    fn inputs_start_cycles_at_once_within_the_flood_bound() {
        let mut s = Schedule::new(50.0, &cfg(Trigger::Samples));
        assert!(s.input_driven());
        s.started(0.0, Cause::Timer, 0.0);
        assert_eq!(s.finished(0.0004), 0);
        assert!((s.input_earliest() - 0.001).abs() < 1e-12);
        assert!((s.timer_due() - 0.02).abs() < 1e-12);
        s.started(0.0035, Cause::Input, 0.0035);
        assert_eq!(s.finished(0.004), 0);
        // After an input-driven cycle the timer waits a quarter period longer.
        assert!((s.timer_due() - (0.0035 + 0.025)).abs() < 1e-12);
        // Then, with no input, the configured rate.
        s.started(0.0285, Cause::Timer, 0.0285);
        assert_eq!(s.finished(0.029), 0);
        assert!((s.timer_due() - 0.0485).abs() < 1e-12);
    }

    #[test]
    fn an_input_driven_cycle_that_overruns_is_counted() {
        let mut s = Schedule::new(500.0, &cfg(Trigger::Samples));
        s.started(1.0, Cause::Input, 1.0);
        assert_eq!(s.finished(1.0015), 0);
        s.started(1.002, Cause::Input, 1.002);
        assert_eq!(s.finished(1.002 + 0.0065), 3);
    }
}
