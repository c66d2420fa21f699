//! The closed-loop session: operator → (delay) → window → MPC step → (delay) → robot.
//!
//! Cycle `k` runs at `t_k = t_0 + k Δt` (`Δt = 1 / rate`):
//!
//! ```text
//! operator   h_k = h(t_k)                       sampled at t_k, stamped t_k
//! service    sees the samples with t ≤ t_k − d_os,  plan P_k = step(window, ẽ(t_k), now = t_k)
//! robot      P_k arrives at t_k + d_sr; at robot time τ the newest arrived plan P (arrived at a) gives
//!              compensated:     x(τ) = P(τ)                     (the plan's absolute time axis)
//!              not compensated: x(τ) = P(t_c(P) + τ − a)        (each plan played from its start)
//! ```
//!
//! The robot is sampled `robot_substeps` times per cycle on `(t_{k−1}, t_k]`; each cycle's
//! record keeps the last sample (at `t_k`) and the worst violation and clearance over all of
//! them, against the true environment `ẽ(τ)` (not the controller's tightened one). With no
//! delays the robot is exactly where the newest plan says (the benchmark's closed loop).
//!
//! The operator is simulated open loop: [`SimOperator`] steers by its own direct-control
//! position, not by the robot's, so the same script gives the same commands in every mode
//! (the modes are compared on identical input).

mod robot;

use std::collections::VecDeque;

use crate::operator_model::{OperatorSample, OperatorScript, SimOperator};
use crate::scenario::Scenario;
use control_core::constraints::Environment;
use control_core::error::{finite, in_range, CoreError, CoreResult};
use control_core::estimate::Sample;
use control_core::model::PHI0;
use control_core::mpc::{Assist, Mode, MpcConfig, MpcController, MpcInput, MpcOutput};
use control_core::optimize::PlanStatus;
use control_core::skill::{builtin_skills, Skill};

use robot::{distance, Robot, RobotCycle};

/// Slack on delivery times, so that a delay that is a whole number of cycles arrives on time
/// despite rounding.
const TIME_EPS: f64 = 1e-9;

/// Largest one-way delay a session accepts (s); the MPC's horizon is 1 s.
pub const MAX_DELAY_S: f64 = 1.0;

/// One-way delays of a session and how the robot handles the service → robot one.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Delays {
    /// Operator sample → service (s).
    pub operator_to_service_s: f64,
    /// Plan → robot (s).
    pub service_to_robot_s: f64,
    /// The robot executes the plan at its own time on the plan's absolute axis (method §6);
    /// otherwise it plays each plan from its first point on arrival.
    pub compensated: bool,
}

impl Delays {
    /// No delays.
    pub const NONE: Delays = Delays {
        operator_to_service_s: 0.0,
        service_to_robot_s: 0.0,
        compensated: true,
    };

    /// The same delay `one_way_s` both ways.
    pub fn symmetric(one_way_s: f64, compensated: bool) -> Self {
        Self {
            operator_to_service_s: one_way_s,
            service_to_robot_s: one_way_s,
            compensated,
        }
    }

    fn validate(&self) -> CoreResult<()> {
        in_range(
            "operator_to_service_s",
            self.operator_to_service_s,
            0.0,
            MAX_DELAY_S,
        )?;
        in_range(
            "service_to_robot_s",
            self.service_to_robot_s,
            0.0,
            MAX_DELAY_S,
        )?;
        Ok(())
    }
}

/// What the robot must respect, as a function of time.
#[derive(Clone, Debug, PartialEq)]
pub enum World {
    /// The same environment at every time.
    Static(Environment),
    /// The standard scenario's board and (if on) its moving edge.
    Scenario(Scenario),
}

impl World {
    /// The true environment at `t` (also what the tracker reports to the service, undelayed).
    pub fn environment(&self, t: f64) -> Environment {
        match self {
            World::Static(env) => env.clone(),
            World::Scenario(sc) => sc.environment(t),
        }
    }
}

/// Everything that determines a session.
#[derive(Clone, Debug)]
pub struct SessionSpec {
    /// A name for progress lines and plots.
    pub label: String,
    /// The simulated operator.
    pub script: OperatorScript,
    /// Session length after the script's start (s).
    pub duration_s: f64,
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// The environment.
    pub world: World,
    /// One-way delays.
    pub delays: Delays,
    /// Robot samples per cycle for violations and clearances.
    pub robot_substeps: usize,
    /// The controller's settings (`assist` and `warmup` say the mode).
    pub mpc: MpcConfig,
    /// The controller's skills (the built-ins unless set).
    pub skills: Vec<Skill>,
}

impl SessionSpec {
    /// A session at 50 Hz without delays, in mode `assist`, with the controller's default
    /// warm-up (direct control for direct control, minimal intervention otherwise).
    pub fn new(
        label: impl Into<String>,
        script: OperatorScript,
        assist: Assist,
        world: World,
        duration_s: f64,
    ) -> Self {
        Self {
            label: label.into(),
            script,
            duration_s,
            rate_hz: 50.0,
            world,
            delays: Delays::NONE,
            robot_substeps: 4,
            mpc: MpcConfig {
                assist,
                ..MpcConfig::default()
            },
            skills: builtin_skills(),
        }
    }

