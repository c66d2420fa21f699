//! From a board plan to a joint plan: IK of every horizon point, seeded from the last plan.
//!
//! Given plan knots `(t_j, x_j)` on the board and the board frame, find joint targets `q_j` with
//! `FK(q_j) = target(x_j)` (tool on the board point, perpendicular to it) and joint velocities
//! `q̇_j` by finite differences along the plan:
//!
//! ```text
//! q_j = IK(target(x_j); seed = q_{j−1}),   q_0 seeded by the previous joint plan at t_0,
//! q̇_j = (q_{j+1} − q_{j−1}) / (t_{j+1} − t_{j−1})   (one-sided at the ends)
//! ```
//!
//! Seeding the first point from the previous plan at the same time keeps the redundant joint
//! continuous from cycle to cycle. Pure; a failed point fails the whole plan (the caller holds).

use crate::error::{CoreError, CoreResult};
use crate::ik::{BoardFrame, IkSolver};
use crate::lwr::N_JOINTS;
use crate::trajectory::sample_hermite;

/// A joint trajectory over absolute time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointTrajectory {
    /// Knot times (s), increasing.
    pub times: Vec<f64>,
    /// Joint targets (rad).
    pub q: Vec<[f64; N_JOINTS]>,
    /// Joint velocities (rad/s).
    pub qd: Vec<[f64; N_JOINTS]>,
}

impl JointTrajectory {
    /// Joints and joint velocities at `t` (Hermite; holds at the ends). `None` when empty.
    pub fn sample(&self, t: f64) -> Option<([f64; N_JOINTS], [f64; N_JOINTS])> {
        let (mut q, mut qd) = ([0.0; N_JOINTS], [0.0; N_JOINTS]);
        sample_hermite(&self.times, &self.q, &self.qd, t, &mut q, &mut qd).then_some((q, qd))
    }
}

/// IK of board plans, remembering the last joint plan for seeding.
#[derive(Clone, Debug)]
pub struct JointPlanner {
    solver: IkSolver,
    frame: BoardFrame,
    standoff: f64,
    rest: [f64; N_JOINTS],
    last: JointTrajectory,
}

impl JointPlanner {
    /// A planner that seeds its first plan from `rest` (e.g. the measured joints).
    pub fn new(solver: IkSolver, frame: BoardFrame, standoff: f64, rest: [f64; N_JOINTS]) -> Self {
        Self {
            solver,
            frame,
            standoff,
            rest,
            last: JointTrajectory::default(),
        }
    }

    /// A new board pose (from the tracker).
    pub fn set_frame(&mut self, frame: BoardFrame) {
        self.frame = frame;
    }

    /// The board frame in use.
    pub fn frame(&self) -> &BoardFrame {
        &self.frame
    }

    /// Forgets the last plan; the next one is seeded from `rest`.
    pub fn reset(&mut self, rest: [f64; N_JOINTS]) {
        self.rest = rest;
        self.last = JointTrajectory::default();
    }

    /// The last joint plan.
    pub fn last(&self) -> &JointTrajectory {
        &self.last
    }

