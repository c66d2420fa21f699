//! The demo's measures, from its MCAP recording read back (and the nodes' own reports).
//!
//! Time axis: session time `τ = t − t_op`, `t_op` the operator stream's start, estimated from
//! the recorded samples as `min_k (stamp_k − (seq_k − 1)/R)` (sample `seq` is due at
//! `(seq − 1)/R` unless the stream skipped a grid point, which only makes the term larger). The
//! tracker's scenario time is found the same way. Every node stamps with the same machine
//! clock, so stamps of different nodes compare directly.
//!
//! - **Executed trajectory**: every recorded `JointState.q_measured` through the one LWR model
//!   (`control_core::lwr::LwrModel::fk`) into board coordinates of the tracked board frame.
//! - **Direct control**: the board path the operator's raw commands draw if the robot followed
//!   them exactly — `x ← x + h_k (τ_{k+1} − τ_k)` over the recorded samples, from the
//!   configured start point (where the service's plans, and the arm, start).
//! - **Violations** of the executed trajectory against the true world (the tracker's scenario
//!   at its own time): outside the tracker's board, or closer to the moving edge than its
//!   margin, by more than `simulation::experiments::metrics::VIOLATION_TOL`; counted in
//!   service cycles (a cycle violates when any robot sample in it does), as `service eval` does
//!   (`Safety::of`).
//! - **Switch and identification**: the service's statuses as a `SessionTrace` (fields the
//!   demo does not measure are zero), the truth from the operator script's command switch
//!   times; `recognised_at` gives the time from which every shared cycle chooses the cycloid,
//!   reported relative to the scheduled switch; `settled_identification` with the estimation
//!   window `t_w` excludes the first `t_w` after each true switch and after each entry into
//!   shared control (the window then holds one skill's data only) — the same rule as
//!   `service eval`.
//!
//! Contract: pure given the recording's bytes; a recording that lacks what the measures need
//! is an error naming what is missing.

use std::collections::BTreeMap;

use control_core::mpc::Mode;
use proto::v1;
use simulation::experiments::metrics::{
    recognised_at, settled_identification, Safety, VIOLATION_TOL,
};
use simulation::experiments::population::{percentile, period_speed_cv};
use simulation::experiments::{CycleRecord, Delays, SessionTrace};

use super::progress::mode_name;
use crate::bench::Percentiles;

mod context;
mod figures;
mod recording;
#[cfg(test)]
mod tests;
mod trace;

pub use context::Context;
pub use figures::{
    summary_line, timing_hint, BridgeFigures, DemoMetrics, LatencyFigures, PathSpeedCv, RunFacts,
    Series, Violations,
};
pub use recording::Recording;
use trace::{cycle_record, direct_control, judge_robot, robot_samples, stamp, Clock, RobotSample};

/// Joints still moving less than this (rad) over [`REST_WINDOW_S`] count as at rest.
const REST_TOLERANCE_RAD: f64 = 1e-4;
/// The end of the recording looked at for rest (s).
const REST_WINDOW_S: f64 = 0.25;
/// Time after a return to command mode in which the arm rejoins the plan (s).
const RECOVERY_S: f64 = 1.0;

fn percentiles_ms(mut v: Vec<f64>) -> LatencyFigures {
    let p = Percentiles::of(&mut v);
    LatencyFigures {
        p50_ms: p.p50,
        p99_ms: p.p99,
        max_ms: p.max,
        samples: p.n,
    }
}

/// Share of the session's cycles per mode, and the whole cycle's times (into the series).
fn modes_and_timing(
    statuses: &[(f64, &v1::ControllerStatus)],
    clock: &Clock,
    series: &mut Series,
) -> (BTreeMap<String, f64>, Percentiles) {
    let session: Vec<&(f64, &v1::ControllerStatus)> = statuses
        .iter()
        .filter(|(t, _)| clock.in_session(*t))
        .collect();
    let mut mode_counts: BTreeMap<String, u64> = BTreeMap::new();
    for (_, s) in &session {
        *mode_counts.entry(mode_name(s.mode).to_owned()).or_default() += 1;
    }
    let n = session.len().max(1) as f64;
    let mode_shares = mode_counts
        .into_iter()
        .map(|(m, c)| (m, c as f64 / n))
        .collect();
    let mut cycle_us: Vec<f64> = session
        .iter()
        .filter_map(|(t, s)| s.times.map(|x| (*t, x.cycle_us)))
        .filter(|(_, us)| us.is_finite())
        .map(|(t, us)| {
            series.cycle_us.push([t, us]);
            us
        })
        .collect();
    (mode_shares, Percentiles::of(&mut cycle_us))
}

