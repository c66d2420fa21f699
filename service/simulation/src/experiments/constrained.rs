//! IV-C and IV-D: direct control, minimal intervention and shared control against constraints.
//!
//! **IV-C, a static boundary.** An operator draws a skill along a long board ("strip", right to
//! left, no steering) on a path that drifts slowly towards the top edge, so that the pattern
//! reaches it a few seconds after the warm-up and would be several centimetres over it by the
//! end (the paper's Fig. 7): direct control leaves the board, minimal intervention clips the
//! pattern at the edge, shared control should bend the path and keep the pattern. Per run:
//!
//! ```text
//! violations       cycles whose robot samples leave the board by > 1e-6 m, and the deepest
//! F_x              of the robot's path from measure_from on, with the intended skill
//! amplitude kept   A_fit(robot path) / A_fit(operator's direct-control path)
//! ```
//!
//! **IV-D, a moving straight edge.** The standard scenario (board + an edge sweeping in from the
//! left): violations and the minimum clearance to the edge for each mode.

use std::f64::consts::PI;

use crate::operator_model::{named_skill, NoviceProfile, OperatorScript, Segment, SimOperator};
use crate::scenario::Scenario;
use control_core::constraints::{Board, Environment};
use control_core::error::CoreResult;
use control_core::measures::MeasureConfig;
use control_core::mpc::Assist;

use super::metrics::{direct_path_fit, executed_fit, fitted_amplitude, mean, Safety};
use super::session::{SessionSpec, SessionTrace, World};
use super::switch::paired;

/// The three modes compared, in report order.
pub const MODES: [Assist; 3] = [Assist::Direct, Assist::MinimalIntervention, Assist::Shared];

/// A short name of a mode: `dc`, `mi`, `sc`.
pub fn mode_name(assist: Assist) -> &'static str {
    match assist {
        Assist::Direct => "dc",
        Assist::MinimalIntervention => "mi",
        Assist::Shared => "sc",
    }
}

/// A script of the standard skill `skill` heading `heading` whose underlying path starts at
/// `centre` (the commanded point is offset from it by the pattern), with no steering.
pub fn script_from_centre(
    skill: &str,
    seed: u64,
    profile: NoviceProfile,
    centre: [f64; 2],
    heading: f64,
) -> CoreResult<OperatorScript> {
    let skill = named_skill(skill)?;
    let theta = OperatorScript::standard_theta(skill.as_ref(), heading);
    let mut script = OperatorScript {
        segments: vec![Segment::given(0.0, skill, theta)],
        profile,
        seed,
        start: centre,
        steering: None,
    };
    // Where the path's point is when the commanded point starts at `centre`; shift by the offset.
    let first = SimOperator::new(script.clone())?.sample(script.session_start())?;
    for ((start, c), p) in script.start.iter_mut().zip(centre).zip(first.path_position) {
        *start += c - p;
    }
    Ok(script)
}

/// Settings of the static-boundary experiment (IV-C).
#[derive(Clone, Debug, PartialEq)]
pub struct BoundaryExperiment {
    pub seeds: Vec<u64>,
    /// Intended skills, by name.
    pub skills: Vec<String>,
    pub profile: NoviceProfile,
    pub duration_s: f64,
    /// Start of the measured part (after the warm-up) (s).
    pub measure_from_s: f64,
    /// The strip board.
    pub board: Board,
    /// Start of the underlying path (m).
    pub start: [f64; 2],
    /// Heading of the underlying path (rad).
    pub heading: f64,
}

impl BoundaryExperiment {
    /// Wave and cycloid, three novices each, 12 s along a 2 m × 0.34 m strip. The path starts
    /// with the pattern's top (amplitude 5 cm) 4 cm below the top edge and rises at 0.06 rad
    /// (7 mm/s): without bias it meets the edge after about 5.5 s and would end 4.6 cm over it.
    pub fn standard() -> Self {
        Self {
            seeds: vec![1, 2, 3],
            skills: vec!["wave".into(), "cycloid".into()],
            profile: NoviceProfile::novice(),
            duration_s: 12.0,
            measure_from_s: 2.0,
            board: Board {
                min: [-1.0, -0.17],
                max: [1.0, 0.17],
            },
            start: [0.7, 0.08],
            heading: PI - 0.06,
        }
    }

