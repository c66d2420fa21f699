//! What the operator sees, as data: the view-model fed by the service's messages and the
//! client's own commands, and the one-line status of `--headless`.
//!
//! The view-model keeps the board's bounds (from `BoardPose`, the demo board until one
//! arrives), the robot's trail (the last [`TRAIL_LEN`] board points, from `JointState.board`
//! when the bridge reports it, else from `ControllerStatus.board_position`; once a joint state
//! with a board point has arrived the status is no longer used, so two sources never
//! interleave), the newest plan's board points, the obstacles in board coordinates (segments,
//! circles, half-planes; tracked 3-D edges are listed but not drawn: projecting them is the
//! service's job), and the newest status (mode, posterior, latencies, stage times, rejections).
//!
//! Contract: pure. Updates take the receive time as an argument; nothing here reads a clock.
//! Malformed messages (missing fields, non-finite numbers) leave the model as it was, except
//! for a counter of what was ignored.

use std::collections::VecDeque;

use control_core::ik::DEMO_BOARD_HALF_EXTENTS;
use proto::v1::{
    obstacle::Shape, BoardPose, ControllerStatus, JointPlan, JointState, JoystickSample, Mode,
    ObstacleUpdate,
};

/// Board points kept in the trail.
pub const TRAIL_LEN: usize = 1500;

/// An obstacle drawn on the board.
#[derive(Clone, Debug, PartialEq)]
pub enum DrawnObstacle {
    /// A segment `a b`, with the side the robot keeps (`+1` left, `−1` right).
    Segment { a: [f64; 2], b: [f64; 2], side: i32 },
    /// A disc.
    Circle { center: [f64; 2], radius: f64 },
    /// The boundary line of `n · x ≤ offset`.
    HalfPlane { normal: [f64; 2], offset: f64 },
    /// A keep-out polygon, its vertices in order.
    Polygon { vertices: Vec<[f64; 2]> },
    /// A 3-D tracked edge (not drawn).
    Tracked { id: u32 },
}

/// The newest status, reduced to what is shown.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StatusView {
    pub mode: String,
    pub chosen_skill: String,
    /// Posterior of the identified skill (0..1).
    pub confidence: f64,
    /// The chosen skill stopped fitting: the service follows the stick until it knows the new one.
    pub misfit: bool,
    /// `(skill, probability)`, in the service's order.
    pub posterior: Vec<(String, f64)>,
    pub infeasible: bool,
    pub hold_reason: String,
    pub operator_in_control: String,
    /// Operator and robot one-way delays (ms) and lead (ms).
    pub operator_delay_ms: Option<f64>,
    pub robot_delay_ms: Option<f64>,
    pub lead_ms: f64,
    pub lead_exceeds_horizon: bool,
    /// Stage times (µs): estimate, identify, optimise, IK, cycle.
    pub times_us: [f64; 5],
    /// `(reason, count)`.
    pub rejections: Vec<(String, u64)>,
    /// The service's stamp of this status (its clock).
    pub stamp_s: f64,
}

/// The operator's own stream, as the client sent it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CommandView {
    pub velocity: [f64; 2],
    pub deadman: bool,
    pub published: u64,
    /// Where the commands come from ("script wave+cycloid novice seed 1", "keyboard", ...).
    pub source: String,
}

/// Everything the live view shows.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewModel {
    pub robot_id: String,
    pub operator_id: String,
    pub board_min: [f64; 2],
    pub board_max: [f64; 2],
    pub trail: VecDeque<[f64; 2]>,
    /// Whether the trail comes from the bridge's joint states (else from the status).
    pub trail_from_joint_state: bool,
    pub plan: Vec<[f64; 2]>,
    pub plan_skill: String,
    pub plan_mode: String,
    pub obstacles: Vec<DrawnObstacle>,
    pub status: Option<StatusView>,
    pub command: CommandView,
    /// Messages received per stream: status, plan, joint state, obstacles, board pose.
    pub received: [u64; 5],
    /// Messages ignored as malformed.
    pub ignored: u64,
    /// The newest refusal of our samples by the service and when it arrived (client clock).
    pub refused: Option<(crate::stream::Refusal, f64)>,
    /// Receive time (client clock) of the newest status.
    pub last_status_rx_s: Option<f64>,
}

fn finite2(p: [f64; 2]) -> Option<[f64; 2]> {
    (p[0].is_finite() && p[1].is_finite()).then_some(p)
}

