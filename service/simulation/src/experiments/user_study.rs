//! IV-E: the "user study" with simulated novices: wave and cycloid, direct vs shared control.
//!
//! Each participant (a seed and a profile) draws each skill once straight along the board,
//! right to left, with no boundary in the way (as in the paper's study); the same commands are
//! executed in direct control and in shared control (a paired design: the simulated hand does
//! not react to the robot). From `measure_from_s` on (after the warm-up, whose motion is the
//! stick's in both modes):
//!
//! ```text
//! F_h = (1/T) min_θ Σ_k ‖u(s(t_k); θ) − h_k‖²      of the commands (identical in both modes)
//! F_x = (1/T) min_θ Σ_k ‖x(s(t_k); θ) − x_k‖²      of the robot's positions
//! ```
//!
//! with the intended skill and a straight underlying path (`measures`). `F_x` of the operator's
//! noiseless intended path is reported too: the part of `F_x` that comes from the operator's
//! own drift in amplitude and frequency, lag and pauses, which shared control follows by design.

use std::f64::consts::PI;

use crate::operator_model::{named_skill, NoviceProfile};
use control_core::constraints::Environment;
use control_core::error::{CoreError, CoreResult};
use control_core::measures::MeasureConfig;
use control_core::mpc::Assist;

use super::constrained::{mode_name, script_from_centre};
use super::metrics::{command_fit, executed_fit, intended_path_fit, mean, median};
use super::session::{SessionSpec, SessionTrace, World};
use super::switch::paired;

/// The modes of the study.
pub const STUDY_MODES: [Assist; 2] = [Assist::Direct, Assist::Shared];

/// A profile preset by name: `clean`, `expert`, `novice`, `poor`.
pub fn profile_named(name: &str) -> CoreResult<NoviceProfile> {
    match name {
        "clean" => Ok(NoviceProfile::clean()),
        "expert" => Ok(NoviceProfile::expert()),
        "novice" => Ok(NoviceProfile::novice()),
        "poor" => Ok(NoviceProfile::poor()),
        _ => Err(CoreError::Unknown {
            kind: "operator profile",
            name: name.to_string(),
        }),
    }
}

/// A simulated participant.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Participant {
    pub seed: u64,
    /// A preset of [`profile_named`].
    pub profile: String,
}

/// Settings of the study.
#[derive(Clone, Debug, PartialEq)]
pub struct UserStudy {
    pub participants: Vec<Participant>,
    /// Skills, by name.
    pub skills: Vec<String>,
    /// Trial length (s).
    pub duration_s: f64,
    /// Start of the measured part (s).
    pub measure_from_s: f64,
    /// Start of the path's centre line (m); the heading is −x.
    pub start: [f64; 2],
}

impl UserStudy {
    /// Eleven participants (seven novices, four poor), wave and cycloid, 12 s trials measured
    /// from 2 s.
    pub fn standard() -> Self {
        let participants = (0..11)
            .map(|i| Participant {
                seed: 101 + i,
                profile: if i % 3 == 2 { "poor" } else { "novice" }.into(),
            })
            .collect();
        Self {
            participants,
            skills: vec!["wave".into(), "cycloid".into()],
            duration_s: 12.0,
            measure_from_s: 2.0,
            start: [0.7, 0.0],
        }
    }

