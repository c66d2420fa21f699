//! A stand-in tracking system: the board's pose and the standard scenario's moving edge, as a
//! tracker would report them.
//!
//! At scenario time `t` the edge is `simulation::scenario::Scenario::edge_at(t)`: a segment
//! `a(t) b(t)` in board coordinates moving with velocity `v(t)` (a triangle-wave sweep along
//! x1), the robot to stay on its right with a margin. It goes on the wire as
//!
//! - a [`Segment`] in board coordinates (obstacle id [`SEGMENT_ID`]): `a`, `b`, `velocity`,
//!   `angular_velocity`, `side = −1` (right of a→b), `margin`; and/or
//! - a [`TrackedEdge`] in the robot base frame (obstacle id [`TRACKED_EDGE_ID`]), what a marker
//!   on a ruler would give: position `B(m)` with `m = (a + b)/2` and `B` the board frame's
//!   map to base coordinates, orientation `R_board · R_z(γ)` with `γ` the board angle of `b − a`
//!   (so the pose's x axis runs along the edge), length `|b − a|`, linear velocity
//!   `R_board (v, 0)`, angular velocity `ω n` (board normal), the same side and margin.
//!
//! Keep-out zones ([`TrackerScene::keep_out`], static polygons in board coordinates, e.g. a
//! fixture) go out with every update as `Polygon`s, ids from [`KEEP_OUT_FIRST_ID`].
//!
//! The board pose is the board frame (`ik::BoardFrame`, the demo board by default) with the
//! scenario's controller board (`Scenario::board()`, the demo board less the inset) as its
//! usable bounds. Contract: pure; time and header are arguments.

use control_core::constraints::{Board, MovingEdge, Polygon, Side};
use control_core::ik::BoardFrame;
use nalgebra::{UnitQuaternion, Vector3};
use proto::v1::{
    obstacle::Shape, BoardBounds, BoardPose, Header, Obstacle, ObstacleUpdate, Pose, Quaternion,
    Segment, TrackedEdge, Vec2, Vec3,
};
use simulation::scenario::Scenario;

/// Obstacle id of the edge reported as a board-coordinate segment.
pub const SEGMENT_ID: u32 = 1;
/// Obstacle id of the edge reported as a tracked 3-D edge.
pub const TRACKED_EDGE_ID: u32 = 2;
/// Obstacle id of the first keep-out zone (the next ones follow).
pub const KEEP_OUT_FIRST_ID: u32 = 100;

/// How the edge is reported.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EdgeReport {
    /// No edge (an empty obstacle set).
    None,
    /// A board-coordinate segment.
    Segment,
    /// A tracked edge in the base frame (the service projects it).
    Tracked,
    /// Both, with different ids (to check the service's projection against the segment).
    Both,
}

impl EdgeReport {
    /// From `none`, `segment`, `tracked`, `both`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Self::None),
            "segment" => Ok(Self::Segment),
            "tracked" => Ok(Self::Tracked),
            "both" => Ok(Self::Both),
            other => Err(format!(
                "edge report `{other}` is not one of none, segment, tracked, both"
            )),
        }
    }
}

/// What the stand-in tracker reports.
#[derive(Clone, Debug)]
pub struct TrackerScene {
    /// The session whose edge moves.
    pub scenario: Scenario,
    /// The board frame in the robot base frame.
    pub frame: BoardFrame,
    /// Usable area of the board (board coordinates).
    pub bounds: Board,
    /// How the edge goes on the wire.
    pub edge: EdgeReport,
    /// Static keep-out zones (board coordinates).
    pub keep_out: Vec<Polygon>,
}

impl Default for TrackerScene {
    /// The standard scenario on the demo board, the edge as a segment.
    fn default() -> Self {
        let scenario = Scenario::default();
        Self {
            bounds: scenario.board(),
            scenario,
            frame: BoardFrame::demo(),
            edge: EdgeReport::Segment,
            keep_out: Vec::new(),
        }
    }
}

fn v2(p: [f64; 2]) -> Vec2 {
    Vec2 { x: p[0], y: p[1] }
}

