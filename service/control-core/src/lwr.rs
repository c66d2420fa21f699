//! The KUKA LWR 4+ model: DH parameters, joint limits, forward kinematics, Jacobian.
//!
//! The arm is a chain of seven revolute joints in standard Denavit–Hartenberg form (all `a = 0`,
//! `θ_i = q_i`, fri-lwr.md):
//!
//! ```text
//! T(q) = A_1(q_1) ⋯ A_7(q_7) · T_tool,      A_i(θ) = Rz(θ) · Tz(d_i) · Rx(α_i),
//! J(q) = [ z_{i−1} × (p − p_{i−1}) ; z_{i−1} ]_{i = 1..7}    (6 × 7, base frame, at the tool point p)
//! ```
//!
//! where `z_{i−1}, p_{i−1}` are the axis and origin of joint `i` (frame `i−1`), so that
//! `[ṗ; ω] = J(q) q̇` with `ω` the angular velocity of the tool in the base frame.
//!
//! The geometry that matters for reachability: joints 1–3 meet at the shoulder `(0, 0, d_1)`,
//! joints 5–7 at the wrist, `d_7` before the flange along the tool axis, and the shoulder–wrist
//! distance depends on the elbow alone, `‖w − s‖² = d_3² + d_5² + 2 d_3 d_5 cos q_4`.
//!
//! [`urdf`] writes the same arm as a URDF for viewers (`urdf/lwr4plus.urdf`, kept in sync by a
//! test).
//!
//! Contract: this is the one definition of the LWR in the workspace (the control core and the
//! robot bridge both use it). Every public function validates its input (length, finiteness)
//! and returns a [`CoreError`] instead of panicking. Limits are in radians (per second, per
//! second squared); the conservative (URDF) velocity row is the default.

use nalgebra::{Isometry3, Matrix3, Rotation3, SMatrix, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::FRAC_PI_2;

use crate::error::{all_finite, CoreError, CoreResult};

pub mod urdf;

/// Number of joints of the LWR.
pub const N_JOINTS: usize = 7;

/// Joint names in chain order, as KUKA labels them.
pub const JOINT_NAMES: [&str; N_JOINTS] = ["A1", "A2", "E1", "A3", "A4", "A5", "A6"];

/// DH link offsets `d_i` (m); `d_7` is the wrist-to-flange distance.
pub const DH_D: [f64; N_JOINTS] = [0.3105, 0.0, 0.4, 0.0, 0.39, 0.0, 0.078];
/// DH link lengths `a_i` (m): all zero on the LWR.
pub const DH_A: [f64; N_JOINTS] = [0.0; N_JOINTS];
/// DH twists `α_i` (rad).
pub const DH_ALPHA: [f64; N_JOINTS] = [
    FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, 0.0,
];
/// `sin α_i`, exact (so that `q = 0` gives an exactly vertical arm, not one off by 1e-17).
const SIN_ALPHA: [f64; N_JOINTS] = [1.0, -1.0, -1.0, 1.0, 1.0, -1.0, 0.0];
/// `cos α_i`, exact.
const COS_ALPHA: [f64; N_JOINTS] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];

/// Height of the flange above the base at `q = 0` (m): the arm stands straight up.
pub const FLANGE_HEIGHT_AT_ZERO: f64 = 1.1785;

/// Position limits `|q_i| <= limit` (deg).
pub const POSITION_LIMITS_DEG: [f64; N_JOINTS] = [170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0];
/// Conservative velocity limits, as in the public URDFs (deg/s). The default.
pub const CONSERVATIVE_VELOCITY_LIMITS_DEG: [f64; N_JOINTS] =
    [110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0];
/// Velocity limits of the controller configuration (deg/s).
pub const CONTROLLER_VELOCITY_LIMITS_DEG: [f64; N_JOINTS] =
    [120.0, 120.0, 160.0, 160.0, 250.0, 220.0, 220.0];
/// Acceleration limits of the controller configuration (deg/s²); the only acceleration row.
pub const CONTROLLER_ACCELERATION_LIMITS_DEG: [f64; N_JOINTS] =
    [1200.0, 1200.0, 1600.0, 1600.0, 2500.0, 4400.0, 4400.0];

/// Default margin kept inside the position limits (0.5°, in rad).
pub const DEFAULT_POSITION_MARGIN: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// The 6 × 7 geometric Jacobian: rows `ṗ_x, ṗ_y, ṗ_z, ω_x, ω_y, ω_z`, one column per joint.
pub type Jacobian = SMatrix<f64, 6, N_JOINTS>;

