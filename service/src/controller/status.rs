//! The outgoing messages: a cycle's core output in wire form, and the status as JSON.

use std::collections::BTreeMap;

use control_core::constraints::ConstraintKind;
use control_core::joint_plan::JointTrajectory;
use control_core::lwr::N_JOINTS;
use control_core::mpc::{Mode, MpcOutput};
use control_core::optimize::PlanStatus;
use proto::v1;
use serde_json::json;

use super::laps::Laps;
use super::SENDER;
use crate::latency::PeerEstimate;

/// The wire mode of a core mode.
pub fn wire_mode(mode: Mode) -> v1::Mode {
    match mode {
        Mode::Direct => v1::Mode::Direct,
        Mode::Shared => v1::Mode::Shared,
        Mode::MinimalIntervention => v1::Mode::MinimalIntervention,
        Mode::Hold => v1::Mode::Hold,
    }
}

fn header(seq: u64, stamp: f64) -> Option<v1::Header> {
    Some(v1::Header {
        stamp_s: stamp,
        seq,
        sender: SENDER.into(),
    })
}

fn vec2(p: [f64; 2]) -> Option<v1::Vec2> {
    Some(v1::Vec2 { x: p[0], y: p[1] })
}

/// Everything a joint plan is made of.
pub struct PlanParts<'a> {
    pub seq: u64,
    pub stamp: f64,
    pub out: &'a MpcOutput,
    /// The joint plan of `out`, or `None` when its IK failed.
    pub joints: Option<&'a JointTrajectory>,
    /// Where the last good joint plan is now (for a hold after an IK failure).
    pub hold_at: Option<[f64; N_JOINTS]>,
    pub now: f64,
    pub horizon: f64,
    pub skill_names: &'a [String],
    pub robot_offset: f64,
    pub lead_exceeds: bool,
    pub joint_state_echo: Option<v1::ClockEcho>,
    /// The newest operator sample taken in (of the operator in control).
    pub operator_echo: Option<v1::ClockEcho>,
}

/// The plan message: the core's board plan with its joints, or — if IK failed — a hold where the
/// last good joint plan is now.
pub fn joint_plan(p: PlanParts) -> v1::JointPlan {
    let (mode, points) = match (p.joints, p.hold_at) {
        (Some(j), _) => (
            wire_mode(p.out.mode),
            j.times
                .iter()
                .zip(&j.q)
                .zip(&j.qd)
                .zip(&p.out.positions)
                .map(|(((&t_s, q), qd), &x)| v1::JointPoint {
                    t_s,
                    q: q.to_vec(),
                    qd: qd.to_vec(),
                    board: vec2(x),
                })
                .collect(),
        ),
        (None, Some(q)) => {
            let (x, _) = p.out.sample(p.now);
            let point = |t_s| v1::JointPoint {
                t_s,
                q: q.to_vec(),
                qd: vec![0.0; N_JOINTS],
                board: vec2(x),
            };
            (v1::Mode::Hold, vec![point(p.now), point(p.now + p.horizon)])
        }
        (None, None) => (v1::Mode::Hold, Vec::new()),
    };
    let skill = match (mode, p.out.skill) {
        (v1::Mode::Shared, Some(i)) => p.skill_names.get(i).cloned().unwrap_or_default(),
        _ => String::new(),
    };
    v1::JointPlan {
        header: header(p.seq, p.stamp),
        mode: mode as i32,
        points,
        robot_clock_offset_s: p.robot_offset,
        skill,
        lead_exceeds_horizon: p.lead_exceeds,
        joint_state_echo: p.joint_state_echo,
        operator_echo: p.operator_echo,
        // Signed by the node as it publishes (proto::signing): the controller holds no key.
        signature: Vec::new(),
    }
}

/// Everything a status is made of.
pub struct StatusParts<'a> {
    pub seq: u64,
    pub stamp: f64,
    pub out: &'a MpcOutput,
    pub ik_ok: bool,
    pub skill_names: &'a [String],
    pub laps: &'a Laps,
    pub ik_us: f64,
    pub cycle_us: f64,
    pub operator: Option<PeerEstimate>,
    pub robot: Option<PeerEstimate>,
    pub lead: f64,
    pub lead_exceeds: bool,
    pub rejections: &'a BTreeMap<String, u64>,
    pub hold_reason: String,
    pub in_control: String,
}

fn latency(e: Option<PeerEstimate>) -> Option<v1::PeerLatency> {
    e.map(|e| v1::PeerLatency {
        clock_offset_s: e.clock_offset_s,
        delay_s: e.delay_s,
        samples: e.samples as u64,
    })
}