    /// Joint plan of the board knots `(times[j], points[j])`. On error the last plan is kept.
    pub fn plan(&mut self, times: &[f64], points: &[[f64; 2]]) -> CoreResult<&JointTrajectory> {
        if times.len() != points.len() || times.is_empty() {
            return Err(CoreError::WrongLength {
                what: "board plan points",
                got: points.len(),
                expected: times.len().max(1),
            });
        }
        // Each knot starts from where the last plan is at its time (a cycle's drift away, and
        // the posture it chose: fewer IK steps than from the knot before), beyond that plan's
        // span from the knot before.
        let last = &self.last;
        let within = |t: f64| {
            last.times.first().is_some_and(|&a| a <= t)
                && last.times.last().is_some_and(|&b| t <= b)
        };
        let seed = last.sample(times[0]).map_or(self.rest, |(q, _)| q);
        let q = self
            .solver
            .solve_path_hinted(&self.frame, points, self.standoff, &seed, |j| {
                within(times[j])
                    .then(|| last.sample(times[j]).map(|(q, _)| q))
                    .flatten()
            })?;
        let n = q.len();
        let mut qd = vec![[0.0; N_JOINTS]; n];
        for (j, qd_j) in qd.iter_mut().enumerate() {
            let (a, b) = (j.saturating_sub(1), (j + 1).min(n - 1));
            let dt = times[b] - times[a];
            if dt > 0.0 {
                for (k, v) in qd_j.iter_mut().enumerate() {
                    *v = (q[b][k] - q[a][k]) / dt;
                }
            }
        }
        self.last = JointTrajectory {
            times: times.to_vec(),
            q,
            qd,
        };
        Ok(&self.last)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::{IkConfig, DEMO_PREFERRED_POSTURE, DEMO_STANDOFF};
    use crate::lwr::LwrModel;

    fn planner() -> JointPlanner {
        let solver = IkSolver::new(LwrModel::default(), IkConfig::default()).unwrap();
        JointPlanner::new(
            solver,
            BoardFrame::demo(),
            DEMO_STANDOFF,
            DEMO_PREFERRED_POSTURE,
        )
    }

    #[test]
    fn plans_reach_their_board_points_and_stay_continuous() {
        let mut p = planner();
        let model = LwrModel::default();
        let frame = BoardFrame::demo();
        let mut previous: Option<JointTrajectory> = None;
        for cycle in 0..50 {
            let t0 = cycle as f64 * 0.02;
            let times: Vec<f64> = (0..=25).map(|j| t0 + j as f64 * 0.04).collect();
            let points: Vec<[f64; 2]> = times
                .iter()
                .map(|&t| [0.2 * (t * 0.8).sin(), 0.1 * (t * 1.3).cos()])
                .collect();
            let plan = p.plan(&times, &points).unwrap().clone();
            for (q, x) in plan.q.iter().zip(&points) {
                let pose = model.fk(q).unwrap();
                let target = frame.tool_target(*x, DEMO_STANDOFF).unwrap();
                let err = (pose.translation.vector - target.translation.vector).norm();
                assert!(err < 1e-4, "{err}");
            }
            if let Some(prev) = previous {
                // The same board path replanned keeps the posture the old plan chose, knot by
                // knot: the new plan is where the old one was at the same times.
                for (&t, q_new) in plan.times.iter().zip(&plan.q) {
                    if t > *prev.times.last().unwrap() {
                        break;
                    }
                    let (q_old, _) = prev.sample(t).unwrap();
                    let jump = q_old
                        .iter()
                        .zip(q_new)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max);
                    assert!(jump < 1e-3, "joint jump {jump} rad at {t}");
                }
            }
            previous = Some(plan);
        }
    }

    #[test]
    fn a_plan_that_stands_still_has_exactly_zero_joint_velocity() {
        let mut p = planner();
        let times: Vec<f64> = (0..=25).map(|j| j as f64 * 0.04).collect();
        let moving: Vec<[f64; 2]> = times.iter().map(|&t| [0.05 * t, -0.02 * t]).collect();
        p.plan(&times, &moving).unwrap();
        // Braked to a stop at the first knot's point, one cycle later.
        let later: Vec<f64> = times.iter().map(|t| t + 0.02).collect();
        let stopped = vec![moving[1]; later.len()];
        let plan = p.plan(&later, &stopped).unwrap();
        assert!(plan.qd.iter().flatten().all(|&v| v == 0.0), "{:?}", plan.qd);
        assert!(plan.q.iter().all(|q| *q == plan.q[0]));
    }

    #[test]
    fn bad_plans_are_errors_and_keep_the_last_plan() {
        let mut p = planner();
        assert!(p.plan(&[], &[]).is_err());
        assert!(p.plan(&[0.0, 0.1], &[[0.0, 0.0]]).is_err());
        assert!(p.plan(&[0.0], &[[f64::NAN, 0.0]]).is_err());
        assert!(p.plan(&[0.0], &[[5.0, 5.0]]).is_err());
        assert!(p.last().times.is_empty());
    }
}
