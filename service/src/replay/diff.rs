//! Comparing a replay with its recording: the first differing field of a plan or a status, the
//! configuration fields an override changed, and both runs summarised alike.
//!
//! Contract: [`plan`] and [`status`] return `None` exactly when the two messages are equal (a
//! status's stage durations aside), else the first differing field by name with both values.

use std::collections::BTreeMap;

use proto::v1;

use super::ReplayReport;
use crate::config::ServiceConfig;
use crate::controller::mode_name;

/// The first of the named fields of `$a` and `$b` that differ, as text.
macro_rules! first_difference {
    ($what:literal, $a:expr, $b:expr, [$($field:ident),* $(,)?]) => {{
        let (a, b) = ($a, $b);
        None$(.or_else(|| (a.$field != b.$field).then(|| format!(
            concat!($what, ".", stringify!($field), ": recorded {:?}, replayed {:?}"),
            a.$field, b.$field
        ))))*
    }};
}

/// The first difference of two plans (the recorded one without its signature).
pub fn plan(recorded: &v1::JointPlan, replayed: &v1::JointPlan) -> Option<String> {
    if recorded == replayed {
        return None;
    }
    let field = mode("plan", recorded.mode, replayed.mode).or_else(|| {
        first_difference!(
            "plan",
            recorded,
            replayed,
            [
                header,
                skill,
                robot_clock_offset_s,
                lead_exceeds_horizon,
                joint_state_echo
            ]
        )
    });
    field
        .or_else(|| {
            let (a, b) = (&recorded.points, &replayed.points);
            if a.len() != b.len() {
                return Some(format!(
                    "plan.points: recorded {} points, replayed {}",
                    a.len(),
                    b.len()
                ));
            }
            let i = a.iter().zip(b).position(|(x, y)| x != y)?;
            Some(format!(
                "plan.points[{i}]: recorded {:?}, replayed {:?}",
                a[i], b[i]
            ))
        })
        .or_else(|| Some("plan: a field differs".into()))
}

/// The first difference of two statuses, their stage durations (`times`) aside.
pub fn status(recorded: &v1::ControllerStatus, replayed: &v1::ControllerStatus) -> Option<String> {
    let untimed = |s: &v1::ControllerStatus| v1::ControllerStatus {
        times: None,
        ..s.clone()
    };
    if untimed(recorded) == untimed(replayed) {
        return None;
    }
    mode("status", recorded.mode, replayed.mode)
        .or_else(|| {
            first_difference!(
                "status",
                recorded,
                replayed,
                [
                    header,
                    chosen_skill,
                    skills,
                    theta_hat,
                    theta_star,
                    constraints,
                    infeasible,
                    operator,
                    robot,
                    lead_s,
                    lead_exceeds_horizon,
                    rejections,
                    hold_reason,
                    board_position,
                    operator_in_control,
                    confidence
                ]
            )
        })
        .or_else(|| Some("status: a field differs".into()))
}

/// The modes, by name, if they differ.
fn mode(what: &str, recorded: i32, replayed: i32) -> Option<String> {
    (recorded != replayed).then(|| {
        format!(
            "{what}.mode: recorded {}, replayed {}",
            mode_name(recorded),
            mode_name(replayed)
        )
    })
}

/// The configuration fields (TOML paths) where `b` differs from `a`.
pub fn config_changes(a: &ServiceConfig, b: &ServiceConfig) -> Vec<String> {
    fn walk(prefix: &str, a: &toml::Value, b: &toml::Value, out: &mut Vec<String>) {
        match (a, b) {
            (toml::Value::Table(x), toml::Value::Table(y)) => {
                let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                for k in keys {
                    let path = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => walk(&path, u, v, out),
                        _ => out.push(path),
                    }
                }
            }
            _ if a != b => out.push(prefix.to_owned()),
            _ => {}
        }
    }
    let table = |c: &ServiceConfig| toml::Value::try_from(c).unwrap_or(toml::Value::Boolean(false));
    let mut out = Vec::new();
    walk("", &table(a), &table(b), &mut out);
    out
}

