//! The tracked board's frame: origin `o`, orientation `R`, in-plane axes `e1 = R x̂`,
//! `e2 = R ŷ`, normal `n = R ẑ`, and the tool pose over a board point,
//!
//! ```text
//! p = o + x1 e1 + x2 e2 + standoff · n,      R_tool = [e1, −e2, −n] = R · Rx(π),
//! ```
//!
//! with the demo board's pose and extents.
//!
//! Contract: [`BoardFrame::from_pose`] rejects non-finite poses and quaternions further than
//! [`QUATERNION_NORM_TOLERANCE`] from unit norm (typed errors) and normalises the rest;
//! [`BoardFrame::tool_target`] rejects non-finite points; the other methods are pure.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::error::{all_finite, finite, CoreError, CoreResult};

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
