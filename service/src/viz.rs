//! Foxglove views of a session: what a 3-D viewer needs, derived from what the service records.
//!
//! Given the stream of recorded messages `r_1, r_2, …` (accepted inputs, plans, statuses, each
//! with its log time `t_k`), [`VizBuilder::take`] maps each `r_k` to zero or more messages in
//! Foxglove's well-known protobuf schemas, logged at `t_k`:
//!
//! | topic (`skillctl/<robot>/viz/…`) | schema | from | at most |
//! |---|---|---|---|
//! | `tf` | `foxglove.FrameTransforms` | the whole tree in every message: the newest joint state's `lwr_base_link → lwr_link_1 → ⋯ → lwr_flange → tool` and the newest board pose's `lwr_base_link → board` | on joint states [`TF_PERIOD_NS`]; on board poses [`BOARD_TF_PERIOD_NS`] while no joint states come; again every [`SCENE_REFRESH_NS`] |
//! | `scene` | `foxglove.SceneUpdate` | board poses and obstacle updates: the board, each obstacle, the tracked edge | on change, [`SCENE_PERIOD_NS`]; again every [`SCENE_REFRESH_NS`] |
//! | `plan` | `foxglove.SceneUpdate` | every plan: its board path, coloured by mode | every plan |
//! | `paths` | `foxglove.SceneUpdate` | the executed path (joint states' board points) and the direct-control path (the operator's commands integrated from the executed point where they began) | [`PATHS_PERIOD_NS`] |
//! | `scene_points`, `plan_points`, `paths_points` | `foxglove.PointCloud` | the same three drawings, their lines sampled as points in the board frame ([`points`]): Rerun draws point clouds but not scene updates | with each drawing |
//! | `robot_description` | `std_msgs/msg/String` as JSON ([`robot_description`]), what a URDF layer takes from a topic | the URDF | every [`DESCRIPTION_REFRESH_NS`] |
//!
//! The link transforms are [`control_core::lwr::urdf::link_transforms`] of the measured joints,
//! so a viewer that loads `lwr4plus.urdf` animates it. Every transforms message holds the whole
//! tree, because a viewer that seeks keeps only a topic's newest message. Board entities are
//! drawn in the `board` frame, in board coordinates, so they follow the tracked board; until a
//! tracker reports one, the board is the configured one, from the first record on. The skill
//! posterior and the mode need no view of their own: the status channel's fields plot as they
//! are.
//!
//! Contract: pure and deterministic (no clock, no I/O): the same records give the same views.
//! Inputs are taken as recorded, that is validated by the controller, but a record that does not
//! decode is skipped, never a panic. The refresh periods let a viewer that connects late (the
//! live view keeps no history) see the board and the robot within a second.

mod paths;
mod points;
mod scene;

pub use paths::direct_command;
use paths::{DirectControl, Trace};

use control_core::ik::BoardFrame;
use control_core::lwr::{urdf, LwrModel, N_JOINTS};
use foxglove::messages as fg;
use foxglove::Encode;
use nalgebra::Isometry3;
use proto::keys::{RobotKeys, Stream};
use proto::v1;
use proto::Message;

use crate::config::BoardConfig;
use crate::recorder::{Encoding, Record};

/// The board's frame: board coordinates in its plane, `z` its normal.
pub const BOARD_FRAME: &str = "board";
/// The tool's frame, on the flange.
pub const TOOL_FRAME: &str = "tool";
// The spacings are a tenth short of the rates' periods, so that inputs at a multiple of the rate
// give the rate whatever their jitter (the bridge's 100 Hz joint states: transforms at 50 Hz).

/// Shortest spacing of the arm's transforms (about 50 Hz).
pub const TF_PERIOD_NS: u64 = 18_000_000;
/// Shortest spacing of the board's transform (about 10 Hz).
pub const BOARD_TF_PERIOD_NS: u64 = 90_000_000;
/// Shortest spacing of scene updates (about 10 Hz).
pub const SCENE_PERIOD_NS: u64 = 90_000_000;
/// The scene is sent again after this long without a change (1 s).
pub const SCENE_REFRESH_NS: u64 = 1_000_000_000;
/// Shortest spacing of the paths' updates (about 5 Hz).
pub const PATHS_PERIOD_NS: u64 = 180_000_000;
/// Shortest spacing of the points kept on each path (about 20 Hz).
pub const PATH_POINT_PERIOD_NS: u64 = 45_000_000;
/// Most points kept on each path (60 s at 20 Hz); the oldest go first.
pub const PATH_POINTS: usize = 1200;
/// The URDF is sent again after this long (5 s).
pub const DESCRIPTION_REFRESH_NS: u64 = 5_000_000_000;

