//! Keep-out disc moving with constant velocity: `c(t) = c₀ + v (t − t₀)`,
//! `g = r − ‖x − c(t)‖`, `∇g = −(x − c)/‖x − c‖`.

use super::{non_negative, sub, unit_or, ConstraintKind, ObstacleKind};
use crate::error::{all_finite, CoreResult};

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

impl ObstacleKind for Circle {
    fn kind(&self) -> ConstraintKind {
        ConstraintKind::Circle
    }

    fn constraint(&self, x: [f64; 2], t: f64) -> ([f64; 2], f64) {
        Circle::constraint(self, x, t)
    }

    fn tighten(&mut self, margin: f64) {
        self.radius += margin;
    }

    fn validate(&self) -> CoreResult<()> {
        let c = self;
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
        non_negative("circle radius", c.radius)
    }

    fn restamp(&mut self, stamp: f64) {
        self.stamp = stamp;
    }
}
