//! The IK solver's settings, [`IkConfig`], with the demo board's preferred posture as the
//! default of its null-space drive.
//!
//! ```text
//! λ ∈ (0, 1],  tolerances ∈ (0, 1e-3] m and (0, 1e-2] rad,  k_n ∈ [0, 1],  margin ∈ [0, 10°],
//! ζ ∈ (0, 1] rad,  max_step ∈ (0, 1] rad,  z_max ∈ [0, max_step],  1 ≤ max_iterations ≤ 10⁴
//! ```
//!
//! Contract: [`IkConfig::validate`] checks those ranges and that the preferred posture lies
//! inside the joint limits minus the margin; a setting out of range is a typed error.

use crate::error::{all_finite, finite, CoreError, CoreResult};
use crate::lwr::{JointLimits, DEFAULT_POSITION_MARGIN, N_JOINTS};

/// A preferred posture (and a good first seed) for the demo board: the arm in its vertical
/// plane (A1 = E1 = A4 = 0), elbow up at 90°, A6 turned so that the tool x is `e1`; its tool
/// point is within 0.1 mm of the board's centre (at [`DEMO_STANDOFF`]), every joint ≥ 30° from
/// its limit.
///
/// [`DEMO_STANDOFF`]: super::DEMO_STANDOFF
pub const DEMO_PREFERRED_POSTURE: [f64; N_JOINTS] = [
    0.0,
    -0.9618,
    0.0,
    1.5683,
    0.0,
    0.9593,
    -std::f64::consts::FRAC_PI_2,
];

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