/// Per skill, `(τ, probability)` of the session's shared cycles.
fn posterior(trace: &SessionTrace, ctx: &Context, clock: &Clock) -> Vec<(String, Vec<[f64; 2]>)> {
    ctx.skills
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let pts = trace
                .cycles
                .iter()
                .filter(|c| c.mode == Mode::Shared && clock.in_session(c.t))
                .map(|c| [c.t, c.posterior.get(i).copied().unwrap_or(f64::NAN)])
                .collect();
            (name.clone(), pts)
        })
        .collect()
}

/// Plan stamp → bridge receipt (ms), once per echoed plan, into the series.
fn plan_latency(rec: &Recording, clock: &Clock, series: &mut Series) -> Vec<f64> {
    let mut seen = std::collections::HashSet::new();
    let mut latency = Vec::new();
    for js in &rec.joint_states {
        if let Some(e) = &js.plan_echo {
            let d = e.received_s - e.origin_stamp_s;
            if d.is_finite() && seen.insert(e.origin_seq) {
                latency.push(1e3 * d);
                series
                    .plan_latency_ms
                    .push([e.origin_stamp_s - clock.t_op, 1e3 * d]);
            }
        }
    }
    latency
}

/// The service's last one-way delay estimate (ms) of the peer `pick` names.
fn delay_ms(
    rec: &Recording,
    pick: fn(&v1::ControllerStatus) -> &Option<v1::PeerLatency>,
) -> Option<f64> {
    rec.statuses
        .iter()
        .rev()
        .find_map(|s| pick(s).filter(|l| l.samples > 0).map(|l| 1e3 * l.delay_s))
}

/// The arm moved less than [`REST_TOLERANCE_RAD`] in every joint over the last
/// [`REST_WINDOW_S`].
fn at_rest(robot: &[RobotSample]) -> bool {
    let last_t = robot.last().map_or(0.0, |r| r.0);
    let last_q = robot.last().map(|r| r.2.clone()).unwrap_or_default();
    robot
        .iter()
        .filter(|r| r.0 >= last_t - REST_WINDOW_S)
        .all(|r| {
            r.2.iter()
                .zip(&last_q)
                .all(|(a, b)| (a - b).abs() < REST_TOLERANCE_RAD)
        })
}

/// The bridge's figures with the fallbacks in session time.
fn bridge_in_session(run: &RunFacts, clock: &Clock) -> BridgeFigures {
    let mut b = run.bridge.clone();
    for f in &mut b.fallbacks {
        f.at_s = f.wall_s - clock.t_op;
        f.resumed_at_s = f.resumed_wall_s.map(|w| w - clock.t_op);
    }
    b
}

/// Violating cycles of the session, of those outside every fallback and its recovery, and
/// after the session.
fn violating_cycles(trace: &SessionTrace, b: &BridgeFigures, clock: &Clock) -> [usize; 3] {
    // Cycles of a fallback and its recovery: from the fallback until RECOVERY_S after the
    // return to command mode (the arm restarts from rest where the controller stopped it and
    // must rejoin the plan), or to the end.
    let in_recovery = |t: f64| {
        b.fallbacks
            .iter()
            .any(|f| t >= f.at_s - 1e-9 && f.resumed_at_s.is_none_or(|r| t <= r + RECOVERY_S))
    };
    let violating = |keep: &dyn Fn(f64) -> bool| {
        trace
            .cycles
            .iter()
            .filter(|c| c.violation > VIOLATION_TOL && keep(c.t))
            .count()
    };
    [
        violating(&|t| clock.in_session(t)),
        violating(&|t| clock.in_session(t) && !in_recovery(t)),
        violating(&|t| t > clock.end + 1e-9),
    ]
}

/// The service's refusals by reason, from its last status.
fn rejected_inputs(rec: &Recording) -> BTreeMap<String, u64> {
    rec.statuses
        .last()
        .map(|s| {
            s.rejections
                .iter()
                .map(|r| (r.reason.clone(), r.count))
                .collect()
        })
        .unwrap_or_default()
}

