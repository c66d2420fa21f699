//! The session reconstructed from its recording: the time axis, the robot's samples on the
//! board, the service's cycles as a session trace, and both judged against the true world
//! (the parent module's docs give the rules).
//!
//! Contract: pure; a recording without operator samples, obstacle updates or seven-joint
//! states is an error naming what is missing.

use control_core::constraints::{Environment, Obstacle};
use control_core::lwr::LwrModel;
use control_core::mpc::Mode;
use control_core::optimize::PlanStatus;
use operator_client::tracker::TrackerScene;
use proto::v1;
use robot_bridge::fri::State;
use simulation::experiments::metrics::{board_clearance, edge_clearance, min_opt, VIOLATION_TOL};
use simulation::experiments::CycleRecord;

use super::{Context, Recording, Series};

pub(super) fn stamp(h: &Option<v1::Header>) -> Option<(f64, u64)> {
    h.as_ref()
        .filter(|h| h.stamp_s.is_finite())
        .map(|h| (h.stamp_s, h.seq))
}

/// `min_k (stamp_k − (seq_k − 1)/rate)`: when the stream's first sample was due.
pub(super) fn stream_start(stamps: impl Iterator<Item = (f64, u64)>, rate: f64) -> Option<f64> {
    stamps
        .map(|(t, seq)| t - seq.saturating_sub(1) as f64 / rate)
        .reduce(f64::min)
}

fn core_mode(mode: i32) -> Mode {
    match v1::Mode::try_from(mode) {
        Ok(v1::Mode::Direct) => Mode::Direct,
        Ok(v1::Mode::Shared) => Mode::Shared,
        Ok(v1::Mode::MinimalIntervention) => Mode::MinimalIntervention,
        _ => Mode::Hold,
    }
}

/// The world's verdict on a board point at tracker time `tau`: violation, edge and board
/// clearance.
pub(super) fn judge(
    scene: &TrackerScene,
    x: [f64; 2],
    tau: f64,
) -> (f64, Option<f64>, Option<f64>) {
    let mut env = Environment {
        board: Some(scene.bounds),
        ..scene.scenario.environment(tau)
    };
    env.obstacles
        .extend(scene.keep_out.iter().cloned().map(Obstacle::from));
    (
        env.position_violation(x, tau),
        edge_clearance(&env, x, tau),
        board_clearance(&env, x),
    )
}

/// The session's time axis (module docs): the operator stream's start, the tracker's, and the
/// operator's last sample in session time.
pub(super) struct Clock {
    pub(super) t_op: f64,
    pub(super) t_tracker: f64,
    pub(super) end: f64,
}

impl Clock {
    pub(super) fn of(rec: &Recording, ctx: &Context) -> Result<Self, String> {
        let t_op = stream_start(
            rec.joystick.iter().filter_map(|m| stamp(&m.header)),
            ctx.operator_rate_hz,
        )
        .ok_or("the recording holds no operator samples")?;
        let t_tracker = stream_start(
            rec.obstacles.iter().filter_map(|m| stamp(&m.header)),
            ctx.tracker_rate_hz,
        )
        .ok_or("the recording holds no obstacle updates")?;
        let end = rec
            .joystick
            .iter()
            .filter_map(|m| stamp(&m.header))
            .map(|(t, _)| t - t_op)
            .reduce(f64::max)
            .unwrap_or(0.0);
        Ok(Self {
            t_op,
            t_tracker,
            end,
        })
    }

    pub(super) fn in_session(&self, t: f64) -> bool {
        (-1e-9..=self.end + 1e-9).contains(&t)
    }
}

/// One robot sample: session time, board point, measured joints, in command mode.
pub(super) type RobotSample<'a> = (f64, [f64; 2], &'a Vec<f64>, bool);

pub(super) fn robot_samples<'a>(
    rec: &'a Recording,
    ctx: &Context,
    clock: &Clock,
) -> Result<Vec<RobotSample<'a>>, String> {
    let model = LwrModel::default();
    let mut robot = Vec::with_capacity(rec.joint_states.len());
    for js in &rec.joint_states {
        let Some((t, _)) = stamp(&js.header) else {
            continue;
        };
        if js.q_measured.len() != control_core::lwr::N_JOINTS {
            continue;
        }
        let pose = model.fk(&js.q_measured).map_err(|e| e.to_string())?;
        let (x, _) = ctx.scene.frame.board_coordinates(&pose.translation.vector);
        let commanding = js.fri_state == u32::from(State::Command.to_wire());
        robot.push((t - clock.t_op, x, &js.q_measured, commanding));
    }
    if robot.is_empty() {
        return Err("the recording holds no joint states with seven joints".into());
    }
    Ok(robot)
}

