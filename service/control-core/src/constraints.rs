//! The environment `ẽ` on the board: bounds, half-planes, circles, moving straight edges, speeds.
//!
//! Every constraint is written in the one form the solvers use,
//!
//! ```text
//! g(x, t) ≤ 0        with its exact gradient ∇ₓg        (x ∈ ℝ² board position, m; t absolute s)
//! g(u)    ≤ 0        with ∇ᵤg                           (u ∈ ℝ² board velocity, m/s)
//! ```
//!
//! so `g > 0` is the amount of violation in metres (positions) or metres per second (speeds):
//!
//! | constraint  | data                                 | `g`                                  |
//! |-------------|--------------------------------------|--------------------------------------|
//! | board       | `x_min ≤ x ≤ x_max`                  | `x_min,i − x_i`, `x_i − x_max,i`      |
//! | half-plane  | `n·x ≤ c`, `‖n‖ = 1`                 | `n·x − c`                            |
//! | circle      | centre `c(t) = c₀ + v (t − t₀)`, `r` | `r − ‖x − c(t)‖` (keep-out)           |
//! | moving edge | segment `a(t) b(t)`, side, margin    | `margin − d±(x, a(t) b(t))`          |
//! | speed       | `‖u‖ ≤ v_max`, `|u_i| ≤ v_max,i`     | `‖u‖ − v_max`, `±u_i − v_max,i`       |
//!
//! A moving edge is tracked at stamp `t₀` with end points `a₀, b₀`; it is extrapolated rigidly: its
//! midpoint moves with the linear velocity and its half-vector `(b − a)/2` turns with the angular
//! velocity about the midpoint. Its signed distance `d±` is the Euclidean distance to the segment
//! carrying the sign of the side of the segment's line, `+` on the allowed side. A point behind
//! the edge is therefore infeasible however far it is, not merely "near" it. Between the end
//! perpendiculars `d± = n·(x − a)` (n the allowed-side unit normal); beyond an end it is
//! `±‖x − end‖`. The two pieces join continuously and with equal gradients at the end
//! perpendiculars. The function is not smooth on the segment itself (where it is zero, so a
//! positive margin keeps solutions away) and jumps on the line's extension beyond the ends: the
//! whole half-plane behind the edge's line counts as behind the edge, which is the conservative
//! reading of "stay on this side of the straight edge".
//!
//! Contract: pure functions of their arguments; [`Environment::validate`] returns a typed
//! [`CoreError`] for NaN/inf, non-unit normals, negative radii/margins/speeds, zero-length edges
//! and an empty board. The evaluation functions assume a validated environment.

use crate::error::{all_finite, finite, CoreError, CoreResult};

/// Tolerance on `‖n‖ = 1` for half-plane normals.
pub const UNIT_NORMAL_TOL: f64 = 1e-9;

/// The rectangle of the board, `min ≤ x ≤ max` per axis (m).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Board {
    /// Lower corner.
    pub min: [f64; 2],
    /// Upper corner.
    pub max: [f64; 2],
}

/// A half-plane `normal · x ≤ offset` with a unit normal.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HalfPlane {
    /// Unit outward normal `n`.
    pub normal: [f64; 2],
    /// `c` in `n·x ≤ c` (m).
    pub offset: f64,
}

/// A circular keep-out region, possibly moving with constant velocity.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Circle {
    /// Centre at time `stamp` (m).
    pub centre: [f64; 2],
    /// Radius (m), `≥ 0`.
    pub radius: f64,
    /// Velocity of the centre (m/s).
    pub velocity: [f64; 2],
    /// Time at which `centre` was observed (s).
    pub stamp: f64,
}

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

/// Speed limits on the board velocity.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SpeedLimit {
    /// `‖u‖ ≤ v_max` (m/s), if any.
    pub v_max: Option<f64>,
    /// `|u_i| ≤ per_axis[i]` (m/s), if any.
    pub per_axis: Option<[f64; 2]>,
    /// `‖du/dt‖ ≤ a_max` (m/s²) between consecutive plan points, if any (enforced by the
    /// trajectory optimiser on its grid).
    #[serde(default)]
    pub a_max: Option<f64>,
}

/// Everything the plan must respect.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Environment {
    /// The board rectangle, if bounded.
    pub board: Option<Board>,
    /// Static half-planes.
    pub half_planes: Vec<HalfPlane>,
    /// Circular keep-outs.
    pub circles: Vec<Circle>,
    /// Moving straight edges.
    pub edges: Vec<MovingEdge>,
    /// Speed limits.
    pub speed: SpeedLimit,
}