/// One run summarised from its statuses.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunFigures {
    pub cycles: u64,
    /// Cycles by mode.
    pub modes: BTreeMap<String, u64>,
    /// Cycles by the chosen skill, in shared control and minimal intervention.
    pub skills: BTreeMap<String, u64>,
    /// Cycles in which at least one constraint of a kind was active.
    pub constraint_cycles: BTreeMap<String, u64>,
    /// Cycles by hold reason.
    pub holds: BTreeMap<String, u64>,
    /// Cycles whose optimisation was infeasible.
    pub infeasible: u64,
}

impl RunFigures {
    pub fn add(&mut self, s: &v1::ControllerStatus) {
        self.cycles += 1;
        let mode = mode_name(s.mode);
        *self.modes.entry(mode.into()).or_default() += 1;
        if matches!(mode, "shared" | "minimal_intervention") && !s.chosen_skill.is_empty() {
            *self.skills.entry(s.chosen_skill.clone()).or_default() += 1;
        }
        for c in s.constraints.iter().filter(|c| c.active > 0) {
            *self.constraint_cycles.entry(c.kind.clone()).or_default() += 1;
        }
        if !s.hold_reason.is_empty() {
            *self.holds.entry(s.hold_reason.clone()).or_default() += 1;
        }
        self.infeasible += u64::from(s.infeasible);
    }

    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "cycles": self.cycles,
            "modes": self.modes,
            "skills": self.skills,
            "constraint_cycles": self.constraint_cycles,
            "holds": self.holds,
            "infeasible": self.infeasible,
        })
    }
}

/// Distance between the two runs' board positions, over the cycles both have one (m).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Deviation {
    pub cycles: u64,
    pub sum: f64,
    pub max: f64,
}

impl Deviation {
    pub fn add(&mut self, a: &v1::ControllerStatus, b: &v1::ControllerStatus) {
        if let (Some(p), Some(q)) = (&a.board_position, &b.board_position) {
            let d = (p.x - q.x).hypot(p.y - q.y);
            if d.is_finite() {
                self.cycles += 1;
                self.sum += d;
                self.max = self.max.max(d);
            }
        }
    }

    /// Mean distance (m); 0 without cycles.
    pub fn mean(&self) -> f64 {
        if self.cycles == 0 {
            0.0
        } else {
            self.sum / self.cycles as f64
        }
    }
}

/// "What changed": each count of the recorded run against the replayed one.
pub fn render_changes(report: &ReplayReport) -> String {
    let (a, b) = (&report.recorded, &report.replayed);
    let mut out = format!(
        "what changed (recorded -> replayed, in cycles of {} -> {}):\n",
        a.cycles, b.cycles
    );
    for (name, x, y) in [
        ("modes", &a.modes, &b.modes),
        ("skills", &a.skills, &b.skills),
        (
            "constraints active",
            &a.constraint_cycles,
            &b.constraint_cycles,
        ),
        ("holds", &a.holds, &b.holds),
    ] {
        let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
        let cells: Vec<String> = keys
            .into_iter()
            .map(|k| {
                let (u, v) = (x.get(k).copied(), y.get(k).copied());
                let (u, v) = (u.unwrap_or(0), v.unwrap_or(0));
                if u == v {
                    format!("{k} {u}")
                } else {
                    format!("{k} {u} -> {v}")
                }
            })
            .collect();
        let cells = if cells.is_empty() {
            "none".to_owned()
        } else {
            cells.join(", ")
        };
        out += &format!("  {name}: {cells}\n");
    }
    out += &format!("  infeasible: {} -> {}\n", a.infeasible, b.infeasible);
    let d = &report.board_deviation;
    out += &format!(
        "  board position: {:.1} mm apart on average, at most {:.1} mm ({} cycles)\n",
        d.mean() * 1e3,
        d.max * 1e3,
        d.cycles
    );
    out
}
