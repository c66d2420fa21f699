//! `service replay`: a session recording fed back through a fresh controller.
//!
//! The problem: the controller is a function of its input sequence. A recording holds that
//! sequence in the order the controller saw it — every payload taken in (accepted on its own
//! key, refused under `rejected`) with its receive time `r_i`, and the journal
//! (`ControllerJournal`): the configuration and creation time, the operators' comings and goings
//! as the lease applied them, and for each cycle `k` its time `t_k`, compute-time estimate `c_k`,
//! header stamp `σ_k` and the refusals counted outside the controller. With
//!
//! ```text
//! C_0 = Controller::new(config, t_created)
//! (C_k, ŷ_k) = step(ingest(C_{k−1}, inputs of cycle k), t_k, c_k, σ_k)
//! ```
//!
//! the replayed outputs `ŷ_k = (plan_k, status_k)` equal the recorded `y_k` for every `k`
//! ("identical"), the stage durations aside (they are measurements of the machine, not outputs
//! of the inputs, and are not compared). The first `k` where they differ, or the first input
//! whose verdict differs, is the *divergence*. With another configuration (`--config`, layered
//! over the recorded one) the same inputs give a what-if run — open loop: the robot's recorded
//! joint states are fed as they were — and [`ReplayReport`] summarises what changed: modes,
//! skills, constraint activity, holds, and how far apart the board positions are.
//!
//! Contract: [`replay`] is pure (bytes in, report out; no clock, no I/O) and never panics on a
//! damaged or foreign recording: it returns a [`ReplayError`] naming what is missing. Refusals
//! made by the node before the controller (`…/queue_full`, `…/too_large`) are in the recording but were never
//! the controller's input; their counts come from the journal instead. So do the counts of
//! the controller's refusals of undecodable payloads that a recording which fell behind left
//! out (`unrecorded_rejections`, [`crate::outlet::RecordSender`]).

mod diff;

use std::collections::VecDeque;

use proto::keys::{RobotKeys, Stream};
use proto::v1::{self, controller_journal::Entry};

use crate::config::ServiceConfig;
use crate::controller::{Controller, Verdict, INPUTS, QUEUE_FULL, TOO_LARGE};
pub use diff::{Deviation, RunFigures};
use proto::recording::{ns_to_secs, RecordingError};

/// What cannot be replayed, and why.
#[derive(Clone, Debug, PartialEq)]
pub enum ReplayError {
    /// The bytes are not a readable MCAP file, or a message in it does not decode.
    Recording(RecordingError),
    /// No controller journal: the recording was not made by `service run`/`demo` of a version
    /// that journals, or it is of another program.
    NoJournal,
    /// The recorded configuration (or the override) does not make a controller.
    Config(String),
}

impl std::fmt::Display for ReplayError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Recording(e) => write!(f, "{e}"),
            Self::NoJournal => write!(
                f,
                "the recording has no controller journal (`skillctl/<robot>/journal`): it was \
                 not made by a service that journals its cycles, so it cannot be replayed"
            ),
            Self::Config(e) => write!(f, "configuration: {e}"),
        }
    }
}

impl std::error::Error for ReplayError {}

/// Where the replay first departed from the recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence {
    /// Cycles replayed before it (0-based index of the cycle, or of the next one for an input).
    pub cycle: u64,
    /// Seconds since the controller was made.
    pub t_s: f64,
    /// What differs, e.g. `status.mode: recorded "shared", replayed "minimal_intervention"`.
    pub what: String,
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayReport {
    /// The version of the service that recorded.
    pub recorded_version: String,
    /// The configuration fields the override changed (TOML paths).
    pub config_changes: Vec<String>,
    /// Cycles replayed, inputs taken in, presence changes applied.
    pub cycles: u64,
    pub inputs: u64,
    pub presence: u64,
    /// `None`: identical.
    pub divergence: Option<Divergence>,
    /// The recorded and the replayed run, summarised the same way.
    pub recorded: RunFigures,
    pub replayed: RunFigures,
    /// How far apart the two runs' board positions are, cycle by cycle.
    pub board_deviation: Deviation,
}

