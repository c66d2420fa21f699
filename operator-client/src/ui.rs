//! The terminal: the live view at 10 Hz with keyboard control, or a status line per second.
//!
//! Keys (presses; terminals do not report releases): arrows or WASD step the keyboard stick's
//! velocity, `x` or `0` stops it, space toggles its deadman, `q`, Esc or Ctrl-C quit. Without a
//! keyboard stick (joystick, script, replay) only quitting does anything.
//!
//! Contract: [`key_action`] is the pure key map; [`run_terminal`] owns the terminal (raw mode,
//! alternate screen, restored on exit and on panic) until quit or until `done` is set.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ratatui::crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use crate::mapping::StickKey;
use crate::render::render;
use crate::source::SharedKeyboard;
use crate::view::ViewModel;

/// What a key does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UiAction {
    Quit,
    Stick(StickKey),
}

/// The key map of the module docs.
pub fn key_action(key: &KeyEvent) -> Option<UiAction> {
    if key.kind != KeyEventKind::Press {
        return None;
    }
    let stick = |k| Some(UiAction::Stick(k));
    match key.code {
        KeyCode::Char('c') if key.modifiers.contains(KeyModifiers::CONTROL) => Some(UiAction::Quit),
        KeyCode::Char('q') | KeyCode::Esc => Some(UiAction::Quit),
        KeyCode::Left | KeyCode::Char('a') => stick(StickKey::Left),
        KeyCode::Right | KeyCode::Char('d') => stick(StickKey::Right),
        KeyCode::Up | KeyCode::Char('w') => stick(StickKey::Up),
        KeyCode::Down | KeyCode::Char('s') => stick(StickKey::Down),
        KeyCode::Char('x') | KeyCode::Char('0') => stick(StickKey::Stop),
        KeyCode::Char(' ') => stick(StickKey::Deadman),
        _ => None,
    }
}

/// Whether a live view can run here.
pub fn terminal_available() -> bool {
    std::io::stdout().is_terminal() && std::io::stdin().is_terminal()
}

/// Runs the live view until quit (returns true) or until `done` is set (returns false).
pub fn run_terminal(
    view: Arc<Mutex<ViewModel>>,
    keyboard: Option<SharedKeyboard>,
    done: Arc<AtomicBool>,
) -> std::io::Result<bool> {
    let mut terminal = ratatui::try_init()?;
    let result = (|| -> std::io::Result<bool> {
        loop {
            if done.load(Ordering::Relaxed) {
                return Ok(false);
            }
            let snapshot = view
                .lock()
                .map_err(|_| std::io::Error::other("view model poisoned"))?
                .clone();
            terminal.draw(|f| render(f, &snapshot, proto::net::now_s(), keyboard.is_some()))?;
            if event::poll(Duration::from_millis(100))? {
                if let Event::Key(key) = event::read()? {
                    match key_action(&key) {
                        Some(UiAction::Quit) => return Ok(true),
                        Some(UiAction::Stick(k)) => {
                            if let Some(stick) = &keyboard {
                                if let Ok(mut s) = stick.lock() {
                                    s.press(k);
                                }
                            }
                        }
                        None => {}
                    }
                }
            }
        }
    })();
    ratatui::restore();
    result
}

/// Prints the status line once a second until `done` is set.
pub async fn run_headless(view: Arc<Mutex<ViewModel>>, done: Arc<AtomicBool>) {
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    tick.tick().await;
    while !done.load(Ordering::Relaxed) {
        tokio::select! {
            _ = tick.tick() => {}
            _ = tokio::time::sleep(Duration::from_millis(50)) => continue,
        }
        if let Ok(vm) = view.lock() {
            println!("{}", vm.status_line(proto::net::now_s()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn press(code: KeyCode) -> KeyEvent {
        KeyEvent::new(code, KeyModifiers::NONE)
    }

    #[test]
    fn keys_map_to_stick_steps_deadman_and_quit() {
        assert_eq!(
            key_action(&press(KeyCode::Char('w'))),
            Some(UiAction::Stick(StickKey::Up))
        );
        assert_eq!(
            key_action(&press(KeyCode::Left)),
            Some(UiAction::Stick(StickKey::Left))
        );
        assert_eq!(
            key_action(&press(KeyCode::Char(' '))),
            Some(UiAction::Stick(StickKey::Deadman))
        );
        assert_eq!(key_action(&press(KeyCode::Char('q'))), Some(UiAction::Quit));
        assert_eq!(
            key_action(&KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL)),
            Some(UiAction::Quit)
        );
        let mut release = press(KeyCode::Up);
        release.kind = KeyEventKind::Release;
        assert_eq!(key_action(&release), None);
    }
}
