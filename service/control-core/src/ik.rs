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

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use nalgebra::{SVector, Vector6};

use crate::error::{all_finite, finite, CoreError, CoreResult};
use crate::lwr::{
    joint_vector, to_quaternion, Jacobian, JointLimits, LwrModel, DEFAULT_POSITION_MARGIN, N_JOINTS,
};

/// Largest accepted `|‖q‖ − 1|` of a tracked quaternion; within it the quaternion is normalised.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Centre of the demo board in the robot base frame (m): a vertical board facing the robot,
/// 0.68 m ahead, its centre 0.22 m above the base (bottom edge 0.02 m above it).
///
/// Why vertical: with the tool perpendicular, the wrist sits `standoff + d_7` off the board on
/// its normal, so the wrist points form a copy of the board, and each must keep
/// `0.40 m <= ‖w − shoulder‖ <= 0.79 m` (the elbow alone sets this distance; `|q_4| <= 120°`).
/// A 0.6 m × 0.4 m rectangle fits that shell with room to spare only when its wrist copy lies
/// about 0.5–0.6 m from the shoulder and is centred near the foot of the perpendicular from it.
/// For a horizontal table that foot is under the robot's own base (a horizontal board 0.45–0.55 m
/// ahead at 0–0.3 m height puts the elbow on its 120° limit over part of the board); for a board
/// standing in front of the robot it is straight ahead near shoulder height. Over this board
/// (standoff [`DEMO_STANDOFF`]) the streamed solutions keep every joint ≥ 27° from its limit,
/// `A5 ≥ 33°` away from the wrist singularity and `σ_min(J) ≥ 0.14` (tests print the figures).
pub const DEMO_BOARD_POSITION: [f64; 3] = [0.68, 0.0, 0.22];
/// Orientation of the demo board `[w, x, y, z]`: `e1 = −ŷ` (the robot's right), `e2 = ẑ` (up),
/// normal `n = −x̂` (towards the robot).
pub const DEMO_BOARD_QUATERNION: [f64; 4] = [0.5, 0.5, -0.5, -0.5];
/// Half extents of the demo board (m): `x1 ∈ [−0.3, 0.3]`, `x2 ∈ [−0.2, 0.2]`.
pub const DEMO_BOARD_HALF_EXTENTS: [f64; 2] = [0.3, 0.2];
/// Distance of the tool point from the demo board along its normal (m).
pub const DEMO_STANDOFF: f64 = 0.05;
/// A preferred posture (and a good first seed) for the demo board: the arm in its vertical
/// plane (A1 = E1 = A4 = 0), elbow up at 90°, A6 turned so that the tool x is `e1`; its tool
/// point is within 0.1 mm of the board's centre (at [`DEMO_STANDOFF`]), every joint ≥ 30° from
/// its limit.
pub const DEMO_PREFERRED_POSTURE: [f64; N_JOINTS] = [
    0.0,
    -0.9618,
    0.0,
    1.5683,
    0.0,
    0.9593,
    -std::f64::consts::FRAC_PI_2,
];

/// Keeps clamped joints a hair inside `limit − margin`, so "inside" is strict after rounding.
const INNER_EPS: f64 = 1e-9;
/// The null-space drive acts while the task error exceeds this many tolerances; the last steps
/// polish the task alone (see [`IkSolver::solve`]).
const NULLSPACE_ERROR_FACTOR: f64 = 100.0;
/// Largest position error fed to one step (m); larger errors are approached along their line.
const MAX_TASK_POSITION: f64 = 0.1;
/// Largest orientation error fed to one step (rad).
const MAX_TASK_ORIENTATION: f64 = 0.5;

/// The tracked board: origin and orientation, so axes `e1, e2` and normal `n`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoardFrame {
    origin: Vector3<f64>,
    rotation: UnitQuaternion<f64>,
}

