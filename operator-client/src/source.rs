//! Where the operator's commands come from: a schedule of sample times and the command at each.
//!
//! A source answers two questions, in stream time `t` (seconds since the stream started):
//! when is the next sample due (`next_due`), and what is the command then (`command_at`).
//! Rate sources (joystick, keyboard, simulated operator) are due on the grid `t_k = k / R`,
//! skipping grid points that have already passed (a late control sample is worth less than the
//! next fresh one); a replay is due at the recorded times, in order, none skipped.
//!
//! Contract: sources are deterministic functions of their inputs and the times asked (the
//! shared-state sources return whatever the device thread or the keyboard put there last);
//! times asked never decrease. They do no I/O and read no clock.

use std::sync::{Arc, Mutex};

use crate::mapping::{KeyboardStick, MappedCommand};

/// One command, as it goes on the wire.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Command {
    /// Board velocity (m/s), after mapping.
    pub velocity: [f64; 2],
    /// Raw axes in `[−1, 1]`.
    pub axes: Vec<f32>,
    /// Button bit field.
    pub buttons: u32,
    /// Whether the deadman is held.
    pub deadman: bool,
}

impl Command {
    /// A command from a mapped reading and the raw reading it came from.
    pub fn mapped(mapped: MappedCommand, axes: Vec<f32>, buttons: u32) -> Self {
        Self {
            velocity: mapped.velocity,
            axes,
            buttons,
            deadman: mapped.deadman,
        }
    }
}

/// Why a source cannot go on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourceError(pub String);

impl std::fmt::Display for SourceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SourceError {}

/// A stream of operator commands (see the module docs).
pub trait CommandSource: Send {
    /// Stream time of the next sample, given the stream time `now`; `None` when the source is
    /// done. Never earlier than the previous due time.
    fn next_due(&mut self, now: f64) -> Option<f64>;
    /// The command at the due time `t` just returned by [`CommandSource::next_due`].
    fn command_at(&mut self, t: f64) -> Result<Command, SourceError>;
    /// A short name for status lines ("script wave+cycloid novice", "joystick ...").
    fn label(&self) -> String;
    /// Due times passed over so far because the stream was late for them (a rate source skips
    /// them rather than send a burst of stale samples).
    fn skipped(&self) -> u64 {
        0
    }
}

/// The fixed-rate schedule of rate sources, with an optional end.
#[derive(Clone, Debug, PartialEq)]
pub struct RateSchedule {
    rate_hz: f64,
    duration_s: Option<f64>,
    next_k: u64,
    skipped: u64,
}

impl RateSchedule {
    /// Samples at `rate_hz` (must be in (0, 10 kHz]), for `duration_s` if given.
    pub fn new(rate_hz: f64, duration_s: Option<f64>) -> Result<Self, SourceError> {
        if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 10_000.0) {
            return Err(SourceError(format!(
                "rate {rate_hz} Hz is not in (0, 10000]"
            )));
        }
        if let Some(d) = duration_s {
            if !(d.is_finite() && d >= 0.0) {
                return Err(SourceError(format!("duration {d} s is not a time")));
            }
        }
        Ok(Self {
            rate_hz,
            duration_s,
            next_k: 0,
            skipped: 0,
        })
    }

    /// The sample rate (Hz).
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// The next grid time at or after `now` (at least one grid step after the last one).
    pub fn next_due(&mut self, now: f64) -> Option<f64> {
        // The small slack keeps a grid time computed as `k / R` from rounding up to `k + 1`.
        let k_now = (now.max(0.0) * self.rate_hz - 1e-9).ceil().max(0.0) as u64;
        let k = self.next_k.max(k_now);
        let t = k as f64 / self.rate_hz;
        if self.duration_s.is_some_and(|d| t > d + 1e-9) {
            return None;
        }
        self.skipped += k - self.next_k;
        self.next_k = k + 1;
        Some(t)
    }

    /// Grid times passed over so far because `now` was already past them.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

