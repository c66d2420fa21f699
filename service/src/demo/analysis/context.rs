//! What the measures need to know about the session besides the recording: the service's
//! skills and assistance, the tracker's world, the operator script's segments and switches.
//!
//! Contract: built from the same configuration, scene and script the demo ran; `truth` is the
//! skill the operator's commands mean at a session time.

use control_core::mpc::Assist;
use operator_client::script::ScriptConfig;
use operator_client::stream::TrackerOptions;
use operator_client::tracker::TrackerScene;
use simulation::operator_model::SimOperator;

use crate::config::ServiceConfig;

/// What the measures need to know about the session besides the recording.
#[derive(Clone, Debug)]
pub struct Context {
    /// The service's skills, in its order.
    pub skills: Vec<String>,
    pub assist: Assist,
    /// The world: the tracker's board, board frame and moving edge.
    pub scene: TrackerScene,
    /// Where the plans (and the arm) start, board coordinates.
    pub start: [f64; 2],
    /// Identification settling time (s), the population's.
    pub settle_s: f64,
    /// Scheduled switch times of the script (session time, s).
    pub switches: Vec<f64>,
    /// When the operator's commands switch (scheduled switch + reaction lag), session time.
    pub command_switches: Vec<f64>,
    /// The skill meant in each segment of the script.
    pub script_skills: Vec<String>,
    /// The pattern's period in time (`P / v0`, s) of each segment, if it has one.
    pub script_periods_s: Vec<Option<f64>>,
    pub operator_rate_hz: f64,
    pub tracker_rate_hz: f64,
}

impl Context {
    pub fn new(
        cfg: &ServiceConfig,
        scene: &TrackerScene,
        script: &ScriptConfig,
    ) -> Result<Self, String> {
        let operator_script = script.operator_script().map_err(|e| e.to_string())?;
        let t0 = operator_script.session_start();
        let operator = SimOperator::new(operator_script.clone()).map_err(|e| e.to_string())?;
        Ok(Self {
            skills: cfg
                .skill_set()
                .map_err(|e| e.to_string())?
                .iter()
                .map(|s| s.name().to_owned())
                .collect(),
            assist: cfg.assist,
            scene: scene.clone(),
            start: cfg.board.start,
            settle_s: simulation::experiments::population::SETTLE_S,
            switches: operator_script.segments[1..]
                .iter()
                .map(|s| s.start_s - t0)
                .collect(),
            command_switches: operator
                .command_switch_times()
                .iter()
                .map(|t| t - t0)
                .collect(),
            script_skills: operator_script
                .segments
                .iter()
                .map(|s| s.skill.name().to_owned())
                .collect(),
            script_periods_s: operator_script
                .segments
                .iter()
                .map(|s| {
                    let v0 = s.theta[control_core::model::V0];
                    s.skill
                        .period(&s.theta[control_core::model::RHO..])
                        .filter(|_| v0 > 0.0)
                        .map(|p| p / v0)
                })
                .collect(),
            operator_rate_hz: script.rate_hz,
            tracker_rate_hz: TrackerOptions::default().rate_hz,
        })
    }

    /// The skill the operator's commands mean at session time `t` (index into `skills`).
    pub(super) fn truth(&self, t: f64) -> Option<usize> {
        let segment = self.command_switches.iter().filter(|&&s| s <= t).count();
        let name = self.script_skills.get(segment)?;
        self.skills.iter().position(|s| s == name)
    }
}
