//! The standard synthetic session shared by the benchmark, the experiments and the demo.
//!
//! A simulated novice operator draws the paper's wave and then its cycloid (switch at
//! `switch_at_s`), keeping to the 0.6 m × 0.4 m demo board; the controller's board is slightly
//! smaller (`inset` on every side), so the pattern keeps touching its boundary; a straight edge
//! (a ruler moved by hand, as in the paper's Fig. 8) sweeps in from the left and back, with a
//! triangle-wave motion, and the robot must stay to its right. Pure: everything is a function of
//! time.

use crate::operator_model::{NoviceProfile, OperatorScript};
use control_core::constraints::{Board, Environment, MovingEdge, Side};
use control_core::ik::DEMO_BOARD_HALF_EXTENTS;

/// Parameters of the standard session.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Operator switches from wave to cycloid at this time (s).
    pub switch_at_s: f64,
    /// How far inside the demo board the controller's board ends (m).
    pub inset: f64,
    /// Whether the moving edge is there.
    pub edge: bool,
    /// Leftmost and rightmost x of the edge's sweep (m).
    pub edge_sweep: (f64, f64),
    /// Period of the sweep (s).
    pub edge_period_s: f64,
    /// Distance the robot keeps from the edge (m).
    pub edge_margin: f64,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            switch_at_s: 20.0,
            inset: 0.03,
            edge: true,
            edge_sweep: (-0.4, -0.12),
            edge_period_s: 12.0,
            edge_margin: 0.01,
        }
    }
}

impl Scenario {
    /// The operator of the session.
    pub fn operator(&self, seed: u64, profile: NoviceProfile) -> OperatorScript {
        OperatorScript::wave_then_cycloid(self.switch_at_s, seed, profile)
    }

    /// The controller's board.
    pub fn board(&self) -> Board {
        let [hx, hy] = DEMO_BOARD_HALF_EXTENTS;
        Board {
            min: [-hx + self.inset, -hy + self.inset],
            max: [hx - self.inset, hy - self.inset],
        }
    }

    /// The edge as a tracker would report it at `t`: position and velocity now.
    pub fn edge_at(&self, t: f64) -> MovingEdge {
        let (x0, x1) = self.edge_sweep;
        let half = 0.5 * self.edge_period_s;
        let phase = t.rem_euclid(self.edge_period_s);
        let speed = (x1 - x0) / half;
        let (x, vx) = if phase < half {
            (x0 + speed * phase, speed)
        } else {
            (x1 - speed * (phase - half), -speed)
        };
        MovingEdge {
            a: [x, -0.3],
            b: [x, 0.3],
            stamp: t,
            velocity: [vx, 0.0],
            angular_velocity: 0.0,
            side: Side::Right,
            margin: self.edge_margin,
        }
    }

    /// Everything the plan must respect at `t`.
    pub fn environment(&self, t: f64) -> Environment {
        Environment {
            board: Some(self.board()),
            obstacles: if self.edge {
                vec![self.edge_at(t).into()]
            } else {
                Vec::new()
            },
            ..Environment::unconstrained()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_edge_sweeps_continuously_and_reports_its_velocity() {
        let sc = Scenario::default();
        let dt = 1e-3;
        for k in 0..20_000 {
            let t = k as f64 * dt;
            let (e0, e1) = (sc.edge_at(t), sc.edge_at(t + dt));
            let dx = e1.a[0] - e0.a[0];
            assert!((dx - e0.velocity[0] * dt).abs() < 1e-6 || (dx.abs() < 1e-4));
            assert!(e0.a[0] >= sc.edge_sweep.0 - 1e-12 && e0.a[0] <= sc.edge_sweep.1 + 1e-12);
        }
        sc.environment(3.0).validate().unwrap();
    }
}