impl ReplayReport {
    /// Every plan and status as recorded, and every input judged as recorded.
    pub fn identical(&self) -> bool {
        self.divergence.is_none()
    }
}

/// One recorded event, in file order.
enum Event {
    Journal(Entry),
    Input {
        stream: Stream,
        payload: Vec<u8>,
        received: f64,
        recorded: Verdict,
    },
    Plan(Box<v1::JointPlan>),
    Status(Box<v1::ControllerStatus>),
}

/// Replays the MCAP recording `bytes`; `config_override` is a partial TOML layered over the
/// recorded configuration.
pub fn replay(bytes: &[u8], config_override: Option<&str>) -> Result<ReplayReport, ReplayError> {
    let (start, events) = read(bytes)?;
    let recorded_cfg = replayable_config(&start.config_toml, None)?;
    let cfg = match config_override {
        Some(text) => replayable_config(&start.config_toml, Some(text))?,
        None => recorded_cfg.clone(),
    };
    let mut ctl =
        Controller::new(&cfg, start.created_s).map_err(|e| ReplayError::Config(e.to_string()))?;
    let mut run = Run::new(start.created_s);
    for event in events {
        run.apply(&mut ctl, event);
    }
    Ok(ReplayReport {
        recorded_version: start.version,
        config_changes: diff::config_changes(&recorded_cfg, &cfg),
        cycles: run.cycles,
        inputs: run.inputs,
        presence: run.presence,
        divergence: run.divergence,
        recorded: run.recorded,
        replayed: run.replayed,
        board_deviation: run.deviation,
    })
}

/// The recorded configuration (with `over` layered on it) as the controller needs it: the
/// session, the plan key, the recording file and the live view are the node's, not the
/// controller's, and may not exist where the replay runs, so they are reset.
fn replayable_config(recorded: &str, over: Option<&str>) -> Result<ServiceConfig, ReplayError> {
    let config = |e: &dyn std::fmt::Display| ReplayError::Config(e.to_string());
    let mut table: toml::Table = recorded.parse().map_err(|e| config(&e))?;
    for node_only in ["net", "security", "recording", "foxglove"] {
        table.remove(node_only);
    }
    // The dump repeats `assist` as `mpc.assist`; the top-level one is the setting, so an
    // override of `assist` must not meet the recorded copy.
    if let Some(toml::Value::Table(mpc)) = table.get_mut("mpc") {
        mpc.remove("assist");
    }
    let base = toml::to_string(&table).map_err(|e| config(&e))?;
    ServiceConfig::from_toml_layers(&base, over.unwrap_or("")).map_err(|e| config(&e))
}

