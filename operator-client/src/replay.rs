//! Replaying recorded operator samples with their original timing.
//!
//! A recording is a list of samples `(τ_i, c_i)` with non-decreasing times; the replay publishes
//! `c_i` at stream time `τ_i − τ_0` (re-stamped with the current clock and a fresh sequence
//! number), so the gaps between samples are the recorded ones. Two formats:
//!
//! **CSV**, with a header row; columns by name, in any order, others ignored:
//!
//! | column | meaning | required |
//! |---|---|---|
//! | `t_s` | sample time (s, any epoch) | yes |
//! | `vx`, `vy` | commanded board velocity (m/s) | yes |
//! | `deadman` | `1`/`0` or `true`/`false` | no (held) |
//! | `buttons` | button bit field | no (`1` if the deadman is held, else `0`) |
//! | `axis0`, `axis1`, … | raw axes in `[−1, 1]` | no (none) |
//!
//! **MCAP** recordings of the service: the `skillctl.v1.JoystickSample` messages of one channel
//! `skillctl/<robot>/joystick` (which robot is chosen when the file has several), of one sender
//! (chosen when several operators are recorded), timed by the operator's own `header.stamp_s`
//! (the original publication times, free of the network's jitter), sorted by it, duplicate
//! sequence numbers dropped.
//!
//! Contract: loading validates everything (finite times, non-decreasing in CSV, at most
//! [`MAX_RECORDING_S`] after the first, finite velocities within ±10 m/s, axes within
//! `[−1, 1]`) and says which row or message is wrong.

use std::collections::BTreeSet;
use std::path::Path;

use proto::keys::{RobotKeys, Stream};
use proto::v1::JoystickSample;

use crate::source::{Command, CommandSource, SourceError};

/// Largest speed a recorded sample may command (m/s).
const MAX_RECORDED_SPEED: f64 = 10.0;

/// Longest recording replayed (s after its first sample): a week, far beyond any session, and
/// well within what the stream's clock can wait for.
pub const MAX_RECORDING_S: f64 = 7.0 * 86_400.0;

/// Refuses a sample time `t` (s after the first) beyond [`MAX_RECORDING_S`], naming `what`.
fn check_span(t: f64, what: &str) -> Result<(), SourceError> {
    if t <= MAX_RECORDING_S {
        return Ok(());
    }
    Err(SourceError(format!(
        "{what}: {t} s after the first sample, longer than any recording replayed ({MAX_RECORDING_S} s)"
    )))
}

/// One recorded sample.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedSample {
    /// Time relative to the recording's first sample (s).
    pub t: f64,
    /// The command.
    pub command: Command,
}

/// Which samples of an MCAP recording to replay.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct McapSelection {
    /// Robot id of the channel (`None`: the only one in the file).
    pub robot: Option<String>,
    /// Sender (`None`: the only one on the channel).
    pub sender: Option<String>,
}

fn err(msg: impl Into<String>) -> SourceError {
    SourceError(msg.into())
}

fn check_command(c: &Command, what: &str) -> Result<(), SourceError> {
    for v in c.velocity {
        if !(v.is_finite() && v.abs() <= MAX_RECORDED_SPEED) {
            return Err(err(format!("{what}: velocity {v} m/s is not a speed")));
        }
    }
    if let Some(a) = c
        .axes
        .iter()
        .find(|a| !(a.is_finite() && (-1.0..=1.0).contains(*a)))
    {
        return Err(err(format!("{what}: axis reading {a} is not in [-1, 1]")));
    }
    Ok(())
}

fn parse_bool(s: &str) -> Option<bool> {
    match s.trim() {
        "1" | "true" | "TRUE" | "True" => Some(true),
        "0" | "false" | "FALSE" | "False" => Some(false),
        _ => None,
    }
}

