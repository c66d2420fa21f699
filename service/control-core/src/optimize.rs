//! Trajectory optimisation by SQP with Clarabel (paper eqs. 9–10, method §4).
//!
//! Given the estimated parameters `θ̂` of the identified skill, the current point `x_c` at time
//! `t_c` and the environment `ẽ`, find the closest parameters that keep the plan admissible:
//!
//! ```text
//! θ* = argmin_θ ‖θ − θ̂‖²_W
//!      s.t.  g(x(t_j; θ), t_c + t_j) ≤ 0     position rows of ẽ (obstacles at the absolute time)
//!            g(u(t_j; θ)) ≤ 0                speed rows
//!            θ_min ≤ θ ≤ θ_max,  α_c = α̂_c     (model::theta_bounds; the heading stays)
//!      on t_j = j T_f / M,  j = 1..M;   x(0; θ) = x_c by construction (model::evaluate_path).
//! ```
//!
//! `W` is diagonal, `W_k = weight_k / scale_k²`: heavy on the skill's `ρ` (the pattern is what
//! the operator is doing, so it is kept), light on the curvatures `φ0, φ1` (so the underlying
//! path bends around obstacles instead), moderate on `v0`.
//!
//! Contract:
//! - If `θ̂` satisfies every row and bound, it is returned bit for bit, without any QP
//!   ([`PlanStatus::Unconstrained`]).
//! - Otherwise the SQP of [`sqp`] runs from the best of `θ̂`, the caller's warm start and (with
//!   no warm start) `θ̂` bent like the last plan. Its work is bounded: at most
//!   [`SqpSettings::max_qp_solves`] QPs per call, retries included. A [`PlanStatus::Feasible`]
//!   plan satisfies every grid row to `1e-6` (internally `1e-7`); when the budget ran out it is
//!   the cheapest admissible iterate found, not necessarily the optimum (the next cycle,
//!   warm-started from it, continues).
//! - When no admissible plan is found (an obstacle on top of the robot, `x_c` off the board, or
//!   the budget spent before reaching one), the best-effort iterate is returned as
//!   [`PlanStatus::Infeasible`] with its largest violation; this is a status, not an error.
//! - Errors only for bad input: wrong `θ̂` length, NaN/inf, an invalid environment or config.
//!
//! The constraints hold on the grid, and at [`FIRST_INTERVAL_CHECKS`] more points inside its first
//! interval (the part the robot executes before the next plan): between grid points the pattern
//! may bulge out by a little (about a millimetre at the default `M = 25` for the patterns of the
//! benchmarks).

use crate::constraints::{ConstraintKind, Environment};
use crate::error::{all_finite, finite, CoreError, CoreResult};
use crate::model::{
    evaluate_path, n_theta, theta_bounds, validate_theta, PathBounds, PathEval, ALPHA, PHI0, PHI1,
    RHO, V0,
};
use crate::skill::SkillPattern;

mod curvature;
mod qp;
pub(crate) mod sqp;

pub use sqp::SqpSettings;
use sqp::{Nlp, Objective, Outcome, Rows, Workspace};

/// Extra constraint points inside the grid's first interval `(0, T_f/M)`.
///
/// The robot executes only the start of each plan before the next one replaces it (0.02 s of a
/// 0.04 s first interval at 50 Hz), and the heading at `t_c` is fixed (`α_c`), so a plan can leave
/// a constraint only by curving away: quadratically in time. Checked only at `T_f/M`, such a
/// plan meets an approaching edge there and is inside it before: in the moving-edge experiment
/// the executed motion kept going 2.5 mm into the constraint while every grid point held. These
/// points bound that to the bulge between them.
pub const FIRST_INTERVAL_CHECKS: usize = 3;

/// A plan is reported feasible only if every grid row holds to this.
pub const PLAN_FEASIBILITY_TOL: f64 = 1e-6;
/// A row counts as active when `g ≥ −ACTIVE_TOL`.
pub const ACTIVE_TOL: f64 = 1e-6;

/// Weights of the cost `‖θ − θ̂‖²_W`, as `weight / scale²` per parameter.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CostWeights {
    /// Weight and scale (m/s) of `v0`.
    pub v0: (f64, f64),
    /// Weight and scale (1/m) of `φ0`.
    pub phi0: (f64, f64),
    /// Weight and scale (1/m²) of `φ1`.
    pub phi1: (f64, f64),
    /// Weight of every skill parameter; its scale is the skill's [`SkillPattern::scales`].
    pub rho: f64,
}