const fn to_radians(deg: [f64; N_JOINTS]) -> [f64; N_JOINTS] {
    let mut out = [0.0; N_JOINTS];
    let mut i = 0;
    while i < N_JOINTS {
        out[i] = deg[i] * std::f64::consts::PI / 180.0;
        i += 1;
    }
    out
}

/// Symmetric joint limits in radians: `|q_i| <= pos_i`, `|q̇_i| <= vel_i`, `|q̈_i| <= acc_i`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointLimits {
    /// Position limits (rad).
    pub pos: [f64; N_JOINTS],
    /// Velocity limits (rad/s).
    pub vel: [f64; N_JOINTS],
    /// Acceleration limits (rad/s²).
    pub acc: [f64; N_JOINTS],
}

impl Default for JointLimits {
    fn default() -> Self {
        Self::conservative()
    }
}

impl JointLimits {
    /// Position limits with the conservative (URDF) velocity row and the controller's
    /// acceleration row: what the service and the bridge use unless told otherwise.
    pub const fn conservative() -> Self {
        Self {
            pos: to_radians(POSITION_LIMITS_DEG),
            vel: to_radians(CONSERVATIVE_VELOCITY_LIMITS_DEG),
            acc: to_radians(CONTROLLER_ACCELERATION_LIMITS_DEG),
        }
    }

    /// Position limits with the controller configuration's velocity and acceleration rows.
    pub const fn controller() -> Self {
        Self {
            pos: to_radians(POSITION_LIMITS_DEG),
            vel: to_radians(CONTROLLER_VELOCITY_LIMITS_DEG),
            acc: to_radians(CONTROLLER_ACCELERATION_LIMITS_DEG),
        }
    }

    /// Checks that every limit is finite and positive (e.g. after loading from a file).
    pub fn validate(&self) -> CoreResult<()> {
        for (what, row) in [
            ("position limit", &self.pos),
            ("velocity limit", &self.vel),
            ("acceleration limit", &self.acc),
        ] {
            all_finite(what, row)?;
            if let Some(&bad) = row.iter().find(|&&x| x <= 0.0) {
                return Err(CoreError::OutOfRange {
                    what,
                    value: bad,
                    min: f64::MIN_POSITIVE,
                    max: f64::INFINITY,
                });
            }
        }
        Ok(())
    }

    /// Whether every joint satisfies `|q_i| < pos_i − margin` (strictly; NaN is never within).
    pub fn within_position_limits(&self, q: &[f64; N_JOINTS], margin: f64) -> bool {
        q.iter()
            .zip(&self.pos)
            .all(|(&qi, &lim)| qi.abs() < lim - margin)
    }

    /// The joint clamped into `[−(pos_i − margin), pos_i − margin]` (a NaN stays NaN).
    pub fn clamp_position(&self, q: &[f64; N_JOINTS], margin: f64) -> [f64; N_JOINTS] {
        std::array::from_fn(|i| {
            let bound = (self.pos[i] - margin).max(0.0);
            q[i].clamp(-bound, bound)
        })
    }

    /// Distance of each joint to its nearer position limit, `pos_i − |q_i|` (negative if beyond).
    pub fn position_headroom(&self, q: &[f64; N_JOINTS]) -> [f64; N_JOINTS] {
        std::array::from_fn(|i| self.pos[i] - q[i].abs())
    }
}

/// Checks a joint vector from outside (length and finiteness) and copies it into an array.
pub fn joint_vector(what: &'static str, q: &[f64]) -> CoreResult<[f64; N_JOINTS]> {
    if q.len() != N_JOINTS {
        return Err(CoreError::WrongLength {
            what,
            got: q.len(),
            expected: N_JOINTS,
        });
    }
    all_finite(what, q)?;
    Ok(std::array::from_fn(|i| q[i]))
}

/// The LWR with a rigid tool on its flange (identity: the tool point is the flange centre).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LwrModel {
    /// Pose of the tool frame in the flange frame.
    pub tool: Isometry3<f64>,
}

impl Default for LwrModel {
    fn default() -> Self {
        Self {
            tool: Isometry3::identity(),
        }
    }
}

/// The unit quaternion of a rotation matrix (Shepperd's method, robust at every angle).
pub(crate) fn to_quaternion(r: &Matrix3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r))
}

/// The chain at one `q`: the tool's rotation and position, and each joint's axis and origin
/// (from which the Jacobian follows when it is needed).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Chain {
    pub rotation: Matrix3<f64>,
    pub position: Vector3<f64>,
    axes: [Vector3<f64>; N_JOINTS],
    origins: [Vector3<f64>; N_JOINTS],
}