/// Loads a CSV recording (columns in the module docs).
pub fn load_csv<R: std::io::Read>(reader: R) -> Result<Vec<RecordedSample>, SourceError> {
    let mut csv = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(reader);
    let headers = csv
        .headers()
        .map_err(|e| err(format!("CSV header: {e}")))?
        .clone();
    let column = |name: &str| headers.iter().position(|h| h == name);
    let need = |name: &str| {
        column(name).ok_or_else(|| err(format!("CSV has no `{name}` column (needs t_s, vx, vy)")))
    };
    let (ct, cx, cy) = (need("t_s")?, need("vx")?, need("vy")?);
    let cdeadman = column("deadman");
    let cbuttons = column("buttons");
    let mut axis_columns = Vec::new();
    while let Some(c) = column(&format!("axis{}", axis_columns.len())) {
        axis_columns.push(c);
    }

    let mut samples: Vec<RecordedSample> = Vec::new();
    let mut t0 = None;
    for (i, record) in csv.records().enumerate() {
        let row = i + 2; // 1-based, after the header
        let record = record.map_err(|e| err(format!("CSV row {row}: {e}")))?;
        let field = |c: usize| record.get(c).unwrap_or("");
        let number = |c: usize| -> Result<f64, SourceError> {
            field(c).parse::<f64>().map_err(|_| {
                err(format!(
                    "CSV row {row}: `{}` in column `{}` is not a number",
                    field(c),
                    &headers[c]
                ))
            })
        };
        let t = number(ct)?;
        if !t.is_finite() {
            return Err(err(format!("CSV row {row}: time {t} is not finite")));
        }
        let t0 = *t0.get_or_insert(t);
        let t = t - t0;
        if samples.last().is_some_and(|s| t < s.t) {
            return Err(err(format!("CSV row {row}: time goes backwards")));
        }
        check_span(t, &format!("CSV row {row}"))?;
        let deadman = match cdeadman {
            Some(c) => parse_bool(field(c)).ok_or_else(|| {
                err(format!(
                    "CSV row {row}: deadman `{}` is not 0/1/true/false",
                    field(c)
                ))
            })?,
            None => true,
        };
        let buttons = match cbuttons {
            Some(c) => field(c).parse::<u32>().map_err(|_| {
                err(format!(
                    "CSV row {row}: buttons `{}` is not a bit field",
                    field(c)
                ))
            })?,
            None => u32::from(deadman),
        };
        let axes = axis_columns
            .iter()
            .map(|&c| number(c).map(|a| a as f32))
            .collect::<Result<Vec<_>, _>>()?;
        let command = Command {
            velocity: [number(cx)?, number(cy)?],
            axes,
            buttons,
            deadman,
        };
        check_command(&command, &format!("CSV row {row}"))?;
        samples.push(RecordedSample { t, command });
    }
    if samples.is_empty() {
        return Err(err("CSV has no samples"));
    }
    Ok(samples)
}

/// Loads the joystick samples of an MCAP recording (see the module docs).
pub fn load_mcap(
    bytes: &[u8],
    selection: &McapSelection,
) -> Result<Vec<RecordedSample>, SourceError> {
    let wanted_topic = match &selection.robot {
        Some(robot) => Some(
            RobotKeys::new(robot)
                .map_err(|e| err(e.to_string()))?
                .stream(Stream::Joystick),
        ),
        None => None,
    };
    let joystick_chunk = format!("/{}", Stream::Joystick.chunk());
    let mut topics = BTreeSet::new();
    let mut found: Vec<(String, JoystickSample)> = Vec::new();
    let stream = proto::recording::read(bytes).map_err(|e| err(e.to_string()))?;
    for message in stream {
        let message = message.map_err(|e| err(e.to_string()))?;
        let topic = message.topic();
        let is_joystick = message.schema_name() == Some(Stream::Joystick.message_name())
            && topic.ends_with(&joystick_chunk);
        if !is_joystick || wanted_topic.as_ref().is_some_and(|t| t != topic) {
            continue;
        }
        topics.insert(topic.to_owned());
        let sample: JoystickSample = message.decode().map_err(|e| err(e.to_string()))?;
        found.push((topic.to_owned(), sample));
    }
    if topics.len() > 1 {
        return Err(err(format!(
            "the recording has joystick channels of several robots ({}): choose one with --robot",
            topics.into_iter().collect::<Vec<_>>().join(", ")
        )));
    }
    let senders: BTreeSet<String> = found
        .iter()
        .filter_map(|(_, s)| s.header.as_ref().map(|h| h.sender.clone()))
        .collect();
    let sender = match &selection.sender {
        Some(s) => s.clone(),
        None if senders.len() == 1 => senders.iter().next().cloned().unwrap_or_default(),
        None if senders.is_empty() => {
            return Err(err(
                "the recording has no joystick samples with headers (channel skillctl/<robot>/joystick)",
            ))
        }
        None => {
            return Err(err(format!(
                "the recording has samples of several operators ({}): choose one with --sender",
                senders.into_iter().collect::<Vec<_>>().join(", ")
            )))
        }
    };
    let mut picked: Vec<(f64, u64, Command)> = Vec::new();
    for (topic, s) in found {
        let Some(h) = s.header.as_ref() else { continue };
        if h.sender != sender {
            continue;
        }
        let v = s.velocity.unwrap_or_default();
        let command = Command {
            velocity: [v.x, v.y],
            axes: s.axes.clone(),
            buttons: s.buttons,
            deadman: s.deadman,
        };
        let what = format!("{topic} seq {}", h.seq);
        if !h.stamp_s.is_finite() {
            return Err(err(format!("{what}: stamp is not finite")));
        }
        check_command(&command, &what)?;
        picked.push((h.stamp_s, h.seq, command));
    }
    picked.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    picked.dedup_by_key(|p| p.1);
    let Some(t0) = picked.first().map(|p| p.0) else {
        return Err(err(format!(
            "the recording has no joystick samples of `{sender}`"
        )));
    };
    if let Some(last) = picked.last() {
        check_span(last.0 - t0, &format!("seq {}", last.1))?;
    }
    Ok(picked
        .into_iter()
        .map(|(t, _, command)| RecordedSample { t: t - t0, command })
        .collect())
}

