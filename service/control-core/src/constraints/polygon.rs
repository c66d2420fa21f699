//! Keep-out polygon, possibly moving: a zone the tool must stay `margin` away from (a fixture,
//! a clamp, a part of the board not to be touched), any simple polygon, convex or not.
//!
//! With the vertices `vᵢ(t) = vᵢ + v (t − t₀)` and `d(x)` the distance from `x` to the nearest
//! boundary point `p*`, the signed distance is `s(x) = +d` outside and `−d` inside (even-odd
//! rule), and
//!
//! ```text
//! g(x, t) = margin − s(x),      ∇ₓg = −σ (x − p*) / d,    σ = +1 outside, −1 inside
//! ```
//!
//! so a point anywhere inside is infeasible by at least `margin`, and `g` is continuous. It is
//! smooth off the boundary except where two boundary points are equally near (the bisectors of
//! concave corners); on the boundary (`d = 0`) the gradient is the nearest edge's outward
//! normal. A positive margin keeps solutions off both.
//!
//! Contract: [`Polygon::validate`] (through [`ObstacleKind`]) refuses fewer than 3 or more than
//! [`MAX_POLYGON_VERTICES`] vertices, non-finite numbers, a negative margin, zero-length edges,
//! no area and crossing or touching edges; the evaluation assumes a validated polygon.

use super::{dot, non_negative, sub, ConstraintKind, ObstacleKind};
use crate::error::{all_finite, CoreError, CoreResult};

/// Most vertices of one polygon (each costs a segment distance per row evaluation).
pub const MAX_POLYGON_VERTICES: usize = 64;

/// A keep-out polygon.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Polygon {
    /// Vertices at `stamp` (m), in order around the boundary, either orientation.
    pub vertices: Vec<[f64; 2]>,
    /// Velocity of the whole polygon (m/s).
    pub velocity: [f64; 2],
    /// Time the vertices were observed (s).
    pub stamp: f64,
    /// Distance to keep from the polygon (m), `≥ 0`.
    pub margin: f64,
}

impl Polygon {
    /// A static polygon with no margin.
    pub fn fixed(vertices: Vec<[f64; 2]>) -> Self {
        Self {
            vertices,
            velocity: [0.0, 0.0],
            stamp: 0.0,
            margin: 0.0,
        }
    }

