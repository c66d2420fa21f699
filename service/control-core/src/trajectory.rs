//! Time-stamped trajectories and their interpolation.
//!
//! A plan is a list of knots `(t_j, p_j, v_j)` with `t_j` strictly increasing. Between knots it is
//! the cubic Hermite curve matching positions and velocities at both ends,
//!
//! ```text
//! p(t) = h00(σ) p_j + h10(σ) Δ v_j + h01(σ) p_{j+1} + h11(σ) Δ v_{j+1},   σ = (t − t_j)/Δ,
//! ```
//!
//! which is exact for cubic motion and `O(Δ⁴)` accurate for smooth motion, so a 40 ms plan grid
//! stays within a micrometre of the model. Before the first knot the plan is its first knot;
//! after the last it holds the last position with zero velocity (a robot holds at a plan's end).
//! Works in any dimension (board points, joint vectors). Pure; no allocation.

/// Position and velocity of a Hermite trajectory at `t`, written into `p` and `v`.
///
/// `times`, `positions` and `velocities` have one entry per knot; `positions[j]` and
/// `velocities[j]` have the dimension of `p`. Returns `false` (leaving `p`, `v` untouched) when
/// there are no knots.
pub fn sample_hermite<P: AsRef<[f64]>>(
    times: &[f64],
    positions: &[P],
    velocities: &[P],
    t: f64,
    p: &mut [f64],
    v: &mut [f64],
) -> bool {
    let n = times.len().min(positions.len()).min(velocities.len());
    if n == 0 {
        return false;
    }
    let dim = p.len().min(v.len());
    if n == 1 || t.is_nan() || t <= times[0] {
        p[..dim].copy_from_slice(&positions[0].as_ref()[..dim]);
        let hold = n > 1 && !t.is_nan();
        for (k, vk) in v[..dim].iter_mut().enumerate() {
            *vk = if hold { velocities[0].as_ref()[k] } else { 0.0 };
        }
        return true;
    }
    if t >= times[n - 1] {
        p[..dim].copy_from_slice(&positions[n - 1].as_ref()[..dim]);
        v[..dim].fill(0.0);
        return true;
    }
    // First knot after t (binary search; times increase).
    let j1 = times[..n].partition_point(|&tj| tj <= t).clamp(1, n - 1);
    let j0 = j1 - 1;
    let dt = times[j1] - times[j0];
    if dt <= 0.0 {
        p[..dim].copy_from_slice(&positions[j1].as_ref()[..dim]);
        v[..dim].copy_from_slice(&velocities[j1].as_ref()[..dim]);
        return true;
    }
    let s = (t - times[j0]) / dt;
    let (s2, s3) = (s * s, s * s * s);
    let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
    let h10 = s3 - 2.0 * s2 + s;
    let h01 = -2.0 * s3 + 3.0 * s2;
    let h11 = s3 - s2;
    let d00 = (6.0 * s2 - 6.0 * s) / dt;
    let d10 = 3.0 * s2 - 4.0 * s + 1.0;
    let d01 = (-6.0 * s2 + 6.0 * s) / dt;
    let d11 = 3.0 * s2 - 2.0 * s;
    let (p0, p1) = (positions[j0].as_ref(), positions[j1].as_ref());
    let (v0, v1) = (velocities[j0].as_ref(), velocities[j1].as_ref());
    for k in 0..dim {
        p[k] = h00 * p0[k] + h10 * dt * v0[k] + h01 * p1[k] + h11 * dt * v1[k];
        v[k] = d00 * p0[k] + d10 * v0[k] + d01 * p1[k] + d11 * v1[k];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_cubic_motion_exactly() {
        let f = |t: f64| [t * t * t - 2.0 * t, 0.5 * t * t];
        let df = |t: f64| [3.0 * t * t - 2.0, t];
        let times: Vec<f64> = (0..6).map(|j| j as f64 * 0.3).collect();
        let pos: Vec<[f64; 2]> = times.iter().map(|&t| f(t)).collect();
        let vel: Vec<[f64; 2]> = times.iter().map(|&t| df(t)).collect();
        for k in 0..100 {
            let t = k as f64 * 0.015;
            let (mut p, mut v) = ([0.0; 2], [0.0; 2]);
            assert!(sample_hermite(&times, &pos, &vel, t, &mut p, &mut v));
            for d in 0..2 {
                assert!((p[d] - f(t)[d]).abs() < 1e-12);
                assert!((v[d] - df(t)[d]).abs() < 1e-11);
            }
        }
    }

    #[test]
    fn holds_outside_the_knots_and_survives_nan() {
        let times = [1.0, 2.0];
        let pos = [[0.0], [1.0]];
        let vel = [[1.0], [1.0]];
        let (mut p, mut v) = ([9.0], [9.0]);
        sample_hermite(&times, &pos, &vel, 5.0, &mut p, &mut v);
        assert_eq!((p, v), ([1.0], [0.0]));
        sample_hermite(&times, &pos, &vel, 0.0, &mut p, &mut v);
        assert_eq!((p, v), ([0.0], [1.0]));
        sample_hermite(&times, &pos, &vel, f64::NAN, &mut p, &mut v);
        assert_eq!((p, v), ([0.0], [0.0]));
        let empty: [[f64; 1]; 0] = [];
        assert!(!sample_hermite(&[], &empty, &empty, 0.0, &mut p, &mut v));
    }
}
