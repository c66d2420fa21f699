//! The operator population benchmark: many seeded simulated novices, defined as data.
//!
//! The paper's study has 11 participants drawing one skill each along a straight line. Real
//! operators turn (curvature 4–20 1/m on a small board), draw patterns of 1.5–6 cm at 0.4–3 Hz
//! and 0.03–0.25 m/s, loop either way, pause, and switch skill whenever they like. A
//! [`Population`] is a list of [`OperatorGroup`]s, each a count of operators and a range per
//! property; operator `j` of group `g` draws every property uniformly from its range with
//! `ChaCha8Rng` seeded by `(seed, g, j)`:
//!
//! ```text
//! κ_turn ~ U[turn_curvature],  A ~ U[amplitude_m],  v0 ~ U[speed_mps],
//! f_Hz   ~ U[f_lo, min(f_hi, a_lat / (2π A), f_spatial_max · v0)]      (lateral speed ≤ a_lat)
//! κ_turn ← min(κ_turn, turn_pattern_max / A)                           (σκ < 1: no cusping U-turns)
//! segments: skills drawn without immediate repeats, lengths ~ U[segment_s] until duration_s
//! wave (A, f_Hz / v0, β),  cycloid (A, ±f_Hz / v0, β) (direction per segment),  line ()
//! ```
//!
//! and each profile field (tremor, drift, lag, bias, pauses) from its range. An operator with
//! `steering = "board"` keeps to a board (enlarged so that a U-turn of radius `1/κ_turn` fits
//! between its edges with the pattern), turning back at `κ_turn`; one with `steering = "none"`
//! runs open loop along a straight route on an unbounded plane. Every operator is run twice on
//! the same commands, in direct and in shared control ([`Population::sessions`]); the measures
//! are in `measure`.
//!
//! Contract: pure and deterministic — the same population gives the same operators, sessions
//! and metrics bit for bit. Bad ranges are [`CoreError`]s.

mod evaluate;
mod fidelity;
mod measure;
#[cfg(test)]
mod probes;
mod segments;
mod speed;
#[cfg(test)]
mod tests;

pub use evaluate::{OperatorMetrics, PopulationMetrics, SkillFigures};
pub use fidelity::WindowFidelity;
pub use measure::{percentile, replay_detector, DetectorPoint, Recognition, SETTLE_S};
pub use speed::{period_speed_cv, shape_distances};

use std::f64::consts::{PI, TAU};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::operator_model::{
    named_skill, NoviceProfile, OperatorScript, PathStart, Segment, SteeringRegion,
};
use control_core::constraints::{Board, Environment};
use control_core::error::{in_range, CoreError, CoreResult};
use control_core::mpc::{Assist, MpcConfig};
use control_core::skill::file::SkillFile;
use control_core::skill::{builtin_skills, Skill};

use super::session::{SessionSpec, World};

/// A closed range `[lo, hi]` drawn uniformly (`lo == hi` is a constant).
pub type Range = [f64; 2];

/// How a group's operators keep to the board.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Steering {
    /// They watch their own point and turn back near the board's edge.
    Board,
    /// Open loop along a straight route, on an unbounded plane.
    None,
}

/// A group of operators with a range per property. See the module docs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorGroup {
    /// A name for the table.
    pub name: String,
    /// Operators in the group.
    pub count: usize,
    pub steering: Steering,
    /// Skills the operators switch between, by name.
    pub skills: Vec<String>,
    /// Length of a skill segment (s).
    pub segment_s: Range,
    /// Curvature of the turns back at the board's edge (1/m).
    pub turn_curvature: Range,
    /// Wave amplitude and loop radius (m).
    pub amplitude_m: Range,
    /// Pattern frequency and loop rate (Hz).
    pub frequency_hz: Range,
    /// Speed along the underlying path (m/s).
    pub speed_mps: Range,
    pub tremor_rms_mps: Range,
    pub tremor_corr_s: Range,
    pub amplitude_drift: Range,
    pub frequency_drift: Range,
    pub drift_time_s: Range,
    pub lag_s: Range,
    pub bias_mps: Range,
    pub pause_rate_hz: Range,
    pub pause_mean_s: Range,
}