    /// The same session with other delays.
    pub fn with_delays(mut self, delays: Delays) -> Self {
        self.delays = delays;
        self
    }

    /// The mode once the warm-up is over.
    pub fn assist(&self) -> Assist {
        self.mpc.assist
    }

    /// Number of cycles (the first at the script's start, the last at its end).
    pub fn cycles(&self) -> usize {
        (self.duration_s * self.rate_hz).round() as usize + 1
    }

    /// Checks the settings (the script and controller are checked when they are built).
    pub fn validate(&self) -> CoreResult<()> {
        in_range("session duration_s", self.duration_s, 0.0, 3600.0)?;
        in_range("session rate_hz", self.rate_hz, 1.0, 1000.0)?;
        if self.robot_substeps == 0 || self.robot_substeps > 100 {
            return Err(CoreError::InvalidConfig(format!(
                "robot_substeps must be in 1..=100, got {}",
                self.robot_substeps
            )));
        }
        self.delays.validate()?;
        if let World::Static(env) = &self.world {
            env.validate()?;
        }
        Ok(())
    }
}

/// Receives a mark just before and just after each MPC step; the shell implements it with a
/// clock to time the cycle. `()` ignores them.
pub trait StepClock {
    /// The step is about to run.
    fn step_begins(&mut self);
    /// The step has returned.
    fn step_ends(&mut self);
}

impl StepClock for () {
    fn step_begins(&mut self) {}
    fn step_ends(&mut self) {}
}

/// One control cycle of a session.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CycleRecord {
    /// Cycle time `t_k` (s).
    pub t: f64,
    /// What produced this cycle's plan.
    pub mode: Mode,
    /// The plan's status.
    pub status: PlanStatus,
    /// Chosen skill (index into [`SessionTrace::skills`]) of a shared plan.
    pub chosen: Option<usize>,
    /// The skill the operator means at `t_k`, if it is one of the controller's.
    pub truth: Option<usize>,
    /// The identifier's posterior (empty outside shared control).
    pub posterior: Vec<f64>,
    /// The operator's command `h(t_k)` (m/s).
    pub command: [f64; 2],
    /// The operator's noiseless intended command at `t_k` (m/s).
    pub intended_velocity: [f64; 2],
    /// Whether the operator's stick is (partly) released.
    pub pausing: bool,
    /// The operator's own direct-control position `∫ h dt` (m).
    pub dc_position: [f64; 2],
    /// The operator's noiseless direct-control position `∫ g · intended dt` (m).
    pub intended_position: [f64; 2],
    /// The robot at `t_k` (m).
    pub executed: [f64; 2],
    /// The robot's velocity at `t_k` (m/s).
    pub executed_velocity: [f64; 2],
    /// `‖executed − P_k(t_k)‖`, the robot against the service's newest plan (m).
    pub plan_error: f64,
    /// Largest jump of the robot's target when a new plan took over in this cycle (m).
    pub plan_jump: f64,
    /// Worst true position violation `max(0, g)` over the cycle's robot samples (m).
    pub violation: f64,
    /// Smallest signed distance to any moving edge over the cycle's robot samples (m,
    /// negative behind it, margin not subtracted); `None` without edges.
    pub edge_clearance: Option<f64>,
    /// Smallest signed distance inside the board over the cycle's robot samples (m).
    pub board_clearance: Option<f64>,
    /// SQP iterations of the step.
    pub sqp_iterations: usize,
    /// QP solves of the step.
    pub qp_solves: usize,
    /// Estimation (LM) iterations of the step, summed over the skills.
    pub estimation_iterations: usize,
    /// What the recognition measures need.
    pub detail: CycleDetail,
}

/// The recognition side of a cycle: what the population benchmark measures.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct CycleDetail {
    /// Curvature of the operator's intended underlying path at `t_k` (1/m).
    pub path_curvature: f64,
    /// The identifier's choice (SC), whatever the plan's mode.
    pub identified: Option<usize>,
    /// The identifier's evidence per skill (see `Identifier::filter`), for replays.
    pub evidence: Vec<Option<[f64; 2]>>,
    /// Largest speed on the plan's grid (m/s).
    pub plan_speed_max: f64,
    /// The plan's re-timing (`velocity_profile = "path"`), if it was re-timed.
    pub timing: Option<control_core::mpc::PlanTiming>,
    /// `θ*` of the chosen skill's plan (SC), for probes.
    pub theta_star: Option<Vec<f64>>,
    /// The misfit watch fired (`MpcOutput::misfit`).
    pub misfit: bool,
}

/// A whole session.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SessionTrace {
    /// The spec's label.
    pub label: String,
    /// The assistance of the session.
    pub assist: Assist,
    /// The controller's skills, by name, in index order.
    pub skills: Vec<String>,
    /// Real times at which the operator's commands switch skill.
    pub switch_times: Vec<f64>,
    /// The delays.
    pub delays: Delays,
    /// One record per cycle.
    pub cycles: Vec<CycleRecord>,
}

