//! Board frame and inverse kinematics for the LWR (method §7).
//!
//! The tracked board pose `(o, R)` gives in-plane axes `e1 = R x̂`, `e2 = R ŷ` and normal
//! `n = R ẑ`. A board point `(x1, x2)` (m, origin at the board's centre) is served by the tool
//! pose
//!
//! ```text
//! p = o + x1 e1 + x2 e2 + standoff · n,      R_tool = [e1, −e2, −n] = R · Rx(π),
//! ```
//!
//! tool axis `−n` and a fixed spin (tool x along `e1`): a 6-D task for 7 joints. The IK solves
//! `f(q) = T*` by damped least squares with joint clamping, the spare degree of freedom spent
//! through the (damped) null-space projector of the task:
//!
//! ```text
//! e  = [p* − p(q); 2 v],   (w, v) = q* ⊗ q(q)⁻¹, w >= 0     (task error, base frame)
//! Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e + (I − Jᵀ (J Jᵀ + λ² I)⁻¹ J) z(q) = z + Jᵀ (J Jᵀ + λ² I)⁻¹ (e − J z)
//! z_i = clamp(k_n [ −(q_i − q_pref,i) + b(q_i − q_lo,i) − b(q_hi,i − q_i) ], ±z_max),
//! b(d) = ζ (ζ/d − 1)₊
//! ```
//!
//! where `2 v = 2 sin(θ/2) a` is the rotation vector `θ a` of `R* R(q)ᵀ` up to `O(θ³)`, and `ζ`
//! is the width of the zone in front of each (margin-shrunk) limit where the barrier `b` pushes
//! the joint back. A joint whose step would cross its bound is fixed on the bound and the
//! step re-solved for the others (its column removed from `J`); the step is then scaled so that
//! no joint moves more than `max_step`. The iterate therefore never leaves the box.
//!
//! The drive `z` acts only while the task error is large (a hundred tolerances): the
//! self-motion manifold is curved and the projector damped, so each driven step costs a small
//! task error, which the final undriven steps remove at the damped Newton rate
//! `λ² / (σ² + λ²)` per step. Redundancy is thus resolved as the tool moves: a target already
//! met by the seed returns the seed unchanged, and self-motion per solve is bounded by the
//! drive's steps times `z_max`.
//!
//! Contract: [`IkSolver::solve`] returns only joint vectors that satisfy
//! `|q_i| < limit_i − margin` and whose forward kinematics meets the target within the
//! configured position and orientation tolerances (checked at the returned `q`); otherwise
//! [`CoreError::IkNotConverged`] with the errors reached. Non-finite targets, seeds or board
//! points and non-unit quaternions are typed errors. Pure and deterministic: the seed (the
//! previous cycle's solution) is the only memory.

use nalgebra::{Isometry3, Vector6};

use crate::error::{all_finite, finite, CoreError, CoreResult};
use crate::lwr::{joint_vector, to_quaternion, JointLimits, LwrModel, N_JOINTS};

mod board;
mod config;
mod step;

pub use board::{
    BoardFrame, DEMO_BOARD_HALF_EXTENTS, DEMO_BOARD_POSITION, DEMO_BOARD_QUATERNION, DEMO_STANDOFF,
    QUATERNION_NORM_TOLERANCE,
};
pub use config::{IkConfig, DEMO_PREFERRED_POSTURE};

/// Keeps clamped joints a hair inside `limit − margin`, so "inside" is strict after rounding.
const INNER_EPS: f64 = 1e-9;
/// The null-space drive acts while the task error exceeds this many tolerances; the last steps
/// polish the task alone (see [`IkSolver::solve`]).
const NULLSPACE_ERROR_FACTOR: f64 = 100.0;
/// Largest position error fed to one step (m); larger errors are approached along their line.
const MAX_TASK_POSITION: f64 = 0.1;
/// Largest orientation error fed to one step (rad).
const MAX_TASK_ORIENTATION: f64 = 0.5;
/// A converged IK solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkSolution {
    /// Joint positions (rad), inside the limits minus the margin.
    pub q: [f64; N_JOINTS],
    /// Steps taken from the seed.
    pub iterations: usize,
    /// `‖p* − p(q)‖` at `q` (m).
    pub position_error: f64,
    /// Angle of `R* R(q)ᵀ` at `q` (rad).
    pub orientation_error: f64,
}

/// Damped-least-squares IK for the LWR with a null-space posture drive.
#[derive(Clone, Debug)]
pub struct IkSolver {
    model: LwrModel,
    config: IkConfig,
    /// Bounds the iterate lives in: `∓(limit − margin − INNER_EPS)`.
    lower: [f64; N_JOINTS],
    upper: [f64; N_JOINTS],
    /// Hard position limits (seeds beyond them are rejected, not clamped).
    hard: [f64; N_JOINTS],
}

impl IkSolver {
    /// A solver for `model` with a validated `config`.
    pub fn new(model: LwrModel, config: IkConfig) -> CoreResult<Self> {
        config.validate()?;
        let hard = JointLimits::conservative().pos;
        let upper = std::array::from_fn(|i| hard[i] - config.limit_margin - INNER_EPS);
        Ok(Self {
            model,
            config,
            lower: upper.map(|u: f64| -u),
            upper,
            hard,
        })
    }

    /// The solver's settings.
    pub fn config(&self) -> &IkConfig {
        &self.config
    }

    /// The arm model (with its tool) the solver inverts.
    pub fn model(&self) -> &LwrModel {
        &self.model
    }

