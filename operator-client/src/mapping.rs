//! From raw device axes to a board velocity: axis selection, inversion, dead band, scale and
//! the deadman.
//!
//! A device reports axes `a_i ∈ [−1, 1]` and a button bit field. The commanded board velocity is
//!
//! ```text
//! u_d = s · D_δ(σ_d · clamp(a_{i_d}, −1, 1))     d ∈ {x1, x2}, σ_d = −1 if axis d is inverted
//! D_δ(a) = sign(a) · (|a| − δ) / (1 − δ)  if |a| > δ,  0 otherwise       (dead band δ ∈ [0, 1))
//! u = 0 when the deadman button is configured and not held
//! ```
//!
//! `D_δ` is continuous (it rescales what is left after the dead band, so full deflection is still
//! `s` m/s and leaving the band does not jump); `s` is the speed at full deflection (m/s).
//!
//! Contract: pure. A missing axis (index past the device's axes) or a non-finite reading counts
//! as centred, never a panic; [`StickMapping::validate`] refuses a dead band outside `[0, 1)`, a
//! negative or non-finite scale, and a deadman bit past 31. [`KeyboardStick`] is the same for an
//! operator without a joystick: keys step the velocity, space toggles the deadman.

use std::fmt;

/// One board axis: which device axis drives it, and whether it is inverted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AxisBinding {
    /// Index into the device's axes.
    pub index: usize,
    /// Negate the reading (e.g. a stick whose "up" reads negative).
    pub inverted: bool,
}

/// How a device drives the board.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StickMapping {
    /// Drives board x1.
    pub x: AxisBinding,
    /// Drives board x2.
    pub y: AxisBinding,
    /// Dead band `δ ∈ [0, 1)` on each axis, in raw units.
    pub dead_band: f64,
    /// Board speed at full deflection `s` (m/s).
    pub scale_mps: f64,
    /// Button bit that must be held for a non-zero command; `None`: always enabled.
    pub deadman_button: Option<u32>,
}

impl Default for StickMapping {
    /// Axis 0 → x1, axis 1 → x2, 5 % dead band, 0.3 m/s at full deflection, button 0 as deadman.
    fn default() -> Self {
        Self {
            x: AxisBinding {
                index: 0,
                inverted: false,
            },
            y: AxisBinding {
                index: 1,
                inverted: false,
            },
            dead_band: 0.05,
            scale_mps: 0.3,
            deadman_button: Some(0),
        }
    }
}

/// A mapping the client refuses.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MappingError(pub String);

impl fmt::Display for MappingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "stick mapping: {}", self.0)
    }
}

impl std::error::Error for MappingError {}

/// What the mapping makes of one reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MappedCommand {
    /// Board velocity (m/s); zero while the deadman is released.
    pub velocity: [f64; 2],
    /// Whether the deadman is held (true when none is configured).
    pub deadman: bool,
}

/// The continuous dead band `D_δ` of the module docs, on a reading clamped to `[−1, 1]`.
pub fn dead_band(a: f64, delta: f64) -> f64 {
    let a = if a.is_finite() {
        a.clamp(-1.0, 1.0)
    } else {
        0.0
    };
    if a.abs() <= delta {
        0.0
    } else {
        a.signum() * (a.abs() - delta) / (1.0 - delta)
    }
}

impl StickMapping {
    /// Checks the ranges of the module contract.
    pub fn validate(&self) -> Result<(), MappingError> {
        if !(self.dead_band.is_finite() && (0.0..1.0).contains(&self.dead_band)) {
            return Err(MappingError(format!(
                "dead band {} is not in [0, 1)",
                self.dead_band
            )));
        }
        if !(self.scale_mps.is_finite() && self.scale_mps >= 0.0 && self.scale_mps <= 10.0) {
            return Err(MappingError(format!(
                "scale {} m/s is not in [0, 10]",
                self.scale_mps
            )));
        }
        if let Some(bit) = self.deadman_button {
            if bit > 31 {
                return Err(MappingError(format!(
                    "deadman button {bit} does not fit the 32-bit button field"
                )));
            }
        }
        Ok(())
    }