impl SessionTrace {
    /// Index of the skill named `name`.
    pub fn skill_index(&self, name: &str) -> Option<usize> {
        self.skills.iter().position(|s| s == name)
    }
}

/// The operator → service link: samples on their way, and the service's window of those that
/// have arrived.
#[derive(Default)]
struct ServiceLink {
    sent: VecDeque<Sample>,
    window: Vec<Sample>,
}

impl ServiceLink {
    /// Sends `sample`, delivers every sample stamped at or before `arrived_by`, and keeps the
    /// window's newest `keep` seconds.
    fn advance(&mut self, sample: Sample, arrived_by: f64, keep: f64) {
        self.sent.push_back(sample);
        while self
            .sent
            .front()
            .is_some_and(|s| s.t <= arrived_by + TIME_EPS)
        {
            self.window.extend(self.sent.pop_front());
        }
        if let Some(newest) = self.window.last().map(|s| s.t) {
            let first = self.window.partition_point(|s| s.t < newest - keep);
            self.window.drain(..first);
        }
    }
}

/// Runs one session. `clock` brackets every MPC step.
pub fn run_session(spec: &SessionSpec, clock: &mut dyn StepClock) -> CoreResult<SessionTrace> {
    spec.validate()?;
    let skills = spec.skills.clone();
    let mut operator = SimOperator::new(spec.script.clone())?;
    let t0 = spec.script.session_start();
    let start = spec.script.start;
    let mut mpc = MpcController::new(skills.clone(), spec.mpc.clone(), start, t0)?;
    let dt = 1.0 / spec.rate_hz;
    let keep = spec.mpc.history_s();
    let d = spec.delays;

    let mut link = ServiceLink::default();
    let mut robot = Robot::new(start, d.compensated);
    let mut cycles = Vec::with_capacity(spec.cycles());

    for k in 0..spec.cycles() {
        let t = t0 + k as f64 * dt;
        let op = operator.sample(t)?;
        link.advance(Sample { t, h: op.h }, t - d.operator_to_service_s, keep);
        let env = spec.world.environment(t);
        let input = MpcInput {
            now: t,
            samples: &link.window,
            enabled: true,
            hold: false,
            env: &env,
            // Compensated: the plan takes over from the previous one when it arrives.
            commit_until: d.compensated.then_some(t + d.service_to_robot_s),
        };
        clock.step_begins();
        let stepped = mpc.step(&input, &mut ());
        clock.step_ends();
        let plan = stepped?.clone();
        robot.send(t + d.service_to_robot_s, plan.clone());

        // The robot over (t − Δt, t] (just t on the first cycle).
        let substeps = if k == 0 { 1 } else { spec.robot_substeps };
        let moved = robot.run_cycle(&spec.world, k == 0, t, dt, substeps);
        finite(
            "executed position",
            moved.executed.0[0] + moved.executed.0[1],
        )?;
        let truth = skills.iter().position(|s| s.name() == op.skill.name());
        cycles.push(cycle_record(t, &op, &plan, truth, moved));
    }
    Ok(SessionTrace {
        label: spec.label.clone(),
        assist: spec.assist(),
        skills: skills.iter().map(|s| s.name().to_string()).collect(),
        switch_times: operator.command_switch_times(),
        delays: d,
        cycles,
    })
}

/// The record of the cycle at `t`: the operator's sample, the service's plan, the true skill's
/// index and what the robot did.
fn cycle_record(
    t: f64,
    op: &OperatorSample,
    plan: &MpcOutput,
    truth: Option<usize>,
    moved: RobotCycle,
) -> CycleRecord {
    CycleRecord {
        t,
        mode: plan.mode,
        status: plan.status,
        chosen: if plan.mode == Mode::Shared {
            plan.skill
        } else {
            None
        },
        truth,
        posterior: plan.posterior.clone(),
        command: op.h,
        intended_velocity: op.intended,
        pausing: op.pausing,
        dc_position: op.dc_position,
        intended_position: op.intended_position,
        executed: moved.executed.0,
        executed_velocity: moved.executed.1,
        plan_error: distance(moved.executed.0, plan.sample(t).0),
        plan_jump: moved.jump,
        violation: moved.violation,
        edge_clearance: moved.edge,
        board_clearance: moved.board,
        sqp_iterations: plan.sqp_iterations,
        qp_solves: plan.qp_solves,
        estimation_iterations: plan.fits.iter().flatten().map(|f| f.iterations).sum(),
        detail: CycleDetail {
            path_curvature: op.theta.get(PHI0).copied().unwrap_or(0.0),
            identified: plan.identified,
            evidence: plan.evidence.clone(),
            plan_speed_max: plan
                .velocities
                .iter()
                .map(|v| v[0].hypot(v[1]))
                .fold(0.0, f64::max),
            timing: plan.timing,
            theta_star: plan.theta_star.clone(),
            misfit: plan.misfit,
        },
    }
}