    fn runs(&self) -> impl Iterator<Item = (&str, u64, Assist)> + '_ {
        self.skills.iter().flat_map(move |skill| {
            self.seeds
                .iter()
                .flat_map(move |&seed| MODES.into_iter().map(move |m| (skill.as_str(), seed, m)))
        })
    }

    /// The sessions: skill × seed × mode.
    pub fn sessions(&self) -> CoreResult<Vec<SessionSpec>> {
        let env = Environment {
            board: Some(self.board),
            ..Environment::unconstrained()
        };
        self.runs()
            .map(|(skill, seed, assist)| {
                let script =
                    script_from_centre(skill, seed, self.profile, self.start, self.heading)?;
                Ok(SessionSpec::new(
                    format!("boundary {skill} seed {seed} {}", mode_name(assist)),
                    script,
                    assist,
                    World::Static(env.clone()),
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
    ) -> CoreResult<ConstraintMetrics> {
        let mut runs = Vec::new();
        for (trace, (skill, seed, assist)) in paired("boundary", traces, self.runs())? {
            let pattern = named_skill(skill)?;
            let fit = executed_fit(trace, pattern.as_ref(), self.measure_from_s, cfg)?;
            let reference = direct_path_fit(trace, pattern.as_ref(), self.measure_from_s, cfg)?;
            runs.push(ConstraintRun {
                skill: skill.to_string(),
                seed,
                mode: mode_name(assist).into(),
                safety: Safety::of(trace, 0.0),
                fx: Some(fit.value),
                amplitude_kept: Some(fitted_amplitude(&fit)? / fitted_amplitude(&reference)?),
            });
        }
        Ok(ConstraintMetrics::from_runs(runs))
    }
}

/// The standard scenario with the edge sweeping from x = −0.35 m to the board's centre line and
/// back every 12 s. The default sweep (to x = −0.12 m) stays clear of these operators' direct
/// control path (1.4 cm minimum clearance over 3 seeds × 40 s), so nothing would need avoiding.
pub fn intruding_edge() -> Scenario {
    Scenario {
        edge_sweep: (-0.35, 0.0),
        ..Scenario::default()
    }
}

/// Settings of the moving-edge experiment (IV-D).
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeExperiment {
    pub seeds: Vec<u64>,
    pub profile: NoviceProfile,
    pub duration_s: f64,
    /// The session: board, edge sweep, operator (wave, then cycloid).
    pub scenario: Scenario,
}

impl EdgeExperiment {
    /// Three novices, 40 s of the standard scenario with [`intruding_edge`].
    pub fn standard() -> Self {
        Self {
            seeds: vec![1, 2, 3],
            profile: NoviceProfile::novice(),
            duration_s: 40.0,
            scenario: intruding_edge(),
        }
    }

    fn runs(&self) -> impl Iterator<Item = (u64, Assist)> + '_ {
        self.seeds
            .iter()
            .flat_map(|&seed| MODES.into_iter().map(move |m| (seed, m)))
    }

    /// The sessions: seed × mode.
    pub fn sessions(&self) -> Vec<SessionSpec> {
        self.runs()
            .map(|(seed, assist)| {
                SessionSpec::new(
                    format!("edge seed {seed} {}", mode_name(assist)),
                    self.scenario.operator(seed, self.profile),
                    assist,
                    World::Scenario(self.scenario.clone()),
                    self.duration_s,
                )
            })
            .collect()
    }

    /// The metrics of the sessions' traces (in the order of [`Self::sessions`]).
    pub fn evaluate(&self, traces: &[SessionTrace]) -> CoreResult<ConstraintMetrics> {
        let runs = paired("edge", traces, self.runs())?
            .into_iter()
            .map(|(trace, (seed, assist))| ConstraintRun {
                skill: "wave then cycloid".into(),
                seed,
                mode: mode_name(assist).into(),
                safety: Safety::of(trace, 0.0),
                fx: None,
                amplitude_kept: None,
            })
            .collect();
        Ok(ConstraintMetrics::from_runs(runs))
    }
}

/// One session's outcome.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ConstraintRun {
    pub skill: String,
    pub seed: u64,
    /// `dc`, `mi` or `sc`.
    pub mode: String,
    pub safety: Safety,
    /// `F_x` of the robot's path with the intended skill (IV-C).
    pub fx: Option<f64>,
    /// Fitted amplitude of the robot's path over that of the direct-control path (IV-C).
    pub amplitude_kept: Option<f64>,
}

/// All sessions of one mode together.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ModeSummary {
    pub mode: String,
    pub safety: Safety,
    /// Mean over the runs, where measured.
    pub fx_mean: Option<f64>,
    pub amplitude_kept_mean: Option<f64>,
}

/// An experiment's outcome: per mode, and per run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ConstraintMetrics {
    pub modes: Vec<ModeSummary>,
    pub runs: Vec<ConstraintRun>,
}

impl ConstraintMetrics {
    fn from_runs(runs: Vec<ConstraintRun>) -> Self {
        let modes = MODES
            .iter()
            .map(|&m| {
                let name = mode_name(m);
                let of_mode: Vec<&ConstraintRun> = runs.iter().filter(|r| r.mode == name).collect();
                let fx: Vec<f64> = of_mode.iter().filter_map(|r| r.fx).collect();
                let kept: Vec<f64> = of_mode.iter().filter_map(|r| r.amplitude_kept).collect();
                ModeSummary {
                    mode: name.into(),
                    safety: of_mode
                        .iter()
                        .fold(Safety::empty(), |s, r| s.merge(r.safety)),
                    fx_mean: mean(&fx),
                    amplitude_kept_mean: mean(&kept),
                }
            })
            .collect();
        Self { modes, runs }
    }

    /// The summary of mode `dc`, `mi` or `sc`.
    pub fn mode(&self, name: &str) -> Option<&ModeSummary> {
        self.modes.iter().find(|m| m.mode == name)
    }
}
