//! The paper's experiments (Sec. IV-B to IV-E, method §8) as closed-loop simulations.
//!
//! A *session* couples a simulated operator, the MPC step and a robot that executes the plans,
//! at 50 Hz, with optional one-way delays (see [`session`]):
//!
//! ```text
//! h_k = operator(t_k)  →(d_os)→  P_k = MPC(window, ẽ(t_k), t_k)  →(d_sr)→  x(τ) = P(τ)  or  P(t_c + τ − arrival)
//! ```
//!
//! and returns a per-cycle trace: mode, chosen and true skill, posterior, the operator's
//! direct-control position and the robot's executed one, violations against the true
//! environment, clearances, solver work. The experiments are sets of sessions plus the
//! measures of their traces:
//!
//! | experiment | sessions | measures |
//! |---|---|---|
//! | [`SwitchExperiment`] (IV-B) | wave → cycloid at 20 s, SC, seeds | recognition delay, settled identification accuracy |
//! | [`BoundaryExperiment`] (IV-C) | a pattern 2 cm over a static edge, DC / MI / SC | violations, `F_x`, amplitude kept |
//! | [`EdgeExperiment`] (IV-D) | the scenario with an edge sweeping to the board's centre, DC / MI / SC | violations, minimum clearance |
//! | [`UserStudy`] (IV-E) | 11 novices × wave, cycloid × DC, SC | `F_h`, `F_x` |
//! | [`LatencySweep`] | 0–200 ms each way, compensated or not, SC, IV-D's scenario | velocity and plan errors, plan jumps, violations |
//!
//! Each experiment lists its sessions (`sessions()`) and measures their traces (`evaluate()`),
//! so a shell may run the sessions in any order or in parallel; [`Suite`] bundles them.
//!
//! Contract: pure and deterministic — the same settings and seeds give the same traces and
//! metrics bit for bit. No clocks: the caller times MPC steps through a [`StepClock`]. Bad
//! settings are [`CoreError`]s.

mod constrained;
mod latency;
pub mod metrics;
pub mod population;
mod session;
mod switch;
#[cfg(test)]
mod tests;
mod user_study;

pub use constrained::{
    mode_name, script_from_centre, BoundaryExperiment, ConstraintMetrics, ConstraintRun,
    EdgeExperiment, ModeSummary, MODES,
};
pub use latency::{LatencyMetrics, LatencyRow, LatencySweep};
pub use session::{
    run_session, CycleDetail, CycleRecord, Delays, SessionSpec, SessionTrace, StepClock, World,
    MAX_DELAY_S,
};
pub use switch::{SwitchExperiment, SwitchMetrics, SwitchRun, GENTLE_TURNS};
pub use user_study::{
    profile_named, Group, Paired, Participant, Trial, UserStudy, UserStudyMetrics, STUDY_MODES,
};

use control_core::error::{CoreError, CoreResult};
use control_core::measures::MeasureConfig;

/// Which experiment a session belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    Switch,
    SwitchTightTurns,
    Boundary,
    Edge,
    UserStudy,
    Latency,
    /// The operator population (`population`), run by the shell beside the suite.
    Population,
}

/// All experiments.
#[derive(Clone, Debug, PartialEq)]
pub struct Suite {
    pub switch: SwitchExperiment,
    /// The switch with the standard scenario's tight turns (a diagnosis, see [`GENTLE_TURNS`]).
    pub switch_tight_turns: SwitchExperiment,
    pub boundary: BoundaryExperiment,
    pub edge: EdgeExperiment,
    pub user_study: UserStudy,
    pub latency: LatencySweep,
    /// Settings of the fit measures `F_h`, `F_x`.
    pub measures: MeasureConfig,
}

/// Every experiment's outcome.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SuiteMetrics {
    pub switch: SwitchMetrics,
    pub switch_tight_turns: SwitchMetrics,
    pub boundary: ConstraintMetrics,
    pub edge: ConstraintMetrics,
    pub user_study: UserStudyMetrics,
    pub latency: LatencyMetrics,
}