fn vec2(v: Option<&proto::v1::Vec2>) -> Option<[f64; 2]> {
    v.and_then(|v| finite2([v.x, v.y]))
}

/// The display name of a mode.
pub fn mode_name(mode: i32) -> &'static str {
    match Mode::try_from(mode) {
        Ok(Mode::Direct) => "direct",
        Ok(Mode::Shared) => "shared",
        Ok(Mode::MinimalIntervention) => "minimal-intervention",
        Ok(Mode::Hold) => "hold",
        _ => "unspecified",
    }
}

impl ViewModel {
    /// An empty view of `robot_id` for operator `operator_id`, on the demo board.
    pub fn new(robot_id: &str, operator_id: &str) -> Self {
        let [hx, hy] = DEMO_BOARD_HALF_EXTENTS;
        Self {
            robot_id: robot_id.into(),
            operator_id: operator_id.into(),
            board_min: [-hx, -hy],
            board_max: [hx, hy],
            trail: VecDeque::with_capacity(TRAIL_LEN),
            trail_from_joint_state: false,
            plan: Vec::new(),
            plan_skill: String::new(),
            plan_mode: String::new(),
            obstacles: Vec::new(),
            status: None,
            command: CommandView::default(),
            received: [0; 5],
            ignored: 0,
            refused: None,
            last_status_rx_s: None,
        }
    }

    fn push_trail(&mut self, p: [f64; 2]) {
        if self.trail.len() == TRAIL_LEN {
            self.trail.pop_front();
        }
        self.trail.push_back(p);
    }

    /// A controller status arrived at `rx_s` (client clock).
    pub fn on_status(&mut self, s: &ControllerStatus, rx_s: f64) {
        self.received[0] += 1;
        let Some(header) = s.header.as_ref().filter(|h| h.stamp_s.is_finite()) else {
            self.ignored += 1;
            return;
        };
        if !self.trail_from_joint_state {
            if let Some(p) = vec2(s.board_position.as_ref()) {
                self.push_trail(p);
            }
        }
        let delay_ms = |p: Option<&proto::v1::PeerLatency>| {
            p.filter(|p| p.samples > 0 && p.delay_s.is_finite())
                .map(|p| 1e3 * p.delay_s)
        };
        let t = s.times.unwrap_or_default();
        self.status = Some(StatusView {
            mode: mode_name(s.mode).into(),
            chosen_skill: s.chosen_skill.clone(),
            confidence: s.confidence,
            misfit: s.misfit,
            posterior: s
                .skills
                .iter()
                .map(|p| (p.skill.clone(), p.probability))
                .collect(),
            infeasible: s.infeasible,
            hold_reason: s.hold_reason.clone(),
            operator_in_control: s.operator_in_control.clone(),
            operator_delay_ms: delay_ms(s.operator.as_ref()),
            robot_delay_ms: delay_ms(s.robot.as_ref()),
            lead_ms: 1e3 * s.lead_s,
            lead_exceeds_horizon: s.lead_exceeds_horizon,
            times_us: [
                t.estimate_us,
                t.identify_us,
                t.optimize_us,
                t.ik_us,
                t.cycle_us,
            ],
            rejections: s
                .rejections
                .iter()
                .map(|r| (r.reason.clone(), r.count))
                .collect(),
            stamp_s: header.stamp_s,
        });
        self.last_status_rx_s = Some(rx_s);
    }

    /// A joint plan arrived.
    pub fn on_plan(&mut self, p: &JointPlan) {
        self.received[1] += 1;
        let points: Option<Vec<[f64; 2]>> =
            p.points.iter().map(|q| vec2(q.board.as_ref())).collect();
        match points {
            Some(points) => {
                self.plan = points;
                self.plan_skill = p.skill.clone();
                self.plan_mode = mode_name(p.mode).into();
            }
            None => self.ignored += 1,
        }
    }

    /// A joint state arrived (its board point, if any, extends the trail).
    pub fn on_joint_state(&mut self, s: &JointState) {
        self.received[2] += 1;
        if let Some(p) = vec2(s.board.as_ref()) {
            if !self.trail_from_joint_state {
                self.trail_from_joint_state = true;
                self.trail.clear();
            }
            self.push_trail(p);
        }
    }

