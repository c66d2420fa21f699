//! The latency sweep: the standard scenario in shared control with the same one-way delay `d`
//! operator → service and service → robot, with and without compensation (method §6).
//!
//! ```text
//! velocity error  RMS ‖ẋ_robot(t) − u_intended(t)‖   the robot against what the operator means
//!                                                    now (cycles with the stick held)
//! plan error      RMS ‖x_robot(t) − P_k(t)‖          the robot against the service's newest plan
//! plan jump       max ‖P_new(τ) − P_old(τ)‖          the target's jump when a plan takes over
//! safety          violations of the true board and edge, minimum edge clearance
//! ```
//!
//! Without compensation the robot runs `2d` (plus a cycle) behind the plans' time axis: the
//! motion is smooth but late, and a moving edge is met where it was, not where it is. With
//! compensation the robot is on time but a new plan, computed from fresher samples, may take
//! over from a slightly different point.

use crate::operator_model::NoviceProfile;
use crate::scenario::Scenario;
use control_core::error::CoreResult;
use control_core::mpc::Assist;

use super::constrained::intruding_edge;
use super::metrics::{cycles_from, mean, Safety};
use super::session::{Delays, SessionSpec, SessionTrace, World};
use super::switch::paired;

/// Settings of the sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct LatencySweep {
    /// One-way delays (ms), each used both ways.
    pub one_way_ms: Vec<f64>,
    pub seeds: Vec<u64>,
    pub profile: NoviceProfile,
    pub duration_s: f64,
    /// Start of the measured part (s).
    pub measure_from_s: f64,
    pub scenario: Scenario,
}

impl LatencySweep {
    /// 0, 50, 100, 200 ms; two novices; 30 s of the standard scenario with the intruding edge
    /// of IV-D.
    pub fn standard() -> Self {
        Self {
            one_way_ms: vec![0.0, 50.0, 100.0, 200.0],
            seeds: vec![1, 2],
            profile: NoviceProfile::novice(),
            duration_s: 30.0,
            measure_from_s: 2.0,
            scenario: intruding_edge(),
        }
    }

    fn points(&self) -> impl Iterator<Item = (f64, bool, u64)> + '_ {
        self.one_way_ms.iter().flat_map(move |&ms| {
            [true, false]
                .into_iter()
                .flat_map(move |c| self.seeds.iter().map(move |&s| (ms, c, s)))
        })
    }

    /// The sessions: delay × compensation × seed.
    pub fn sessions(&self) -> Vec<SessionSpec> {
        self.points()
            .map(|(ms, compensated, seed)| {
                SessionSpec::new(
                    format!(
                        "latency {ms} ms {} seed {seed}",
                        if compensated {
                            "compensated"
                        } else {
                            "uncompensated"
                        }
                    ),
                    self.scenario.operator(seed, self.profile),
                    Assist::Shared,
                    World::Scenario(self.scenario.clone()),
                    self.duration_s,
                )
                .with_delays(Delays::symmetric(ms * 1e-3, compensated))
            })
            .collect()
    }

    /// The metrics of the sessions' traces (in the order of [`Self::sessions`]).
    pub fn evaluate(&self, traces: &[SessionTrace]) -> CoreResult<LatencyMetrics> {
        let mut rows: Vec<LatencyRow> = Vec::new();
        for (trace, (ms, compensated, _)) in paired("latency", traces, self.points())? {
            let measured = cycles_from(trace, self.measure_from_s);
            let held: Vec<f64> = measured
                .iter()
                .filter(|c| !c.pausing)
                .map(|c| {
                    let e = [
                        c.executed_velocity[0] - c.intended_velocity[0],
                        c.executed_velocity[1] - c.intended_velocity[1],
                    ];
                    e[0] * e[0] + e[1] * e[1]
                })
                .collect();
            let plan: Vec<f64> = measured.iter().map(|c| c.plan_error.powi(2)).collect();
            let run = LatencyRow {
                one_way_ms: ms,
                compensated,
                sessions: 1,
                velocity_error_rms: mean(&held).unwrap_or(0.0).sqrt(),
                plan_error_rms: mean(&plan).unwrap_or(0.0).sqrt(),
                max_plan_jump_m: measured.iter().fold(0.0, |m, c| m.max(c.plan_jump)),
                safety: Safety::of(trace, 0.0),
            };
            match rows
                .iter_mut()
                .find(|r| r.one_way_ms == ms && r.compensated == compensated)
            {
                Some(row) => row.absorb(&run),
                None => rows.push(run),
            }
        }
        Ok(LatencyMetrics { rows })
    }
}

/// One point of the sweep, over its seeds (errors are the RMS over all of them).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LatencyRow {
    pub one_way_ms: f64,
    pub compensated: bool,
    pub sessions: usize,
    /// m/s.
    pub velocity_error_rms: f64,
    /// m.
    pub plan_error_rms: f64,
    /// m.
    pub max_plan_jump_m: f64,
    pub safety: Safety,
}

impl LatencyRow {
    fn absorb(&mut self, other: &LatencyRow) {
        let n = self.sessions as f64;
        let pool = |a: f64, b: f64| ((n * a * a + b * b) / (n + 1.0)).sqrt();
        self.velocity_error_rms = pool(self.velocity_error_rms, other.velocity_error_rms);
        self.plan_error_rms = pool(self.plan_error_rms, other.plan_error_rms);
        self.max_plan_jump_m = self.max_plan_jump_m.max(other.max_plan_jump_m);
        self.safety = self.safety.merge(other.safety);
        self.sessions += 1;
    }
}

/// The sweep's outcome.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LatencyMetrics {
    pub rows: Vec<LatencyRow>,
}
