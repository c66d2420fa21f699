//! Cold-start seeds from a window's dominant oscillation.
//!
//! For each frequency `ν` on a grid, fits `h(τ) ≈ c + a cos(2πντ) + b sin(2πντ)` (both components,
//! weighted least squares) and scores `ν` by the energy the fit explains. This is a
//! Lomb–Scargle-style periodogram: unlike a plain DFT it stays meaningful when the window holds
//! only one or two periods and is unevenly sampled. Every built-in pattern is, on a straight
//! path, exactly of this form: the constant `c = v0 T` is the drift along the underlying path
//! (so `‖c‖` seeds `v0` far better than the mean speed, which a loop inflates), and the largest
//! singular value of `[a b]` is the pattern's velocity amplitude (`A·2πν` for a wave, `r·2πν` for
//! a cycloid), whichever way it is polarised.

use crate::lsq::cholesky_solve;
use std::f64::consts::TAU;

/// One peak of the periodogram.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Oscillation {
    /// Temporal frequency (Hz).
    pub nu: f64,
    /// The constant part `c` (m/s): the drift velocity.
    pub drift: [f64; 2],
    /// Velocity amplitude of the oscillating part (m/s).
    pub amplitude: f64,
    /// Explained weighted energy (for ranking).
    pub score: f64,
}

/// Largest number of grid frequencies (bounds the cost for very long records).
const MAX_GRID: usize = 4000;

/// Weighted LS fit of `[1, cos, sin]` at frequency `nu`, given `cos, sin` per sample.
fn fit_at(
    h: &[[f64; 2]],
    w: &[f64],
    cs: impl Iterator<Item = (f64, f64)>,
    nu: f64,
) -> Option<Oscillation> {
    let mut g = [0.0; 6]; // 11 1c 1s cc cs ss
    let mut b = [[0.0; 3]; 2];
    for ((hk, &wk), (c, s)) in h.iter().zip(w).zip(cs) {
        g[0] += wk;
        g[1] += wk * c;
        g[2] += wk * s;
        g[3] += wk * c * c;
        g[4] += wk * c * s;
        g[5] += wk * s * s;
        for d in 0..2 {
            let y = wk * hk[d];
            b[d][0] += y;
            b[d][1] += y * c;
            b[d][2] += y * s;
        }
    }
    let gram = [g[0], g[1], g[2], g[1], g[3], g[4], g[2], g[4], g[5]];
    let mut x = b;
    let mut score = 0.0;
    for d in 0..2 {
        let mut m = gram;
        // A tiny ridge keeps ν ≈ 0 (cos ≈ 1, collinear with the constant) solvable.
        for i in 0..3 {
            m[4 * i] += 1e-12 * g[0];
        }
        if !cholesky_solve(&mut m, &mut x[d], 3) {
            return None;
        }
        score += (0..3).map(|i| b[d][i] * x[d][i]).sum::<f64>();
    }
    // Largest singular value of [[a_x, b_x], [a_y, b_y]].
    let (ax, bx, ay, by) = (x[0][1], x[0][2], x[1][1], x[1][2]);
    let fro2 = ax * ax + bx * bx + ay * ay + by * by;
    let det = ax * by - bx * ay;
    let amp2 = 0.5 * (fro2 + (fro2 * fro2 - 4.0 * det * det).max(0.0).sqrt());
    let osc = Oscillation {
        nu,
        drift: [x[0][0], x[1][0]],
        amplitude: amp2.sqrt(),
        score,
    };
    (osc.score.is_finite() && osc.amplitude.is_finite()).then_some(osc)
}

