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
//! Under the `path` velocity profile ([`crate::profile`]) the caller passes a path speed to
//! [`TrajectoryOptimizer::optimize_retimed`]: each check's real time `t_j` is mapped to the model
//! time `τ̃_j` at which the model (timed at constant speed along its path, on `θ̂`) is where the
//! robot is at `t_j`; rows are evaluated there, obstacles at `t_c + t_j`, and speed rows on the
//! real velocity `u(τ̃_j) dτ̃/dt`. The plan's times are the real ones.
//!
//! The constraints hold on the grid, and at [`FIRST_INTERVAL_CHECKS`] more points inside its first
//! interval (the part the robot executes before the next plan): between grid points the pattern
//! may bulge out by a little (about a millimetre at the default `M = 25` for the patterns of the
//! benchmarks).

use crate::constraints::Environment;
use crate::error::{all_finite, finite, CoreResult};
use crate::model::{evaluate_path, theta_bounds, validate_theta, PathEval, ALPHA, PHI0, PHI1, V0};
use crate::skill::SkillPattern;

mod config;
mod curvature;
mod plan;
mod qp;
mod rows;
pub(crate) mod sqp;

pub use config::{CostWeights, OptimizerConfig, MAX_HORIZON_S, MAX_STEPS};
pub use plan::{ActiveCounts, HorizonPlan, OptimizedPlan, PlanStatus};
use rows::ThetaRows;
pub use sqp::SqpSettings;
use sqp::{Objective, SqpResult, Workspace};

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

/// The optimiser, holding its configuration and work buffers.
#[derive(Clone, Debug)]
pub struct TrajectoryOptimizer {
    config: OptimizerConfig,
    /// The plan's grid after `t_c`.
    grid: Vec<f64>,
    /// Where the constraints are imposed: the start (speed only), [`FIRST_INTERVAL_CHECKS`]
    /// points inside the first interval, and the grid.
    checks: Vec<f64>,
    /// The checks' model times and rates for this call (see [`Self::optimize_retimed`]).
    timed: Timed,
    path: PathEval,
    work: Workspace,
    /// The last plan's skill, time and `θ*`, to seed a cold start with the path's bend.
    last: Option<(String, f64, Vec<f64>)>,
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
            timed: Timed::default(),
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
        self.optimize_retimed(skill, theta_hat, x_c, t_c, env, warm, None)
    }

    /// As [`Self::optimize_warm`], with the plan re-timed to the constant path speed `path_speed`
    /// (m/s) when given ([`crate::profile::retime`] on `θ̂`): the model is evaluated where the
    /// robot is at each real check time, obstacles at those real times, and the speed rows on
    /// the real velocities. The plan's times are real and its velocities real.
    #[allow(clippy::too_many_arguments)]
    pub fn optimize_retimed(
        &mut self,
        skill: &dyn SkillPattern,
        theta_hat: &[f64],
        x_c: [f64; 2],
        t_c: f64,
        env: &Environment,
        warm: Option<&[f64]>,
        path_speed: Option<f64>,
    ) -> CoreResult<OptimizedPlan> {
        validate_theta(skill, theta_hat)?;
        if let Some(v) = path_speed {
            finite("path speed", v)?;
        }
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
        self.timed.set(skill, theta_hat, path_speed, &self.checks);
        let mut nlp = ThetaRows {
            skill,
            env,
            x_c,
            t_c,
            grid: &self.timed.model,
            real: &self.checks,
            rate: &self.timed.rate,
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
        // bend: the obstacles that bent it are still there.
        let bent = match warm {
            None => bent_start(&self.last, self.config.horizon, theta_hat, t_c),
            Some(_) => None,
        };
        let starts: Vec<&[f64]> = warm.as_deref().into_iter().chain(bent.as_deref()).collect();
        let res = solve_with_retry(&mut nlp, &obj, &starts, &self.config.sqp, &mut self.work);
        let plan = self.plan_at(skill, &res, x_c, t_c, &lo, &hi, &scales);
        let theta = res.z;
        self.last = Some((skill.name().to_string(), t_c, theta.clone()));
        Ok(OptimizedPlan { theta, plan })
    }

    /// The plan at `θ* = res.z`: the model re-evaluated on the full grid, point 0 included (the
    /// rows held at the checks), with its active rows and bounds and its status.
    #[allow(clippy::too_many_arguments)]
    fn plan_at(
        &self,
        skill: &dyn SkillPattern,
        res: &SqpResult,
        x_c: [f64; 2],
        t_c: f64,
        lo: &[f64],
        hi: &[f64],
        scales: &[f64],
    ) -> HorizonPlan {
        let theta = &res.z;
        let mut times = Vec::with_capacity(self.grid.len() + 1);
        times.push(0.0);
        times.extend_from_slice(&self.grid);
        // The full grid is the checks without the points inside the first interval.
        let on_grid = |v: &[f64]| -> Vec<f64> {
            std::iter::once(v[0])
                .chain(v[FIRST_INTERVAL_CHECKS + 1..].iter().copied())
                .collect()
        };
        let (model, rate) = (on_grid(&self.timed.model), on_grid(&self.timed.rate));
        let mut full = PathEval::default();
        evaluate_path(skill, theta, x_c, &model, false, &mut full);
        let velocities = full
            .u
            .iter()
            .zip(&rate)
            .map(|(u, r)| [u[0] * r, u[1] * r])
            .collect();
        let mut active = ActiveCounts::from_rows(&res.rows);
        let bound_tol = |k: usize| ACTIVE_TOL * scales[k];
        active.bounds = (0..theta.len())
            .filter(|&k| {
                k != ALPHA && (theta[k] - lo[k] <= bound_tol(k) || hi[k] - theta[k] <= bound_tol(k))
            })
            .count();
        HorizonPlan {
            t_c,
            times,
            positions: full.x,
            velocities,
            status: PlanStatus::of(res),
            sqp_iterations: res.iterations,
            qp_solves: res.qp_solves,
            max_violation: res.max_violation,
            active,
        }
    }
}

