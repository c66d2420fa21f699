//! What the optimiser (and minimal intervention) returns: a plan over the horizon,
//!
//! ```text
//! (t_j − t_c, x_j, u_j),  j = 0..=M,   x_0 = x_c,
//! ```
//!
//! how it came about ([`PlanStatus`]), the work it took and its active constraints.
//!
//! Contract: plain data; [`PlanStatus::of`] reads a status off an SQP result, the same way for
//! every caller.

use super::sqp::{Outcome, Rows, SqpResult};
use super::{ACTIVE_TOL, PLAN_FEASIBILITY_TOL};
use crate::constraints::ConstraintKind;

/// How a plan came about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PlanStatus {
    /// Nothing was in the way: the plan is the operator's prediction, untouched.
    Unconstrained,
    /// Constraints were active and every grid row holds to [`PLAN_FEASIBILITY_TOL`].
    Feasible,
    /// No admissible plan was found; this is the best effort (see `max_violation`).
    Infeasible,
}

impl PlanStatus {
    /// The status of an SQP answer: unconstrained when no QP was needed, feasible when every
    /// row holds to [`PLAN_FEASIBILITY_TOL`], infeasible otherwise.
    pub(crate) fn of(res: &SqpResult) -> Self {
        match res.outcome {
            Outcome::Unconstrained => PlanStatus::Unconstrained,
            _ if res.max_violation <= PLAN_FEASIBILITY_TOL => PlanStatus::Feasible,
            _ => PlanStatus::Infeasible,
        }
    }
}

/// Number of active rows (`g ≥ −ACTIVE_TOL`) over the grid, per kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ActiveCounts {
    /// By [`ConstraintKind`], indexed in [`ConstraintKind::ALL`]'s order.
    pub rows: [usize; ConstraintKind::ALL.len()],
    /// Parameter bounds at their limit (optimiser only).
    pub bounds: usize,
}

impl ActiveCounts {
    pub(crate) fn from_rows(rows: &Rows) -> Self {
        let mut c = Self::default();
        for (g, kind) in rows.g.iter().zip(&rows.kind) {
            if *g >= -ACTIVE_TOL {
                c.rows[*kind as usize] += 1;
            }
        }
        c
    }

    /// Active rows of one kind.
    pub fn of(&self, kind: ConstraintKind) -> usize {
        self.rows[kind as usize]
    }

    /// Total number of active rows.
    pub fn total(&self) -> usize {
        self.rows.iter().sum::<usize>() + self.bounds
    }
}

/// A plan over the horizon, as the MPC step publishes it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HorizonPlan {
    /// Current (absolute) time `t_c` (s).
    pub t_c: f64,
    /// `t_j − t_c`, `j = 0..=M` (s); point 0 is the current point.
    pub times: Vec<f64>,
    /// Planned positions `x_j` (m); `positions[0] = x_c`.
    pub positions: Vec<[f64; 2]>,
    /// Planned board velocities at `t_j` (m/s).
    pub velocities: Vec<[f64; 2]>,
    /// How the plan came about.
    pub status: PlanStatus,
    /// SQP iterations (0 when unconstrained).
    pub sqp_iterations: usize,
    /// Clarabel solves (0 when unconstrained).
    pub qp_solves: usize,
    /// Largest constraint violation over the grid (0 when feasible to rounding).
    pub max_violation: f64,
    /// Active rows at the plan, per kind.
    pub active: ActiveCounts,
}

/// The optimiser's result: `θ*` and its plan.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OptimizedPlan {
    /// `θ*` (equal to `θ̂` bit for bit when unconstrained).
    pub theta: Vec<f64>,
    /// The horizon plan of `θ*`.
    pub plan: HorizonPlan,
}