/// The `count` strongest periodogram peaks over `range` (Hz), strongest first. Never empty for a
/// non-empty window with positive weights (falls back to the middle of the range).
pub(crate) fn dominant_oscillations(
    tau: &[f64],
    h: &[[f64; 2]],
    w: &[f64],
    range: (f64, f64),
    count: usize,
) -> Vec<Oscillation> {
    let span = tau.last().copied().unwrap_or(0.0) - tau.first().copied().unwrap_or(0.0);
    let (lo, hi) = range;
    let mut step = (0.25 / span.max(1e-3)).min(0.05);
    let mut n_grid = ((hi - lo) / step).ceil() as usize + 1;
    if n_grid > MAX_GRID {
        n_grid = MAX_GRID;
        step = (hi - lo) / (MAX_GRID - 1) as f64;
    }
    // e^{i2πντ} advanced across the grid by one complex multiply per sample.
    let mut z: Vec<[f64; 2]> = tau
        .iter()
        .map(|&t| {
            let (s, c) = (TAU * lo * t).sin_cos();
            [c, s]
        })
        .collect();
    let rot: Vec<[f64; 2]> = tau
        .iter()
        .map(|&t| {
            let (s, c) = (TAU * step * t).sin_cos();
            [c, s]
        })
        .collect();
    let mut fits: Vec<Option<Oscillation>> = Vec::with_capacity(n_grid);
    for i in 0..n_grid {
        let nu = lo + i as f64 * step;
        fits.push(fit_at(h, w, z.iter().map(|v| (v[0], v[1])), nu));
        for (zk, rk) in z.iter_mut().zip(&rot) {
            *zk = [zk[0] * rk[0] - zk[1] * rk[1], zk[0] * rk[1] + zk[1] * rk[0]];
        }
    }
    let score = |i: usize| fits[i].map_or(f64::NEG_INFINITY, |f| f.score);
    let mut peaks: Vec<Oscillation> = Vec::new();
    for (i, grid_fit) in fits.iter().enumerate() {
        let s = score(i);
        let left = if i > 0 {
            score(i - 1)
        } else {
            f64::NEG_INFINITY
        };
        let right = if i + 1 < n_grid {
            score(i + 1)
        } else {
            f64::NEG_INFINITY
        };
        if !(s.is_finite() && s >= left && s > right) {
            continue;
        }
        // Parabolic refinement of the peak between grid points.
        let mut nu = lo + i as f64 * step;
        if left.is_finite() && right.is_finite() {
            let denom = left - 2.0 * s + right;
            if denom < 0.0 {
                nu += step * (0.5 * (left - right) / denom).clamp(-0.5, 0.5);
            }
        }
        let refined = fit_at(
            h,
            w,
            tau.iter()
                .map(|&t| (TAU * nu * t).sin_cos())
                .map(|(s, c)| (c, s)),
            nu,
        );
        if let Some(f) = refined.or(*grid_fit) {
            peaks.push(f);
        }
    }
    peaks.sort_by(|a, b| b.score.total_cmp(&a.score));
    peaks.truncate(count.max(1));
    if peaks.is_empty() {
        let wsum: f64 = w.iter().sum::<f64>().max(f64::MIN_POSITIVE);
        let mut drift = [0.0; 2];
        for (hk, &wk) in h.iter().zip(w) {
            drift[0] += wk * hk[0] / wsum;
            drift[1] += wk * hk[1] / wsum;
        }
        peaks.push(Oscillation {
            nu: 0.5 * (lo + hi),
            drift,
            amplitude: 0.0,
            score: 0.0,
        });
    }
    peaks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_frequency_drift_and_amplitude_of_a_short_record() {
        // 1.2 periods of a 0.8 Hz oscillation on a drift, polarised along a diagonal.
        let tau: Vec<f64> = (0..75).map(|k| (k as f64 - 74.0) * 0.02).collect();
        let h: Vec<[f64; 2]> = tau
            .iter()
            .map(|&t| {
                let o = 0.3 * (TAU * 0.8 * t + 0.4).cos();
                [0.1 + o * 0.6, -0.05 + o * 0.8]
            })
            .collect();
        let w = vec![0.02; 75];
        let peaks = dominant_oscillations(&tau, &h, &w, (0.2, 4.0), 3);
        let p = peaks[0];
        assert!((p.nu - 0.8).abs() < 0.02, "{p:?}");
        assert!(
            (p.drift[0] - 0.1).abs() < 0.01 && (p.drift[1] + 0.05).abs() < 0.01,
            "{p:?}"
        );
        assert!((p.amplitude - 0.3).abs() < 0.02, "{p:?}");
    }
}