impl Chain {
    /// Column `i` is `[z_{i−1} × (p − p_{i−1}); z_{i−1}]`.
    pub fn jacobian(&self) -> Jacobian {
        let mut jacobian = Jacobian::zeros();
        for i in 0..N_JOINTS {
            let linear = self.axes[i].cross(&(self.position - self.origins[i]));
            jacobian.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
            jacobian
                .fixed_view_mut::<3, 1>(3, i)
                .copy_from(&self.axes[i]);
        }
        jacobian
    }

    /// The tool pose as an isometry.
    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.position),
            to_quaternion(&self.rotation),
        )
    }
}

impl LwrModel {
    /// A model with the given tool; rejects a tool pose that is not finite.
    pub fn new(tool: Isometry3<f64>) -> CoreResult<Self> {
        all_finite("tool translation", tool.translation.vector.as_slice())?;
        all_finite("tool rotation", tool.rotation.coords.as_slice())?;
        Ok(Self { tool })
    }

    /// Pose of the tool in the base frame, `T(q)`.
    pub fn fk(&self, q: &[f64]) -> CoreResult<Isometry3<f64>> {
        let q = joint_vector("joint positions", q)?;
        Ok(self.chain(&q).pose())
    }

    /// Geometric Jacobian `J(q)` at the tool point, in the base frame.
    pub fn jacobian(&self, q: &[f64]) -> CoreResult<Jacobian> {
        let q = joint_vector("joint positions", q)?;
        Ok(self.chain(&q).jacobian())
    }

    /// `T(q)` and `J(q)` together (one pass through the chain).
    pub fn fk_jacobian(&self, q: &[f64]) -> CoreResult<(Isometry3<f64>, Jacobian)> {
        let q = joint_vector("joint positions", q)?;
        let chain = self.chain(&q);
        Ok((chain.pose(), chain.jacobian()))
    }