    /// The signed distance `s(x)` at time `t` and its gradient `∇ₓs` (module docs).
    pub fn signed_distance(&self, x: [f64; 2], t: f64) -> (f64, [f64; 2]) {
        let dt = t - self.stamp;
        // Shift the point instead of every vertex: the same geometry, fewer operations.
        let x = [x[0] - self.velocity[0] * dt, x[1] - self.velocity[1] * dt];
        let n = self.vertices.len();
        let mut best = (f64::INFINITY, [0.0; 2], 0);
        let mut inside = false;
        for i in 0..n {
            let (a, b) = (self.vertices[i], self.vertices[(i + 1) % n]);
            // Even-odd rule: count the edges crossing the horizontal ray to the right of x.
            if (a[1] > x[1]) != (b[1] > x[1]) {
                let at = a[0] + (x[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                if x[0] < at {
                    inside = !inside;
                }
            }
            let ab = sub(b, a);
            let s = (dot(sub(x, a), ab) / dot(ab, ab)).clamp(0.0, 1.0);
            let p = [a[0] + s * ab[0], a[1] + s * ab[1]];
            let d = sub(x, p);
            let d2 = dot(d, d);
            if d2 < best.0 {
                best = (d2, p, i);
            }
        }
        let (d2, p, edge) = best;
        let d = d2.sqrt();
        let sign = if inside { -1.0 } else { 1.0 };
        let grad = if d > 0.0 {
            let r = sub(x, p);
            [sign * r[0] / d, sign * r[1] / d]
        } else {
            self.outward_normal(edge)
        };
        (sign * d, grad)
    }

    /// Unit outward normal of edge `i` (from vertex `i` to `i + 1`).
    fn outward_normal(&self, i: usize) -> [f64; 2] {
        let n = self.vertices.len();
        let ab = sub(self.vertices[(i + 1) % n], self.vertices[i]);
        let len = ab[0].hypot(ab[1]);
        // Counter-clockwise vertices (positive area): the outside is to the right.
        let ccw = if self.signed_area() > 0.0 { 1.0 } else { -1.0 };
        [ccw * ab[1] / len, -ccw * ab[0] / len]
    }

    /// The shoelace area, positive for counter-clockwise vertices (m²).
    pub fn signed_area(&self) -> f64 {
        let n = self.vertices.len();
        let twice: f64 = (0..n)
            .map(|i| {
                let (a, b) = (self.vertices[i], self.vertices[(i + 1) % n]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum();
        0.5 * twice
    }
}

impl ObstacleKind for Polygon {
    fn kind(&self) -> ConstraintKind {
        ConstraintKind::Polygon
    }

    fn constraint(&self, x: [f64; 2], t: f64) -> ([f64; 2], f64) {
        let (s, grad) = self.signed_distance(x, t);
        ([-grad[0], -grad[1]], self.margin - s)
    }

    fn tighten(&mut self, margin: f64) {
        self.margin += margin;
    }

    fn validate(&self) -> CoreResult<()> {
        let n = self.vertices.len();
        if !(3..=MAX_POLYGON_VERTICES).contains(&n) {
            return Err(CoreError::OutOfRange {
                what: "polygon vertex count",
                value: n as f64,
                min: 3.0,
                max: MAX_POLYGON_VERTICES as f64,
            });
        }
        for v in &self.vertices {
            all_finite("polygon vertex", v)?;
        }
        all_finite("polygon", &[self.velocity[0], self.velocity[1], self.stamp])?;
        non_negative("polygon margin", self.margin)?;
        let scale = self
            .vertices
            .iter()
            .fold(1.0f64, |m, v| m.max(v[0].abs()).max(v[1].abs()));
        let tiny = 1e3 * f64::EPSILON * scale;
        for i in 0..n {
            let ab = sub(self.vertices[(i + 1) % n], self.vertices[i]);
            if ab[0].hypot(ab[1]) <= tiny {
                return Err(CoreError::NotSimplePolygon("an edge has zero length"));
            }
        }
        for i in 0..n {
            // Edges that share no vertex must not meet.
            for j in i + 2..n {
                if i == 0 && j == n - 1 {
                    continue;
                }
                let (a, b) = (self.vertices[i], self.vertices[(i + 1) % n]);
                let (c, d) = (self.vertices[j], self.vertices[(j + 1) % n]);
                if segments_meet(a, b, c, d) {
                    return Err(CoreError::NotSimplePolygon("two edges cross or touch"));
                }
            }
        }
        if self.signed_area().abs() <= tiny * tiny {
            return Err(CoreError::NotSimplePolygon("no area"));
        }
        Ok(())
    }

    fn restamp(&mut self, stamp: f64) {
        self.stamp = stamp;
    }
}

/// Whether the closed segments `a b` and `c d` have a point in common.
fn segments_meet(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let cross = |o: [f64; 2], p: [f64; 2], q: [f64; 2]| {
        (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])
    };
    let on = |o: [f64; 2], p: [f64; 2], q: [f64; 2]| {
        q[0] >= o[0].min(p[0])
            && q[0] <= o[0].max(p[0])
            && q[1] >= o[1].min(p[1])
            && q[1] <= o[1].max(p[1])
    };
    let (d1, d2) = (cross(c, d, a), cross(c, d, b));
    let (d3, d4) = (cross(a, b, c), cross(a, b, d));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && on(c, d, a))
        || (d2 == 0.0 && on(c, d, b))
        || (d3 == 0.0 && on(a, b, c))
        || (d4 == 0.0 && on(a, b, d))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::constraints::{Environment, Obstacle};

    /// An L-shaped zone: the square [0, 0.2]² without its upper-right quarter.
    fn ell() -> Polygon {
        Polygon {
            margin: 0.01,
            ..Polygon::fixed(vec![
                [0.0, 0.0],
                [0.2, 0.0],
                [0.2, 0.1],
                [0.1, 0.1],
                [0.1, 0.2],
                [0.0, 0.2],
            ])
        }
    }

    #[test]
    fn inside_is_infeasible_outside_is_the_distance_to_the_boundary() {
        let p = ell();
        p.validate().unwrap();
        // Inside, 0.05 from the nearest edge: g = margin + 0.05.
        let (_, g) = ObstacleKind::constraint(&p, [0.05, 0.05], 0.0);
        assert!((g - 0.06).abs() < 1e-15, "{g}");
        // In the notch (outside, 0.05 from both inner edges): g = margin − 0.05.
        let (grad, g) = ObstacleKind::constraint(&p, [0.15, 0.13], 0.0);
        assert!((g - (0.01 - 0.03)).abs() < 1e-15, "{g}");
        assert!((grad[0] - 0.0).abs() < 1e-15 && (grad[1] + 1.0).abs() < 1e-15);
        // Beyond a corner: the distance to the vertex.
        let (_, g) = ObstacleKind::constraint(&p, [0.23, -0.04], 0.0);
        assert!((g - (0.01 - 0.05)).abs() < 1e-12, "{g}");
        // Orientation does not matter.
        let mut cw = p.clone();
        cw.vertices.reverse();
        // (Points with one nearest boundary point: at a tie the gradient is either one.)
        for x in [[0.05, 0.04], [0.15, 0.13], [0.3, 0.25], [0.12, 0.02]] {
            let (a, b) = (
                ObstacleKind::constraint(&p, x, 0.0),
                ObstacleKind::constraint(&cw, x, 0.0),
            );
            assert!((a.1 - b.1).abs() < 1e-15 && (a.0[0] - b.0[0]).abs() < 1e-12);
        }
    }

    #[test]
    fn the_gradient_matches_central_differences_and_a_moving_zone_moves() {
        let mut p = ell();
        p.velocity = [0.1, -0.05];
        p.stamp = 2.0;
        let h = 1e-7;
        for (x, t) in [
            ([0.05, 0.03], 2.0),
            ([0.32, 0.07], 3.0),
            ([0.17, 0.16], 2.5),
            ([-0.1, 0.3], 1.0),
            ([0.12, 0.05], 2.2),
        ] {
            let (grad, _) = ObstacleKind::constraint(&p, x, t);
            for k in 0..2 {
                let (mut lo, mut hi) = (x, x);
                lo[k] -= h;
                hi[k] += h;
                let fd = (ObstacleKind::constraint(&p, hi, t).1
                    - ObstacleKind::constraint(&p, lo, t).1)
                    / (2.0 * h);
                assert!(
                    (fd - grad[k]).abs() < 1e-6,
                    "{x:?} {t}: {fd} vs {}",
                    grad[k]
                );
            }
        }
        // One second after the stamp the zone has moved by its velocity.
        let (_, g0) = ObstacleKind::constraint(&p, [0.05, 0.05], 2.0);
        let (_, g1) = ObstacleKind::constraint(&p, [0.15, 0.0], 3.0);
        assert!((g0 - g1).abs() < 1e-12);
    }

    #[test]
    fn bad_polygons_are_refused() {
        let bow_tie = Polygon::fixed(vec![[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]);
        let flat = Polygon::fixed(vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]);
        let two = Polygon::fixed(vec![[0.0, 0.0], [1.0, 0.0]]);
        let repeated = Polygon::fixed(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
        let nan = Polygon::fixed(vec![[0.0, 0.0], [f64::NAN, 0.0], [0.0, 1.0]]);
        let mut negative = ell();
        negative.margin = -0.1;
        for p in [bow_tie, flat, two, repeated, nan, negative] {
            assert!(p.validate().is_err(), "{p:?}");
            let env = Environment {
                obstacles: vec![Obstacle::Polygon(p)],
                ..Environment::default()
            };
            assert!(env.validate().is_err());
        }
        let many = Polygon::fixed(
            (0..=MAX_POLYGON_VERTICES)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / (MAX_POLYGON_VERTICES + 1) as f64;
                    [a.cos(), a.sin()]
                })
                .collect(),
        );
        assert!(many.validate().is_err());
    }

    #[test]
    fn tightening_grows_the_margin() {
        let env = Environment {
            obstacles: vec![ell().into()],
            ..Environment::default()
        };
        let x = [0.3, 0.05];
        let before = env.position_violation(x, 0.0);
        let after = env.tightened(0.2).position_violation(x, 0.0);
        assert_eq!(before, 0.0);
        assert!((after - 0.11).abs() < 1e-12, "{after}");
    }
}