    /// An obstacle set arrived (it replaces the previous one).
    pub fn on_obstacles(&mut self, u: &ObstacleUpdate) {
        self.received[3] += 1;
        let mut drawn = Vec::with_capacity(u.obstacles.len());
        for o in &u.obstacles {
            let shape = match &o.shape {
                Some(Shape::Segment(s)) => vec2(s.a.as_ref())
                    .zip(vec2(s.b.as_ref()))
                    .map(|(a, b)| DrawnObstacle::Segment { a, b, side: s.side }),
                Some(Shape::Circle(c)) => vec2(c.center.as_ref())
                    .filter(|_| c.radius.is_finite())
                    .map(|center| DrawnObstacle::Circle {
                        center,
                        radius: c.radius,
                    }),
                Some(Shape::HalfPlane(h)) => vec2(h.normal.as_ref())
                    .filter(|_| h.offset.is_finite())
                    .map(|normal| DrawnObstacle::HalfPlane {
                        normal,
                        offset: h.offset,
                    }),
                Some(Shape::Polygon(p)) => p
                    .vertices
                    .iter()
                    .map(|v| vec2(Some(v)))
                    .collect::<Option<Vec<_>>>()
                    .filter(|v| v.len() >= 3)
                    .map(|vertices| DrawnObstacle::Polygon { vertices }),
                Some(Shape::TrackedEdge(_)) => Some(DrawnObstacle::Tracked { id: o.id }),
                // Bounds are drawn as the board.
                Some(Shape::Bounds(_)) | None => continue,
            };
            match shape {
                Some(s) => drawn.push(s),
                None => {
                    self.ignored += 1;
                    return;
                }
            }
        }
        self.obstacles = drawn;
    }

    /// A board pose arrived (its bounds become the drawn board).
    pub fn on_board_pose(&mut self, p: &BoardPose) {
        self.received[4] += 1;
        let bounds = p.bounds.as_ref();
        match (
            vec2(bounds.and_then(|b| b.min.as_ref())),
            vec2(bounds.and_then(|b| b.max.as_ref())),
        ) {
            (Some(min), Some(max)) if max[0] > min[0] && max[1] > min[1] => {
                self.board_min = min;
                self.board_max = max;
            }
            _ => self.ignored += 1,
        }
    }

    /// The client published `sample` (from source `source`).
    pub fn on_command(&mut self, sample: &JoystickSample, source: String) {
        let v = sample.velocity.unwrap_or_default();
        self.command = CommandView {
            velocity: [v.x, v.y],
            deadman: sample.deadman,
            published: self.command.published + 1,
            source,
        };
    }

    /// Age of the newest status at `now_s` (client clock), if any arrived.
    pub fn status_age_s(&self, now_s: f64) -> Option<f64> {
        self.last_status_rx_s.map(|t| now_s - t)
    }

    /// The skill with the highest posterior, with its probability.
    pub fn best_skill(&self) -> Option<(&str, f64)> {
        self.status
            .as_ref()?
            .posterior
            .iter()
            .fold(None, |best, (s, p)| match best {
                Some((_, bp)) if bp >= *p => best,
                _ => Some((s.as_str(), *p)),
            })
    }

    /// The `--headless` line.
    pub fn status_line(&self, now_s: f64) -> String {
        let c = &self.command;
        let mut line = format!(
            "{} sent {} v=({:+.3},{:+.3}) deadman={}",
            self.operator_id,
            c.published,
            c.velocity[0],
            c.velocity[1],
            if c.deadman { "on" } else { "off" }
        );
        match (&self.status, self.status_age_s(now_s)) {
            (Some(s), Some(age)) => {
                let posterior: Vec<String> = s
                    .posterior
                    .iter()
                    .map(|(k, p)| format!("{k}={p:.2}"))
                    .collect();
                line.push_str(&format!(
                    " | {} skill={} [{}] confidence={:.2} cycle={:.0}us op-delay={} lead={:.0}ms rejected={} status-age={:.1}s",
                    s.mode,
                    if s.chosen_skill.is_empty() { "-" } else { &s.chosen_skill },
                    posterior.join(" "),
                    s.confidence,
                    s.times_us[4],
                    s.operator_delay_ms
                        .map_or("-".to_string(), |d| format!("{d:.1}ms")),
                    s.lead_ms,
                    s.rejections.iter().map(|r| r.1).sum::<u64>(),
                    age
                ));
                if !s.hold_reason.is_empty() {
                    line.push_str(&format!(" hold=\"{}\"", s.hold_reason));
                }
            }
            _ => line.push_str(" | no status from the service yet"),
        }
        if let Some(r) = self.recent_refusal(now_s) {
            line.push_str(&format!(" | {r}"));
        }
        line
    }

