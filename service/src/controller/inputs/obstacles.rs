//! Obstacle updates into core obstacles: the board bounds, half-planes, circles, moving edges
//! (projected onto the board) and polygons of one `ObstacleUpdate`, validated shape by shape.
//!
//! Contract: an update becomes an [`ObstacleSet`] or the reason it was refused; a refused update
//! changes nothing; nothing panics on any input.

use control_core::constraints::{
    Board, Circle, HalfPlane, MovingEdge, Obstacle, ObstacleKind, Polygon, Side,
    MAX_POLYGON_VERTICES,
};
use control_core::ik::BoardFrame;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use proto::v1;

use super::{
    bounds, finite_number, finite_vec2, pose, vec2, vec2_or_zero, vec3_or_zero, Reason,
    MIN_EDGE_LENGTH, NORMAL_TOLERANCE,
};

/// An obstacle set in core terms, stamps in the service clock.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObstacleSet {
    pub bounds: Option<Board>,
    /// Every other shape, in the order of [`ConstraintKind`] (and of the message within a
    /// kind): the order the controller's constraint rows have always had.
    pub obstacles: Vec<Obstacle>,
}

fn side(s: i32) -> Result<Side, Reason> {
    match s {
        1 => Ok(Side::Left),
        -1 => Ok(Side::Right),
        _ => Err("bad_side"),
    }
}

fn margin(m: f64) -> Result<f64, Reason> {
    let m = finite_number(m)?;
    if m >= 0.0 {
        Ok(m)
    } else {
        Err("negative_margin")
    }
}

/// Intersection of two board rectangles (`None` when they do not overlap).
pub fn intersect(a: Board, b: Board) -> Option<Board> {
    let min = [a.min[0].max(b.min[0]), a.min[1].max(b.min[1])];
    let max = [a.max[0].min(b.max[0]), a.max[1].min(b.max[1])];
    (min[0] < max[0] && min[1] < max[1]).then_some(Board { min, max })
}

/// Converts a full obstacle update (validated shape by shape; any bad shape refuses the update).
/// `stamp` is the update's time in the service clock; `frame` projects tracked edges.
pub fn obstacle_set(
    msg: &v1::ObstacleUpdate,
    stamp: f64,
    frame: &BoardFrame,
    max_obstacles: usize,
) -> Result<ObstacleSet, Reason> {
    use v1::obstacle::Shape;
    if msg.obstacles.len() > max_obstacles {
        return Err("too_many");
    }
    let mut ids = Vec::with_capacity(msg.obstacles.len());
    let mut set = ObstacleSet::default();
    for ob in &msg.obstacles {
        if ids.contains(&ob.id) {
            return Err("duplicate_id");
        }
        ids.push(ob.id);
        match ob.shape.as_ref().ok_or("empty_obstacle")? {
            Shape::Bounds(b) => {
                let b = bounds(b)?;
                set.bounds = match set.bounds {
                    None => Some(b),
                    Some(old) => Some(intersect(old, b).ok_or("empty_bounds")?),
                };
            }
            Shape::HalfPlane(h) => {
                let n = vec2(&h.normal)?;
                let offset = finite_number(h.offset)?;
                let norm = n[0].hypot(n[1]);
                if (norm - 1.0).abs() > NORMAL_TOLERANCE {
                    return Err("non_unit_normal");
                }
                set.obstacles.push(Obstacle::HalfPlane(HalfPlane {
                    normal: [n[0] / norm, n[1] / norm],
                    offset: offset / norm,
                }));
            }
            Shape::Circle(c) => {
                let radius = finite_number(c.radius)?;
                if radius < 0.0 {
                    return Err("negative_radius");
                }
                set.obstacles.push(Obstacle::Circle(Circle {
                    centre: vec2(&c.center)?,
                    radius,
                    velocity: vec2_or_zero(&c.velocity)?,
                    stamp,
                }));
            }
            Shape::Segment(s) => {
                let (a, b) = (vec2(&s.a)?, vec2(&s.b)?);
                if (b[0] - a[0]).hypot(b[1] - a[1]) < MIN_EDGE_LENGTH {
                    return Err("zero_length");
                }
                set.obstacles.push(Obstacle::Edge(MovingEdge {
                    a,
                    b,
                    stamp,
                    velocity: vec2_or_zero(&s.velocity)?,
                    angular_velocity: finite_number(s.angular_velocity)?,
                    side: side(s.side)?,
                    margin: margin(s.margin)?,
                }));
            }
            Shape::TrackedEdge(e) => set
                .obstacles
                .push(Obstacle::Edge(project_edge(e, stamp, frame)?)),
            Shape::Polygon(p) => set.obstacles.push(Obstacle::Polygon(polygon(p, stamp)?)),
        }
    }
    set.obstacles.sort_by_key(|o| o.as_kind().kind() as u8);
    Ok(set)
}

/// A keep-out polygon in board coordinates, observed at `stamp` (service clock).
fn polygon(p: &v1::Polygon, stamp: f64) -> Result<Polygon, Reason> {
    if p.vertices.len() > MAX_POLYGON_VERTICES {
        return Err("too_many_vertices");
    }
    if p.vertices.len() < 3 {
        return Err("too_few_vertices");
    }
    let vertices = p
        .vertices
        .iter()
        .map(finite_vec2)
        .collect::<Result<Vec<_>, Reason>>()?;
    let polygon = Polygon {
        vertices,
        velocity: vec2_or_zero(&p.velocity)?,
        stamp,
        margin: margin(p.margin)?,
    };
    polygon.validate().map_err(|_| "not_simple")?;
    Ok(polygon)
}

/// A tracked 3-D edge on the board: its end points `p ± (L/2) R x̂` in board coordinates, its
/// linear velocity's in-plane part and its angular velocity about the board normal.
pub fn project_edge(
    e: &v1::TrackedEdge,
    stamp: f64,
    frame: &BoardFrame,
) -> Result<MovingEdge, Reason> {
    let (position, [w, x, y, z]) = pose(&e.pose)?;
    let length = finite_number(e.length)?;
    if length < MIN_EDGE_LENGTH {
        return Err("zero_length");
    }
    let rotation = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z));
    let dir = rotation * Vector3::x();
    let centre = Vector3::from(position);
    let (a, _) = frame.board_coordinates(&(centre - 0.5 * length * dir));
    let (b, _) = frame.board_coordinates(&(centre + 0.5 * length * dir));
    if (b[0] - a[0]).hypot(b[1] - a[1]) < MIN_EDGE_LENGTH {
        return Err("zero_length");
    }
    let v = vec3_or_zero(&e.linear_velocity)?;
    let omega = vec3_or_zero(&e.angular_velocity)?;
    Ok(MovingEdge {
        a,
        b,
        stamp,
        velocity: [v.dot(&frame.e1()), v.dot(&frame.e2())],
        angular_velocity: omega.dot(&frame.normal()),
        side: side(e.side)?,
        margin: margin(e.margin)?,
    })
}