fn v3(p: &Vector3<f64>) -> Vec3 {
    Vec3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

fn side_code(side: Side) -> i32 {
    match side {
        Side::Left => 1,
        Side::Right => -1,
    }
}

/// The edge as a board-coordinate [`Segment`].
pub fn segment_of(edge: &MovingEdge) -> Segment {
    Segment {
        a: Some(v2(edge.a)),
        b: Some(v2(edge.b)),
        velocity: Some(v2(edge.velocity)),
        angular_velocity: edge.angular_velocity,
        side: side_code(edge.side),
        margin: edge.margin,
    }
}

/// The edge as a base-frame [`TrackedEdge`] seen on the board `frame`.
pub fn tracked_edge_of(edge: &MovingEdge, frame: &BoardFrame) -> TrackedEdge {
    let mid = [0.5 * (edge.a[0] + edge.b[0]), 0.5 * (edge.a[1] + edge.b[1])];
    let d = [edge.b[0] - edge.a[0], edge.b[1] - edge.a[1]];
    let gamma = d[1].atan2(d[0]);
    let rotation = frame.rotation() * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), gamma);
    let q = rotation.quaternion();
    let board_rotation = frame.rotation();
    TrackedEdge {
        pose: Some(Pose {
            position: Some(v3(&frame.point(mid, 0.0))),
            orientation: Some(Quaternion {
                w: q.w,
                x: q.i,
                y: q.j,
                z: q.k,
            }),
        }),
        length: d[0].hypot(d[1]),
        linear_velocity: Some(v3(
            &(board_rotation * Vector3::new(edge.velocity[0], edge.velocity[1], 0.0))
        )),
        angular_velocity: Some(v3(&(frame.normal() * edge.angular_velocity))),
        side: side_code(edge.side),
        margin: edge.margin,
    }
}

impl TrackerScene {
    /// The board pose message.
    pub fn board_pose(&self, header: Header) -> BoardPose {
        let o = self.frame.origin();
        let q = self.frame.rotation();
        let q = q.quaternion();
        BoardPose {
            header: Some(header),
            pose: Some(Pose {
                position: Some(v3(&o)),
                orientation: Some(Quaternion {
                    w: q.w,
                    x: q.i,
                    y: q.j,
                    z: q.k,
                }),
            }),
            bounds: Some(BoardBounds {
                min: Some(v2(self.bounds.min)),
                max: Some(v2(self.bounds.max)),
            }),
        }
    }

    /// The obstacle set at scenario time `t`.
    pub fn obstacles(&self, header: Header, t: f64) -> ObstacleUpdate {
        let edge = self.scenario.edge_at(t);
        let mut obstacles = Vec::new();
        if matches!(self.edge, EdgeReport::Segment | EdgeReport::Both) {
            obstacles.push(Obstacle {
                id: SEGMENT_ID,
                shape: Some(Shape::Segment(segment_of(&edge))),
            });
        }
        if matches!(self.edge, EdgeReport::Tracked | EdgeReport::Both) {
            obstacles.push(Obstacle {
                id: TRACKED_EDGE_ID,
                shape: Some(Shape::TrackedEdge(tracked_edge_of(&edge, &self.frame))),
            });
        }
        for (i, zone) in self.keep_out.iter().enumerate() {
            obstacles.push(Obstacle {
                id: KEEP_OUT_FIRST_ID + i as u32,
                shape: Some(Shape::Polygon(proto::v1::Polygon {
                    vertices: zone.vertices.iter().map(|&v| v2(v)).collect(),
                    velocity: Some(v2(zone.velocity)),
                    margin: zone.margin,
                })),
            });
        }
        ObstacleUpdate {
            header: Some(header),
            obstacles,
        }
    }
}