impl BoardFrame {
    /// From a tracked pose: `position` (m) and quaternion `[w, x, y, z]`, normalised if its norm
    /// is within [`QUATERNION_NORM_TOLERANCE`] of one and rejected otherwise.
    pub fn from_pose(position: [f64; 3], quaternion: [f64; 4]) -> CoreResult<Self> {
        all_finite("board position", &position)?;
        all_finite("board quaternion", &quaternion)?;
        let [w, x, y, z] = quaternion;
        let raw = Quaternion::new(w, x, y, z);
        let norm = raw.norm();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(CoreError::NonUnitQuaternion { norm });
        }
        Ok(Self {
            origin: Vector3::from(position),
            rotation: UnitQuaternion::new_normalize(raw),
        })
    }

    /// The demo board ([`DEMO_BOARD_POSITION`], [`DEMO_BOARD_QUATERNION`]).
    pub fn demo() -> Self {
        let [w, x, y, z] = DEMO_BOARD_QUATERNION;
        Self {
            origin: Vector3::from(DEMO_BOARD_POSITION),
            rotation: UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)),
        }
    }

    /// Board centre `o` in the base frame.
    pub fn origin(&self) -> Vector3<f64> {
        self.origin
    }

    /// Board orientation `R` (columns `e1, e2, n`).
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.rotation
    }

    /// First in-plane axis `e1 = R x̂`.
    pub fn e1(&self) -> Vector3<f64> {
        self.rotation * Vector3::x()
    }

    /// Second in-plane axis `e2 = R ŷ`.
    pub fn e2(&self) -> Vector3<f64> {
        self.rotation * Vector3::y()
    }

    /// Normal `n = R ẑ`; the tool works on the side it points to.
    pub fn normal(&self) -> Vector3<f64> {
        self.rotation * Vector3::z()
    }

    /// The point `o + x1 e1 + x2 e2 + height · n` (no validation; see [`Self::tool_target`]).
    pub fn point(&self, x: [f64; 2], height: f64) -> Vector3<f64> {
        self.origin + self.rotation * Vector3::new(x[0], x[1], height)
    }

    /// Tool orientation over the board: tool z along `−n`, tool x along `e1`.
    pub fn tool_rotation(&self) -> UnitQuaternion<f64> {
        self.rotation * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    }

    /// The tool pose that serves board point `x` at `standoff` above the board.
    pub fn tool_target(&self, x: [f64; 2], standoff: f64) -> CoreResult<Isometry3<f64>> {
        all_finite("board point", &x)?;
        finite("standoff", standoff)?;
        Ok(Isometry3::from_parts(
            Translation3::from(self.point(x, standoff)),
            self.tool_rotation(),
        ))
    }

    /// Board coordinates `(x1, x2)` of a base-frame point and its height along `n`.
    pub fn board_coordinates(&self, p: &Vector3<f64>) -> ([f64; 2], f64) {
        let local = self.rotation.inverse() * (p - self.origin);
        ([local.x, local.y], local.z)
    }
}

/// Settings of the IK solver. Angles in rad, lengths in m.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IkConfig {
    /// Damping `λ` of the task step (m, rad): trades speed of convergence for robustness near
    /// singular postures.
    pub damping: f64,
    /// Most steps per solve.
    pub max_iterations: usize,
    /// Accepted position error `‖p* − p‖` (m).
    pub position_tolerance: f64,
    /// Accepted orientation error, the angle of `R* Rᵀ` (rad).
    pub orientation_tolerance: f64,
    /// Gain `k_n` of the null-space drive towards the preferred posture and away from limits
    /// (fraction of the posture error removed per step, where the task allows).
    pub nullspace_gain: f64,
    /// Margin kept inside every position limit (rad).
    pub limit_margin: f64,
    /// Width `ζ` of the zone before each (margin-shrunk) limit in which the barrier acts (rad).
    pub limit_zone: f64,
    /// Largest change of any joint in one step (rad).
    pub max_step: f64,
    /// Largest change of any joint by the null-space drive in one step (rad). The drive is not
    /// time-aware, so this bounds the speed of self-motion along a stream of targets.
    pub max_nullspace_step: f64,
    /// Posture the redundancy is drawn towards (elbow up for the demo board).
    pub preferred_posture: [f64; N_JOINTS],
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            damping: 0.01,
            max_iterations: 100,
            position_tolerance: 1e-6,
            orientation_tolerance: 1e-5,
            nullspace_gain: 0.05,
            limit_margin: DEFAULT_POSITION_MARGIN,
            limit_zone: 20f64.to_radians(),
            max_step: 0.3,
            max_nullspace_step: 0.005,
            preferred_posture: DEMO_PREFERRED_POSTURE,
        }
    }
}