/// Shared settings and the groups.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Population {
    /// Seed of all draws.
    pub seed: u64,
    /// Session length of every operator (s).
    pub duration_s: f64,
    /// Half extents of the smallest board (m); enlarged per operator to fit its turns.
    pub board_half_extents: [f64; 2],
    /// Largest lateral pattern speed `2π f A` an operator draws (m/s).
    pub max_lateral_speed_mps: f64,
    /// Largest spatial frequency `f_Hz / v0` (cycles per metre; the skills' bound is 60).
    pub max_spatial_frequency: f64,
    /// Largest `σ κ_turn` (a wave whose turns make it cusp is not drawn).
    pub turn_pattern_max: f64,
    /// Joystick saturation per axis (m/s).
    pub joystick_max_mps: f64,
    /// Fitting window of the local pattern fidelity (s).
    pub fidelity_window_s: f64,
    /// A cycle counts as "in a turn" when the intended path's curvature exceeded this in the
    /// estimation window before it (1/m).
    pub turn_threshold: f64,
    /// Demonstration patterns (`figure8`, `zigzag`) the controller knows as skills learned
    /// from a simulated expert's 20 s demonstration, next to the three built-ins. The
    /// operators who perform them perform the analytic pattern.
    #[serde(default)]
    pub learned: Vec<String>,
    pub groups: Vec<OperatorGroup>,
}

/// One drawn operator.
#[derive(Clone, Debug)]
pub struct PopulationOperator {
    /// `group/index`.
    pub label: String,
    pub group: String,
    pub steering: Steering,
    pub turn_curvature: f64,
    pub amplitude_m: f64,
    pub frequency_hz: f64,
    pub speed_mps: f64,
    /// The skills of its segments, in order.
    pub skills: Vec<String>,
    pub script: OperatorScript,
    pub world: World,
}

fn draw(rng: &mut ChaCha8Rng, r: Range) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

fn check_range(what: &'static str, r: Range, min: f64, max: f64) -> CoreResult<()> {
    in_range(what, r[0], min, max)?;
    in_range(what, r[1], r[0], max)?;
    Ok(())
}

impl OperatorGroup {
    fn validate(&self) -> CoreResult<()> {
        if self.skills.is_empty() || self.count > 10_000 {
            return Err(CoreError::InvalidConfig(format!(
                "group {}: needs at least one skill and at most 10000 operators",
                self.name
            )));
        }
        for s in &self.skills {
            named_skill(s)?;
        }
        check_range("segment_s", self.segment_s, 1.0, 3600.0)?;
        check_range("turn_curvature", self.turn_curvature, 0.1, 100.0)?;
        check_range("amplitude_m", self.amplitude_m, 1e-3, 0.25)?;
        check_range("frequency_hz", self.frequency_hz, 0.05, 10.0)?;
        check_range("speed_mps", self.speed_mps, 0.01, 1.0)?;
        check_range("tremor_rms_mps", self.tremor_rms_mps, 0.0, 1.0)?;
        check_range("tremor_corr_s", self.tremor_corr_s, 1e-3, 10.0)?;
        check_range("amplitude_drift", self.amplitude_drift, 0.0, 0.9)?;
        check_range("frequency_drift", self.frequency_drift, 0.0, 0.9)?;
        check_range("drift_time_s", self.drift_time_s, 0.1, 1e4)?;
        check_range("lag_s", self.lag_s, 0.0, 2.0)?;
        check_range("bias_mps", self.bias_mps, 0.0, 1.0)?;
        check_range("pause_rate_hz", self.pause_rate_hz, 0.0, 10.0)?;
        check_range("pause_mean_s", self.pause_mean_s, 0.01, 600.0)?;
        Ok(())
    }

