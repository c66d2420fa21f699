//! Simulated operators as a command source: `simulation::operator_model` on a real-time grid.
//!
//! The script is a list of skills `S_0, S_1, …` meant in turn, segment `k` from `k · T_switch`
//! (each with the standard `θ` of `OperatorScript::standard_theta`, the later ones continuing the
//! underlying path), a novice profile preset and a seed; the stream samples
//! `h(t_k)` of [`SimOperator`] at `t_k = k / R` in stream time. For `wave, cycloid` this is exactly
//! `OperatorScript::wave_then_cycloid(T_switch, seed, profile)`, the paper's IV-B session.
//!
//! Contract: a pure function of the configuration and the times asked (the simulator's own
//! contract: same script, same times, bit-identical samples). The deadman is held throughout
//! (the simulated operator's pauses release the stick, not the enable button).

use control_core::skill::Skill;
use simulation::operator_model::named_skill;
use simulation::operator_model::{
    NoviceProfile, OperatorSample, OperatorScript, Segment, SimOperator, STANDARD_HEADING,
};

use crate::source::{Command, CommandSource, RateSchedule, SourceError};

/// A named novice profile.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProfilePreset {
    Clean,
    Expert,
    Novice,
    Poor,
}

impl ProfilePreset {
    /// The preset of a name (`clean`, `expert`, `novice`, `poor`).
    pub fn parse(name: &str) -> Result<Self, SourceError> {
        match name {
            "clean" => Ok(Self::Clean),
            "expert" => Ok(Self::Expert),
            "novice" => Ok(Self::Novice),
            "poor" => Ok(Self::Poor),
            other => Err(SourceError(format!(
                "profile `{other}` is not one of clean, expert, novice, poor"
            ))),
        }
    }

    /// The preset's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Clean => "clean",
            Self::Expert => "expert",
            Self::Novice => "novice",
            Self::Poor => "poor",
        }
    }

    /// The profile of `simulation::operator_model`.
    pub fn profile(self) -> NoviceProfile {
        match self {
            Self::Clean => NoviceProfile::clean(),
            Self::Expert => NoviceProfile::expert(),
            Self::Novice => NoviceProfile::novice(),
            Self::Poor => NoviceProfile::poor(),
        }
    }
}

/// What a simulated operator does.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptConfig {
    /// Skills meant in turn (at least one): built in, or demonstration patterns.
    pub skills: Vec<String>,
    /// Time between skill switches `T_switch` (s).
    pub switch_s: f64,
    /// The operator's departures from the intended command.
    pub profile: ProfilePreset,
    /// Seed of all randomness.
    pub seed: u64,
    /// Stream duration (s); `None` runs until stopped.
    pub duration_s: Option<f64>,
    /// Sample rate (Hz).
    pub rate_hz: f64,
    /// Follow a straight line rather than keep to the standard board: a demonstration for
    /// `service skill learn`, which needs steady stretches.
    pub straight: bool,
}

impl Default for ScriptConfig {
    /// The paper's IV-B session: wave, cycloid from 20 s, a novice, seed 1, 50 Hz, 40 s.
    fn default() -> Self {
        Self {
            skills: vec!["wave".into(), "cycloid".into()],
            switch_s: simulation::operator_model::DEFAULT_SWITCH_S,
            profile: ProfilePreset::Novice,
            seed: 1,
            duration_s: Some(40.0),
            rate_hz: 50.0,
            straight: false,
        }
    }
}

impl ScriptConfig {
    /// The operator script of the module docs.
    pub fn operator_script(&self) -> Result<OperatorScript, SourceError> {
        let skills: Vec<Skill> = self
            .skills
            .iter()
            .map(|name| {
                named_skill(name).map_err(|_| {
                    SourceError(format!(
                        "skill `{name}` is neither built in (line, wave, cycloid) nor a \
                         demonstration pattern ({})",
                        simulation::demonstrations::NAMES.join(", ")
                    ))
                })
            })
            .collect::<Result<_, _>>()?;
        let Some(first) = skills.first() else {
            return Err(SourceError("a script needs at least one skill".into()));
        };
        if skills.len() > 1 && !(self.switch_s.is_finite() && self.switch_s > 0.0) {
            return Err(SourceError(format!(
                "switch time {} s must be positive",
                self.switch_s
            )));
        }
        let mut script = OperatorScript::single(first.clone(), self.seed, self.profile.profile());
        for (k, skill) in skills.iter().enumerate().skip(1) {
            let theta = OperatorScript::standard_theta(skill.as_ref(), STANDARD_HEADING);
            script
                .segments
                .push(Segment::new(k as f64 * self.switch_s, skill.clone(), theta));
        }
        if self.straight {
            script.steering = None;
        }
        script.validate().map_err(|e| SourceError(e.to_string()))?;
        Ok(script)
    }
}

/// A simulated operator sampled on the stream's grid.
pub struct ScriptSource {
    schedule: RateSchedule,
    operator: SimOperator,
    label: String,
    last: Option<OperatorSample>,
}

impl ScriptSource {
    /// The source of `config` (validated).
    pub fn new(config: &ScriptConfig) -> Result<Self, SourceError> {
        let script = config.operator_script()?;
        let operator = SimOperator::new(script).map_err(|e| SourceError(e.to_string()))?;
        let schedule = RateSchedule::new(config.rate_hz, config.duration_s)?;
        Ok(Self {
            schedule,
            operator,
            label: format!(
                "script {} {} seed {}",
                config.skills.join("+"),
                config.profile.name(),
                config.seed
            ),
            last: None,
        })
    }

    /// The simulator's newest sample (ground truth: the skill meant, `θ`, positions).
    pub fn last_sample(&self) -> Option<&OperatorSample> {
        self.last.as_ref()
    }
}

/// Full deflection of the simulated stick (m/s), for the raw axes field.
fn full_deflection(profile: &NoviceProfile) -> f64 {
    if profile.max_speed_mps > 0.0 {
        profile.max_speed_mps
    } else {
        1.0
    }
}

impl CommandSource for ScriptSource {
    fn next_due(&mut self, now: f64) -> Option<f64> {
        self.schedule.next_due(now)
    }

    fn command_at(&mut self, t: f64) -> Result<Command, SourceError> {
        let sample = self
            .operator
            .sample(self.operator.script().session_start() + t)
            .map_err(|e| SourceError(format!("simulated operator: {e}")))?;
        let full = full_deflection(&self.operator.script().profile);
        let command = Command {
            velocity: sample.h,
            axes: sample
                .h
                .iter()
                .map(|v| (v / full).clamp(-1.0, 1.0) as f32)
                .collect(),
            buttons: 1,
            deadman: true,
        };
        self.last = Some(sample);
        Ok(command)
    }

    fn label(&self) -> String {
        match &self.last {
            Some(s) => format!("{} (meaning {})", self.label, s.skill.name()),
            None => self.label.clone(),
        }
    }

    fn skipped(&self) -> u64 {
        self.schedule.skipped()
    }
}
