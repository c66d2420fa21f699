//! Keep-in half-plane `n·x ≤ c` with a unit normal: `g = n·x − c`, `∇g = n`.

use super::{dot, ConstraintKind, ObstacleKind, UNIT_NORMAL_TOL};
use crate::error::{all_finite, CoreError, CoreResult};

/// A half-plane `normal · x ≤ offset` with a unit normal.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HalfPlane {
    /// Unit outward normal `n`.
    pub normal: [f64; 2],
    /// `c` in `n·x ≤ c` (m).
    pub offset: f64,
}

impl ObstacleKind for HalfPlane {
    fn kind(&self) -> ConstraintKind {
        ConstraintKind::HalfPlane
    }

    fn constraint(&self, x: [f64; 2], _t: f64) -> ([f64; 2], f64) {
        (self.normal, dot(self.normal, x) - self.offset)
    }

    fn tighten(&mut self, margin: f64) {
        self.offset -= margin;
    }

    fn validate(&self) -> CoreResult<()> {
        all_finite("half-plane", &[self.normal[0], self.normal[1], self.offset])?;
        let norm = self.normal[0].hypot(self.normal[1]);
        if (norm - 1.0).abs() > UNIT_NORMAL_TOL {
            return Err(CoreError::OutOfRange {
                what: "half-plane normal norm",
                value: norm,
                min: 1.0 - UNIT_NORMAL_TOL,
                max: 1.0 + UNIT_NORMAL_TOL,
            });
        }
        Ok(())
    }

    fn restamp(&mut self, _stamp: f64) {}
}