/// A command shared with another thread (a device reader or the keyboard), sampled at a rate.
pub struct SharedSource {
    schedule: RateSchedule,
    latest: Arc<Mutex<Command>>,
    label: String,
}

impl SharedSource {
    /// Samples whatever is in `latest` at the schedule's times.
    pub fn new(schedule: RateSchedule, latest: Arc<Mutex<Command>>, label: String) -> Self {
        Self {
            schedule,
            latest,
            label,
        }
    }
}

impl CommandSource for SharedSource {
    fn next_due(&mut self, now: f64) -> Option<f64> {
        self.schedule.next_due(now)
    }

    fn command_at(&mut self, _t: f64) -> Result<Command, SourceError> {
        let guard = self
            .latest
            .lock()
            .map_err(|_| SourceError("the input thread panicked".into()))?;
        Ok(guard.clone())
    }

    fn label(&self) -> String {
        self.label.clone()
    }

    fn skipped(&self) -> u64 {
        self.schedule.skipped()
    }
}

/// The keyboard stick shared between the terminal view (which presses keys) and the stream.
pub type SharedKeyboard = Arc<Mutex<KeyboardStick>>;

/// Samples a [`KeyboardStick`] at a rate.
pub struct KeyboardSource {
    schedule: RateSchedule,
    stick: SharedKeyboard,
}

impl KeyboardSource {
    /// Samples `stick` at the schedule's times.
    pub fn new(schedule: RateSchedule, stick: SharedKeyboard) -> Self {
        Self { schedule, stick }
    }
}

impl CommandSource for KeyboardSource {
    fn next_due(&mut self, now: f64) -> Option<f64> {
        self.schedule.next_due(now)
    }

    fn command_at(&mut self, _t: f64) -> Result<Command, SourceError> {
        let stick = *self
            .stick
            .lock()
            .map_err(|_| SourceError("the keyboard thread panicked".into()))?;
        let buttons = u32::from(stick.deadman);
        Ok(Command::mapped(
            stick.command(),
            stick.axes().to_vec(),
            buttons,
        ))
    }

    fn label(&self) -> String {
        "keyboard".into()
    }

    fn skipped(&self) -> u64 {
        self.schedule.skipped()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_schedule_skips_passed_grid_points_and_ends() {
        let mut s = RateSchedule::new(50.0, Some(0.1)).unwrap();
        assert_eq!(s.next_due(0.0), Some(0.0));
        assert_eq!(s.next_due(0.0), Some(0.02));
        // Late: the loop woke at 0.071, the next due point is 0.08 (0.04..0.06 are skipped).
        assert_eq!(s.next_due(0.071), Some(0.08));
        assert_eq!(s.skipped(), 2);
        assert_eq!(s.next_due(0.08), Some(0.1));
        assert_eq!(s.skipped(), 2);
        assert_eq!(s.next_due(0.1), None);
        assert!(RateSchedule::new(0.0, None).is_err());
        assert!(RateSchedule::new(50.0, Some(f64::NAN)).is_err());
    }

    #[test]
    fn the_keyboard_source_reports_the_stick() {
        let stick = Arc::new(Mutex::new(KeyboardStick::new(0.1, 0.2)));
        let mut src = KeyboardSource::new(RateSchedule::new(10.0, None).unwrap(), stick.clone());
        let t = src.next_due(0.0).unwrap();
        assert_eq!(src.command_at(t).unwrap().velocity, [0.0, 0.0]);
        {
            let mut k = stick.lock().unwrap();
            k.press(crate::mapping::StickKey::Deadman);
            k.press(crate::mapping::StickKey::Up);
        }
        let t = src.next_due(0.1).unwrap();
        let c = src.command_at(t).unwrap();
        assert_eq!(c.velocity, [0.0, 0.1]);
        assert!(c.deadman);
        assert_eq!(c.buttons, 1);
        assert_eq!(c.axes, vec![0.0, 0.5]);
    }
}