/// Model times and rates of the optimiser's checks for one call: the real times and 1, or the
/// timing law of a re-timed plan.
#[derive(Clone, Debug, Default)]
struct Timed {
    model: Vec<f64>,
    rate: Vec<f64>,
}

impl Timed {
    fn set(
        &mut self,
        skill: &dyn SkillPattern,
        theta: &[f64],
        path_speed: Option<f64>,
        checks: &[f64],
    ) {
        match path_speed {
            Some(v_p) => {
                crate::profile::retime(skill, theta, v_p, checks, &mut self.model, &mut self.rate)
            }
            None => {
                self.model.clear();
                self.model.extend_from_slice(checks);
                self.rate.clear();
                self.rate.resize(checks.len(), 1.0);
            }
        }
    }
}

/// `θ̂` with the bend of the last plan (`v0, φ0, φ1`, propagated from its time to `t_c`), if
/// that plan is at most a horizon old.
fn bent_start(
    last: &Option<(String, f64, Vec<f64>)>,
    horizon: f64,
    theta_hat: &[f64],
    t_c: f64,
) -> Option<Vec<f64>> {
    let (_, t_prev, prev) = last.as_ref()?;
    if !(0.0..=horizon).contains(&(t_c - t_prev)) {
        return None;
    }
    let dt = t_c - t_prev;
    let mut seed = theta_hat.to_vec();
    seed[V0] = prev[V0];
    seed[PHI0] = prev[PHI0] + prev[PHI1] * prev[V0] * dt;
    seed[PHI1] = prev[PHI1];
    Some(seed)
}

/// The SQP from `starts`, within the budget of `max_qp_solves` QPs. When that ends inadmissible
/// with budget left, the warm start may sit in a poor basin: the SQP runs again from `θ̂` with
/// what is left, and the less violating answer is kept, with the work of both.
fn solve_with_retry(
    nlp: &mut ThetaRows<'_>,
    obj: &Objective<'_>,
    starts: &[&[f64]],
    settings: &SqpSettings,
    work: &mut Workspace,
) -> SqpResult {
    let budget = settings.max_qp_solves;
    let res = sqp::solve(nlp, obj, starts, settings, work, budget);
    if !starts.is_empty() && res.max_violation > PLAN_FEASIBILITY_TOL && res.qp_solves < budget {
        let cold = sqp::solve(nlp, obj, &[], settings, work, budget - res.qp_solves);
        return res.or_less_violating(cold);
    }
    res
}

#[cfg(test)]
pub(crate) mod tests;
#[cfg(test)]
mod timing;
