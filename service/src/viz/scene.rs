//! The scene's drawings: board-frame entities in Foxglove's `SceneUpdate`.
//!
//! Each function maps a state to one `SceneUpdate` that first deletes every entity of its topic
//! and then draws the state whole, so a removed obstacle disappears and an entity never outlives
//! the state it shows. Lines lie a little above the board (`z` in m) so that they are not hidden
//! in its surface. Pure.

use super::{timestamp, BOARD_FRAME};
use control_core::lwr::urdf::BASE_LINK;
use foxglove::messages as fg;
use proto::v1;
use std::collections::VecDeque;
use std::f64::consts::TAU;

/// Height of the obstacles' and the board's lines over the board (m).
const SCENE_Z: f64 = 0.001;
/// Height of the paths (m).
const PATH_Z: f64 = 0.002;
/// Height of the plan (m), over the paths.
const PLAN_Z: f64 = 0.003;
/// Half-length drawn of a half-plane's boundary beyond the board's half-diagonal (m).
const HALF_PLANE_OVERHANG: f64 = 0.1;
/// Segments of a drawn circle.
const CIRCLE_SEGMENTS: usize = 48;
/// Thickness of the lines, in pixels (scale-invariant, so that they stay visible from afar).
const LINE_PX: f64 = 3.0;

const BOARD_FILL: [f64; 4] = [0.85, 0.85, 0.8, 0.6];
const BOARD_EDGE: [f64; 4] = [0.3, 0.3, 0.3, 1.0];
const KEEP_OUT: [f64; 4] = [0.85, 0.1, 0.1, 1.0];
const KEEP_IN: [f64; 4] = [0.95, 0.55, 0.0, 1.0];
const EDGE: [f64; 4] = [0.7, 0.0, 0.7, 1.0];
const EXECUTED: [f64; 4] = [0.05, 0.05, 0.05, 1.0];
const DIRECT: [f64; 4] = [0.55, 0.55, 0.55, 1.0];

/// The board (its area and outline) and every obstacle.
pub fn board_and_obstacles(
    at: u64,
    board: Option<&v1::BoardPose>,
    obstacles: &[v1::Obstacle],
) -> fg::SceneUpdate {
    let mut entities = Vec::new();
    let bounds = board.and_then(|b| b.bounds.as_ref()).and_then(rect);
    if let Some((lo, hi)) = bounds {
        let mut e = entity(at, "board", BOARD_FRAME);
        e.cubes.push(fg::CubePrimitive {
            pose: Some(pose_at([
                (lo[0] + hi[0]) / 2.0,
                (lo[1] + hi[1]) / 2.0,
                -0.001,
            ])),
            size: Some(fg::Vector3 {
                x: hi[0] - lo[0],
                y: hi[1] - lo[1],
                z: 0.002,
            }),
            color: Some(color(BOARD_FILL)),
        });
        e.lines
            .push(line_loop(&corners(lo, hi), SCENE_Z, BOARD_EDGE));
        entities.push(e);
    }
    for o in obstacles {
        if let Some(e) = obstacle(at, o, bounds) {
            entities.push(e);
        }
    }
    update(entities)
}

/// The plan's board path, coloured by its mode.
pub fn plan(at: u64, plan: &v1::JointPlan) -> fg::SceneUpdate {
    let points: Vec<[f64; 2]> = plan
        .points
        .iter()
        .filter_map(|p| p.board.as_ref())
        .filter(|b| b.x.is_finite() && b.y.is_finite())
        .map(|b| [b.x, b.y])
        .collect();
    let mut entities = Vec::new();
    if !points.is_empty() {
        let mut e = entity(at, "plan", BOARD_FRAME);
        e.lines
            .push(line_strip(points.iter(), PLAN_Z, mode_colour(plan.mode())));
        entities.push(e);
    }
    update(entities)
}

/// The executed path and the direct-control path.
pub fn paths(
    at: u64,
    executed: &VecDeque<[f64; 2]>,
    direct: &VecDeque<[f64; 2]>,
) -> fg::SceneUpdate {
    let mut entities = Vec::new();
    for (id, path, rgba) in [("executed", executed, EXECUTED), ("direct", direct, DIRECT)] {
        if path.len() >= 2 {
            let mut e = entity(at, id, BOARD_FRAME);
            e.lines.push(line_strip(path.iter(), PATH_Z, rgba));
            entities.push(e);
        }
    }
    update(entities)
}

/// The colour of a plan in `mode`: shared blue, minimal intervention violet, direct green.
fn mode_colour(mode: v1::Mode) -> [f64; 4] {
    match mode {
        v1::Mode::Shared => [0.1, 0.35, 0.95, 1.0],
        v1::Mode::MinimalIntervention => [0.55, 0.2, 0.85, 1.0],
        v1::Mode::Direct => [0.1, 0.65, 0.2, 1.0],
        v1::Mode::Hold | v1::Mode::Unspecified => [0.5, 0.5, 0.5, 1.0],
    }
}