/// One view channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// `foxglove.FrameTransforms`: the arm's links and the board.
    Tf,
    /// `foxglove.SceneUpdate`: the board, the obstacles, the tracked edge.
    Scene,
    /// `foxglove.SceneUpdate`: the current plan's board path.
    Plan,
    /// `foxglove.SceneUpdate`: the executed and direct-control paths.
    Paths,
    /// `foxglove.PointCloud`: [`View::Scene`]'s lines as points ([`points`]), for Rerun.
    ScenePoints,
    /// `foxglove.PointCloud`: [`View::Plan`]'s.
    PlanPoints,
    /// `foxglove.PointCloud`: [`View::Paths`]'.
    PathsPoints,
    /// The URDF ([`robot_description`]).
    RobotDescription,
}

impl View {
    /// Every view, in the order of the table above.
    pub const ALL: [View; 8] = [
        View::Tf,
        View::Scene,
        View::Plan,
        View::Paths,
        View::ScenePoints,
        View::PlanPoints,
        View::PathsPoints,
        View::RobotDescription,
    ];

    /// Its name under `skillctl/<robot>/viz/`.
    pub fn name(self) -> &'static str {
        match self {
            View::Tf => "tf",
            View::Scene => "scene",
            View::Plan => "plan",
            View::Paths => "paths",
            View::ScenePoints => "scene_points",
            View::PlanPoints => "plan_points",
            View::PathsPoints => "paths_points",
            View::RobotDescription => "robot_description",
        }
    }

    /// The schema name of its messages.
    pub fn message_name(self) -> &'static str {
        match self {
            View::Tf => "foxglove.FrameTransforms",
            View::Scene | View::Plan | View::Paths => "foxglove.SceneUpdate",
            View::ScenePoints | View::PlanPoints | View::PathsPoints => "foxglove.PointCloud",
            View::RobotDescription => DESCRIPTION_SCHEMA,
        }
    }
}

/// Schema name of the robot description: the one a viewer's URDF layer takes from a topic
/// (Foxglove and Lichtblick filter on this name; ROS is not needed).
pub const DESCRIPTION_SCHEMA: &str = "std_msgs/msg/String";

/// The JSON schema of [`DESCRIPTION_SCHEMA`]: one string, `data`.
const DESCRIPTION_JSON_SCHEMA: &[u8] =
    br#"{"type":"object","properties":{"data":{"type":"string"}},"required":["data"]}"#;

/// The encoding of the view messages named `name` (a Foxglove schema, or the robot
/// description's); `None` for any other name.
pub fn encoding(name: &str) -> Option<Encoding> {
    if name == DESCRIPTION_SCHEMA {
        return Some(Encoding {
            schema_encoding: "jsonschema",
            schema: DESCRIPTION_JSON_SCHEMA,
            message_encoding: "json",
        });
    }
    fn of<T: Encode>() -> Option<(String, &'static [u8])> {
        let schema = T::get_schema()?;
        match schema.data {
            std::borrow::Cow::Borrowed(data) => Some((schema.name, data)),
            std::borrow::Cow::Owned(_) => None,
        }
    }
    [
        of::<fg::FrameTransforms>(),
        of::<fg::SceneUpdate>(),
        of::<fg::PointCloud>(),
    ]
    .into_iter()
    .flatten()
    .find(|(n, _)| n == name)
    .map(|(_, schema)| Encoding {
        schema_encoding: "protobuf",
        schema,
        message_encoding: "protobuf",
    })
}

/// The robot description message: the URDF as `{"data": "<robot …>"}`.
pub fn robot_description() -> Vec<u8> {
    serde_json::json!({ "data": urdf::urdf() })
        .to_string()
        .into_bytes()
}

/// The configured board (`[board]`) as a tracker would report it.
pub fn configured_board(b: &BoardConfig) -> v1::BoardPose {
    let [w, x, y, z] = b.orientation;
    let [px, py, pz] = b.position;
    let vec2 = |v: [f64; 2]| Some(v1::Vec2 { x: v[0], y: v[1] });
    v1::BoardPose {
        header: None,
        pose: Some(v1::Pose {
            position: Some(v1::Vec3 {
                x: px,
                y: py,
                z: pz,
            }),
            orientation: Some(v1::Quaternion { w, x, y, z }),
        }),
        bounds: Some(v1::BoardBounds {
            min: vec2(b.min),
            max: vec2(b.max),
        }),
    }
}