/// Kind of a constraint row, for counting active constraints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ConstraintKind {
    /// A board bound.
    Board,
    /// A half-plane.
    HalfPlane,
    /// A circle.
    Circle,
    /// A moving edge.
    Edge,
    /// A speed limit.
    Speed,
}

/// One evaluated constraint `g ≤ 0` with its gradient.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConstraintValue {
    /// What it is.
    pub kind: ConstraintKind,
    /// `g` (positive = violated by that much).
    pub g: f64,
    /// `∂g/∂x` (or `∂g/∂u` for speeds).
    pub grad: [f64; 2],
}

#[inline]
fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

#[inline]
fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// `x / ‖x‖`, or `fallback` at the origin (a subgradient there).
#[inline]
fn unit_or(x: [f64; 2], norm: f64, fallback: [f64; 2]) -> [f64; 2] {
    if norm > 0.0 {
        [x[0] / norm, x[1] / norm]
    } else {
        fallback
    }
}

impl Circle {
    /// Centre at time `t`.
    pub fn centre_at(&self, t: f64) -> [f64; 2] {
        let dt = t - self.stamp;
        [
            self.centre[0] + self.velocity[0] * dt,
            self.centre[1] + self.velocity[1] * dt,
        ]
    }

    /// `g = r − ‖x − c(t)‖` and `∇ₓg`.
    pub fn constraint(&self, x: [f64; 2], t: f64) -> ([f64; 2], f64) {
        let d = sub(x, self.centre_at(t));
        let norm = d[0].hypot(d[1]);
        let u = unit_or(d, norm, [1.0, 0.0]);
        ([-u[0], -u[1]], self.radius - norm)
    }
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

impl Environment {
    /// An environment with nothing in it.
    pub fn unconstrained() -> Self {
        Self::default()
    }

    /// The same environment with every position constraint tightened by `margin` (m): the board
    /// and half-planes move inwards, circles grow, edges keep a larger margin. Speed limits are
    /// unchanged. A board narrower than `2 margin` collapses to its centre line.
    pub fn tightened(&self, margin: f64) -> Self {
        let mut env = self.clone();
        if let Some(b) = env.board.as_mut() {
            for k in 0..2 {
                let m = margin.min(0.5 * (b.max[k] - b.min[k]).max(0.0));
                b.min[k] += m;
                b.max[k] -= m;
            }
        }
        for h in &mut env.half_planes {
            h.offset -= margin;
        }
        for c in &mut env.circles {
            c.radius += margin;
        }
        for e in &mut env.edges {
            e.margin += margin;
        }
        env
    }

    /// Checks every number and shape; see the module contract.
    pub fn validate(&self) -> CoreResult<()> {
        if let Some(board) = &self.board {
            all_finite(
                "board",
                &[board.min[0], board.min[1], board.max[0], board.max[1]],
            )?;
            for i in 0..2 {
                if board.min[i] >= board.max[i] {
                    return Err(CoreError::OutOfRange {
                        what: "board max (must exceed min)",
                        value: board.max[i],
                        min: board.min[i],
                        max: f64::INFINITY,
                    });
                }
            }
        }
        for hp in &self.half_planes {
            all_finite("half-plane", &[hp.normal[0], hp.normal[1], hp.offset])?;
            let norm = hp.normal[0].hypot(hp.normal[1]);
            if (norm - 1.0).abs() > UNIT_NORMAL_TOL {
                return Err(CoreError::OutOfRange {
                    what: "half-plane normal norm",
                    value: norm,
                    min: 1.0 - UNIT_NORMAL_TOL,
                    max: 1.0 + UNIT_NORMAL_TOL,
                });
            }
        }
        for c in &self.circles {
            all_finite(
                "circle",
                &[
                    c.centre[0],
                    c.centre[1],
                    c.velocity[0],
                    c.velocity[1],
                    c.stamp,
                ],
            )?;
            non_negative("circle radius", c.radius)?;
        }
        for e in &self.edges {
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
        }
        if let Some(v) = self.speed.v_max {
            positive("speed limit", v)?;
        }
        if let Some(axes) = self.speed.per_axis {
            positive("per-axis speed limit", axes[0])?;
            positive("per-axis speed limit", axes[1])?;
        }
        if let Some(a) = self.speed.a_max {
            positive("acceleration limit", a)?;
        }
        Ok(())
    }