    /// Whether the deadman is held in `buttons`.
    pub fn deadman_held(&self, buttons: u32) -> bool {
        self.deadman_button
            .is_none_or(|bit| buttons & (1u32 << bit) != 0)
    }

    /// The board velocity for raw `axes` and `buttons`.
    pub fn map(&self, axes: &[f32], buttons: u32) -> MappedCommand {
        let axis = |b: AxisBinding| {
            let raw = axes.get(b.index).map_or(0.0, |&a| f64::from(a));
            let raw = if b.inverted { -raw } else { raw };
            self.scale_mps * dead_band(raw, self.dead_band)
        };
        let deadman = self.deadman_held(buttons);
        let velocity = if deadman {
            [axis(self.x), axis(self.y)]
        } else {
            [0.0, 0.0]
        };
        MappedCommand { velocity, deadman }
    }
}

/// A key that drives the keyboard stick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StickKey {
    /// Step the velocity by one step towards −x1, +x1, +x2, −x2.
    Left,
    Right,
    Up,
    Down,
    /// Zero the velocity.
    Stop,
    /// Toggle the deadman.
    Deadman,
}

/// A virtual two-axis stick driven by key presses (terminals report presses, not releases):
/// each press steps one axis by `step_mps`, bounded by `±max_mps`; the deadman starts released.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyboardStick {
    /// Commanded board velocity (m/s), before the deadman.
    pub velocity: [f64; 2],
    /// Whether the deadman is held.
    pub deadman: bool,
    /// Velocity change per key press (m/s).
    pub step_mps: f64,
    /// Largest speed per axis (m/s).
    pub max_mps: f64,
}

impl KeyboardStick {
    /// At rest, deadman released.
    pub fn new(step_mps: f64, max_mps: f64) -> Self {
        Self {
            velocity: [0.0, 0.0],
            deadman: false,
            step_mps,
            max_mps,
        }
    }

    /// Applies one key press.
    pub fn press(&mut self, key: StickKey) {
        let step = |v: &mut f64, d: f64| {
            let next = *v + d * self.step_mps;
            // Snap to zero when a step crosses it, so that opposite presses return to rest.
            *v = if next.abs() < 0.5 * self.step_mps {
                0.0
            } else {
                next.clamp(-self.max_mps, self.max_mps)
            };
        };
        match key {
            StickKey::Left => step(&mut self.velocity[0], -1.0),
            StickKey::Right => step(&mut self.velocity[0], 1.0),
            StickKey::Up => step(&mut self.velocity[1], 1.0),
            StickKey::Down => step(&mut self.velocity[1], -1.0),
            StickKey::Stop => self.velocity = [0.0, 0.0],
            StickKey::Deadman => self.deadman = !self.deadman,
        }
    }

    /// The command now: the velocity while the deadman is held, zero otherwise.
    pub fn command(&self) -> MappedCommand {
        MappedCommand {
            velocity: if self.deadman {
                self.velocity
            } else {
                [0.0, 0.0]
            },
            deadman: self.deadman,
        }
    }