/// What the views are drawn from, kept between records.
#[derive(Debug)]
pub struct VizBuilder {
    topics: Topics,
    /// The newest log time seen (ns): the clock the rates are kept on.
    clock: u64,
    tool: Isometry3<f64>,
    /// [`robot_description`], made once.
    description: Vec<u8>,
    board: Option<v1::BoardPose>,
    /// The newest arm transforms (from the newest joint state).
    arm: Vec<fg::FrameTransform>,
    obstacles: Vec<v1::Obstacle>,
    scene_changed: bool,
    last_scene_ns: Option<u64>,
    last_tf_ns: Option<u64>,
    /// When a tree was last sent (for a joint state, a board pose or a refresh).
    last_tree_ns: Option<u64>,
    last_paths_ns: Option<u64>,
    last_description_ns: Option<u64>,
    executed: Trace,
    last_executed: Option<[f64; 2]>,
    direct: DirectControl,
}

/// The input topics read and the view topics written.
#[derive(Debug)]
struct Topics {
    joint_state: String,
    board_pose: String,
    obstacles: String,
    joystick: String,
    plan: String,
    views: [String; 8],
}

impl VizBuilder {
    /// Views of robot `keys` with the arm's tool `model.tool`, on `board` until a tracker
    /// reports one.
    pub fn new(keys: &RobotKeys, model: &LwrModel, board: Option<v1::BoardPose>) -> Self {
        Self {
            topics: Topics {
                joint_state: keys.stream(Stream::JointState),
                board_pose: keys.stream(Stream::BoardPose),
                obstacles: keys.stream(Stream::Obstacles),
                joystick: keys.stream(Stream::Joystick),
                plan: keys.stream(Stream::JointPlan),
                views: View::ALL.map(|v| keys.viz(v.name())),
            },
            tool: model.tool,
            description: robot_description(),
            clock: 0,
            scene_changed: board.is_some(),
            board,
            arm: Vec::new(),
            obstacles: Vec::new(),
            last_scene_ns: None,
            last_tf_ns: None,
            last_tree_ns: None,
            last_paths_ns: None,
            last_description_ns: None,
            executed: Trace::default(),
            last_executed: None,
            direct: DirectControl::default(),
        }
    }

    /// The topic of `view`.
    pub fn topic(&self, view: View) -> &str {
        &self.topics.views[view as usize]
    }

    /// The views that record `rec` gives, logged at its log time.
    pub fn take(&mut self, rec: &Record) -> Vec<Record> {
        let at = rec.log_time_ns;
        // Log times are receive times for inputs and stamps for outputs, so they interleave out
        // of order by up to a cycle: the rates are kept on the newest time seen.
        self.clock = self.clock.max(at);
        let mut out = Vec::new();
        if due(self.last_description_ns, self.clock, DESCRIPTION_REFRESH_NS) {
            self.last_description_ns = Some(self.clock);
            out.push(self.record(View::RobotDescription, at, self.description.clone()));
        }
        let t = &self.topics;
        if rec.topic == t.joint_state {
            if let Ok(js) = v1::JointState::decode(&rec.data[..]) {
                self.joint_state(at, &js, &mut out);
            }
        } else if rec.topic == t.board_pose {
            if let Ok(b) = v1::BoardPose::decode(&rec.data[..]) {
                self.board = Some(b);
                self.scene_changed = true;
                // While joint states flow, their trees carry the board too.
                if due(self.last_tree_ns, self.clock, BOARD_TF_PERIOD_NS) {
                    out.push(self.tree(at));
                }
            }
        } else if rec.topic == t.obstacles {
            if let Ok(o) = v1::ObstacleUpdate::decode(&rec.data[..]) {
                self.obstacles = o.obstacles;
                self.scene_changed = true;
            }
        } else if rec.topic == t.joystick {
            if let Ok(j) = v1::JoystickSample::decode(&rec.data[..]) {
                self.direct.take(at, direct_command(&j), self.last_executed);
            }
        } else if rec.topic == t.plan {
            if let Ok(p) = v1::JointPlan::decode(&rec.data[..]) {
                self.drawing(View::Plan, at, &scene::plan(at, &p), &mut out);
            }
        }
        let scene_due = if self.scene_changed {
            due(self.last_scene_ns, self.clock, SCENE_PERIOD_NS)
        } else {
            self.last_scene_ns
                .is_some_and(|t| self.clock >= t.saturating_add(SCENE_REFRESH_NS))
        };
        if scene_due && (self.board.is_some() || !self.obstacles.is_empty()) {
            self.last_scene_ns = Some(self.clock);
            self.scene_changed = false;
            let msg = scene::board_and_obstacles(at, self.board.as_ref(), &self.obstacles);
            self.drawing(View::Scene, at, &msg, &mut out);
        }
        // The tree as known (the configured board from the first record on), again after a
        // quiet second: a viewer that joins late can place the board without joint states.
        let known = self.board.is_some() || !self.arm.is_empty();
        if known && due(self.last_tree_ns, self.clock, SCENE_REFRESH_NS) {
            out.push(self.tree(at));
        }
        if !self.executed.points.is_empty() && due(self.last_paths_ns, self.clock, PATHS_PERIOD_NS)
        {
            self.last_paths_ns = Some(self.clock);
            let msg = scene::paths(at, &self.executed.points, &self.direct.trace.points);
            self.drawing(View::Paths, at, &msg, &mut out);
        }
        out
    }