/// The constraint outcome: the robot's samples as judged, the trace's safety, the violating
/// cycles ([`violating_cycles`]) and the direct-control path's samples and violations.
fn violations(
    judged: &trace::RobotJudgement,
    safety: &Safety,
    [violating_session, violating_outside, violating_after]: [usize; 3],
    (dc_samples, dc_violating): (usize, usize),
    ctx: &Context,
) -> Violations {
    Violations {
        violating_cycles: safety.violating_cycles,
        cycles_checked: judged.checked,
        samples: judged.samples,
        violating_samples: judged.violating_samples,
        violating_cycles_session: violating_session,
        violating_cycles_outside_fallbacks: violating_outside,
        violating_cycles_after_session: violating_after,
        recovery_s: RECOVERY_S,
        samples_not_commanding: judged.monitor_samples,
        max_depth_m: safety.max_depth_m,
        min_edge_clearance_m: safety.min_edge_clearance_m,
        edge_margin_m: ctx.scene.scenario.edge_margin,
        min_board_clearance_m: safety.min_board_clearance_m,
        tolerance_m: VIOLATION_TOL,
        direct_control_violating_samples: dc_violating,
        direct_control_samples: dc_samples,
    }
}

/// The scheduled switch (if in the session), when the commands switch, and when the skill
/// switched to (the script's second; the cycloid by default) was recognised (session times, s).
fn switch_times(
    trace: &SessionTrace,
    ctx: &Context,
    end: f64,
) -> (Option<f64>, Option<f64>, Option<f64>) {
    let switch_at = ctx.switches.first().copied().filter(|&s| s < end);
    let commands_at = trace.switch_times.first().copied();
    let to = ctx
        .script_skills
        .get(1)
        .and_then(|name| ctx.skills.iter().position(|s| s == name));
    let recognised = match (commands_at, to) {
        (Some(c), Some(i)) => recognised_at(trace, i, c),
        _ => None,
    };
    (switch_at, commands_at, recognised)
}

/// The service's statuses in session time (from the operator's start on).
fn statuses_in_session<'a>(
    rec: &'a Recording,
    clock: &Clock,
) -> Result<Vec<(f64, &'a v1::ControllerStatus)>, String> {
    let statuses: Vec<(f64, &v1::ControllerStatus)> = rec
        .statuses
        .iter()
        .filter_map(|s| stamp(&s.header).map(|(t, _)| (t - clock.t_op, s)))
        .filter(|(t, _)| *t >= 0.0)
        .collect();
    if statuses.is_empty() {
        return Err("the recording holds no controller status in the session".into());
    }
    Ok(statuses)
}

/// The service's cycles as a session trace, with the script's switches up to `end`.
fn session_trace(ctx: &Context, end: f64, cycles: Vec<CycleRecord>) -> SessionTrace {
    SessionTrace {
        label: "demo".into(),
        assist: ctx.assist,
        skills: ctx.skills.clone(),
        switch_times: ctx
            .command_switches
            .iter()
            .copied()
            .filter(|&s| s <= end)
            .collect(),
        delays: Delays::NONE,
        cycles,
    }
}