impl IkConfig {
    /// Checks every setting's range and that the preferred posture is inside the limits.
    pub fn validate(&self) -> CoreResult<()> {
        in_open_range("IK damping", self.damping, 0.0, 1.0)?;
        if self.max_iterations == 0 || self.max_iterations > 10_000 {
            return Err(CoreError::OutOfRange {
                what: "IK max iterations",
                value: self.max_iterations as f64,
                min: 1.0,
                max: 10_000.0,
            });
        }
        in_open_range("IK position tolerance", self.position_tolerance, 0.0, 1e-3)?;
        in_open_range(
            "IK orientation tolerance",
            self.orientation_tolerance,
            0.0,
            1e-2,
        )?;
        crate::error::in_range("IK null-space gain", self.nullspace_gain, 0.0, 1.0)?;
        crate::error::in_range(
            "IK limit margin",
            self.limit_margin,
            0.0,
            10f64.to_radians(),
        )?;
        in_open_range("IK limit zone", self.limit_zone, 0.0, 1.0)?;
        in_open_range("IK max step", self.max_step, 0.0, 1.0)?;
        crate::error::in_range(
            "IK max null-space step",
            self.max_nullspace_step,
            0.0,
            self.max_step,
        )?;
        all_finite("IK preferred posture", &self.preferred_posture)?;
        if !JointLimits::conservative()
            .within_position_limits(&self.preferred_posture, self.limit_margin)
        {
            return Err(CoreError::InvalidConfig(
                "IK preferred posture is not inside the joint limits minus the margin".into(),
            ));
        }
        Ok(())
    }
}