    fn joint_state(&mut self, at: u64, js: &v1::JointState, out: &mut Vec<Record>) {
        if let Some(b) = js
            .board
            .as_ref()
            .filter(|b| b.x.is_finite() && b.y.is_finite())
        {
            self.last_executed = Some([b.x, b.y]);
            self.executed.push(at, [b.x, b.y]);
        }
        let Ok(q) = <[f64; N_JOINTS]>::try_from(js.q_measured.as_slice()) else {
            return;
        };
        if !q.iter().all(|v| v.is_finite()) || !due(self.last_tf_ns, self.clock, TF_PERIOD_NS) {
            return;
        }
        self.last_tf_ns = Some(self.clock);
        let stamp = timestamp(at);
        self.arm = urdf::link_transforms(&q)
            .into_iter()
            .map(|l| frame_transform(stamp, l.parent, l.child, &l.pose))
            .collect();
        self.arm.push(frame_transform(
            stamp,
            urdf::FLANGE_LINK.into(),
            TOOL_FRAME.into(),
            &self.tool,
        ));
        out.push(self.tree(at));
    }

    /// The whole tree as known: the arm's newest transforms, then the board's.
    fn tree(&mut self, at: u64) -> Record {
        self.last_tree_ns = Some(self.clock);
        let mut transforms = self.arm.clone();
        transforms.extend(self.board_transform(at));
        self.view(View::Tf, at, &fg::FrameTransforms { transforms })
    }

    fn board_transform(&self, at: u64) -> Option<fg::FrameTransform> {
        Some(frame_transform(
            timestamp(at),
            urdf::BASE_LINK.into(),
            BOARD_FRAME.into(),
            &self.board_in_base()?,
        ))
    }

    /// The tracked (or configured) board's pose in the base frame.
    fn board_in_base(&self) -> Option<Isometry3<f64>> {
        let pose = self.board.as_ref()?.pose.as_ref()?;
        let (p, q) = (pose.position.as_ref()?, pose.orientation.as_ref()?);
        let frame = BoardFrame::from_pose([p.x, p.y, p.z], [q.w, q.x, q.y, q.z]).ok()?;
        Some(Isometry3::from_parts(
            frame.origin().into(),
            frame.rotation(),
        ))
    }

    /// A drawing on `view` and, on its points view, the same as a point cloud.
    fn drawing(&self, view: View, at: u64, msg: &fg::SceneUpdate, out: &mut Vec<Record>) {
        let (points, spacing) = match view {
            View::Scene => (View::ScenePoints, points::SCENE_SPACING_M),
            View::Plan => (View::PlanPoints, points::PLAN_SPACING_M),
            _ => (View::PathsPoints, points::PATH_SPACING_M),
        };
        out.push(self.view(view, at, msg));
        let base_to_board = self.board_in_base().map(|b| b.inverse());
        let to_board = |frame: &str| match frame {
            BOARD_FRAME => Some(Isometry3::identity()),
            urdf::BASE_LINK => base_to_board,
            _ => None,
        };
        out.push(self.view(points, at, &points::cloud(msg, at, spacing, to_board)));
    }

    fn view(&self, view: View, at: u64, msg: &impl Message) -> Record {
        self.record(view, at, msg.encode_to_vec())
    }

    fn record(&self, view: View, at: u64, data: Vec<u8>) -> Record {
        Record {
            topic: self.topic(view).to_owned(),
            message_name: view.message_name(),
            log_time_ns: at,
            publish_time_ns: at,
            data,
        }
    }
}

/// Whether a view last sent at `last` is due again at `now`, `period` later.
fn due(last: Option<u64>, now: u64, period: u64) -> bool {
    last.is_none_or(|t| now >= t.saturating_add(period))
}

/// A log time in ns as Foxglove's timestamp.
pub(crate) fn timestamp(ns: u64) -> fg::Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    fg::Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

fn frame_transform(
    stamp: fg::Timestamp,
    parent: String,
    child: String,
    pose: &Isometry3<f64>,
) -> fg::FrameTransform {
    let t = pose.translation.vector;
    let r = pose.rotation;
    fg::FrameTransform {
        timestamp: Some(stamp),
        parent_frame_id: parent,
        child_frame_id: child,
        translation: Some(fg::Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        }),
        rotation: Some(fg::Quaternion {
            x: r.i,
            y: r.j,
            z: r.k,
            w: r.w,
        }),
    }
}

#[cfg(test)]
mod tests;