    fn profile(&self, rng: &mut ChaCha8Rng, joystick: f64) -> NoviceProfile {
        NoviceProfile {
            tremor_rms_mps: draw(rng, self.tremor_rms_mps),
            tremor_corr_s: draw(rng, self.tremor_corr_s),
            amplitude_drift: draw(rng, self.amplitude_drift),
            frequency_drift: draw(rng, self.frequency_drift),
            drift_time_s: draw(rng, self.drift_time_s),
            lag_s: draw(rng, self.lag_s),
            bias_mps: draw(rng, self.bias_mps),
            pause_rate_hz: draw(rng, self.pause_rate_hz),
            pause_mean_s: draw(rng, self.pause_mean_s),
            max_speed_mps: joystick,
        }
    }
}

impl Population {
    /// Checks the shared settings and every group.
    pub fn validate(&self) -> CoreResult<()> {
        in_range("duration_s", self.duration_s, 2.0, 3600.0)?;
        for d in 0..2 {
            in_range("board_half_extents", self.board_half_extents[d], 0.05, 10.0)?;
        }
        in_range(
            "max_lateral_speed_mps",
            self.max_lateral_speed_mps,
            0.01,
            5.0,
        )?;
        in_range(
            "max_spatial_frequency",
            self.max_spatial_frequency,
            1.0,
            60.0,
        )?;
        in_range("turn_pattern_max", self.turn_pattern_max, 0.05, 5.0)?;
        in_range("joystick_max_mps", self.joystick_max_mps, 0.05, 10.0)?;
        in_range("fidelity_window_s", self.fidelity_window_s, 0.5, 20.0)?;
        in_range("turn_threshold", self.turn_threshold, 0.0, 100.0)?;
        for name in &self.learned {
            if !crate::demonstrations::NAMES.contains(&name.as_str()) {
                return Err(CoreError::Unknown {
                    kind: "demonstration pattern",
                    name: name.clone(),
                });
            }
        }
        self.groups.iter().try_for_each(OperatorGroup::validate)
    }

    /// The same population with at most `n` operators per group (a quick subset).
    pub fn subset(&self, n: usize) -> Self {
        let mut p = self.clone();
        for g in &mut p.groups {
            g.count = g.count.min(n);
        }
        p
    }

    /// Every operator, group by group.
    pub fn operators(&self) -> CoreResult<Vec<PopulationOperator>> {
        self.validate()?;
        let mut out = Vec::new();
        for (gi, g) in self.groups.iter().enumerate() {
            for j in 0..g.count {
                let stream = self.seed ^ ((gi as u64 + 1) << 40) ^ (j as u64 + 1);
                out.push(self.operator(g, j, &mut ChaCha8Rng::seed_from_u64(stream))?);
            }
        }
        Ok(out)
    }