/// Measures the session (see the module docs).
pub fn measure(
    rec: &Recording,
    ctx: &Context,
    run: &RunFacts,
) -> Result<(DemoMetrics, Series), String> {
    let clock = Clock::of(rec, ctx)?;
    let end = clock.end;
    let robot = robot_samples(rec, ctx, &clock)?;

    let statuses = statuses_in_session(rec, &clock)?;
    let mut cycles: Vec<CycleRecord> = statuses
        .iter()
        .map(|(t, s)| cycle_record(*t, s, ctx))
        .collect();

    let mut series = Series {
        session_end_s: end,
        ..Series::default()
    };
    let judged = judge_robot(&robot, &mut cycles, ctx, &clock, &mut series);
    let (dc_samples, dc_violating) = direct_control(rec, ctx, &clock, &mut series);

    let trace = session_trace(ctx, end, cycles);
    let safety = Safety::of(&trace, 0.0);

    let (switch_at, commands_at, recognised) = switch_times(&trace, ctx, end);
    let (correct, counted) = settled_identification(&trace, ctx.settle_s);
    let path_speed_cv = path_speed_cv(&trace, &robot, ctx);

    let (mode_shares, timing) = modes_and_timing(&statuses, &clock, &mut series);
    series.posterior = posterior(&trace, ctx, &clock);
    let latency = plan_latency(rec, &clock, &mut series);

    // The end: at rest, held, out of command mode.
    let at_rest = at_rest(&robot);
    let final_mode = rec
        .statuses
        .last()
        .map_or("none", |s| mode_name(s.mode))
        .to_owned();
    let rejected_inputs = rejected_inputs(rec);
    let b = bridge_in_session(run, &clock);
    let violating = violating_cycles(&trace, &b, &clock);
    let left_command_mode = b.left_command_mode;
    let metrics = DemoMetrics {
        duration_s: run.stream_s,
        wall_s: run.wall_s,
        cycles: run.cycles,
        overruns: run.overruns,
        plans_published: rec.plans,
        plans_received_by_bridge: b.plans_accepted + b.plans_rejected,
        plans_accepted_by_bridge: b.plans_accepted,
        plans_rejected_by_bridge: b.plans_rejected,
        plans_dropped_by_bridge: b.plans_dropped,
        joystick_samples_sent: run.samples_sent,
        tracker_ticks: run.tracker_ticks,
        inputs_accepted: run.inputs_accepted,
        rejected_inputs_total: rejected_inputs.values().sum(),
        rejected_inputs,
        mode_shares,
        switch_at_s: switch_at,
        switch_commands_at_s: commands_at,
        switch_recognised: recognised.is_some(),
        switch_recognised_at_s: recognised,
        switch_delay_s: match (recognised, switch_at) {
            (Some(r), Some(s)) => Some(r - s),
            _ => None,
        },
        ident_accuracy: (counted > 0).then(|| correct as f64 / counted as f64),
        ident_cycles: counted,
        ident_settle_s: ctx.settle_s,
        path_speed_cv,
        violations: violations(&judged, &safety, violating, (dc_samples, dc_violating), ctx),
        cycle_us_p50: timing.p50,
        cycle_us_p99: timing.p99,
        cycle_us_max: timing.max,
        plan_latency: percentiles_ms(latency),
        robot_delay_ms: delay_ms(rec, |s| &s.robot),
        operator_delay_ms: delay_ms(rec, |s| &s.operator),
        bridge: b,
        robot_at_rest_at_end: at_rest,
        robot_stopped_at_end: at_rest && left_command_mode && final_mode == "hold",
        final_mode,
        recorded_messages: run.recorded,
        channels: rec.channels.clone(),
    };
    Ok((metrics, series))
}

/// The robot's path-speed CV per settled period, for each patterned skill of the script. The
/// cycles' robot positions are the joint states' FK interpolated at the cycle times: a cycle's
/// first joint state lags its start by up to a joint-state period, which would add its jitter to
/// every speed.
fn path_speed_cv(trace: &SessionTrace, robot: &[RobotSample], ctx: &Context) -> Vec<PathSpeedCv> {
    let mut trace = trace.clone();
    for c in &mut trace.cycles {
        let k = robot.partition_point(|r| r.0 < c.t);
        c.executed = match (k.checked_sub(1).map(|i| &robot[i]), robot.get(k)) {
            (Some(a), Some(b)) if b.0 > a.0 => {
                let w = (c.t - a.0) / (b.0 - a.0);
                [
                    a.1[0] + w * (b.1[0] - a.1[0]),
                    a.1[1] + w * (b.1[1] - a.1[1]),
                ]
            }
            _ => [f64::NAN; 2],
        };
    }
    let trace = &trace;
    let mut out: Vec<PathSpeedCv> = Vec::new();
    for (name, period) in ctx.script_skills.iter().zip(&ctx.script_periods_s) {
        let (Some(period), Some(i)) = (period, ctx.skills.iter().position(|k| k == name)) else {
            continue;
        };
        if out.iter().any(|o| o.skill == *name) {
            continue;
        }
        let start = trace.cycles.first().map_or(0.0, |c| c.t);
        let cv = period_speed_cv(trace, i, *period, start + ctx.settle_s);
        out.push(PathSpeedCv {
            skill: name.clone(),
            p50: percentile(&cv, 0.5),
            p90: percentile(&cv, 0.9),
            periods: cv.len(),
        });
    }
    out
}