    /// The chain for a checked `q`, by the DH recursion.
    ///
    /// Frame `i` from frame `i−1`: `p_i = p_{i−1} + d_i z_{i−1}` and the rotation's columns
    /// `x_i = c x + s y`, `y_i = cα (−s x + c y) + sα z`, `z_i = sα (s x − c y) + cα z` with
    /// `(x, y, z)` the columns of frame `i−1` and `c, s = cos q_i, sin q_i`.
    pub(crate) fn chain(&self, q: &[f64; N_JOINTS]) -> Chain {
        let mut axes = [Vector3::zeros(); N_JOINTS];
        let mut origins = [Vector3::zeros(); N_JOINTS];
        let (mut x, mut y, mut z) = (Vector3::x(), Vector3::y(), Vector3::z());
        let mut p = Vector3::zeros();
        for i in 0..N_JOINTS {
            axes[i] = z;
            origins[i] = p;
            let (s, c) = q[i].sin_cos();
            let (sa, ca) = (SIN_ALPHA[i], COS_ALPHA[i]);
            p += DH_D[i] * z;
            let xi = c * x + s * y;
            let yi = ca * (c * y - s * x) + sa * z;
            let zi = sa * (s * x - c * y) + ca * z;
            (x, y, z) = (xi, yi, zi);
        }
        let flange = Matrix3::from_columns(&[x, y, z]);
        let position = p + flange * self.tool.translation.vector;
        let rotation = flange * self.tool.rotation.to_rotation_matrix().matrix();
        Chain {
            rotation,
            position,
            axes,
            origins,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
        to_quaternion(r).scaled_axis()
    }

    #[test]
    fn zero_posture_stands_straight_up() {
        let pose = LwrModel::default().fk(&[0.0; N_JOINTS]).unwrap();
        let t = pose.translation.vector;
        assert!((t.z - FLANGE_HEIGHT_AT_ZERO).abs() < 1e-12, "{t}");
        assert!(t.x.abs() < 1e-12 && t.y.abs() < 1e-12);
        // All twists cancel: the flange frame is the base frame.
        assert!(pose.rotation.angle() < 1e-12);
        assert!((DH_D.iter().sum::<f64>() - FLANGE_HEIGHT_AT_ZERO).abs() < 1e-15);
    }

    #[test]
    fn tool_offset_moves_the_tool_point_along_the_flange_axis() {
        let tool = Isometry3::translation(0.0, 0.0, 0.1);
        let pose = LwrModel::new(tool).unwrap().fk(&[0.0; 7]).unwrap();
        assert!((pose.translation.vector.z - (FLANGE_HEIGHT_AT_ZERO + 0.1)).abs() < 1e-12);
    }

    #[test]
    fn elbow_alone_sets_the_shoulder_wrist_distance() {
        // The reachability argument of the demo board rests on this.
        let q = [0.4, -0.7, 1.1, 1.3, -0.2, 0.9, 0.3];
        let model = LwrModel::default();
        let pose = model.fk(&q).unwrap();
        let wrist = pose.translation.vector - DH_D[6] * (pose.rotation * Vector3::z());
        let shoulder = Vector3::new(0.0, 0.0, DH_D[0]);
        let expected =
            (DH_D[2].powi(2) + DH_D[4].powi(2) + 2.0 * DH_D[2] * DH_D[4] * q[3].cos()).sqrt();
        assert!(((wrist - shoulder).norm() - expected).abs() < 1e-12);
    }

    #[test]
    fn limits_in_radians() {
        let l = JointLimits::conservative();
        assert!((l.pos[0] - 170f64.to_radians()).abs() < 1e-15);
        assert!((l.vel[2] - 128f64.to_radians()).abs() < 1e-15);
        assert!((JointLimits::controller().vel[4] - 250f64.to_radians()).abs() < 1e-15);
        assert!((DEFAULT_POSITION_MARGIN - 0.5f64.to_radians()).abs() < 1e-15);
        assert_eq!(JointLimits::default(), l);
        l.validate().unwrap();
        JointLimits::controller().validate().unwrap();
        let mut bad = l;
        bad.vel[3] = -1.0;
        assert!(matches!(bad.validate(), Err(CoreError::OutOfRange { .. })));
        bad.vel[3] = f64::NAN;
        assert!(matches!(bad.validate(), Err(CoreError::NonFinite { .. })));
    }

    #[test]
    fn position_limit_helpers() {
        let l = JointLimits::conservative();
        let m = DEFAULT_POSITION_MARGIN;
        let mut q = [0.0; 7];
        assert!(l.within_position_limits(&q, m));
        q[1] = l.pos[1] - 0.5 * m;
        assert!(l.within_position_limits(&q, 0.0));
        assert!(!l.within_position_limits(&q, m));
        let c = l.clamp_position(&q, m);
        assert_eq!(c[1], l.pos[1] - m);
        assert!((l.position_headroom(&q)[1] - 0.5 * m).abs() < 1e-15);
        q[4] = f64::NAN;
        assert!(!l.within_position_limits(&q, m));
    }

    #[test]
    fn bad_input_is_an_error() {
        let model = LwrModel::default();
        assert!(matches!(
            model.fk(&[0.0; 6]),
            Err(CoreError::WrongLength { got: 6, .. })
        ));
        let mut q = [0.0; 7];
        q[3] = f64::NAN;
        assert!(matches!(model.fk(&q), Err(CoreError::NonFinite { .. })));
        q[3] = f64::INFINITY;
        assert!(matches!(
            model.jacobian(&q),
            Err(CoreError::NonFinite { .. })
        ));
        assert!(model.fk_jacobian(&[0.0; 8]).is_err());
        let nan_tool = Isometry3::translation(f64::NAN, 0.0, 0.0);
        assert!(matches!(
            LwrModel::new(nan_tool),
            Err(CoreError::NonFinite { .. })
        ));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        /// Both halves of `J` match central differences of `fk`: the linear rows of the position,
        /// the angular rows of the rotation vector of `R(q + h e_i) R(q − h e_i)ᵀ / 2h`.
        #[test]
        fn jacobian_matches_finite_differences(
            q in proptest::array::uniform7(-3.0f64..3.0),
            tool_xyz in proptest::array::uniform3(-0.2f64..0.2),
            tool_rpy in proptest::array::uniform3(-3.0f64..3.0),
        ) {
            let tool = Isometry3::from_parts(
                Translation3::new(tool_xyz[0], tool_xyz[1], tool_xyz[2]),
                UnitQuaternion::from_euler_angles(tool_rpy[0], tool_rpy[1], tool_rpy[2]),
            );
            let model = LwrModel::new(tool).unwrap();
            let (pose, jac) = model.fk_jacobian(&q).unwrap();
            prop_assert!((pose.translation.vector - model.fk(&q).unwrap().translation.vector).norm() < 1e-15);
            let h = 1e-6;
            for i in 0..N_JOINTS {
                let (mut qp, mut qm) = (q, q);
                qp[i] += h;
                qm[i] -= h;
                let (kp, km) = (model.chain(&qp), model.chain(&qm));
                let dp = (kp.position - km.position) / (2.0 * h);
                let dw = rotation_vector(&(kp.rotation * km.rotation.transpose())) / (2.0 * h);
                for r in 0..3 {
                    prop_assert!((jac[(r, i)] - dp[r]).abs() < 1e-8, "linear ({r},{i}): {} vs {}", jac[(r, i)], dp[r]);
                    prop_assert!((jac[(r + 3, i)] - dw[r]).abs() < 1e-8, "angular ({r},{i}): {} vs {}", jac[(r + 3, i)], dw[r]);
                }
            }
        }
    }
}
