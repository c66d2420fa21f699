//! The environment `ẽ` on the board: bounds, half-planes, circles, moving straight edges,
//! keep-out polygons, speeds.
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
//! | polygon     | vertices `vᵢ + v (t − t₀)`, margin    | `margin − s(x)`, `s` signed distance  |
//! | speed       | `‖u‖ ≤ v_max`, `|u_i| ≤ v_max,i`     | `‖u‖ − v_max`, `±u_i − v_max,i`       |
//!
//! The obstacles (every row but the board's and the speeds') are an open set: each kind is a
//! module implementing [`ObstacleKind`], named by a variant of [`Obstacle`] (see [`obstacle`]).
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

mod circle;
mod edge;
mod half_plane;
pub mod obstacle;
mod polygon;

pub use circle::Circle;
pub use edge::{signed_distance_to_segment, MovingEdge, Side};
pub use half_plane::HalfPlane;
pub use obstacle::{Obstacle, ObstacleKind};
pub use polygon::{Polygon, MAX_POLYGON_VERTICES};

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
    /// The obstacles of every kind, one row each per point, in this order.
    pub obstacles: Vec<Obstacle>,
    /// Speed limits.
    pub speed: SpeedLimit,
}

/// Kind of a constraint row, for counting active constraints. The order is the order of the
/// rows of one point (board, then the obstacle kinds) and of the status's activity list.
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
    /// A keep-out polygon.
    Polygon,
}

impl ConstraintKind {
    /// Every kind, in order.
    pub const ALL: [Self; 6] = [
        Self::Board,
        Self::HalfPlane,
        Self::Circle,
        Self::Edge,
        Self::Speed,
        Self::Polygon,
    ];

    /// The kind's name in the status (`ControllerStatus.constraints[].kind`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Board => "bounds",
            Self::HalfPlane => "half_plane",
            Self::Circle => "circle",
            Self::Edge => "segment",
            Self::Speed => "speed",
            Self::Polygon => "polygon",
        }
    }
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
pub(crate) fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

#[inline]
pub(crate) fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// `x / ‖x‖`, or `fallback` at the origin (a subgradient there).
#[inline]
pub(crate) fn unit_or(x: [f64; 2], norm: f64, fallback: [f64; 2]) -> [f64; 2] {
    if norm > 0.0 {
        [x[0] / norm, x[1] / norm]
    } else {
        fallback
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
        for o in &mut env.obstacles {
            o.as_kind_mut().tighten(margin);
        }
        env
    }

    /// The moving edges among the obstacles (for clearance figures).
    pub fn edges(&self) -> impl Iterator<Item = &MovingEdge> {
        self.obstacles.iter().filter_map(Obstacle::as_edge)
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
        for o in &self.obstacles {
            o.as_kind().validate()?;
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
        (if self.board.is_some() { 4 } else { 0 }) + self.obstacles.len()
    }

    /// Number of rows [`Self::speed_constraints`] appends for one velocity.
    pub fn n_speed_rows(&self) -> usize {
        usize::from(self.speed.v_max.is_some()) + if self.speed.per_axis.is_some() { 4 } else { 0 }
    }

    /// Appends every position constraint at `(x, t)`, in a fixed order (board `x_min,0`,
    /// `x_max,0`, `x_min,1`, `x_max,1`; then the obstacles in order).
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
        for o in &self.obstacles {
            let o = o.as_kind();
            let (grad, g) = o.constraint(x, t);
            out.push(ConstraintValue {
                kind: o.kind(),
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

pub(crate) fn non_negative(what: &'static str, x: f64) -> CoreResult<()> {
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