/// The status message of a cycle.
pub fn controller_status(p: StatusParts) -> v1::ControllerStatus {
    let out = p.out;
    let mode = if p.ik_ok {
        wire_mode(out.mode)
    } else {
        v1::Mode::Hold
    };
    let chosen_skill = match (mode, out.skill) {
        (v1::Mode::Shared, Some(i)) => p.skill_names.get(i).cloned().unwrap_or_default(),
        _ => String::new(),
    };
    let skills = p
        .skill_names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let fit = out.fits.get(i).and_then(Option::as_ref);
            v1::SkillProbability {
                skill: name.clone(),
                probability: out.posterior.get(i).copied().unwrap_or(0.0),
                fit_cost: fit.map_or(0.0, |f| f.data_cost),
                theta: fit.map(|f| f.theta.clone()).unwrap_or_default(),
            }
        })
        .collect();
    let a = out.active;
    let constraints = ConstraintKind::ALL
        .into_iter()
        .map(|kind| v1::ConstraintActivity {
            kind: kind.name().into(),
            active: a.of(kind) as u32,
        })
        .collect();
    let us = |d: Option<std::time::Duration>| d.map_or(0.0, |d| d.as_secs_f64() * 1e6);
    v1::ControllerStatus {
        header: header(p.seq, p.stamp),
        mode: mode as i32,
        chosen_skill,
        skills,
        theta_hat: out.theta_hat.clone().unwrap_or_default(),
        theta_star: out.theta_star.clone().unwrap_or_default(),
        constraints,
        infeasible: out.status == PlanStatus::Infeasible,
        times: Some(v1::StageTimes {
            estimate_us: us(p.laps.estimate),
            identify_us: us(p.laps.identify),
            optimize_us: us(p.laps.optimize),
            ik_us: p.ik_us,
            cycle_us: p.cycle_us,
        }),
        operator: latency(p.operator),
        robot: latency(p.robot),
        lead_s: p.lead,
        lead_exceeds_horizon: p.lead_exceeds,
        rejections: p
            .rejections
            .iter()
            .map(|(reason, &count)| v1::Rejection {
                reason: reason.clone(),
                count,
            })
            .collect(),
        hold_reason: p.hold_reason,
        board_position: out.positions.first().copied().and_then(vec2),
        operator_in_control: p.in_control,
        confidence: out.confidence,
        misfit: out.misfit,
    }
}

/// The mode's name as the status JSON spells it (`minimal_intervention`).
pub fn mode_name(mode: i32) -> &'static str {
    match v1::Mode::try_from(mode) {
        Ok(v1::Mode::Direct) => "direct",
        Ok(v1::Mode::Shared) => "shared",
        Ok(v1::Mode::MinimalIntervention) => "minimal_intervention",
        Ok(v1::Mode::Hold) => "hold",
        _ => "unspecified",
    }
}

/// The status as JSON (for the queryable and logs), field names as in the schema.
pub fn status_json(s: &v1::ControllerStatus) -> serde_json::Value {
    let latency = |l: &Option<v1::PeerLatency>| {
        l.as_ref().map(|l| {
            json!({"clock_offset_s": l.clock_offset_s, "delay_s": l.delay_s, "samples": l.samples})
        })
    };
    let header = s.header.clone().unwrap_or_default();
    let times = s.times.unwrap_or_default();
    json!({
        "header": {"stamp_s": header.stamp_s, "seq": header.seq, "sender": header.sender},
        "mode": mode_name(s.mode),
        "chosen_skill": s.chosen_skill,
        "skills": s.skills.iter().map(|k| json!({
            "skill": k.skill, "probability": k.probability, "fit_cost": k.fit_cost, "theta": k.theta,
        })).collect::<Vec<_>>(),
        "theta_hat": s.theta_hat,
        "theta_star": s.theta_star,
        "constraints": s.constraints.iter().map(|c| json!({"kind": c.kind, "active": c.active}))
            .collect::<Vec<_>>(),
        "infeasible": s.infeasible,
        "times": {
            "estimate_us": times.estimate_us, "identify_us": times.identify_us,
            "optimize_us": times.optimize_us, "ik_us": times.ik_us, "cycle_us": times.cycle_us,
        },
        "operator": latency(&s.operator),
        "robot": latency(&s.robot),
        "lead_s": s.lead_s,
        "lead_exceeds_horizon": s.lead_exceeds_horizon,
        "rejections": s.rejections.iter().map(|r| json!({"reason": r.reason, "count": r.count}))
            .collect::<Vec<_>>(),
        "hold_reason": s.hold_reason,
        "board_position": s.board_position.map(|p| [p.x, p.y]),
        "operator_in_control": s.operator_in_control,
        "confidence": s.confidence,
        "misfit": s.misfit,
    })
}
