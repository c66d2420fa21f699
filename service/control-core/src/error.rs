//! Typed errors of the control core.
//!
//! Contract: every public function of the core that takes data which may have come from the
//! network (samples, poses, obstacles, configuration) validates it and returns one of these
//! values instead of panicking. Variants name what was wrong so that the shell can count and
//! report rejections by kind.

use thiserror::Error;

/// Everything the core can refuse.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreError {
    /// A number that must be finite was NaN or infinite.
    #[error("{what} is not finite")]
    NonFinite { what: &'static str },
    /// A value lies outside its admissible range.
    #[error("{what} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        what: &'static str,
        value: f64,
        min: f64,
        max: f64,
    },
    /// A window or sequence has too few elements for the operation.
    #[error("{what}: {got} samples, at least {need} needed")]
    TooFewSamples {
        what: &'static str,
        got: usize,
        need: usize,
    },
    /// Time stamps must strictly increase.
    #[error("{what}: time stamps are not strictly increasing at index {index}")]
    NotIncreasing { what: &'static str, index: usize },
    /// A straight edge whose end points coincide has no direction.
    #[error("edge has zero length")]
    ZeroLengthEdge,
    /// A polygon that is not simple (its edges cross or touch) or has no area.
    #[error("polygon is not simple: {0}")]
    NotSimplePolygon(&'static str),
    /// A quaternion whose norm is too far from one to be a rotation.
    #[error("quaternion norm {norm} is not 1")]
    NonUnitQuaternion { norm: f64 },
    /// A vector slice had the wrong length.
    #[error("{what}: length {got}, expected {expected}")]
    WrongLength {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    /// A fit's cold search waits for a later cycle (the per-cycle search budget is spent).
    #[error("{what}: deferred to a later cycle")]
    Deferred { what: &'static str },
    /// A configuration that cannot work (the message says why).
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// A name (skill, mode, …) that is not known.
    #[error("unknown {kind} `{name}`")]
    Unknown { kind: &'static str, name: String },
    /// Inverse kinematics did not reach the target within tolerance.
    #[error("IK did not converge: position error {position_error_m} m, orientation error {orientation_error_rad} rad")]
    IkNotConverged {
        position_error_m: f64,
        orientation_error_rad: f64,
    },
    /// A numerical solver failed in a way that is not the caller's fault.
    #[error("solver failure: {0}")]
    Solver(String),
}

/// Result alias of the core.
pub type CoreResult<T> = Result<T, CoreError>;

/// Checks that `x` is finite.
pub fn finite(what: &'static str, x: f64) -> CoreResult<f64> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(CoreError::NonFinite { what })
    }
}

/// Checks that every element of `xs` is finite.
pub fn all_finite(what: &'static str, xs: &[f64]) -> CoreResult<()> {
    if xs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(CoreError::NonFinite { what })
    }
}

/// Checks that `x` is finite and lies in `[min, max]`.
pub fn in_range(what: &'static str, x: f64, min: f64, max: f64) -> CoreResult<f64> {
    finite(what, x)?;
    if x < min || x > max {
        Err(CoreError::OutOfRange {
            what,
            value: x,
            min,
            max,
        })
    } else {
        Ok(x)
    }
}