impl Default for CostWeights {
    fn default() -> Self {
        Self {
            v0: (10.0, 0.05),
            phi0: (1.0, 5.0),
            phi1: (1.0, 50.0),
            rho: 100.0,
        }
    }
}

/// Configuration of the trajectory optimiser.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OptimizerConfig {
    /// Horizon length `T_f` (s).
    pub horizon: f64,
    /// Number of grid points `M` after the current one.
    pub steps: usize,
    /// Cost weights.
    pub weights: CostWeights,
    /// Bounds on the underlying-path part of `θ`.
    pub path_bounds: PathBounds,
    /// SQP and Clarabel settings.
    pub sqp: SqpSettings,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            horizon: 1.0,
            steps: 25,
            weights: CostWeights::default(),
            path_bounds: PathBounds::default(),
            sqp: SqpSettings::default(),
        }
    }
}

/// Longest horizon the optimiser accepts (s): a plan is a short look ahead, and absolute plan
/// times must stay representable after adding it to a UNIX stamp.
pub const MAX_HORIZON_S: f64 = 10.0;

/// Largest grid the optimiser accepts (keeps one cycle's work bounded).
pub const MAX_STEPS: usize = 1000;

impl OptimizerConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> CoreResult<()> {
        finite("horizon", self.horizon)?;
        if !(self.horizon > 0.0 && self.horizon <= MAX_HORIZON_S) {
            return Err(CoreError::OutOfRange {
                what: "horizon (s)",
                value: self.horizon,
                min: 0.0,
                max: MAX_HORIZON_S,
            });
        }
        if self.steps == 0 || self.steps > MAX_STEPS {
            return Err(CoreError::OutOfRange {
                what: "horizon steps",
                value: self.steps as f64,
                min: 1.0,
                max: MAX_STEPS as f64,
            });
        }
        let w = &self.weights;
        let pairs = [w.v0, w.phi0, w.phi1, (w.rho, 1.0)];
        if pairs
            .iter()
            .any(|&(a, b)| !(a.is_finite() && a > 0.0 && b.is_finite() && b > 0.0))
        {
            return Err(CoreError::InvalidConfig(
                "cost weights and scales must be positive and finite".into(),
            ));
        }
        let pb = &self.path_bounds;
        for (what, (lo, hi)) in [
            ("v0 bounds", pb.v0),
            ("phi0 bounds", pb.phi0),
            ("phi1 bounds", pb.phi1),
        ] {
            all_finite(what, &[lo, hi])?;
            if lo > hi {
                return Err(CoreError::InvalidConfig(format!("{what}: min > max")));
            }
        }
        if pb.v0.0 <= 0.0 {
            return Err(CoreError::InvalidConfig(
                "v0 lower bound must be positive".into(),
            ));
        }
        self.sqp.validate()
    }

    /// The grid `t_j = j T_f / M`, `j = 0..=M` (s after `t_c`).
    pub fn grid(&self) -> Vec<f64> {
        (0..=self.steps)
            .map(|j| j as f64 * self.horizon / self.steps as f64)
            .collect()
    }

    /// Diagonal of `W` and the per-parameter scales for a skill (`α_c` gets weight 0, it is fixed).
    pub fn weights_and_scales(&self, skill: &dyn SkillPattern) -> (Vec<f64>, Vec<f64>) {
        let w = &self.weights;
        let mut weights = vec![0.0; n_theta(skill)];
        let mut scales = vec![1.0; n_theta(skill)];
        for (k, (wk, sk)) in [(V0, w.v0), (PHI0, w.phi0), (PHI1, w.phi1)] {
            weights[k] = wk / (sk * sk);
            scales[k] = sk;
        }
        for (j, &s) in skill.scales().iter().enumerate() {
            weights[RHO + j] = w.rho / (s * s);
            scales[RHO + j] = s;
        }
        (weights, scales)
    }
}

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

/// The optimiser, holding its configuration and work buffers.
#[derive(Clone, Debug)]
pub struct TrajectoryOptimizer {
    config: OptimizerConfig,
    /// The plan's grid after `t_c`.
    grid: Vec<f64>,
    /// Where the constraints are imposed: the start (speed only), [`FIRST_INTERVAL_CHECKS`]
    /// points inside the first interval, and the grid.
    checks: Vec<f64>,
    path: PathEval,
    work: Workspace,
    /// The last plan's skill, time and `θ*`, to seed a cold start with the path's bend.
    last: Option<(String, f64, Vec<f64>)>,
}

