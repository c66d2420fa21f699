//! A real gamepad or joystick through gilrs, read on its own thread.
//!
//! The device's axes are read in gilrs' standard order [`AXIS_NAMES`] (index 0 = `left-x`, …;
//! gilrs maps a plain joystick's X/Y/Z/RX/RY/RZ to these, so a two-axis flight stick such as
//! the Thrustmaster T-Flight HOTAS X gives its stick on `left-x`/`left-y`, up positive) and its
//! buttons as bits in the order [`BUTTON_NAMES`] (bit 0 = `south`, the trigger of most
//! sticks). The thread keeps the newest reading, mapped by a [`StickMapping`], in a shared
//! [`Command`] that a rate source samples. If the device disconnects the command becomes zero
//! with the deadman released.
//!
//! Contract: [`open_device`] fails with a clear message, and the binary exits non-zero, when
//! gilrs cannot run on the platform or sees no device within the wait.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use gilrs::{Axis, Button, Gilrs};

use crate::mapping::StickMapping;
use crate::source::Command;

/// Axes in the order they are indexed and recorded.
pub const AXES: [Axis; 8] = [
    Axis::LeftStickX,
    Axis::LeftStickY,
    Axis::LeftZ,
    Axis::RightStickX,
    Axis::RightStickY,
    Axis::RightZ,
    Axis::DPadX,
    Axis::DPadY,
];
/// Names of [`AXES`] on the command line.
pub const AXIS_NAMES: [&str; 8] = [
    "left-x", "left-y", "left-z", "right-x", "right-y", "right-z", "dpad-x", "dpad-y",
];
/// Buttons in bit order.
pub const BUTTONS: [Button; 19] = [
    Button::South,
    Button::East,
    Button::North,
    Button::West,
    Button::C,
    Button::Z,
    Button::LeftTrigger,
    Button::LeftTrigger2,
    Button::RightTrigger,
    Button::RightTrigger2,
    Button::Select,
    Button::Start,
    Button::Mode,
    Button::LeftThumb,
    Button::RightThumb,
    Button::DPadUp,
    Button::DPadDown,
    Button::DPadLeft,
    Button::DPadRight,
];
/// Names of [`BUTTONS`] on the command line.
pub const BUTTON_NAMES: [&str; 19] = [
    "south",
    "east",
    "north",
    "west",
    "c",
    "z",
    "lt",
    "lt2",
    "rt",
    "rt2",
    "select",
    "start",
    "mode",
    "lthumb",
    "rthumb",
    "dpad-up",
    "dpad-down",
    "dpad-left",
    "dpad-right",
];

/// An axis by name or index.
pub fn parse_axis(s: &str) -> Result<usize, String> {
    AXIS_NAMES
        .iter()
        .position(|n| *n == s)
        .or_else(|| s.parse::<usize>().ok().filter(|&i| i < AXES.len()))
        .ok_or_else(|| format!("axis `{s}` is not one of {} or 0-7", AXIS_NAMES.join(", ")))
}

/// A deadman button by name or bit, or `none` (always enabled).
pub fn parse_button(s: &str) -> Result<Option<u32>, String> {
    if s == "none" {
        return Ok(None);
    }
    BUTTON_NAMES
        .iter()
        .position(|n| *n == s)
        .or_else(|| s.parse::<usize>().ok().filter(|&i| i < BUTTONS.len()))
        .map(|i| Some(i as u32))
        .ok_or_else(|| {
            format!(
                "button `{s}` is not none, one of {} or 0-18",
                BUTTON_NAMES.join(", ")
            )
        })
}

fn no_device_message(wait: Duration) -> String {
    format!(
        "no joystick or gamepad found (waited {:.1} s). Plug one in, check that /dev/input/event* \
         is readable by this user (group `input`), or use `operator-client keyboard`",
        wait.as_secs_f64()
    )
}

