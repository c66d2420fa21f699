//! IV-B: the skill switch. The standard wave, then the standard cycloid from `switch_at_s`, in
//! shared control on the scenario's board (no edge), over several seeds. The operators keep to
//! the board with turns of [`GENTLE_TURNS`] curvature; [`SwitchExperiment::tight_turns`] is the
//! same with the standard steering, which the identifier cannot follow (see there).
//!
//! ```text
//! t_s      = the operator's command switch time (script switch + reaction lag)
//! t_r      = recognised_at(cycloid, from t_s)            first shared cycle from which on the
//!                                                        chosen skill is the cycloid
//! delay    = t_r − t_s
//! accuracy = settled shared cycles choosing the true skill / settled shared cycles
//! ```

use crate::operator_model::NoviceProfile;
use crate::scenario::Scenario;
use control_core::error::{CoreError, CoreResult};
use control_core::mpc::Assist;

use super::metrics::{mean, median, recognised_at, settled_identification};
use super::session::{SessionSpec, SessionTrace, World};

/// Turn curvature (1/m) of the standard switch experiment's operators. With the standard
/// steering's 15 1/m the wave's turns (`σκ` up to 0.75, nearly cusping) look like loops and the
/// identifier takes about a third of the wave for a cycloid, also for a noiseless operator; at
/// 8 1/m and below the wave is identified in ≥ 98 % of settled cycles (measured on the standard
/// board, 3 seeds × 30 s).
pub const GENTLE_TURNS: f64 = 8.0;

/// Settings of the switch experiment.
#[derive(Clone, Debug, PartialEq)]
pub struct SwitchExperiment {
    /// One session per seed.
    pub seeds: Vec<u64>,
    /// The operators' profile.
    pub profile: NoviceProfile,
    /// Session length (s).
    pub duration_s: f64,
    /// Script time of the switch (s).
    pub switch_at_s: f64,
    /// Curvature (1/m) at which the operators turn back at the board's edge; `None`: the
    /// standard steering's (15 1/m, turns of 6.7 cm radius).
    pub steering_max_curvature: Option<f64>,
    /// Settling time excluded from the accuracy after every switch and shared-control entry
    /// (s); `None`: the population measures' [`super::population::SETTLE_S`].
    pub settle_s: Option<f64>,
}

impl SwitchExperiment {
    /// Six novices, 30 s sessions, the switch at 20 s.
    pub fn standard() -> Self {
        Self {
            seeds: (1..=6).collect(),
            profile: NoviceProfile::novice(),
            duration_s: 30.0,
            switch_at_s: 20.0,
            steering_max_curvature: Some(GENTLE_TURNS),
            settle_s: None,
        }
    }

    /// The same with the standard scenario's tight turns (15 1/m).
    pub fn tight_turns() -> Self {
        Self {
            steering_max_curvature: None,
            ..Self::standard()
        }
    }

    fn scenario(&self) -> Scenario {
        Scenario {
            switch_at_s: self.switch_at_s,
            edge: false,
            ..Scenario::default()
        }
    }

    /// The sessions, one per seed.
    pub fn sessions(&self) -> Vec<SessionSpec> {
        let sc = self.scenario();
        self.seeds
            .iter()
            .map(|&seed| {
                let mut script = sc.operator(seed, self.profile);
                if let (Some(k), Some(region)) =
                    (self.steering_max_curvature, script.steering.as_mut())
                {
                    region.max_curvature = k;
                }
                let turns = if self.steering_max_curvature.is_some() {
                    ""
                } else {
                    " tight turns"
                };
                SessionSpec::new(
                    format!("switch{turns} seed {seed}"),
                    script,
                    Assist::Shared,
                    World::Scenario(sc.clone()),
                    self.duration_s,
                )
            })
            .collect()
    }

    /// The metrics of the sessions' traces (in the order of [`Self::sessions`]).
    pub fn evaluate(&self, traces: &[SessionTrace]) -> CoreResult<SwitchMetrics> {
        let mut runs = Vec::new();
        let (mut correct, mut counted) = (0, 0);
        for (trace, &seed) in paired("switch", traces, self.seeds.iter())? {
            let cycloid = trace.skill_index("cycloid").ok_or(CoreError::Unknown {
                kind: "skill",
                name: "cycloid".into(),
            })?;
            let switch_s = trace.switch_times.first().copied().ok_or_else(|| {
                CoreError::InvalidConfig("the switch lies beyond the session".into())
            })?;
            let recognised_s = recognised_at(trace, cycloid, switch_s);
            let settle = self.settle_s.unwrap_or(super::population::SETTLE_S);
            let (c, n) = settled_identification(trace, settle);
            correct += c;
            counted += n;
            runs.push(SwitchRun {
                seed,
                switch_s,
                recognised_s,
                delay_s: recognised_s.map(|r| r - switch_s),
                accuracy: ratio(c, n),
            });
        }
        let delays: Vec<f64> = runs.iter().filter_map(|r| r.delay_s).collect();
        Ok(SwitchMetrics {
            recognised: delays.len(),
            sessions: runs.len(),
            delay_mean_s: mean(&delays),
            delay_median_s: median(&delays),
            delay_max_s: delays.iter().copied().reduce(f64::max),
            accuracy: ratio(correct, counted),
            runs,
        })
    }
}

/// One seed's outcome.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SwitchRun {
    pub seed: u64,
    /// When the operator's commands switched (s).
    pub switch_s: f64,
    /// When the cycloid was recognised for good (s), if it was.
    pub recognised_s: Option<f64>,
    /// `recognised_s − switch_s`.
    pub delay_s: Option<f64>,
    /// Settled identification accuracy of the session.
    pub accuracy: f64,
}

/// The experiment's outcome.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SwitchMetrics {
    /// Sessions in which the switch was recognised.
    pub recognised: usize,
    pub sessions: usize,
    /// Over the recognised sessions.
    pub delay_mean_s: Option<f64>,
    pub delay_median_s: Option<f64>,
    pub delay_max_s: Option<f64>,
    /// Settled identification accuracy, pooled over all sessions' counted cycles.
    pub accuracy: f64,
    pub runs: Vec<SwitchRun>,
}

/// `a / b`, 0 for `b = 0`.
pub(super) fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 {
        0.0
    } else {
        a as f64 / b as f64
    }
}

/// Each trace with its run (in the order of the sessions), once they are checked to match one
/// to one.
pub(super) fn paired<'t, R>(
    what: &str,
    traces: &'t [SessionTrace],
    runs: impl Iterator<Item = R>,
) -> CoreResult<Vec<(&'t SessionTrace, R)>> {
    let runs: Vec<R> = runs.collect();
    check_count(what, traces.len(), runs.len())?;
    Ok(traces.iter().zip(runs).collect())
}

/// Traces must match the sessions one to one.
fn check_count(what: &str, got: usize, expected: usize) -> CoreResult<()> {
    if got == expected {
        Ok(())
    } else {
        Err(CoreError::InvalidConfig(format!(
            "{what}: {got} traces for {expected} sessions"
        )))
    }
}