/// The constraint rows of `θ` on the horizon grid.
struct ThetaRows<'a> {
    skill: &'a dyn SkillPattern,
    env: &'a Environment,
    x_c: [f64; 2],
    t_c: f64,
    grid: &'a [f64],
    path: &'a mut PathEval,
    buf: Vec<crate::constraints::ConstraintValue>,
}

impl Nlp for ThetaRows<'_> {
    fn n(&self) -> usize {
        n_theta(self.skill)
    }

    fn eval(&mut self, theta: &[f64], with_jac: bool, rows: &mut Rows) {
        let n = theta.len();
        evaluate_path(self.skill, theta, self.x_c, self.grid, with_jac, self.path);
        rows.clear();
        for j in 0..self.grid.len() {
            self.buf.clear();
            // At t = 0 the position is x_c whatever θ is: only the speed is a row there.
            if self.grid[j] > 0.0 {
                self.env.position_constraints(
                    self.path.x[j],
                    self.t_c + self.grid[j],
                    &mut self.buf,
                );
            }
            let n_pos = self.buf.len();
            self.env.speed_constraints(self.path.u[j], &mut self.buf);
            for (r, c) in self.buf.iter().enumerate() {
                rows.g.push(c.g);
                rows.kind.push(c.kind);
                if with_jac {
                    let jac = if r < n_pos {
                        self.path.dx_row(j)
                    } else {
                        self.path.du_row(j)
                    };
                    rows.grad
                        .extend((0..n).map(|k| c.grad[0] * jac[k][0] + c.grad[1] * jac[k][1]));
                }
            }
        }
        if let Some(a_max) = self.env.speed.a_max {
            self.acceleration_rows(a_max, n, with_jac, rows);
        }
    }
}

impl ThetaRows<'_> {
    /// `‖u_{j+1} − u_j‖ / (t_{j+1} − t_j) ≤ a_max` between consecutive points: the plan's
    /// acceleration, by difference on the grid (its gradient is the difference of the `u`
    /// rows, divided by the step).
    fn acceleration_rows(&self, a_max: f64, n: usize, with_jac: bool, rows: &mut Rows) {
        for j in 0..self.grid.len().saturating_sub(1) {
            let dt = self.grid[j + 1] - self.grid[j];
            if dt <= 0.0 {
                continue;
            }
            let (u0, u1) = (self.path.u[j], self.path.u[j + 1]);
            let a = [(u1[0] - u0[0]) / dt, (u1[1] - u0[1]) / dt];
            let norm = a[0].hypot(a[1]);
            rows.g.push(norm - a_max);
            rows.kind.push(ConstraintKind::Speed);
            if with_jac {
                let dir = if norm > 1e-12 {
                    [a[0] / norm, a[1] / norm]
                } else {
                    [0.0; 2]
                };
                let (r0, r1) = (self.path.du_row(j), self.path.du_row(j + 1));
                rows.grad.extend((0..n).map(|k| {
                    (dir[0] * (r1[k][0] - r0[k][0]) + dir[1] * (r1[k][1] - r0[k][1])) / dt
                }));
            }
        }
    }
}