/// `x ∈ (min, max]`, as an `OutOfRange` error otherwise.
fn in_open_range(what: &'static str, x: f64, min: f64, max: f64) -> CoreResult<f64> {
    finite(what, x)?;
    if x <= min || x > max {
        return Err(CoreError::OutOfRange {
            what,
            value: x,
            min,
            max,
        });
    }
    Ok(x)
}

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
        finite("standoff", standoff)?;
        all_finite("IK seed", seed)?;
        for x in board_points {
            all_finite("board point", x)?;
        }
        let mut out = Vec::with_capacity(board_points.len());
        let mut q = *seed;
        for &x in board_points {
            q = self.solve(&frame.tool_target(x, standoff)?, &q)?.q;
            out.push(q);
        }
        Ok(out)
    }

    /// The null-space drive `z(q)`: towards the preferred posture, away from the limits.
    fn nullspace_drive(&self, q: &[f64; N_JOINTS]) -> SVector<f64, N_JOINTS> {
        let cfg = &self.config;
        let zone = cfg.limit_zone;
        let barrier = |d: f64| {
            if d < zone {
                zone * (zone / d.max(1e-6) - 1.0)
            } else {
                0.0
            }
        };
        SVector::from_fn(|i, _| {
            let toward_posture = cfg.preferred_posture[i] - q[i];
            let away_from_limits = barrier(q[i] - self.lower[i]) - barrier(self.upper[i] - q[i]);
            let z = cfg.nullspace_gain * (toward_posture + away_from_limits);
            z.clamp(-cfg.max_nullspace_step, cfg.max_nullspace_step)
        })
    }

    /// One clamped DLS step from `q` for the (already capped) task error `e`.
    fn step(
        &self,
        q: &[f64; N_JOINTS],
        jac: &Jacobian,
        e: &Vector6<f64>,
        with_drive: bool,
    ) -> [f64; N_JOINTS] {
        let with_drive =
            with_drive && self.config.nullspace_gain > 0.0 && self.config.max_nullspace_step > 0.0;
        let drive = if with_drive {
            self.nullspace_drive(q)
        } else {
            SVector::zeros()
        };
        let damping2 = self.config.damping * self.config.damping;
        let mut locked = [false; N_JOINTS];
        let mut dq = [0.0; N_JOINTS];
        // Each pass either locks at least one more joint or ends, so N_JOINTS + 1 passes suffice.
        for _ in 0..=N_JOINTS {
            let mut j = *jac;
            let mut e_free = *e;
            let mut z = drive;
            for i in (0..N_JOINTS).filter(|&i| locked[i]) {
                e_free -= jac.column(i) * dq[i];
                j.column_mut(i).fill(0.0);
                z[i] = 0.0;
            }
            // Δq = z + Jᵀ (J Jᵀ + λ² I)⁻¹ (e − J z): the task step plus the drive through the
            // damped projector, with one factorisation and one solve.
            let free_step = match damped_normal_solve(&j, damping2, &(e_free - j * z)) {
                Some(y) => z + j.tr_mul(&y),
                None => SVector::zeros(),
            };
            let mut newly_locked = false;
            for i in 0..N_JOINTS {
                if locked[i] {
                    continue;
                }
                let next = q[i] + free_step[i];
                if next > self.upper[i] || next < self.lower[i] {
                    dq[i] = next.clamp(self.lower[i], self.upper[i]) - q[i];
                    locked[i] = true;
                    newly_locked = true;
                } else {
                    dq[i] = free_step[i];
                }
            }
            if !newly_locked {
                break;
            }
        }
        // Scaling towards zero keeps q + s Δq inside the box, which is convex and contains q.
        let largest = dq.iter().fold(0.0f64, |m, d| m.max(d.abs()));
        let scale = (self.config.max_step / largest.max(f64::MIN_POSITIVE)).min(1.0);
        dq.map(|d| d * scale)
    }
}

/// `(J Jᵀ + λ² I)⁻¹ b` by an unrolled Cholesky factorisation (`None` if not positive definite,
/// which only NaN can cause since `λ > 0`). Hand-written because it is the inner loop.
fn damped_normal_solve(j: &Jacobian, damping2: f64, b: &Vector6<f64>) -> Option<Vector6<f64>> {
    // Lower triangle of A = J Jᵀ + λ² I, overwritten by its Cholesky factor L.
    let mut a = [[0.0; 6]; 6];
    for r in 0..6 {
        for c in 0..=r {
            a[r][c] = (0..N_JOINTS).map(|k| j[(r, k)] * j[(c, k)]).sum();
        }
        a[r][r] += damping2;
    }
    for c in 0..6 {
        let d = a[c][c] - (0..c).map(|k| a[c][k] * a[c][k]).sum::<f64>();
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        let d = d.sqrt();
        a[c][c] = d;
        for r in c + 1..6 {
            a[r][c] = (a[r][c] - (0..c).map(|k| a[r][k] * a[c][k]).sum::<f64>()) / d;
        }
    }
    // L y = b, then Lᵀ x = y.
    let mut x = [0.0; 6];
    for r in 0..6 {
        x[r] = (b[r] - (0..r).map(|k| a[r][k] * x[k]).sum::<f64>()) / a[r][r];
    }
    for r in (0..6).rev() {
        x[r] = (x[r] - (r + 1..6).map(|k| a[k][r] * x[k]).sum::<f64>()) / a[r][r];
    }
    Some(Vector6::from(x))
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