/// One service cycle, from its status, as a session trace's record (the fields the demo does
/// not measure are zero; the robot's are filled in by [`judge_robot`]).
pub(super) fn cycle_record(t: f64, s: &v1::ControllerStatus, ctx: &Context) -> CycleRecord {
    let mode = core_mode(s.mode);
    let shared = mode == Mode::Shared;
    CycleRecord {
        t,
        mode,
        status: if s.infeasible {
            PlanStatus::Infeasible
        } else if s.constraints.iter().any(|c| c.active > 0) {
            PlanStatus::Feasible
        } else {
            PlanStatus::Unconstrained
        },
        chosen: shared
            .then(|| ctx.skills.iter().position(|k| *k == s.chosen_skill))
            .flatten(),
        truth: ctx.truth(t),
        posterior: if shared {
            ctx.skills
                .iter()
                .map(|k| {
                    s.skills
                        .iter()
                        .find(|p| p.skill == *k)
                        .map_or(0.0, |p| p.probability)
                })
                .collect()
        } else {
            Vec::new()
        },
        command: [0.0; 2],
        intended_velocity: [0.0; 2],
        pausing: false,
        dc_position: [0.0; 2],
        intended_position: [0.0; 2],
        executed: [f64::NAN; 2],
        executed_velocity: [0.0; 2],
        plan_error: 0.0,
        plan_jump: 0.0,
        violation: 0.0,
        edge_clearance: None,
        board_clearance: None,
        sqp_iterations: 0,
        qp_solves: 0,
        estimation_iterations: 0,
        detail: Default::default(),
    }
}

/// What the world said of the robot's samples.
pub(super) struct RobotJudgement {
    pub(super) samples: usize,
    pub(super) violating_samples: usize,
    pub(super) monitor_samples: usize,
    /// Cycles that had robot samples.
    pub(super) checked: usize,
}

/// Judges the robot samples against the true world, into their cycles and the series.
pub(super) fn judge_robot(
    robot: &[RobotSample],
    cycles: &mut [CycleRecord],
    ctx: &Context,
    clock: &Clock,
    series: &mut Series,
) -> RobotJudgement {
    let (mut samples, mut violating_samples, mut monitor_samples) = (0, 0, 0);
    let mut checked = vec![false; cycles.len()];
    let mut closest: Option<(f64, f64, [f64; 2])> = None;
    for (t, x, _, commanding) in robot {
        if clock.in_session(*t) {
            series.executed.push(*x);
        }
        let tau = *t + clock.t_op - clock.t_tracker;
        let k = cycles.partition_point(|c| c.t <= *t);
        if tau < 0.0 || k == 0 {
            continue;
        }
        let (violation, edge, board) = judge(&ctx.scene, *x, tau);
        samples += 1;
        monitor_samples += usize::from(!commanding);
        violating_samples += usize::from(violation > VIOLATION_TOL);
        if let Some(d) = edge {
            series.edge_clearance.push([*t, d]);
            if closest.is_none_or(|(best, _, _)| d < best) {
                closest = Some((d, tau, *x));
            }
        }
        let c = &mut cycles[k - 1];
        checked[k - 1] = true;
        if c.executed[0].is_nan() {
            c.executed = *x;
        }
        c.violation = c.violation.max(violation);
        c.edge_clearance = min_opt(c.edge_clearance, edge);
        c.board_clearance = min_opt(c.board_clearance, board);
    }
    series.closest = closest.map(|(_, tau, x)| (tau, x));
    RobotJudgement {
        samples,
        violating_samples,
        monitor_samples,
        checked: checked.iter().filter(|c| **c).count(),
    }
}

/// Direct control: the operator's raw commands integrated from the start point, into the
/// series; its samples judged, and those violating.
pub(super) fn direct_control(
    rec: &Recording,
    ctx: &Context,
    clock: &Clock,
    series: &mut Series,
) -> (usize, usize) {
    let mut x = ctx.start;
    let mut previous: Option<(f64, [f64; 2])> = None;
    let (mut dc_samples, mut dc_violating) = (0, 0);
    for m in &rec.joystick {
        let Some((t, _)) = stamp(&m.header) else {
            continue;
        };
        let h = crate::viz::direct_command(m);
        if let Some((t0, h0)) = previous {
            let dt = (t - t0).max(0.0);
            x = [x[0] + h0[0] * dt, x[1] + h0[1] * dt];
        }
        previous = Some((t, h));
        series.direct.push(x);
        let tau = t - clock.t_tracker;
        if tau >= 0.0 {
            dc_samples += 1;
            dc_violating += usize::from(judge(&ctx.scene, x, tau).0 > VIOLATION_TOL);
        }
    }
    (dc_samples, dc_violating)
}