    /// A refusal notice about our samples arrived at `rx_s` (client clock).
    pub fn on_refusal(&mut self, r: crate::stream::Refusal, rx_s: f64) {
        self.refused = Some((r, rx_s));
    }

    /// The newest refusal if it arrived within [`REFUSAL_SHOWN_S`] of `now_s`.
    pub fn recent_refusal(&self, now_s: f64) -> Option<&crate::stream::Refusal> {
        self.refused
            .as_ref()
            .filter(|(_, at)| now_s - at <= REFUSAL_SHOWN_S)
            .map(|(r, _)| r)
    }
}

/// How long a refusal stays on screen after its last notice (s); the service repeats notices
/// at most every 0.5 s while the refusals go on.
pub const REFUSAL_SHOWN_S: f64 = 2.0;

#[cfg(test)]
mod tests {
    use super::*;
    use proto::v1::{Header, JointPoint, Vec2};

    fn header(seq: u64) -> Option<Header> {
        Some(Header {
            stamp_s: 10.0 + seq as f64,
            seq,
            sender: "service".into(),
        })
    }

    #[test]
    fn the_trail_prefers_joint_states_and_is_bounded() {
        let mut vm = ViewModel::new("lwr", "op1");
        let status = ControllerStatus {
            header: header(1),
            board_position: Some(Vec2 { x: 0.1, y: 0.0 }),
            ..Default::default()
        };
        vm.on_status(&status, 11.0);
        assert_eq!(vm.trail.len(), 1);
        vm.on_joint_state(&JointState {
            board: Some(Vec2 { x: 0.2, y: 0.0 }),
            ..Default::default()
        });
        assert_eq!(vm.trail, VecDeque::from(vec![[0.2, 0.0]]));
        vm.on_status(&status, 12.0);
        assert_eq!(vm.trail.len(), 1, "status no longer extends the trail");
        for k in 0..2 * TRAIL_LEN {
            vm.on_joint_state(&JointState {
                board: Some(Vec2 {
                    x: k as f64 * 1e-4,
                    y: 0.0,
                }),
                ..Default::default()
            });
        }
        assert_eq!(vm.trail.len(), TRAIL_LEN);
    }

    #[test]
    fn malformed_messages_leave_the_view_as_it_was() {
        let mut vm = ViewModel::new("lwr", "op1");
        vm.on_plan(&JointPlan {
            points: vec![JointPoint {
                board: Some(Vec2 { x: 0.0, y: 0.1 }),
                ..Default::default()
            }],
            skill: "wave".into(),
            mode: Mode::Shared as i32,
            ..Default::default()
        });
        vm.on_plan(&JointPlan {
            points: vec![JointPoint {
                board: Some(Vec2 {
                    x: f64::NAN,
                    y: 0.1,
                }),
                ..Default::default()
            }],
            ..Default::default()
        });
        assert_eq!(vm.plan, vec![[0.0, 0.1]]);
        assert_eq!(vm.plan_mode, "shared");
        vm.on_status(&ControllerStatus::default(), 1.0);
        assert!(vm.status.is_none());
        vm.on_board_pose(&BoardPose::default());
        assert_eq!(vm.board_max, DEMO_BOARD_HALF_EXTENTS);
        assert_eq!(vm.ignored, 3);
    }

    #[test]
    fn the_status_line_names_mode_skill_and_rejections() {
        let mut vm = ViewModel::new("lwr", "op1");
        assert!(vm.status_line(0.0).contains("no status"));
        vm.on_status(
            &ControllerStatus {
                header: header(3),
                mode: Mode::Shared as i32,
                chosen_skill: "cycloid".into(),
                skills: vec![
                    proto::v1::SkillProbability {
                        skill: "wave".into(),
                        probability: 0.1,
                        ..Default::default()
                    },
                    proto::v1::SkillProbability {
                        skill: "cycloid".into(),
                        probability: 0.9,
                        ..Default::default()
                    },
                ],
                rejections: vec![proto::v1::Rejection {
                    reason: "joystick/stale".into(),
                    count: 4,
                }],
                ..Default::default()
            },
            5.0,
        );
        let line = vm.status_line(5.5);
        assert!(
            line.contains("shared skill=cycloid [wave=0.10 cycloid=0.90]"),
            "{line}"
        );
        assert!(line.contains("rejected=4"), "{line}");
        assert_eq!(vm.best_skill(), Some(("cycloid", 0.9)));
    }
}
