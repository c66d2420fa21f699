//! The robot's side of a session: plans in flight from the service, the plan being executed,
//! and the robot's samples over a cycle against the true environment (see the parent module's
//! timeline). With no plan yet the robot stands at the script's start.

use std::collections::VecDeque;

use control_core::mpc::MpcOutput;

use super::super::metrics::{board_clearance, edge_clearance, min_opt};
use super::{World, TIME_EPS};

/// A plan on its way to the robot, or being executed.
struct Delivery {
    arrival: f64,
    plan: MpcOutput,
}

impl Delivery {
    /// The robot's target at robot time `tau`.
    fn target(&self, tau: f64, compensated: bool) -> ([f64; 2], [f64; 2]) {
        if compensated {
            self.plan.sample(tau)
        } else {
            self.plan.sample(self.plan.t_c + (tau - self.arrival))
        }
    }
}

pub(super) fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// What the robot did over one cycle.
pub(super) struct RobotCycle {
    /// Position and velocity at the cycle's last sample (`t_k`).
    pub executed: ([f64; 2], [f64; 2]),
    /// Worst true position violation over the samples.
    pub violation: f64,
    /// Smallest clearance to a moving edge over the samples, if there is one.
    pub edge: Option<f64>,
    /// Smallest clearance inside the board over the samples, if there is one.
    pub board: Option<f64>,
    /// Largest target jump when a new plan took over.
    pub jump: f64,
}

/// The robot: where it starts, how it plays plans, and the plans it has.
pub(super) struct Robot {
    start: [f64; 2],
    compensated: bool,
    in_flight: VecDeque<Delivery>,
    active: Option<Delivery>,
}

impl Robot {
    pub fn new(start: [f64; 2], compensated: bool) -> Self {
        Self {
            start,
            compensated,
            in_flight: VecDeque::new(),
            active: None,
        }
    }

    /// Sends `plan`, to arrive at `arrival`.
    pub fn send(&mut self, arrival: f64, plan: MpcOutput) {
        self.in_flight.push_back(Delivery { arrival, plan });
    }

    /// Takes over every plan that has arrived by `tau`, raising `jump` to the largest jump of
    /// the target among them.
    fn take_arrived(&mut self, tau: f64, jump: &mut f64) {
        while self
            .in_flight
            .front()
            .is_some_and(|p| p.arrival <= tau + TIME_EPS)
        {
            let next = self.in_flight.pop_front();
            if let (Some(old), Some(new)) = (&self.active, &next) {
                let before = old.target(tau, self.compensated).0;
                let after = new.target(tau, self.compensated).0;
                *jump = jump.max(distance(before, after));
            }
            self.active = next;
        }
    }

    /// The robot over `(t − Δt, t]` in `substeps` samples, or just at `t` on the first cycle.
    pub fn run_cycle(
        &mut self,
        world: &World,
        first: bool,
        t: f64,
        dt: f64,
        substeps: usize,
    ) -> RobotCycle {
        let (mut violation, mut edge, mut board, mut jump) = (0.0f64, None, None, 0.0f64);
        let mut executed = (self.start, [0.0; 2]);
        for j in 1..=substeps {
            let tau = t - dt + dt * j as f64 / substeps as f64;
            let tau = if first { t } else { tau };
            self.take_arrived(tau, &mut jump);
            executed = match &self.active {
                Some(p) => p.target(tau, self.compensated),
                None => (self.start, [0.0; 2]),
            };
            let truth_env = world.environment(tau);
            violation = violation.max(truth_env.position_violation(executed.0, tau));
            edge = min_opt(edge, edge_clearance(&truth_env, executed.0, tau));
            board = min_opt(board, board_clearance(&truth_env, executed.0));
        }
        RobotCycle {
            executed,
            violation,
            edge,
            board,
            jump,
        }
    }
}