/// A running device reader.
pub struct Device {
    /// The newest mapped reading.
    pub latest: Arc<Mutex<Command>>,
    /// The device's name.
    pub name: String,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for Device {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Names of the connected devices (for `--list`).
pub fn list_devices(wait: Duration) -> Result<Vec<String>, String> {
    let mut gilrs = new_gilrs()?;
    pump_until_connected(&mut gilrs, wait);
    Ok(gilrs
        .gamepads()
        .map(|(_, g)| g.name().to_string())
        .collect())
}

fn new_gilrs() -> Result<Gilrs, String> {
    match Gilrs::new() {
        Ok(g) => Ok(g),
        Err(gilrs::Error::NotImplemented(_)) => {
            Err("gilrs does not support joysticks on this platform".into())
        }
        Err(e) => Err(format!("cannot read input devices: {e}")),
    }
}

fn pump_until_connected(gilrs: &mut Gilrs, wait: Duration) {
    let deadline = Instant::now() + wait;
    while gilrs.gamepads().next().is_none() && Instant::now() < deadline {
        let _ = gilrs.next_event_blocking(Some(Duration::from_millis(20)));
    }
}

/// Reads the `index`-th connected device (0 = the first) on a thread, mapped by `mapping`;
/// waits up to `wait` for one to appear.
pub fn open_device(index: usize, mapping: StickMapping, wait: Duration) -> Result<Device, String> {
    mapping.validate().map_err(|e| e.to_string())?;
    let latest = Arc::new(Mutex::new(Command::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel::<Result<String, String>>();
    let (latest_in, stop_in) = (latest.clone(), stop.clone());
    let thread = std::thread::Builder::new()
        .name("joystick".into())
        .spawn(move || {
            // Gilrs is not Send on every platform: it lives on this thread only.
            let mut gilrs = match new_gilrs() {
                Ok(g) => g,
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            pump_until_connected(&mut gilrs, wait);
            let Some((id, name)) = gilrs
                .gamepads()
                .nth(index)
                .map(|(id, g)| (id, g.name().to_string()))
            else {
                let found = gilrs.gamepads().count();
                let msg = if found == 0 {
                    no_device_message(wait)
                } else {
                    format!("device {index} does not exist: {found} connected (see --list)")
                };
                let _ = ready_tx.send(Err(msg));
                return;
            };
            let _ = ready_tx.send(Ok(name));
            while !stop_in.load(Ordering::Relaxed) {
                while gilrs
                    .next_event_blocking(Some(Duration::from_millis(10)))
                    .is_some()
                {}
                let pad = gilrs.gamepad(id);
                let command = if pad.is_connected() {
                    let axes: Vec<f32> = AXES.iter().map(|&a| pad.value(a)).collect();
                    let buttons = BUTTONS
                        .iter()
                        .enumerate()
                        .filter(|(_, &b)| pad.is_pressed(b))
                        .fold(0u32, |bits, (i, _)| bits | (1 << i));
                    Command::mapped(mapping.map(&axes, buttons), axes, buttons)
                } else {
                    Command::default()
                };
                if let Ok(mut l) = latest_in.lock() {
                    *l = command;
                }
            }
        })
        .map_err(|e| format!("cannot start the joystick thread: {e}"))?;
    let name = ready_rx
        .recv()
        .map_err(|_| "the joystick thread stopped".to_string())??;
    Ok(Device {
        latest,
        name,
        stop,
        thread: Some(thread),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_and_buttons_parse_by_name_or_index() {
        assert_eq!(parse_axis("left-y"), Ok(1));
        assert_eq!(parse_axis("5"), Ok(5));
        assert!(parse_axis("8").is_err());
        assert!(parse_axis("throttle").is_err());
        assert_eq!(parse_button("south"), Ok(Some(0)));
        assert_eq!(parse_button("rt2"), Ok(Some(9)));
        assert_eq!(parse_button("none"), Ok(None));
        assert!(parse_button("19").is_err());
    }
}
