//! How steady the robot's speed is along the pattern (issue 16's velocity profile).
//!
//! The executed path of a shared-control session is cut into consecutive windows of one
//! pattern period `T` (the operator's `1 / frequency_hz`) in which every cycle is settled shared
//! control of the true skill: the skill meant and the skill imposed agree, no warm-up, hold,
//! pause or minimal-intervention fallback. In each window the robot's path speed, from the
//! difference of its executed positions, has the coefficient of variation
//!
//! ```text
//! cv = std(v_k) / mean(v_k),   v_k = ‖x_k − x_{k−1}‖ / (t_k − t_{k−1})
//! ```
//!
//! Contract: pure; windows without motion are skipped.

use control_core::mpc::Mode;

use super::super::session::SessionTrace;

/// The speed's coefficient of variation in each settled period of skill `skill` from `from` on.
pub fn period_speed_cv(trace: &SessionTrace, skill: usize, period_s: f64, from: f64) -> Vec<f64> {
    let mut out = Vec::new();
    if !(period_s.is_finite() && period_s > 0.0) {
        return out;
    }
    let settled = |k: usize| {
        let c = &trace.cycles[k];
        c.t >= from
            && c.mode == Mode::Shared
            && c.truth == Some(skill)
            && c.chosen == Some(skill)
            && !c.pausing
    };
    let mut speeds: Vec<f64> = Vec::new();
    let mut start = f64::NAN;
    for k in 1..trace.cycles.len() {
        if !(settled(k - 1) && settled(k)) {
            speeds.clear();
            start = f64::NAN;
            continue;
        }
        let (a, b) = (&trace.cycles[k - 1], &trace.cycles[k]);
        let dt = b.t - a.t;
        if dt <= 0.0 {
            continue;
        }
        if start.is_nan() {
            start = a.t;
        }
        let d = (b.executed[0] - a.executed[0]).hypot(b.executed[1] - a.executed[1]);
        speeds.push(d / dt);
        if b.t - start >= period_s {
            let n = speeds.len() as f64;
            let mean = speeds.iter().sum::<f64>() / n;
            if mean > 1e-6 {
                let var = speeds.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
                out.push(var.sqrt() / mean);
            }
            speeds.clear();
            start = b.t;
        }
    }
    out
}

/// How closely `retimed` draws the pattern `reference` drew on the same commands, whatever the
/// timing: for each settled period of skill `skill` in `retimed` (as [`period_speed_cv`]), the
/// RMS distance (m) of its points to the polyline `reference` executed from half a period before
/// to half a period after it, once the window is shifted onto that polyline (translation only,
/// by a few nearest-point iterations, from the shift of the two windows' means). Shared control
/// re-anchors every plan at the robot, so two runs drift apart as a whole; the shift removes
/// that, and what is left is the shape.
pub fn shape_distances(
    retimed: &SessionTrace,
    reference: &SessionTrace,
    skill: usize,
    period_s: f64,
    from: f64,
) -> Vec<f64> {
    let mut out = Vec::new();
    let settled = |c: &super::super::session::CycleRecord| {
        c.t >= from && c.mode == Mode::Shared && c.truth == Some(skill) && c.chosen == Some(skill)
    };
    let mut window: Vec<[f64; 2]> = Vec::new();
    let mut start = f64::NAN;
    for c in &retimed.cycles {
        if !settled(c) {
            window.clear();
            start = f64::NAN;
            continue;
        }
        if start.is_nan() {
            start = c.t;
        }
        window.push(c.executed);
        if c.t - start < period_s {
            continue;
        }
        let same: Vec<[f64; 2]> = reference
            .cycles
            .iter()
            .filter(|r| r.t >= start && r.t <= c.t)
            .map(|r| r.executed)
            .collect();
        let near: Vec<[f64; 2]> = reference
            .cycles
            .iter()
            .filter(|r| r.t >= start - 0.5 * period_s && r.t <= c.t + 0.5 * period_s)
            .map(|r| r.executed)
            .collect();
        if let Some(rms) = aligned_rms(&window, &same, &near) {
            out.push(rms);
        }
        window.clear();
        start = f64::NAN;
    }
    out
}

/// RMS distance of `points`, shifted, to the polyline `line`: the shift starts at the difference
/// of the means of `same` and `points` and follows the mean nearest-point offset.
fn aligned_rms(points: &[[f64; 2]], same: &[[f64; 2]], line: &[[f64; 2]]) -> Option<f64> {
    if points.is_empty() || same.is_empty() || line.len() < 2 {
        return None;
    }
    let mean = |v: &[[f64; 2]]| {
        let n = v.len() as f64;
        let s = v.iter().fold([0.0; 2], |a, p| [a[0] + p[0], a[1] + p[1]]);
        [s[0] / n, s[1] / n]
    };
    let (m_same, m_points) = (mean(same), mean(points));
    let mut shift = [m_same[0] - m_points[0], m_same[1] - m_points[1]];
    let mut rms = f64::NAN;
    for _ in 0..8 {
        let (mut offset, mut sq) = ([0.0; 2], 0.0);
        for p in points {
            let q = [p[0] + shift[0], p[1] + shift[1]];
            let n = line
                .windows(2)
                .map(|w| nearest_on_segment(q, w[0], w[1]))
                .min_by(|a, b| a.1.total_cmp(&b.1))?;
            offset = [offset[0] + n.0[0] - q[0], offset[1] + n.0[1] - q[1]];
            sq += n.1 * n.1;
        }
        let k = points.len() as f64;
        rms = (sq / k).sqrt();
        shift = [shift[0] + offset[0] / k, shift[1] + offset[1] / k];
    }
    Some(rms)
}

/// The point of the segment `ab` nearest to `p`, and its distance.
fn nearest_on_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> ([f64; 2], f64) {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
    (q, (p[0] - q[0]).hypot(p[1] - q[1]))
}