/// Loads a recording by its extension: `.mcap` or `.csv`.
pub fn load_file(
    path: &Path,
    selection: &McapSelection,
) -> Result<Vec<RecordedSample>, SourceError> {
    let read_err = |e: std::io::Error| err(format!("cannot read {}: {e}", path.display()));
    match path.extension().and_then(|e| e.to_str()) {
        Some("mcap") => load_mcap(&std::fs::read(path).map_err(read_err)?, selection),
        Some("csv") => load_csv(std::fs::File::open(path).map_err(read_err)?),
        _ => Err(err(format!(
            "{}: replay reads .csv or .mcap files",
            path.display()
        ))),
    }
}

/// Writes the samples an operator publishes as a CSV that [`load_csv`] reads back (columns
/// `t_s, vx, vy, deadman, buttons`, `t_s` the publication stamp): a demonstration for
/// `service skill learn`, or a session to replay.
/// A write error stops the recording; [`CsvRecorder::finish`] reports it.
pub struct CsvRecorder {
    writer: csv::Writer<std::fs::File>,
    path: String,
    error: Option<String>,
}

impl CsvRecorder {
    /// Creates (or truncates) `path` and writes the header row.
    pub fn create(path: &Path) -> Result<Self, SourceError> {
        let shown = path.display().to_string();
        let mut writer =
            csv::Writer::from_path(path).map_err(|e| err(format!("cannot create {shown}: {e}")))?;
        writer
            .write_record(["t_s", "vx", "vy", "deadman", "buttons"])
            .map_err(|e| err(format!("{shown}: {e}")))?;
        Ok(Self {
            writer,
            path: shown,
            error: None,
        })
    }

    /// Appends one published sample (samples without a header or velocity are skipped).
    pub fn record(&mut self, sample: &JoystickSample) {
        let (Some(h), Some(v)) = (&sample.header, &sample.velocity) else {
            return;
        };
        if self.error.is_some() {
            return;
        }
        let written = self.writer.write_record([
            format!("{:.6}", h.stamp_s),
            v.x.to_string(),
            v.y.to_string(),
            u8::from(sample.deadman).to_string(),
            sample.buttons.to_string(),
        ]);
        self.error = written.err().map(|e| e.to_string());
    }

    /// Flushes the file; the first write error, if any.
    pub fn finish(mut self) -> Result<(), SourceError> {
        let flushed = self.writer.flush().map_err(|e| e.to_string());
        match self.error.take().map_or(flushed, Err) {
            Ok(()) => Ok(()),
            Err(e) => Err(err(format!("recording {}: {e}", self.path))),
        }
    }
}