    fn operator(
        &self,
        g: &OperatorGroup,
        j: usize,
        rng: &mut ChaCha8Rng,
    ) -> CoreResult<PopulationOperator> {
        let amplitude = draw(rng, g.amplitude_m);
        let speed = draw(rng, g.speed_mps);
        let f_hi = g.frequency_hz[1]
            .min(self.max_lateral_speed_mps / (TAU * amplitude))
            .min(self.max_spatial_frequency * speed)
            .max(g.frequency_hz[0]);
        let frequency = draw(rng, [g.frequency_hz[0], f_hi]);
        let turn = draw(rng, g.turn_curvature).min(self.turn_pattern_max / amplitude);
        let profile = g.profile(rng, self.joystick_max_mps);
        let heading = TAU * rng.random::<f64>() - PI;
        let mut skills: Vec<String> = Vec::new();
        let mut segments = Vec::new();
        let mut t = 0.0;
        // A segment starts only when there is time left to perform it (at least the shortest
        // segment length), so that no switch is censored by the session's end.
        while segments.is_empty() || t + g.segment_s[0] <= self.duration_s {
            let choices: Vec<&String> = g
                .skills
                .iter()
                .filter(|s| g.skills.len() == 1 || skills.last() != Some(*s))
                .collect();
            let name = choices[rng.random_range(0..choices.len())].clone();
            let beta = TAU * rng.random::<f64>() - PI;
            let direction = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let mut theta = vec![speed, heading, 0.0, 0.0];
            match name.as_str() {
                "wave" | "figure8" | "zigzag" => {
                    theta.extend_from_slice(&[amplitude, frequency / speed, beta])
                }
                "cycloid" => {
                    theta.extend_from_slice(&[amplitude, direction * frequency / speed, beta])
                }
                _ => {}
            }
            let path = if segments.is_empty() {
                PathStart::Given
            } else {
                PathStart::Continue
            };
            segments.push(Segment::named(t, &name, theta, path)?);
            skills.push(name);
            t += draw(rng, g.segment_s);
        }
        let (start, steering, world) = match g.steering {
            Steering::None => (
                [0.0, 0.0],
                None,
                World::Static(Environment::unconstrained()),
            ),
            Steering::Board => {
                // Room for a U-turn of radius 1/κ with the pattern on both sides, and a margin.
                let need = 1.0 / turn + 2.0 * amplitude + 0.03;
                let half = self.board_half_extents.map(|h| h.max(need));
                let board = Board {
                    min: [-half[0], -half[1]],
                    max: half,
                };
                let mut region = SteeringRegion::new(board.min, board.max);
                region.max_curvature = turn;
                let env = Environment {
                    board: Some(board),
                    ..Environment::default()
                };
                ([0.0, 0.0], Some(region), World::Static(env))
            }
        };
        let script = OperatorScript {
            segments,
            profile,
            seed: rng.random::<u64>(),
            start,
            steering,
        };
        script.validate()?;
        Ok(PopulationOperator {
            label: format!("{}/{j}", g.name),
            group: g.name.clone(),
            steering: g.steering,
            turn_curvature: turn,
            amplitude_m: amplitude,
            frequency_hz: frequency,
            speed_mps: speed,
            skills,
            script,
            world,
        })
    }

    /// Two sessions per operator, on the same commands: direct control, then shared control
    /// with `mpc` (its `assist` is set per session), against [`Population::controller_skills`].
    pub fn sessions(
        &self,
        operators: &[PopulationOperator],
        mpc: &MpcConfig,
    ) -> CoreResult<Vec<SessionSpec>> {
        self.sessions_with(operators, mpc, &self.controller_skills()?)
    }

    /// [`Population::sessions`] against `skills`, for a caller that has learned the skills
    /// already ([`Population::skills_from`]).
    pub fn sessions_with(
        &self,
        operators: &[PopulationOperator],
        mpc: &MpcConfig,
        skills: &[Skill],
    ) -> CoreResult<Vec<SessionSpec>> {
        Ok(operators
            .iter()
            .flat_map(|op| {
                [Assist::Direct, Assist::Shared].map(|assist| {
                    let mut spec = SessionSpec::new(
                        format!("population {} {}", op.label, super::mode_name(assist)),
                        op.script.clone(),
                        assist,
                        op.world.clone(),
                        self.duration_s,
                    );
                    spec.mpc = MpcConfig {
                        assist,
                        ..mpc.clone()
                    };
                    spec.skills = skills.to_vec();
                    spec
                })
            })
            .collect())
    }

    /// The controller's skills: the built-ins, then each of [`Population::learned`] as
    /// learned from [`crate::demonstrations::learned`].
    pub fn controller_skills(&self) -> CoreResult<Vec<Skill>> {
        let files = self
            .learned
            .iter()
            .map(|name| crate::demonstrations::learned(name))
            .collect::<CoreResult<Vec<_>>>()?;
        Self::skills_from(&files)
    }

    /// The built-ins, then the skills of `files` in order: [`Population::controller_skills`]
    /// from skill files learned already.
    pub fn skills_from(files: &[SkillFile]) -> CoreResult<Vec<Skill>> {
        let mut skills = builtin_skills();
        for file in files {
            skills.push(file.skill()?);
        }
        Ok(skills)
    }
}
