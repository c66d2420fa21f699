//! The obstacles as an open set: one trait every kind implements, one enum users name them by.
//!
//! An obstacle is one constraint row per plan point,
//!
//! ```text
//! g(x, t) ≤ 0,   ∇ₓg,        x ∈ ℝ² board position (m), t absolute time (s)
//! ```
//!
//! with `g > 0` the violation in metres. Every consumer goes through [`ObstacleKind`] alone:
//! the optimiser's and minimal intervention's rows and gradients, estimation's neighbourhood
//! checks, the tightening by a safety margin, validation of untrusted input, and the restamping
//! of a moving obstacle into the service clock. So a new kind is one module implementing the
//! trait, one variant of [`Obstacle`] (and [`ConstraintKind`]), and its entry in the schema.
//! The model is Clarabel's cones: an open set behind one trait and a user-facing enum.
//!
//! Contract: [`ObstacleKind::constraint`] is pure and assumes [`ObstacleKind::validate`]
//! passed; `validate` returns a typed [`CoreError`](crate::error::CoreError) for anything non-finite or ill-shaped.

use super::{Circle, ConstraintKind, HalfPlane, MovingEdge, Polygon};
use crate::error::CoreResult;

/// What every obstacle kind provides.
pub trait ObstacleKind {
    /// The kind its rows are counted under.
    fn kind(&self) -> ConstraintKind;
    /// `(∇ₓg, g)` at position `x` and time `t`.
    fn constraint(&self, x: [f64; 2], t: f64) -> ([f64; 2], f64);
    /// Shrinks the allowed set by `margin` (m): a keep-in moves inwards, a keep-out grows.
    fn tighten(&mut self, margin: f64);
    /// Checks every number and the shape.
    fn validate(&self) -> CoreResult<()>;
    /// The time the obstacle was observed at (s, service clock), from which a moving one is
    /// extrapolated; a static kind ignores it.
    fn restamp(&mut self, stamp: f64);
}

/// An obstacle of any kind.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Obstacle {
    /// Keep-in half-plane `n·x ≤ c`.
    HalfPlane(HalfPlane),
    /// Keep-out disc, possibly moving.
    Circle(Circle),
    /// Moving straight edge with a side to stay on.
    Edge(MovingEdge),
    /// Keep-out polygon, possibly moving.
    Polygon(Polygon),
}

impl Obstacle {
    /// The kind's implementation.
    pub fn as_kind(&self) -> &dyn ObstacleKind {
        match self {
            Self::HalfPlane(o) => o,
            Self::Circle(o) => o,
            Self::Edge(o) => o,
            Self::Polygon(o) => o,
        }
    }

    /// The kind's implementation, mutably.
    pub fn as_kind_mut(&mut self) -> &mut dyn ObstacleKind {
        match self {
            Self::HalfPlane(o) => o,
            Self::Circle(o) => o,
            Self::Edge(o) => o,
            Self::Polygon(o) => o,
        }
    }

    /// The moving edge, if it is one.
    pub fn as_edge(&self) -> Option<&MovingEdge> {
        match self {
            Self::Edge(e) => Some(e),
            _ => None,
        }
    }
}

impl From<HalfPlane> for Obstacle {
    fn from(o: HalfPlane) -> Self {
        Self::HalfPlane(o)
    }
}

impl From<Circle> for Obstacle {
    fn from(o: Circle) -> Self {
        Self::Circle(o)
    }
}

impl From<MovingEdge> for Obstacle {
    fn from(o: MovingEdge) -> Self {
        Self::Edge(o)
    }
}

impl From<Polygon> for Obstacle {
    fn from(o: Polygon) -> Self {
        Self::Polygon(o)
    }
}