/// Splits the recording into the journal's start and the events after it (on the keys of the
/// robot the recorded configuration names).
fn read(bytes: &[u8]) -> Result<(v1::JournalStart, Vec<Event>), ReplayError> {
    let stream = proto::recording::read(bytes).map_err(ReplayError::Recording)?;
    let mut start: Option<(v1::JournalStart, RobotKeys)> = None;
    let mut events = Vec::new();
    for message in stream {
        let message = message.map_err(ReplayError::Recording)?;
        let topic = message.topic();
        let Some((_, keys)) = &start else {
            if topic.ends_with("/journal") {
                let journal: v1::ControllerJournal =
                    message.decode().map_err(ReplayError::Recording)?;
                if let Some(Entry::Start(s)) = journal.entry {
                    let robot_id = robot_id_of(&s.config_toml);
                    let keys = RobotKeys::new(&robot_id)
                        .map_err(|e| ReplayError::Config(e.to_string()))?;
                    if topic == keys.journal() {
                        start = Some((s, keys));
                    }
                }
            }
            continue;
        };
        let decode_failed = ReplayError::Recording;
        if topic == keys.journal() {
            let journal: v1::ControllerJournal = message.decode().map_err(decode_failed)?;
            if let Some(entry) = journal.entry {
                events.push(Event::Journal(entry));
            }
        } else if topic == keys.stream(Stream::JointPlan) {
            events.push(Event::Plan(Box::new(
                message.decode().map_err(decode_failed)?,
            )));
        } else if topic == keys.stream(Stream::Status) {
            events.push(Event::Status(Box::new(
                message.decode().map_err(decode_failed)?,
            )));
        } else if topic == keys.stream(Stream::Rejected) {
            let r: v1::RejectedInput = message.decode().map_err(decode_failed)?;
            let stream = INPUTS.into_iter().find(|&s| keys.stream(s) == r.key);
            let why = r.reason.rsplit('/').next();
            let shell_refusal = why == Some(QUEUE_FULL) || why == Some(TOO_LARGE);
            if let (Some(stream), false) = (stream, shell_refusal) {
                events.push(Event::Input {
                    stream,
                    payload: r.payload,
                    received: r.received_s,
                    recorded: Verdict::Rejected { reason: r.reason },
                });
            }
        } else if let Some(stream) = INPUTS.into_iter().find(|&s| keys.stream(s) == topic) {
            events.push(Event::Input {
                stream,
                payload: message.data().to_vec(),
                received: ns_to_secs(message.log_time_ns()),
                recorded: Verdict::Accepted {
                    stamp_s: ns_to_secs(message.publish_time_ns()),
                },
            });
        }
    }
    let (start, _) = start.ok_or(ReplayError::NoJournal)?;
    Ok((start, events))
}

/// The robot id a recorded configuration names (the default's if it names none).
fn robot_id_of(config_toml: &str) -> String {
    config_toml
        .parse::<toml::Table>()
        .ok()
        .and_then(|t| {
            t.get("robot_id")
                .and_then(|v| v.as_str())
                .map(str::to_owned)
        })
        .unwrap_or_else(|| ServiceConfig::default().robot_id)
}

/// The replay in progress.
struct Run {
    created_s: f64,
    cycles: u64,
    inputs: u64,
    presence: u64,
    /// Replayed outputs waiting for their recorded counterparts.
    plans: VecDeque<v1::JointPlan>,
    statuses: VecDeque<v1::ControllerStatus>,
    divergence: Option<Divergence>,
    recorded: RunFigures,
    replayed: RunFigures,
    deviation: Deviation,
}

impl Run {
    fn new(created_s: f64) -> Self {
        Self {
            created_s,
            cycles: 0,
            inputs: 0,
            presence: 0,
            plans: VecDeque::new(),
            statuses: VecDeque::new(),
            divergence: None,
            recorded: RunFigures::default(),
            replayed: RunFigures::default(),
            deviation: Deviation::default(),
        }
    }

    fn diverge(&mut self, t: f64, what: String) {
        if self.divergence.is_none() {
            self.divergence = Some(Divergence {
                cycle: self.cycles,
                t_s: t - self.created_s,
                what,
            });
        }
    }

