//! The cycle clock: the controller cycles a measurement stands for, from its `sendSeqCount`
//! (`n_k`, mod 2¹⁶: 0 a duplicate, above 2¹⁵ an older one), and the robot time `t_k` of the
//! cycle, phase-locked to the receive times (see [`super`]).
//!
//! Contract: lost, duplicated and reordered measurements are counted; more than
//! [`MAX_CATCH_UP`] cycles lost, or a silence longer than the link timeout, is a link loss
//! and the clock starts afresh; a non-finite time never becomes the clock.

use super::BridgeCore;
use crate::fri::Measurement;

/// Most controller cycles caught up after lost measurements (more is a link problem).
const MAX_CATCH_UP: u16 = 10;

impl BridgeCore {
    /// The controller's cycle time: its `desiredCmdSampleTime` where that is in range, else the
    /// configured one.
    pub(super) fn cycle_time_of(&self, m: &Measurement) -> f64 {
        let period = f64::from(m.intf.desired_cmd_sample_time);
        if (0.001..=0.1).contains(&period) {
            period
        } else {
            self.config.safety.cycle_time
        }
    }

    /// A measurement arrived at robot time `now_r`: after a silence (or at a non-finite time)
    /// the link was lost.
    pub(super) fn note_receipt(&mut self, now_r: f64) {
        let silent = self
            .last_rx
            .is_some_and(|t| now_r - t > self.config.link_timeout_s || (now_r - t).is_nan());
        if silent || !now_r.is_finite() {
            self.link_lost();
        }
        self.last_rx = now_r.is_finite().then_some(now_r);
        self.status.counters.measurements += 1;
    }

    /// The controller cycles since the last measurement, from its counter `seq` (0 for a
    /// duplicate or an older one), at most [`MAX_CATCH_UP`].
    pub(super) fn cycles_since_last(&mut self, seq: u16) -> u16 {
        let cycles = match self.last_seq {
            None => 1,
            Some(last) => match seq.wrapping_sub(last) {
                0 => {
                    self.status.counters.duplicates += 1;
                    0
                }
                n if n > 0x8000 => {
                    self.status.counters.reordered += 1;
                    0
                }
                n => {
                    self.status.counters.lost_measurements += u64::from(n - 1);
                    n
                }
            },
        };
        if cycles > MAX_CATCH_UP {
            // Too many cycles lost to catch up smoothly: start afresh.
            self.link_lost();
        }
        if cycles > 0 {
            self.last_seq = Some(seq);
        }
        cycles.min(MAX_CATCH_UP)
    }

    /// The cycle clock (see the module docs).
    pub(super) fn advance_clock(&mut self, cycles: u16, period: f64, now_r: f64) -> f64 {
        let predicted = self.clock.map(|t| t + f64::from(cycles) * period);
        let t = match predicted {
            Some(p) if cycles == 0 => p,
            Some(p) if (now_r - p).abs() <= self.config.clock_resync_s => {
                p + self.config.clock_gain * (now_r - p)
            }
            _ => now_r,
        };
        if t.is_finite() {
            self.clock = Some(t);
        }
        t
    }
}