impl TrajectoryOptimizer {
    /// An optimiser with a validated configuration.
    pub fn new(config: OptimizerConfig) -> CoreResult<Self> {
        config.validate()?;
        let mut grid = config.grid();
        grid.remove(0);
        let first = grid[0];
        // The start too (its speed; see `ThetaRows`), then points inside the first interval.
        let checks = (0..=FIRST_INTERVAL_CHECKS)
            .map(|i| first * i as f64 / (FIRST_INTERVAL_CHECKS + 1) as f64)
            .chain(grid.iter().copied())
            .collect();
        Ok(Self {
            config,
            grid,
            checks,
            path: PathEval::default(),
            work: Workspace::default(),
            last: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &OptimizerConfig {
        &self.config
    }

    /// `θ*` for `θ̂` at `(x_c, t_c)` in `env`; see the module contract.
    pub fn optimize(
        &mut self,
        skill: &dyn SkillPattern,
        theta_hat: &[f64],
        x_c: [f64; 2],
        t_c: f64,
        env: &Environment,
    ) -> CoreResult<OptimizedPlan> {
        self.optimize_warm(skill, theta_hat, x_c, t_c, env, None)
    }

    /// As [`Self::optimize`], also trying `warm` (e.g. the previous `θ*` propagated to `t_c`) as
    /// the SQP's start; it is used when its merit beats `θ̂`'s. Its `α_c` is replaced by `θ̂`'s.
    pub fn optimize_warm(
        &mut self,
        skill: &dyn SkillPattern,
        theta_hat: &[f64],
        x_c: [f64; 2],
        t_c: f64,
        env: &Environment,
        warm: Option<&[f64]>,
    ) -> CoreResult<OptimizedPlan> {
        validate_theta(skill, theta_hat)?;
        all_finite("x_c", &x_c)?;
        finite("t_c", t_c)?;
        env.validate()?;
        let warm = match warm {
            Some(w) => {
                validate_theta(skill, w)?;
                let mut w = w.to_vec();
                w[ALPHA] = theta_hat[ALPHA];
                Some(w)
            }
            None => None,
        };
        let (mut lo, mut hi) = theta_bounds(skill, &self.config.path_bounds);
        lo[ALPHA] = theta_hat[ALPHA];
        hi[ALPHA] = theta_hat[ALPHA];
        let (weights, scales) = self.config.weights_and_scales(skill);
        let obj = Objective {
            target: theta_hat,
            weights: &weights,
            lo: &lo,
            hi: &hi,
            scales: &scales,
        };
        let mut nlp = ThetaRows {
            skill,
            env,
            x_c,
            t_c,
            grid: &self.checks,
            path: &mut self.path,
            buf: Vec::with_capacity(env.n_position_rows() + env.n_speed_rows()),
        };
        // A new skill: forget the curvature learnt on the old one.
        let same_skill = self
            .last
            .as_ref()
            .is_some_and(|(name, _, th)| name == skill.name() && th.len() == theta_hat.len());
        if !same_skill {
            self.work.curvature = Default::default();
        }
        // Without a warm start (first cycle, skill switch), also try θ̂ with the last plan's
        // bend (v0, φ0, φ1, propagated to t_c): the obstacles that bent it are still there.
        let bent = match (&warm, &self.last) {
            (None, Some((_, t_prev, prev)))
                if (0.0..=self.config.horizon).contains(&(t_c - t_prev)) =>
            {
                let dt = t_c - t_prev;
                let mut seed = theta_hat.to_vec();
                seed[V0] = prev[V0];
                seed[PHI0] = prev[PHI0] + prev[PHI1] * prev[V0] * dt;
                seed[PHI1] = prev[PHI1];
                Some(seed)
            }
            _ => None,
        };
        let starts: Vec<&[f64]> = warm.as_deref().into_iter().chain(bent.as_deref()).collect();
        let budget = self.config.sqp.max_qp_solves;
        let mut res = sqp::solve(
            &mut nlp,
            &obj,
            &starts,
            &self.config.sqp,
            &mut self.work,
            budget,
        );
        if !starts.is_empty() && res.max_violation > PLAN_FEASIBILITY_TOL && res.qp_solves < budget
        {
            // The warm start may sit in a poor basin: retry from θ̂ with what is left of the
            // budget, and keep the better plan.
            let cold = sqp::solve(
                &mut nlp,
                &obj,
                &[],
                &self.config.sqp,
                &mut self.work,
                budget - res.qp_solves,
            );
            let (iterations, qp_solves) = (
                res.iterations + cold.iterations,
                res.qp_solves + cold.qp_solves,
            );
            if cold.max_violation < res.max_violation {
                res = cold;
            }
            res.iterations = iterations;
            res.qp_solves = qp_solves;
        }
        let theta = res.z;
        self.last = Some((skill.name().to_string(), t_c, theta.clone()));
        // The plan is the model at θ*: re-evaluate on the full grid, point 0 included.
        let mut times = Vec::with_capacity(self.grid.len() + 1);
        times.push(0.0);
        times.extend_from_slice(&self.grid);
        let mut full = PathEval::default();
        evaluate_path(skill, &theta, x_c, &times, false, &mut full);
        let mut active = ActiveCounts::from_rows(&res.rows);
        let bound_tol = |k: usize| ACTIVE_TOL * scales[k];
        active.bounds = (0..theta.len())
            .filter(|&k| {
                k != ALPHA && (theta[k] - lo[k] <= bound_tol(k) || hi[k] - theta[k] <= bound_tol(k))
            })
            .count();
        let status = match res.outcome {
            Outcome::Unconstrained => PlanStatus::Unconstrained,
            _ if res.max_violation <= PLAN_FEASIBILITY_TOL => PlanStatus::Feasible,
            _ => PlanStatus::Infeasible,
        };
        Ok(OptimizedPlan {
            theta,
            plan: HorizonPlan {
                t_c,
                times,
                positions: full.x,
                velocities: full.u,
                status,
                sqp_iterations: res.iterations,
                qp_solves: res.qp_solves,
                max_violation: res.max_violation,
                active,
            },
        })
    }
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod timing;