fn obstacle(
    at: u64,
    o: &v1::Obstacle,
    bounds: Option<([f64; 2], [f64; 2])>,
) -> Option<fg::SceneEntity> {
    use v1::obstacle::Shape;
    let id = format!("obstacle/{}", o.id);
    let mut e = entity(at, &id, BOARD_FRAME);
    match o.shape.as_ref()? {
        Shape::Bounds(b) => {
            let (lo, hi) = rect(b)?;
            e.lines.push(line_loop(&corners(lo, hi), SCENE_Z, KEEP_IN));
        }
        Shape::HalfPlane(h) => {
            let n = vec2(h.normal.as_ref()?)?;
            let norm = n[0].hypot(n[1]);
            if !(norm > 0.0 && h.offset.is_finite()) {
                return None;
            }
            let n = [n[0] / norm, n[1] / norm];
            let (c, reach) = match bounds {
                Some((lo, hi)) => (
                    [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0],
                    (hi[0] - lo[0]).hypot(hi[1] - lo[1]) / 2.0,
                ),
                None => ([0.0, 0.0], 0.5),
            };
            // The boundary n·x = offset, centred at the board centre's foot point.
            let d = n[0] * c[0] + n[1] * c[1] - h.offset;
            let foot = [c[0] - d * n[0], c[1] - d * n[1]];
            let (t, l) = ([-n[1], n[0]], reach + HALF_PLANE_OVERHANG);
            let ends = [
                [foot[0] - l * t[0], foot[1] - l * t[1]],
                [foot[0] + l * t[0], foot[1] + l * t[1]],
            ];
            e.lines.push(line_strip(ends.iter(), SCENE_Z, KEEP_IN));
        }
        Shape::Circle(c) => {
            let centre = vec2(c.center.as_ref()?)?;
            if !(c.radius.is_finite() && c.radius > 0.0) {
                return None;
            }
            let ring: Vec<[f64; 2]> = (0..CIRCLE_SEGMENTS)
                .map(|k| {
                    let a = TAU * k as f64 / CIRCLE_SEGMENTS as f64;
                    [
                        centre[0] + c.radius * a.cos(),
                        centre[1] + c.radius * a.sin(),
                    ]
                })
                .collect();
            e.lines.push(line_loop(&ring, SCENE_Z, KEEP_OUT));
        }
        Shape::Segment(s) => {
            let ends = [vec2(s.a.as_ref()?)?, vec2(s.b.as_ref()?)?];
            e.lines.push(line_strip(ends.iter(), SCENE_Z, EDGE));
        }
        Shape::TrackedEdge(t) => {
            // In 3-D, in the base frame: along the pose's x axis, centred at its position.
            let pose = t.pose.as_ref()?;
            let (p, q) = (pose.position.as_ref()?, pose.orientation.as_ref()?);
            let rot = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                q.w, q.x, q.y, q.z,
            ));
            let axis = rot * nalgebra::Vector3::x() * (t.length / 2.0);
            let centre = nalgebra::Vector3::new(p.x, p.y, p.z);
            let ends = [centre - axis, centre + axis];
            if !ends.iter().all(|v| v.iter().all(|c| c.is_finite())) {
                return None;
            }
            e.frame_id = BASE_LINK.into();
            e.lines.push(fg::LinePrimitive {
                r#type: fg::line_primitive::Type::LineStrip as i32,
                pose: Some(pose_at([0.0; 3])),
                thickness: LINE_PX,
                scale_invariant: true,
                points: ends.iter().map(|v| point(v.x, v.y, v.z)).collect(),
                color: Some(color(EDGE)),
                ..Default::default()
            });
        }
        Shape::Polygon(p) => {
            let ring: Option<Vec<[f64; 2]>> = p.vertices.iter().map(vec2).collect();
            e.lines.push(line_loop(&ring?, SCENE_Z, KEEP_OUT));
        }
    }
    Some(e)
}

fn update(entities: Vec<fg::SceneEntity>) -> fg::SceneUpdate {
    fg::SceneUpdate {
        deletions: vec![fg::SceneEntityDeletion {
            timestamp: None,
            r#type: fg::scene_entity_deletion::Type::All as i32,
            id: String::new(),
        }],
        entities,
    }
}

fn entity(at: u64, id: &str, frame: &str) -> fg::SceneEntity {
    fg::SceneEntity {
        timestamp: Some(timestamp(at)),
        frame_id: frame.into(),
        id: id.into(),
        frame_locked: true,
        ..Default::default()
    }
}

fn rect(b: &v1::BoardBounds) -> Option<([f64; 2], [f64; 2])> {
    Some((vec2(b.min.as_ref()?)?, vec2(b.max.as_ref()?)?))
}

fn corners(lo: [f64; 2], hi: [f64; 2]) -> [[f64; 2]; 4] {
    [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]]
}

fn vec2(v: &v1::Vec2) -> Option<[f64; 2]> {
    (v.x.is_finite() && v.y.is_finite()).then_some([v.x, v.y])
}

fn line_strip<'a>(
    points: impl Iterator<Item = &'a [f64; 2]>,
    z: f64,
    rgba: [f64; 4],
) -> fg::LinePrimitive {
    fg::LinePrimitive {
        r#type: fg::line_primitive::Type::LineStrip as i32,
        pose: Some(pose_at([0.0; 3])),
        thickness: LINE_PX,
        scale_invariant: true,
        points: points.map(|p| point(p[0], p[1], z)).collect(),
        color: Some(color(rgba)),
        ..Default::default()
    }
}

fn line_loop(points: &[[f64; 2]], z: f64, rgba: [f64; 4]) -> fg::LinePrimitive {
    fg::LinePrimitive {
        r#type: fg::line_primitive::Type::LineLoop as i32,
        ..line_strip(points.iter(), z, rgba)
    }
}

fn point(x: f64, y: f64, z: f64) -> fg::Point3 {
    fg::Point3 { x, y, z }
}

pub(super) fn pose_at(p: [f64; 3]) -> fg::Pose {
    fg::Pose {
        position: Some(fg::Vector3 {
            x: p[0],
            y: p[1],
            z: p[2],
        }),
        orientation: Some(fg::Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

fn color(c: [f64; 4]) -> fg::Color {
    fg::Color {
        r: c[0],
        g: c[1],
        b: c[2],
        a: c[3],
    }
}
