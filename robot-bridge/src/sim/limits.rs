//! TEMPORARY joint limits of the simulated controller.
//!
//! TO BE REPLACED by the single LWR limits definition in `control-core::lwr` once it exists; this
//! type is deliberately minimal (per-joint boxes) so that the swap is a type alias or a `From`.

use control_core::{CoreError, CoreResult};

use crate::fri::LBR_MNJ;

/// Per-joint limits the controller enforces (rad, rad/s, rad/s²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    pub q_min: [f64; LBR_MNJ],
    pub q_max: [f64; LBR_MNJ],
    pub v_max: [f64; LBR_MNJ],
    pub a_max: [f64; LBR_MNJ],
}

impl JointLimits {
    /// The LWR 4+ controller configuration of `shared/docs/fri-lwr.md`: position limits
    /// ±170/±120°, and the controller's (not the conservative URDF) velocity and acceleration rows,
    /// because the controller, not the planner, is what is simulated here.
    pub fn lwr_controller() -> Self {
        let pos_deg = [170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0];
        let vel_deg = [120.0, 120.0, 160.0, 160.0, 250.0, 220.0, 220.0];
        let acc_deg = [1200.0, 1200.0, 1600.0, 1600.0, 2500.0, 4400.0, 4400.0];
        let rad = |d: [f64; LBR_MNJ]| d.map(f64::to_radians);
        Self {
            q_min: rad(pos_deg).map(|x| -x),
            q_max: rad(pos_deg),
            v_max: rad(vel_deg),
            a_max: rad(acc_deg),
        }
    }

    /// Checks that all limits are finite, `q_min < q_max`, and velocity and acceleration limits
    /// are positive.
    pub fn validate(&self) -> CoreResult<()> {
        for j in 0..LBR_MNJ {
            let all = [self.q_min[j], self.q_max[j], self.v_max[j], self.a_max[j]];
            if !all.iter().all(|x| x.is_finite()) {
                return Err(CoreError::NonFinite {
                    what: "joint limit",
                });
            }
            if self.q_min[j] >= self.q_max[j] || self.v_max[j] <= 0.0 || self.a_max[j] <= 0.0 {
                return Err(CoreError::InvalidConfig(format!(
                    "joint {j}: need q_min < q_max and positive v_max, a_max"
                )));
            }
        }
        Ok(())
    }

    /// Whether `q` lies inside the position limits (inclusive).
    pub fn contains(&self, j: usize, q: f64) -> bool {
        j < LBR_MNJ && self.q_min[j] <= q && q <= self.q_max[j]
    }
}