    /// Joints `q` with `fk(q) ≈ target`, starting from `seed` (the previous solution).
    ///
    /// A seed beyond the hard limits is an error; one inside them but within the margin is moved
    /// onto the margin first.
    pub fn solve(&self, target: &Isometry3<f64>, seed: &[f64; N_JOINTS]) -> CoreResult<IkSolution> {
        all_finite("IK target position", target.translation.vector.as_slice())?;
        all_finite("IK target orientation", target.rotation.coords.as_slice())?;
        let norm = target.rotation.coords.norm();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(CoreError::NonUnitQuaternion { norm });
        }
        let seed = joint_vector("IK seed", seed)?;
        for (i, (&qi, &lim)) in seed.iter().zip(&self.hard).enumerate() {
            if qi.abs() > lim {
                return Err(CoreError::OutOfRange {
                    what: SEED_JOINT[i],
                    value: qi,
                    min: -lim,
                    max: lim,
                });
            }
        }
        let mut q: [f64; N_JOINTS] =
            std::array::from_fn(|i| seed[i].clamp(self.lower[i], self.upper[i]));
        let target_position = target.translation.vector;
        let target_rotation = target.rotation;
        let cfg = &self.config;
        // Orientation error through the error quaternion (w, v) = q* q(q)⁻¹, w >= 0:
        // θ = 2 atan2(|v|, w) <= tol  ⇔  |v| <= sin(tol / 2); the step uses 2 v (θ's direction,
        // magnitude 2 sin(θ/2), the same to 1e-9 relative near convergence).
        let half_sin_tolerance = (0.5 * cfg.orientation_tolerance).sin();
        let mut iterations = 0;
        loop {
            let chain = self.model.chain(&q);
            let e_p = target_position - chain.position;
            let error = target_rotation * to_quaternion(&chain.rotation).conjugate();
            let (w, v) = if error.w >= 0.0 {
                (error.w, error.imag())
            } else {
                (-error.w, -error.imag())
            };
            let (position_error, half_sin) = (e_p.norm(), v.norm());
            let converged =
                position_error <= cfg.position_tolerance && half_sin <= half_sin_tolerance;
            if converged || iterations == cfg.max_iterations {
                let orientation_error = 2.0 * half_sin.atan2(w);
                return if converged {
                    Ok(IkSolution {
                        q,
                        iterations,
                        position_error,
                        orientation_error,
                    })
                } else {
                    Err(CoreError::IkNotConverged {
                        position_error_m: position_error,
                        orientation_error_rad: orientation_error,
                    })
                };
            }
            let e_p = e_p * (MAX_TASK_POSITION / position_error).min(1.0);
            let e_o =
                2.0 * v * (MAX_TASK_ORIENTATION / (2.0 * half_sin).max(f64::MIN_POSITIVE)).min(1.0);
            let e = Vector6::new(e_p.x, e_p.y, e_p.z, e_o.x, e_o.y, e_o.z);
            // The drive only while the error is large (module docs: it costs a small task error).
            let drive = position_error > NULLSPACE_ERROR_FACTOR * cfg.position_tolerance
                || half_sin > NULLSPACE_ERROR_FACTOR * half_sin_tolerance;
            let dq = self.step(&q, &chain.jacobian(), &e, drive);
            for i in 0..N_JOINTS {
                q[i] += dq[i];
            }
            iterations += 1;
        }
    }

    /// Joint targets for a sequence of board points, each solved from the previous solution
    /// (the first from `seed`). Fails on the first point that cannot be solved.
    pub fn solve_path(
        &self,
        frame: &BoardFrame,
        board_points: &[[f64; 2]],
        standoff: f64,
        seed: &[f64; N_JOINTS],
    ) -> CoreResult<Vec<[f64; N_JOINTS]>> {
        self.solve_path_hinted(frame, board_points, standoff, seed, |_| None)
    }

    /// [`IkSolver::solve_path`], but point `j` is solved from `hint(j)` when it gives one (the
    /// last plan's joints at that point's time, say), else from the previous solution. A point
    /// equal to its predecessor keeps the predecessor's joints as they are, so a path that
    /// stands still is exactly still (a seed that meets its target comes back unchanged anyway;
    /// this spares the check).
    pub fn solve_path_hinted(
        &self,
        frame: &BoardFrame,
        board_points: &[[f64; 2]],
        standoff: f64,
        seed: &[f64; N_JOINTS],
        hint: impl Fn(usize) -> Option<[f64; N_JOINTS]>,
    ) -> CoreResult<Vec<[f64; N_JOINTS]>> {
        finite("standoff", standoff)?;
        all_finite("IK seed", seed)?;
        for x in board_points {
            all_finite("board point", x)?;
        }
        let mut out = Vec::with_capacity(board_points.len());
        let mut q = *seed;
        for (j, &x) in board_points.iter().enumerate() {
            if j > 0 && x == board_points[j - 1] {
                out.push(q);
                continue;
            }
            let start = hint(j).unwrap_or(q);
            q = self.solve(&frame.tool_target(x, standoff)?, &start)?.q;
            out.push(q);
        }
        Ok(out)
    }
}

/// Names of the seed's joints for `OutOfRange` errors.
const SEED_JOINT: [&str; N_JOINTS] = [
    "IK seed A1",
    "IK seed A2",
    "IK seed E1",
    "IK seed A3",
    "IK seed A4",
    "IK seed A5",
    "IK seed A6",
];

#[cfg(test)]
mod tests;