/// Publishes recorded samples at their recorded times.
pub struct ReplaySource {
    samples: Vec<RecordedSample>,
    next: usize,
    label: String,
}

impl ReplaySource {
    /// A replay of `samples` (as loaded: relative, non-decreasing times).
    pub fn new(samples: Vec<RecordedSample>, label: String) -> Self {
        Self {
            samples,
            next: 0,
            label,
        }
    }

    /// How many samples there are.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

impl CommandSource for ReplaySource {
    fn next_due(&mut self, _now: f64) -> Option<f64> {
        let t = self.samples.get(self.next)?.t;
        Some(t)
    }

    fn command_at(&mut self, _t: f64) -> Result<Command, SourceError> {
        let sample = self
            .samples
            .get(self.next)
            .ok_or_else(|| err("replay asked past its end"))?;
        self.next += 1;
        Ok(sample.command.clone())
    }

    fn label(&self) -> String {
        format!(
            "replay {} ({}/{})",
            self.label,
            self.next,
            self.samples.len()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_csv_with_optional_columns_loads_relative_to_its_first_row() {
        let text = "t_s, vx, vy, deadman, axis0, axis1, note\n\
                    100.0, 0.1, 0.0, 1, 0.5, 0.0, a\n\
                    100.02, 0.1, -0.05, 1, 0.5, -0.25, b\n\
                    100.05, 0, 0, 0, 0, 0, c\n";
        let s = load_csv(text.as_bytes()).unwrap();
        assert_eq!(s.len(), 3);
        assert_eq!(s[0].t, 0.0);
        assert!((s[2].t - 0.05).abs() < 1e-9);
        assert_eq!(s[1].command.velocity, [0.1, -0.05]);
        assert_eq!(s[1].command.axes, vec![0.5, -0.25]);
        assert_eq!(s[1].command.buttons, 1);
        assert!(!s[2].command.deadman);
        let minimal = load_csv("t_s,vx,vy\n0,0.1,0.2\n".as_bytes()).unwrap();
        assert!(minimal[0].command.deadman);
        assert!(minimal[0].command.axes.is_empty());
    }

    #[test]
    fn bad_csv_rows_are_named() {
        for (text, needle) in [
            ("t,vx,vy\n0,0,0\n", "no `t_s` column"),
            ("t_s,vx,vy\n0,0,0\n-1,0,0\n", "row 3: time goes backwards"),
            ("t_s,vx,vy\n0,abc,0\n", "row 2: `abc` in column `vx`"),
            ("t_s,vx,vy\n0,NaN,0\n", "row 2: velocity NaN"),
            ("t_s,vx,vy,axis0\n0,0,0,3\n", "axis reading 3"),
            ("t_s,vx,vy,deadman\n0,0,0,maybe\n", "deadman `maybe`"),
            ("t_s,vx,vy\n", "no samples"),
            (
                "t_s,vx,vy\n0,0,0\n1e20,0,0\n",
                "row 3: 100000000000000000000 s after",
            ),
            ("t_s,vx,vy\n-1e308,0,0\n1e308,0,0\n", "row 3: inf s after"),
        ] {
            let e = load_csv(text.as_bytes()).unwrap_err();
            assert!(e.0.contains(needle), "{text:?}: {e}");
        }
    }

    #[test]
    fn the_replay_is_due_at_the_recorded_times_in_order() {
        let samples =
            load_csv("t_s,vx,vy\n5,0.1,0\n5.1,0.2,0\n5.1,0.3,0\n5.4,0.4,0\n".as_bytes()).unwrap();
        let mut replay = ReplaySource::new(samples, "test".into());
        let mut got = Vec::new();
        while let Some(t) = replay.next_due(10.0) {
            got.push((t, replay.command_at(t).unwrap().velocity[0]));
        }
        let times: Vec<f64> = got.iter().map(|g| (g.0 * 1e6).round() / 1e6).collect();
        assert_eq!(times, vec![0.0, 0.1, 0.1, 0.4]);
        assert_eq!(
            got.iter().map(|g| g.1).collect::<Vec<_>>(),
            vec![0.1, 0.2, 0.3, 0.4]
        );
    }
}
