//! The demo's progress line on stderr: on a terminal one line rewritten in place (`\r`) five
//! times a second; otherwise (a pipe, a log, CI) one plain line every 5 s.
//!
//! The text is a pure function of the elapsed time and the newest `ControllerStatus`
//! ([`line`]); only [`Progress`] writes.

use std::io::{IsTerminal, Write};
use std::time::Duration;

use proto::v1;

/// Whether and how to show progress.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProgressMode {
    /// Rewritten line on a terminal, a line every 5 s otherwise.
    Auto,
    /// Nothing.
    Off,
}

/// Period of the rewritten line.
const TTY_PERIOD: Duration = Duration::from_millis(200);
/// Period of plain lines.
const PLAIN_PERIOD_S: f64 = 5.0;

/// The mode's name as `status_json` spells it (the one definition is the controller's).
pub use crate::controller::mode_name;

/// One progress line: elapsed/total, mode, chosen skill and its probability, plans, rejected.
pub fn line(elapsed_s: f64, total_s: f64, s: &v1::ControllerStatus) -> String {
    let skill = if s.chosen_skill.is_empty() {
        "-".to_owned()
    } else {
        let p = s
            .skills
            .iter()
            .find(|k| k.skill == s.chosen_skill)
            .map_or(f64::NAN, |k| k.probability);
        format!("{} {:.0} %", s.chosen_skill, 100.0 * p)
    };
    let rejected: u64 = s.rejections.iter().map(|r| r.count).sum();
    let plans = s.header.as_ref().map_or(0, |h| h.seq);
    format!(
        "demo {:>5.1}/{:.0} s | {:<20} | skill {:<14} | plans {:>5} | rejected {}",
        elapsed_s.min(total_s),
        total_s,
        mode_name(s.mode),
        skill,
        plans,
        rejected
    )
}

/// Writes progress lines.
pub struct Progress {
    mode: ProgressMode,
    tty: bool,
    total_s: f64,
    next_plain_s: f64,
    width: usize,
}

impl Progress {
    pub fn new(mode: ProgressMode, total_s: f64) -> Self {
        Self {
            mode,
            tty: std::io::stderr().is_terminal(),
            total_s,
            next_plain_s: 0.0,
            width: 0,
        }
    }

    /// How often to call [`Progress::update`].
    pub fn period(&self) -> Duration {
        TTY_PERIOD
    }

    /// Shows the state at `elapsed_s`.
    pub fn update(&mut self, elapsed_s: f64, status: &v1::ControllerStatus) {
        if self.mode == ProgressMode::Off {
            return;
        }
        let text = line(elapsed_s, self.total_s, status);
        let mut err = std::io::stderr().lock();
        if self.tty {
            let pad = self.width.saturating_sub(text.len());
            let _ = write!(err, "\r{text}{}", " ".repeat(pad));
            let _ = err.flush();
            self.width = text.len();
        } else if elapsed_s >= self.next_plain_s {
            let _ = writeln!(err, "{text}");
            self.next_plain_s += PLAIN_PERIOD_S;
        }
    }

    /// Ends the rewritten line.
    pub fn finish(&mut self) {
        if self.mode != ProgressMode::Off && self.tty && self.width > 0 {
            let _ = writeln!(std::io::stderr());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_names_mode_skill_probability_plans_and_rejections() {
        let status = v1::ControllerStatus {
            header: Some(v1::Header {
                stamp_s: 1.0,
                seq: 812,
                sender: "service".into(),
            }),
            mode: v1::Mode::Shared as i32,
            chosen_skill: "wave".into(),
            skills: vec![v1::SkillProbability {
                skill: "wave".into(),
                probability: 0.93,
                ..Default::default()
            }],
            rejections: vec![v1::Rejection {
                reason: "joystick/stale".into(),
                count: 2,
            }],
            ..Default::default()
        };
        let l = line(16.26, 40.0, &status);
        assert!(l.starts_with("demo  16.3/40 s | shared"), "{l}");
        assert!(l.contains("skill wave 93 %"), "{l}");
        assert!(l.contains("plans   812"), "{l}");
        assert!(l.ends_with("rejected 2"), "{l}");
        let idle = line(50.0, 40.0, &v1::ControllerStatus::default());
        assert!(
            idle.contains("40.0/40 s") && idle.contains("skill -"),
            "{idle}"
        );
    }
}
