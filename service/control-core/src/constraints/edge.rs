//! Moving straight edge with a side to stay on: `g = margin − d±(x, a(t) b(t))` (the signed
//! distance of the module docs of [`super`]), the edge extrapolated rigidly from its stamp.

use super::{dot, non_negative, sub, unit_or, ConstraintKind, ObstacleKind};
use crate::error::{all_finite, CoreError, CoreResult};

/// Which side of a directed edge `a → b` is allowed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Side {
    /// Left of `a → b` (counter-clockwise normal).
    Left,
    /// Right of `a → b`.
    Right,
}

/// A straight edge (segment) tracked at `stamp`, moving rigidly.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MovingEdge {
    /// First end point at `stamp` (m).
    pub a: [f64; 2],
    /// Second end point at `stamp` (m).
    pub b: [f64; 2],
    /// Time of the observation (s).
    pub stamp: f64,
    /// Linear velocity of the midpoint (m/s).
    pub velocity: [f64; 2],
    /// Angular velocity about the midpoint (rad/s, counter-clockwise).
    pub angular_velocity: f64,
    /// The side the robot must stay on.
    pub side: Side,
    /// Required signed distance (m), `≥ 0`.
    pub margin: f64,
}

impl MovingEdge {
    /// End points `(a(t), b(t))` extrapolated to time `t`.
    pub fn at(&self, t: f64) -> ([f64; 2], [f64; 2]) {
        let dt = t - self.stamp;
        let mid = [
            0.5 * (self.a[0] + self.b[0]) + self.velocity[0] * dt,
            0.5 * (self.a[1] + self.b[1]) + self.velocity[1] * dt,
        ];
        let half = [0.5 * (self.b[0] - self.a[0]), 0.5 * (self.b[1] - self.a[1])];
        let (s, c) = (self.angular_velocity * dt).sin_cos();
        let h = [c * half[0] - s * half[1], s * half[0] + c * half[1]];
        (
            [mid[0] - h[0], mid[1] - h[1]],
            [mid[0] + h[0], mid[1] + h[1]],
        )
    }

    /// Signed distance `d±(x)` to the edge at time `t` and its gradient in `x` (module docs).
    pub fn signed_distance(&self, x: [f64; 2], t: f64) -> (f64, [f64; 2]) {
        let (a, b) = self.at(t);
        signed_distance_to_segment(x, a, b, self.side)
    }

    /// `g = margin − d±(x, edge(t))` and `∇ₓg`.
    pub fn constraint(&self, x: [f64; 2], t: f64) -> ([f64; 2], f64) {
        let (d, grad) = self.signed_distance(x, t);
        ([-grad[0], -grad[1]], self.margin - d)
    }
}

/// Signed distance from `x` to the segment `a b` (`a ≠ b`), positive on `side`, with gradient.
pub fn signed_distance_to_segment(
    x: [f64; 2],
    a: [f64; 2],
    b: [f64; 2],
    side: Side,
) -> (f64, [f64; 2]) {
    let ab = sub(b, a);
    let len = ab[0].hypot(ab[1]);
    let tangent = [ab[0] / len, ab[1] / len];
    let normal = match side {
        Side::Left => [-tangent[1], tangent[0]],
        Side::Right => [tangent[1], -tangent[0]],
    };
    let ax = sub(x, a);
    let along = dot(ax, tangent);
    let across = dot(ax, normal);
    let sign = if across >= 0.0 { 1.0 } else { -1.0 };
    let end = if along < 0.0 {
        Some(ax)
    } else if along > len {
        Some(sub(x, b))
    } else {
        None
    };
    match end {
        None => (across, normal),
        Some(r) => {
            let dist = r[0].hypot(r[1]);
            let u = unit_or(r, dist, normal);
            (sign * dist, [sign * u[0], sign * u[1]])
        }
    }
}

impl ObstacleKind for MovingEdge {
    fn kind(&self) -> ConstraintKind {
        ConstraintKind::Edge
    }

    fn constraint(&self, x: [f64; 2], t: f64) -> ([f64; 2], f64) {
        MovingEdge::constraint(self, x, t)
    }

    fn tighten(&mut self, margin: f64) {
        self.margin += margin;
    }

    fn validate(&self) -> CoreResult<()> {
        let e = self;
        all_finite(
            "edge",
            &[
                e.a[0],
                e.a[1],
                e.b[0],
                e.b[1],
                e.stamp,
                e.velocity[0],
                e.velocity[1],
                e.angular_velocity,
            ],
        )?;
        non_negative("edge margin", e.margin)?;
        let ab = sub(e.b, e.a);
        if ab[0].hypot(ab[1]) <= f64::EPSILON * (1.0 + e.a[0].abs().max(e.a[1].abs())) {
            return Err(CoreError::ZeroLengthEdge);
        }
        Ok(())
    }

    fn restamp(&mut self, stamp: f64) {
        self.stamp = stamp;
    }
}