    /// Number of rows [`Self::position_constraints`] appends for one point.
    pub fn n_position_rows(&self) -> usize {
        (if self.board.is_some() { 4 } else { 0 })
            + self.half_planes.len()
            + self.circles.len()
            + self.edges.len()
    }

    /// Number of rows [`Self::speed_constraints`] appends for one velocity.
    pub fn n_speed_rows(&self) -> usize {
        usize::from(self.speed.v_max.is_some()) + if self.speed.per_axis.is_some() { 4 } else { 0 }
    }

    /// Appends every position constraint at `(x, t)`, in a fixed order (board `x_min,0`,
    /// `x_max,0`, `x_min,1`, `x_max,1`; half-planes; circles; edges).
    pub fn position_constraints(&self, x: [f64; 2], t: f64, out: &mut Vec<ConstraintValue>) {
        if let Some(board) = &self.board {
            for i in 0..2 {
                let mut e = [0.0; 2];
                e[i] = 1.0;
                out.push(ConstraintValue {
                    kind: ConstraintKind::Board,
                    g: board.min[i] - x[i],
                    grad: [-e[0], -e[1]],
                });
                out.push(ConstraintValue {
                    kind: ConstraintKind::Board,
                    g: x[i] - board.max[i],
                    grad: e,
                });
            }
        }
        for hp in &self.half_planes {
            out.push(ConstraintValue {
                kind: ConstraintKind::HalfPlane,
                g: dot(hp.normal, x) - hp.offset,
                grad: hp.normal,
            });
        }
        for c in &self.circles {
            let (grad, g) = c.constraint(x, t);
            out.push(ConstraintValue {
                kind: ConstraintKind::Circle,
                g,
                grad,
            });
        }
        for e in &self.edges {
            let (grad, g) = e.constraint(x, t);
            out.push(ConstraintValue {
                kind: ConstraintKind::Edge,
                g,
                grad,
            });
        }
    }

    /// Appends every speed constraint on `u` (norm limit, then `±u_0`, `±u_1`).
    pub fn speed_constraints(&self, u: [f64; 2], out: &mut Vec<ConstraintValue>) {
        if let Some(v_max) = self.speed.v_max {
            let norm = u[0].hypot(u[1]);
            out.push(ConstraintValue {
                kind: ConstraintKind::Speed,
                g: norm - v_max,
                grad: unit_or(u, norm, [0.0, 0.0]),
            });
        }
        if let Some(axes) = self.speed.per_axis {
            for i in 0..2 {
                let mut e = [0.0; 2];
                e[i] = 1.0;
                out.push(ConstraintValue {
                    kind: ConstraintKind::Speed,
                    g: u[i] - axes[i],
                    grad: e,
                });
                out.push(ConstraintValue {
                    kind: ConstraintKind::Speed,
                    g: -u[i] - axes[i],
                    grad: [-e[0], -e[1]],
                });
            }
        }
    }

    /// Largest violation `max(0, g)` over the position constraints at `(x, t)`.
    pub fn position_violation(&self, x: [f64; 2], t: f64) -> f64 {
        let mut rows = Vec::with_capacity(self.n_position_rows());
        self.position_constraints(x, t, &mut rows);
        rows.iter().fold(0.0, |m, r| m.max(r.g))
    }

    /// Largest violation `max(0, g)` over the speed constraints at `u`.
    pub fn speed_violation(&self, u: [f64; 2]) -> f64 {
        let mut rows = Vec::with_capacity(self.n_speed_rows());
        self.speed_constraints(u, &mut rows);
        rows.iter().fold(0.0, |m, r| m.max(r.g))
    }
}

fn non_negative(what: &'static str, x: f64) -> CoreResult<()> {
    finite(what, x)?;
    if x < 0.0 {
        return Err(CoreError::OutOfRange {
            what,
            value: x,
            min: 0.0,
            max: f64::INFINITY,
        });
    }
    Ok(())
}

fn positive(what: &'static str, x: f64) -> CoreResult<()> {
    finite(what, x)?;
    if x <= 0.0 {
        return Err(CoreError::OutOfRange {
            what,
            value: x,
            min: f64::MIN_POSITIVE,
            max: f64::INFINITY,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests;