    fn apply(&mut self, ctl: &mut Controller, event: Event) {
        match event {
            Event::Journal(Entry::Start(_)) => {}
            Event::Journal(Entry::Presence(p)) => {
                self.presence += 1;
                if p.joined {
                    ctl.operator_joined(&p.operator_id);
                } else {
                    ctl.operator_left(&p.operator_id, p.received_s);
                }
            }
            Event::Journal(Entry::Cycle(c)) => {
                // As the node does: the notices go out before the cycle runs.
                ctl.take_notices();
                // Counted outside the controller, and the controller's own refusals of
                // undecodable payloads the recording left out: both only counts.
                for r in c.external_rejections.iter().chain(&c.unrecorded_rejections) {
                    ctl.count_rejection(&r.reason, r.count);
                }
                let stamp = c.stamp_s;
                let cycle = ctl.step(c.now_s, c.compute_estimate_s, &|| stamp);
                self.cycles += 1;
                self.replayed.add(&cycle.status);
                self.plans.push_back(cycle.plan);
                self.statuses.push_back(cycle.status);
            }
            Event::Input {
                stream,
                payload,
                received,
                recorded,
            } => {
                self.inputs += 1;
                let verdict = ctl.ingest(stream, &payload, received);
                if !same_verdict(&verdict, &recorded) {
                    let what = format!(
                        "{} input received at {:.6} s: recorded {}, replayed {}",
                        stream.chunk(),
                        received - self.created_s,
                        verdict_text(&recorded),
                        verdict_text(&verdict)
                    );
                    self.diverge(received, what);
                }
            }
            Event::Plan(mut recorded) => {
                // The signature is the node's (its key), not the controller's.
                recorded.signature.clear();
                let t = recorded.header.as_ref().map_or(0.0, |h| h.stamp_s);
                match self.plans.pop_front() {
                    Some(replayed) => {
                        if let Some(d) = diff::plan(&recorded, &replayed) {
                            self.diverge(t, d);
                        }
                    }
                    None => self.diverge(t, "a recorded plan without a journal cycle".into()),
                }
            }
            Event::Status(recorded) => {
                self.recorded.add(&recorded);
                let t = recorded.header.as_ref().map_or(0.0, |h| h.stamp_s);
                match self.statuses.pop_front() {
                    Some(replayed) => {
                        self.deviation.add(&recorded, &replayed);
                        if let Some(d) = diff::status(&recorded, &replayed) {
                            self.diverge(t, d);
                        }
                    }
                    None => self.diverge(t, "a recorded status without a journal cycle".into()),
                }
            }
        }
    }
}

/// Accepted alike (the stamp is the sender's, both read it from the same payload), or refused
/// for the same reason.
fn same_verdict(a: &Verdict, b: &Verdict) -> bool {
    match (a, b) {
        (Verdict::Accepted { .. }, Verdict::Accepted { .. }) => true,
        (Verdict::Rejected { reason: x }, Verdict::Rejected { reason: y }) => x == y,
        _ => false,
    }
}

fn verdict_text(v: &Verdict) -> String {
    match v {
        Verdict::Accepted { .. } => "accepted".into(),
        Verdict::Rejected { reason } => format!("refused ({reason})"),
    }
}

/// The report as text, for the terminal.
pub fn render(report: &ReplayReport) -> String {
    let mut out = format!(
        "replayed {} cycles, {} inputs, {} presence changes (recorded by service {})\n",
        report.cycles, report.inputs, report.presence, report.recorded_version
    );
    if !report.config_changes.is_empty() {
        out += &format!(
            "configuration changed: {}\n",
            report.config_changes.join(", ")
        );
    }
    match &report.divergence {
        None => out += "identical: every plan, status and input verdict as recorded\n",
        Some(d) => {
            out += &format!(
                "first divergence: cycle {} ({:.3} s): {}\n",
                d.cycle, d.t_s, d.what
            );
            out += &diff::render_changes(report);
        }
    }
    out
}

/// The report as JSON (for scripts): `identical`, `divergence`, the counts and both runs'
/// figures.
pub fn to_json(report: &ReplayReport) -> serde_json::Value {
    serde_json::json!({
        "identical": report.identical(),
        "recorded_version": report.recorded_version,
        "config_changes": report.config_changes,
        "cycles": report.cycles,
        "inputs": report.inputs,
        "presence": report.presence,
        "divergence": report.divergence.as_ref().map(|d| serde_json::json!({
            "cycle": d.cycle, "t_s": d.t_s, "what": d.what,
        })),
        "recorded": report.recorded.to_json(),
        "replayed": report.replayed.to_json(),
        "board_deviation_m": {
            "mean": report.board_deviation.mean(),
            "max": report.board_deviation.max,
        },
    })
}
