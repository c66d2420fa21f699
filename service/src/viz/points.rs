//! The drawings again as point clouds, which Rerun draws in 3-D.
//!
//! Rerun (up to 0.46.1) imports `foxglove.PointCloud` as `Points3D` but has no conversion for
//! `foxglove.SceneUpdate`. So each scene view also goes out as one cloud of its lines, sampled
//! every `spacing` metres along them, in the board frame:
//!
//! ```text
//! segment a → b  ↦  a + (k / n) (b − a),   k = 0 … n − 1,   n = max(1, ⌈‖b − a‖ / spacing⌉)
//! ```
//!
//! - Line strips, loops and lists are sampled, with their indices if they have any. Cubes and
//!   other primitives are not: the board's area is drawn by its outline.
//! - A strip's last vertex lies within one spacing of its last point.
//! - An entity in another frame is carried into the board frame by `to_board` (the service
//!   passes the base frame through the tracked board pose). An entity in a frame it cannot place
//!   is left out, and so is a segment with a non-finite end.
//! - A cloud holds at most [`MAX_POINTS`]. A longer drawing (an obstacle from the network can be
//!   any size) is sampled more coarsely, never cut short.
//!
//! Each point is `x, y, z` as f32, then `red, green, blue, alpha` as u8: 16 bytes, little-endian.
//!
//! Contract: pure and deterministic, never a panic.

use super::scene::pose_at;
use super::{timestamp, BOARD_FRAME};
use foxglove::messages as fg;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};

/// Most points in one cloud.
pub const MAX_POINTS: usize = 20_000;
/// Spacing of the points along the scene's lines (m): the board's outline in 240 points, a
/// tenth of the bytes the scene takes at 2 mm, which it re-sends at 10 Hz while an edge moves.
pub const SCENE_SPACING_M: f64 = 0.005;
/// Spacing along the plan (m): a few centimetres, sent every cycle.
pub const PLAN_SPACING_M: f64 = 0.002;
/// Spacing along the paths (m): about their own vertices' at the operators' speeds.
pub const PATH_SPACING_M: f64 = 0.005;
/// Bytes per point.
const STRIDE: usize = 16;

/// One straight piece of a drawn line, in the board frame.
struct Segment {
    a: Point3<f64>,
    b: Point3<f64>,
    rgba: [u8; 4],
}

/// `update`'s lines as one cloud in the board frame, logged at `at`.
pub fn cloud(
    update: &fg::SceneUpdate,
    at: u64,
    spacing: f64,
    to_board: impl Fn(&str) -> Option<Isometry3<f64>>,
) -> fg::PointCloud {
    let segments = segments(update, &to_board);
    let mut data = Vec::new();
    if segments.len() >= MAX_POINTS {
        // Too many vertices for one point each: every k-th segment's start.
        let k = segments.len().div_ceil(MAX_POINTS);
        for s in segments.iter().step_by(k) {
            push(&mut data, &s.a, s.rgba);
        }
    } else {
        // Σ n ≤ length / step + segments ≤ MAX_POINTS.
        let length: f64 = segments.iter().map(|s| (s.b - s.a).norm()).sum();
        let room = (MAX_POINTS - segments.len()) as f64;
        let step = spacing.max(length / room);
        for s in &segments {
            let d = s.b - s.a;
            let n = ((d.norm() / step).ceil() as usize).max(1);
            for k in 0..n {
                push(&mut data, &(s.a + d * (k as f64 / n as f64)), s.rgba);
            }
        }
    }
    fg::PointCloud {
        timestamp: Some(timestamp(at)),
        frame_id: BOARD_FRAME.into(),
        pose: Some(pose_at([0.0; 3])),
        point_stride: STRIDE as u32,
        fields: fields(),
        data: data.into(),
    }
}

/// The points a cloud holds, as `(x, y, z, rgba)`.
#[cfg(test)]
pub fn points_of(cloud: &fg::PointCloud) -> Vec<([f32; 3], [u8; 4])> {
    cloud
        .data
        .chunks_exact(STRIDE)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
            ([f(0), f(4), f(8)], [c[12], c[13], c[14], c[15]])
        })
        .collect()
}

fn segments(
    update: &fg::SceneUpdate,
    to_board: &impl Fn(&str) -> Option<Isometry3<f64>>,
) -> Vec<Segment> {
    use fg::line_primitive::Type;
    let mut out = Vec::new();
    for e in &update.entities {
        let Some(frame) = to_board(&e.frame_id) else {
            continue;
        };
        for line in &e.lines {
            let place = frame
                * line
                    .pose
                    .as_ref()
                    .map_or_else(Isometry3::identity, isometry);
            let at = |i: usize| {
                line.points
                    .get(i)
                    .map(|p| place * Point3::new(p.x, p.y, p.z))
            };
            // The vertex sequence: the indices if given, else the points in order.
            let order: Vec<usize> = if line.indices.is_empty() {
                (0..line.points.len()).collect()
            } else {
                line.indices.iter().map(|&i| i as usize).collect()
            };
            let n = order.len();
            let pairs: Vec<(usize, usize)> = match Type::try_from(line.r#type) {
                Ok(Type::LineList) => (0..n / 2)
                    .map(|i| (order[2 * i], order[2 * i + 1]))
                    .collect(),
                Ok(Type::LineLoop) => (0..n)
                    .filter(|&i| n > 2 || i + 1 < n)
                    .map(|i| (order[i], order[(i + 1) % n]))
                    .collect(),
                _ => (1..n).map(|i| (order[i - 1], order[i])).collect(),
            };
            for (i, j) in pairs {
                let (Some(a), Some(b)) = (at(i), at(j)) else {
                    continue;
                };
                if a.iter().chain(b.iter()).all(|c| c.is_finite()) {
                    let c = line.colors.get(i).or(line.color.as_ref());
                    out.push(Segment {
                        a,
                        b,
                        rgba: c.map_or([255; 4], rgba8),
                    });
                }
            }
        }
    }
    out
}

fn push(data: &mut Vec<u8>, p: &Point3<f64>, rgba: [u8; 4]) {
    for c in [p.x, p.y, p.z] {
        data.extend_from_slice(&(c as f32).to_le_bytes());
    }
    data.extend_from_slice(&rgba);
}

fn fields() -> Vec<fg::PackedElementField> {
    use fg::packed_element_field::NumericType;
    let field = |name: &str, offset: u32, t: NumericType| fg::PackedElementField {
        name: name.into(),
        offset,
        r#type: t as i32,
    };
    vec![
        field("x", 0, NumericType::Float32),
        field("y", 4, NumericType::Float32),
        field("z", 8, NumericType::Float32),
        field("red", 12, NumericType::Uint8),
        field("green", 13, NumericType::Uint8),
        field("blue", 14, NumericType::Uint8),
        field("alpha", 15, NumericType::Uint8),
    ]
}

fn isometry(p: &fg::Pose) -> Isometry3<f64> {
    let t = p
        .position
        .as_ref()
        .map_or_else(Translation3::identity, |v| Translation3::new(v.x, v.y, v.z));
    let r = p
        .orientation
        .as_ref()
        .map_or_else(UnitQuaternion::identity, |q| {
            UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z))
        });
    Isometry3::from_parts(t, r)
}

fn rgba8(c: &fg::Color) -> [u8; 4] {
    // A NaN channel saturates to 0.
    [c.r, c.g, c.b, c.a].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}