    fn trials(&self) -> impl Iterator<Item = (&Participant, &str, Assist)> + '_ {
        self.participants.iter().flat_map(move |p| {
            self.skills
                .iter()
                .flat_map(move |skill| STUDY_MODES.into_iter().map(move |m| (p, skill.as_str(), m)))
        })
    }

    /// The sessions: participant × skill × mode.
    pub fn sessions(&self) -> CoreResult<Vec<SessionSpec>> {
        self.trials()
            .map(|(p, skill, assist)| {
                let profile = profile_named(&p.profile)?;
                let script = script_from_centre(skill, p.seed, profile, self.start, PI)?;
                Ok(SessionSpec::new(
                    format!("study {} {skill} {}", p.seed, mode_name(assist)),
                    script,
                    assist,
                    World::Static(Environment::unconstrained()),
                    self.duration_s,
                ))
            })
            .collect()
    }

    /// The metrics of the sessions' traces (in the order of [`Self::sessions`]).
    pub fn evaluate(
        &self,
        traces: &[SessionTrace],
        cfg: &MeasureConfig,
    ) -> CoreResult<UserStudyMetrics> {
        let mut trials: Vec<Trial> = Vec::new();
        for (trace, (p, skill, assist)) in paired("user study", traces, self.trials())? {
            let pattern = named_skill(skill)?;
            // The commands are the same in both modes: fit them (and the intended path) once per
            // participant and skill.
            let (fh, fx_intended) =
                match trials.iter().find(|t| t.seed == p.seed && t.skill == skill) {
                    Some(t) => (t.fh, t.fx_intended),
                    None => (
                        command_fit(trace, pattern.as_ref(), self.measure_from_s, cfg)?.value,
                        intended_path_fit(trace, pattern.as_ref(), self.measure_from_s, cfg)?.value,
                    ),
                };
            let fx = executed_fit(trace, pattern.as_ref(), self.measure_from_s, cfg)?.value;
            trials.push(Trial {
                seed: p.seed,
                profile: p.profile.clone(),
                skill: skill.to_string(),
                mode: mode_name(assist).into(),
                fh,
                fx,
                fx_intended,
            });
        }
        let mut groups = Vec::new();
        let mut paired = Vec::new();
        for skill in &self.skills {
            for m in STUDY_MODES {
                let of: Vec<&Trial> = trials
                    .iter()
                    .filter(|t| &t.skill == skill && t.mode == mode_name(m))
                    .collect();
                let fh: Vec<f64> = of.iter().map(|t| t.fh).collect();
                let fx: Vec<f64> = of.iter().map(|t| t.fx).collect();
                let intended: Vec<f64> = of.iter().map(|t| t.fx_intended).collect();
                groups.push(Group {
                    skill: skill.clone(),
                    mode: mode_name(m).into(),
                    n: of.len(),
                    fh_mean: mean(&fh).unwrap_or(f64::NAN),
                    fh_median: median(&fh).unwrap_or(f64::NAN),
                    fx_mean: mean(&fx).unwrap_or(f64::NAN),
                    fx_median: median(&fx).unwrap_or(f64::NAN),
                    fx_intended_mean: mean(&intended).unwrap_or(f64::NAN),
                });
            }
            let (mut better, mut of) = (0, 0);
            for p in &self.participants {
                let fx = |mode: &str| {
                    trials
                        .iter()
                        .find(|t| t.seed == p.seed && &t.skill == skill && t.mode == mode)
                        .map(|t| t.fx)
                };
                if let (Some(dc), Some(sc)) = (fx("dc"), fx("sc")) {
                    of += 1;
                    better += usize::from(sc < dc);
                }
            }
            paired.push(Paired {
                skill: skill.clone(),
                sc_better: better,
                participants: of,
            });
        }
        Ok(UserStudyMetrics {
            trials,
            groups,
            paired,
        })
    }
}

/// One trial's measures.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Trial {
    pub seed: u64,
    pub profile: String,
    pub skill: String,
    /// `dc` or `sc`.
    pub mode: String,
    pub fh: f64,
    pub fx: f64,
    /// `F_x` of the operator's noiseless intended path (the same in both modes).
    pub fx_intended: f64,
}

/// The trials of one skill and mode.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Group {
    pub skill: String,
    pub mode: String,
    pub n: usize,
    pub fh_mean: f64,
    pub fh_median: f64,
    pub fx_mean: f64,
    pub fx_median: f64,
    pub fx_intended_mean: f64,
}

/// Participants whose shared-control `F_x` is below their direct-control one.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Paired {
    pub skill: String,
    pub sc_better: usize,
    pub participants: usize,
}

/// The study's outcome.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct UserStudyMetrics {
    pub trials: Vec<Trial>,
    pub groups: Vec<Group>,
    pub paired: Vec<Paired>,
}

impl UserStudyMetrics {
    /// The group of `skill` in mode `dc` / `sc`.
    pub fn group(&self, skill: &str, mode: &str) -> Option<&Group> {
        self.groups
            .iter()
            .find(|g| g.skill == skill && g.mode == mode)
    }
}