/// Keep-out zones from a flat list `x1,y1,x2,y2,...` (board coordinates, m): `vertices` per
/// zone (all of them, one zone, if `None`), each kept `margin` away from and checked as the
/// service checks it. Empty: none. Errors say which flag is wrong (`--keep-out`).
pub fn keep_out_zones(
    xy: &[f64],
    vertices: Option<usize>,
    margin: f64,
) -> Result<Vec<Polygon>, String> {
    use control_core::constraints::ObstacleKind;
    if xy.is_empty() {
        return Ok(Vec::new());
    }
    let n = xy.len();
    let per_zone = 2 * vertices.unwrap_or(n / 2);
    if per_zone < 6 || !n.is_multiple_of(per_zone) {
        // Only the tracker splits the list into zones (`--keep-out-vertices`); elsewhere the
        // list is one zone, and the flag is not there to name.
        return Err(match vertices {
            None => format!(
                "--keep-out: one zone of x,y pairs, at least three vertices, got {n} numbers"
            ),
            Some(v) => format!(
                "--keep-out: {n} numbers are not whole zones of {v} x,y vertices \
                 (--keep-out-vertices {v}, at least 3)"
            ),
        });
    }
    xy.chunks(per_zone)
        .map(|c| {
            let zone = Polygon {
                margin,
                ..Polygon::fixed(c.chunks(2).map(|p| [p[0], p[1]]).collect())
            };
            zone.validate().map_err(|e| format!("--keep-out: {e}"))?;
            Ok(zone)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            stamp_s: 1.0,
            seq: 1,
            sender: "tracker".into(),
        }
    }

    #[test]
    fn a_bad_vertex_list_names_the_flags_there_are() {
        let one = keep_out_zones(&[0.0, 0.0, 0.1, 0.0, 0.1], None, 0.0).unwrap_err();
        assert!(
            one.contains("got 5 numbers") && !one.contains("vertices N"),
            "{one}"
        );
        let two = keep_out_zones(&[0.0; 10], Some(3), 0.0).unwrap_err();
        assert!(two.contains("--keep-out-vertices 3"), "{two}");
        assert!(keep_out_zones(&[0.0; 4], None, 0.0).is_err());
        assert!(keep_out_zones(&[], None, 0.0).unwrap().is_empty());
    }

    #[test]
    fn keep_out_zones_go_out_with_every_update_after_the_edge() {
        let zone = Polygon {
            margin: 0.02,
            ..Polygon::fixed(vec![[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
        };
        let scene = TrackerScene {
            keep_out: vec![zone.clone(), zone],
            ..TrackerScene::default()
        };
        let update = scene.obstacles(header(), 1.0);
        assert_eq!(update.obstacles.len(), 3);
        for (k, o) in update.obstacles[1..].iter().enumerate() {
            assert_eq!(o.id, KEEP_OUT_FIRST_ID + k as u32);
            let Some(Shape::Polygon(p)) = &o.shape else {
                panic!("a polygon")
            };
            assert_eq!(p.vertices.len(), 3);
            assert_eq!((p.vertices[1].x, p.margin), (0.1, 0.02));
        }
    }

    #[test]
    fn the_tracked_edge_projects_back_onto_the_segment() {
        let scene = TrackerScene {
            edge: EdgeReport::Both,
            ..TrackerScene::default()
        };
        for t in [0.0, 2.5, 7.0] {
            let update = scene.obstacles(header(), t);
            assert_eq!(update.obstacles.len(), 2);
            let Some(Shape::Segment(seg)) = &update.obstacles[0].shape else {
                panic!("segment first")
            };
            let Some(Shape::TrackedEdge(te)) = &update.obstacles[1].shape else {
                panic!("tracked edge second")
            };
            assert_eq!(seg.side, -1);
            let pose = te.pose.as_ref().unwrap();
            let p = pose.position.as_ref().unwrap();
            let q = pose.orientation.as_ref().unwrap();
            let rot =
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
            let centre = Vector3::new(p.x, p.y, p.z);
            let half = rot * Vector3::x() * (0.5 * te.length);
            let (a, ha) = scene.frame.board_coordinates(&(centre - half));
            let (b, hb) = scene.frame.board_coordinates(&(centre + half));
            let (sa, sb) = (seg.a.unwrap(), seg.b.unwrap());
            for (got, want) in [(a, [sa.x, sa.y]), (b, [sb.x, sb.y])] {
                assert!((got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9);
            }
            assert!(ha.abs() < 1e-9 && hb.abs() < 1e-9);
            // The base-frame velocity is the board velocity along e1.
            let v = te.linear_velocity.unwrap();
            let vb = scene.frame.e1().dot(&Vector3::new(v.x, v.y, v.z));
            assert!((vb - seg.velocity.unwrap().x).abs() < 1e-12);
        }
    }

    #[test]
    fn the_board_pose_is_the_demo_board_with_the_controller_bounds() {
        let scene = TrackerScene::default();
        let pose = scene.board_pose(header());
        let frame = pose.pose.unwrap();
        let p = frame.position.unwrap();
        let q = frame.orientation.unwrap();
        let back = BoardFrame::from_pose([p.x, p.y, p.z], [q.w, q.x, q.y, q.z]).unwrap();
        assert!((back.origin() - scene.frame.origin()).norm() < 1e-12);
        let b = pose.bounds.unwrap();
        assert_eq!(b.min.unwrap().x, scene.scenario.board().min[0]);
        assert_eq!(b.max.unwrap().y, scene.scenario.board().max[1]);
        assert!(EdgeReport::parse("sideways").is_err());
    }
}