    /// The stick as raw axes in `[−1, 1]` (for the sample's `axes` field).
    pub fn axes(&self) -> [f32; 2] {
        let norm = |v: f64| {
            if self.max_mps > 0.0 {
                (v / self.max_mps).clamp(-1.0, 1.0) as f32
            } else {
                0.0
            }
        };
        [norm(self.velocity[0]), norm(self.velocity[1])]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mapping() -> StickMapping {
        StickMapping {
            dead_band: 0.1,
            scale_mps: 0.2,
            ..StickMapping::default()
        }
    }

    #[test]
    fn the_dead_band_swallows_small_readings_and_is_continuous_outside() {
        let m = mapping();
        for a in [0.0f32, 0.05, -0.08, 0.0999] {
            assert_eq!(m.map(&[a, a], 1).velocity, [0.0, 0.0], "{a}");
        }
        // At the band's edge (as an f32 reading, a hair outside it) the command is nil.
        assert!(m
            .map(&[-0.1, 0.1], 1)
            .velocity
            .iter()
            .all(|v| v.abs() < 1e-8));
        // Just outside the band the command is small (no jump), and it grows linearly.
        let just = m.map(&[0.1001, 0.0], 1).velocity[0];
        assert!(just > 0.0 && just < 1e-4, "{just}");
        let half = m.map(&[0.55, 0.0], 1).velocity[0];
        assert!((half - 0.2 * 0.5).abs() < 1e-6, "{half}");
    }

    #[test]
    fn full_deflection_is_the_scale_and_readings_are_clamped() {
        let m = mapping();
        assert_eq!(m.map(&[1.0, -1.0], 1).velocity, [0.2, -0.2]);
        assert_eq!(m.map(&[7.0, -3.0], 1).velocity, [0.2, -0.2]);
        let fast = StickMapping {
            scale_mps: 0.5,
            ..m
        };
        assert_eq!(fast.map(&[1.0, 0.0], 1).velocity, [0.5, 0.0]);
    }

    #[test]
    fn axes_are_selected_and_inverted() {
        let m = StickMapping {
            x: AxisBinding {
                index: 3,
                inverted: true,
            },
            y: AxisBinding {
                index: 0,
                inverted: false,
            },
            dead_band: 0.0,
            scale_mps: 1.0,
            deadman_button: None,
        };
        let v = m.map(&[0.25, 0.9, 0.9, 0.5], 0).velocity;
        assert_eq!(v, [-0.5, 0.25]);
    }

    #[test]
    fn the_deadman_zeroes_the_command_until_held() {
        let m = StickMapping {
            deadman_button: Some(4),
            ..mapping()
        };
        let released = m.map(&[1.0, 1.0], 0b0_1111);
        assert!(!released.deadman);
        assert_eq!(released.velocity, [0.0, 0.0]);
        let held = m.map(&[1.0, 1.0], 0b1_0000);
        assert!(held.deadman);
        assert_eq!(held.velocity, [0.2, 0.2]);
        let none = StickMapping {
            deadman_button: None,
            ..m
        };
        assert!(none.map(&[1.0, 0.0], 0).deadman);
    }

    #[test]
    fn missing_or_non_finite_axes_read_as_centred() {
        let m = mapping();
        assert_eq!(m.map(&[], 1).velocity, [0.0, 0.0]);
        assert_eq!(m.map(&[f32::NAN, f32::INFINITY], 1).velocity, [0.0, 0.0]);
    }

    #[test]
    fn bad_mappings_are_refused() {
        for bad in [
            StickMapping {
                dead_band: 1.0,
                ..mapping()
            },
            StickMapping {
                dead_band: -0.1,
                ..mapping()
            },
            StickMapping {
                scale_mps: f64::NAN,
                ..mapping()
            },
            StickMapping {
                deadman_button: Some(32),
                ..mapping()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        mapping().validate().unwrap();
    }

    #[test]
    fn the_keyboard_steps_bounds_and_needs_the_deadman() {
        let mut k = KeyboardStick::new(0.05, 0.1);
        k.press(StickKey::Right);
        assert_eq!(k.command().velocity, [0.0, 0.0], "deadman starts released");
        k.press(StickKey::Deadman);
        assert_eq!(k.command().velocity, [0.05, 0.0]);
        for _ in 0..5 {
            k.press(StickKey::Right);
            k.press(StickKey::Down);
        }
        assert_eq!(k.command().velocity, [0.1, -0.1]);
        assert_eq!(k.axes(), [1.0, -1.0]);
        k.press(StickKey::Left);
        k.press(StickKey::Left);
        assert_eq!(
            k.command().velocity[0],
            0.0,
            "opposite presses return to rest"
        );
        k.press(StickKey::Stop);
        assert_eq!(k.command().velocity, [0.0, 0.0]);
        k.press(StickKey::Up);
        k.press(StickKey::Deadman);
        assert_eq!(k.command().velocity, [0.0, 0.0]);
        assert!(!k.command().deadman);
    }
}