impl Suite {
    /// The full settings: each experiment's `standard()`.
    pub fn standard() -> Self {
        Self {
            switch: SwitchExperiment::standard(),
            switch_tight_turns: SwitchExperiment::tight_turns(),
            boundary: BoundaryExperiment::standard(),
            edge: EdgeExperiment::standard(),
            user_study: UserStudy::standard(),
            latency: LatencySweep::standard(),
            measures: MeasureConfig::default(),
        }
    }

    /// Short sessions and few seeds, for tests and smoke runs (the switch at 8 s).
    pub fn quick() -> Self {
        let s = Self::standard();
        Self {
            switch: SwitchExperiment {
                seeds: vec![1],
                duration_s: 14.0,
                switch_at_s: 8.0,
                ..s.switch
            },
            switch_tight_turns: SwitchExperiment {
                seeds: vec![1],
                duration_s: 14.0,
                switch_at_s: 8.0,
                ..s.switch_tight_turns
            },
            boundary: BoundaryExperiment {
                seeds: vec![1],
                skills: vec!["wave".into()],
                duration_s: 8.0,
                ..s.boundary
            },
            edge: EdgeExperiment {
                seeds: vec![1],
                duration_s: 14.0,
                ..s.edge
            },
            user_study: UserStudy {
                participants: s.user_study.participants[..2].to_vec(),
                duration_s: 7.0,
                ..s.user_study
            },
            latency: LatencySweep {
                one_way_ms: vec![0.0, 100.0],
                seeds: vec![1],
                duration_s: 10.0,
                ..s.latency
            },
            measures: s.measures,
        }
    }

    /// Every session, tagged with its experiment, in the order [`Self::evaluate`] expects.
    pub fn sessions(&self) -> CoreResult<Vec<(Part, SessionSpec)>> {
        let tag = |part: Part, v: Vec<SessionSpec>| v.into_iter().map(move |s| (part, s));
        Ok(tag(Part::Switch, self.switch.sessions())
            .chain(tag(
                Part::SwitchTightTurns,
                self.switch_tight_turns.sessions(),
            ))
            .chain(tag(Part::Boundary, self.boundary.sessions()?))
            .chain(tag(Part::Edge, self.edge.sessions()))
            .chain(tag(Part::UserStudy, self.user_study.sessions()?))
            .chain(tag(Part::Latency, self.latency.sessions()))
            .collect())
    }

    /// Measures the traces of [`Self::sessions`], given in the same order.
    pub fn evaluate(
        &self,
        sessions: &[(Part, SessionSpec)],
        traces: &[SessionTrace],
    ) -> CoreResult<SuiteMetrics> {
        if sessions.len() != traces.len() {
            return Err(CoreError::InvalidConfig(format!(
                "{} traces for {} sessions",
                traces.len(),
                sessions.len()
            )));
        }
        let of = |part: Part| -> Vec<SessionTrace> {
            sessions
                .iter()
                .zip(traces)
                .filter(|((p, _), _)| *p == part)
                .map(|(_, t)| t.clone())
                .collect()
        };
        Ok(SuiteMetrics {
            switch: self.switch.evaluate(&of(Part::Switch))?,
            switch_tight_turns: self
                .switch_tight_turns
                .evaluate(&of(Part::SwitchTightTurns))?,
            boundary: self
                .boundary
                .evaluate(&of(Part::Boundary), &self.measures)?,
            edge: self.edge.evaluate(&of(Part::Edge))?,
            user_study: self
                .user_study
                .evaluate(&of(Part::UserStudy), &self.measures)?,
            latency: self.latency.evaluate(&of(Part::Latency))?,
        })
    }

    /// Runs every session in turn and measures them.
    pub fn run(&self, clock: &mut dyn StepClock) -> CoreResult<(SuiteMetrics, Vec<SessionTrace>)> {
        let sessions = self.sessions()?;
        let traces = sessions
            .iter()
            .map(|(_, s)| run_session(s, clock))
            .collect::<CoreResult<Vec<_>>>()?;
        Ok((self.evaluate(&sessions, &traces)?, traces))
    }
}
