//! Signal steps of the learner: a uniform grid without pauses, the integrated path, the
//! pattern's period, and the period-average that removes any periodic pattern.

use std::f64::consts::TAU;

/// Grid spacing of the learner (s).
pub const DT: f64 = 0.01;
/// A run of samples slower than this share of the median speed, lasting at least
/// [`PAUSE_MIN_S`], is a pause and is cut out of the clock.
const PAUSE_SPEED_SHARE: f64 = 0.1;
const PAUSE_MIN_S: f64 = 0.15;
/// Shortest period the learner looks for (s).
const MIN_PERIOD_S: f64 = 0.15;

/// Commands `h` on a uniform grid of [`DT`] from `times`, with pauses cut out.
pub fn resample_without_pauses(times: &[f64], h: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let (t0, t1) = (times[0], times[times.len() - 1]);
    let n = ((t1 - t0) / DT).floor() as usize + 1;
    let mut out = Vec::with_capacity(n);
    let mut j = 0;
    for i in 0..n {
        let t = t0 + i as f64 * DT;
        while j + 2 < times.len() && times[j + 1] <= t {
            j += 1;
        }
        let (ta, tb) = (times[j], times[j + 1]);
        let w = ((t - ta) / (tb - ta)).clamp(0.0, 1.0);
        out.push([
            h[j][0] + w * (h[j + 1][0] - h[j][0]),
            h[j][1] + w * (h[j + 1][1] - h[j][1]),
        ]);
    }
    let mut speeds: Vec<f64> = out.iter().map(|v| v[0].hypot(v[1])).collect();
    speeds.sort_by(f64::total_cmp);
    let slow = PAUSE_SPEED_SHARE * speeds[speeds.len() / 2];
    let min_run = (PAUSE_MIN_S / DT).ceil() as usize;
    let mut keep = vec![true; out.len()];
    let mut i = 0;
    while i < out.len() {
        if out[i][0].hypot(out[i][1]) >= slow {
            i += 1;
            continue;
        }
        let start = i;
        while i < out.len() && out[i][0].hypot(out[i][1]) < slow {
            i += 1;
        }
        if i - start >= min_run {
            keep[start..i].iter_mut().for_each(|k| *k = false);
        }
    }
    out.into_iter()
        .zip(keep)
        .filter_map(|(v, k)| k.then_some(v))
        .collect()
}

/// The path `p_i = ∫ h dt` on the grid (trapezoid), from the origin.
pub fn integrate(h: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p = Vec::with_capacity(h.len());
    let mut acc = [0.0; 2];
    p.push(acc);
    for w in h.windows(2) {
        acc[0] += 0.5 * DT * (w[0][0] + w[1][0]);
        acc[1] += 0.5 * DT * (w[0][1] + w[1][1]);
        p.push(acc);
    }
    p
}

/// The pattern's period (s) and the normalised autocorrelation of the command there: the lag
/// in `[MIN_PERIOD_S, duration / 3]` where the autocorrelation of `h − mean(h)` is highest,
/// or a sub-multiple of it that correlates nearly as well. `None` without any peak.
pub fn period(h: &[[f64; 2]]) -> Option<(f64, f64)> {
    let n = h.len();
    let mean = h.iter().fold([0.0; 2], |m, v| [m[0] + v[0], m[1] + v[1]]);
    let mean = [mean[0] / n as f64, mean[1] / n as f64];
    let x: Vec<[f64; 2]> = h.iter().map(|v| [v[0] - mean[0], v[1] - mean[1]]).collect();
    let max_lag = n / 3;
    let min_lag = (MIN_PERIOD_S / DT).ceil() as usize;
    if max_lag <= min_lag + 2 {
        return None;
    }
    let r = |lag: usize| -> f64 {
        let m = n - lag;
        let sum: f64 = (0..m)
            .map(|i| x[i][0] * x[i + lag][0] + x[i][1] * x[i + lag][1])
            .sum();
        sum / m as f64
    };
    let r0 = r(0);
    if r0 <= 0.0 {
        return None;
    }
    let ac: Vec<f64> = (0..=max_lag + 1).map(|l| r(l) / r0).collect();
    let peaks: Vec<usize> = (min_lag.max(1)..=max_lag)
        .filter(|&l| ac[l] > ac[l - 1] && ac[l] >= ac[l + 1])
        .collect();
    let best = *peaks.iter().max_by(|&&a, &&b| ac[a].total_cmp(&ac[b]))?;
    // A peak at a whole fraction of the best one that correlates nearly as well is the period.
    let lag = peaks
        .iter()
        .copied()
        .filter(|&l| l < best && ac[l] > 0.85 * ac[best])
        .find(|&l| {
            let ratio = best as f64 / l as f64;
            (ratio - ratio.round()).abs() < 0.08
        })
        .unwrap_or(best);
    // Parabolic refinement of the peak between grid lags.
    let (a, b, c) = (ac[lag - 1], ac[lag], ac[lag + 1]);
    let denom = a - 2.0 * b + c;
    let offset = if denom < 0.0 {
        (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some(((lag as f64 + offset) * DT, ac[lag]))
}

/// The average of `p` over one period centred on each sample, for the samples whose window
/// lies inside the record: `(first index, averages)`. Any `T`-periodic part of `p` averages
/// to its mean, so this is the underlying path (up to its curvature over one period).
pub fn period_average(p: &[[f64; 2]], period_s: f64) -> (usize, Vec<[f64; 2]>) {
    // Cumulative trapezoid integral P, read at fractional indices by linear interpolation.
    let mut cum = vec![[0.0; 2]; p.len()];
    for i in 1..p.len() {
        cum[i] = [
            cum[i - 1][0] + 0.5 * DT * (p[i - 1][0] + p[i][0]),
            cum[i - 1][1] + 0.5 * DT * (p[i - 1][1] + p[i][1]),
        ];
    }
    let at = |x: f64| -> [f64; 2] {
        let i = (x.floor() as usize).min(p.len() - 2);
        let w = x - i as f64;
        // Exact integral of the linear interpolant from i to x.
        let part = [
            DT * w * (p[i][0] + 0.5 * w * (p[i + 1][0] - p[i][0])),
            DT * w * (p[i][1] + 0.5 * w * (p[i + 1][1] - p[i][1])),
        ];
        [cum[i][0] + part[0], cum[i][1] + part[1]]
    };
    let half = 0.5 * period_s / DT;
    let first = half.ceil() as usize;
    let last = (p.len() - 1) as f64 - half;
    let mut out = Vec::new();
    let mut i = first;
    while (i as f64) <= last {
        let (a, b) = (at(i as f64 - half), at(i as f64 + half));
        out.push([(b[0] - a[0]) / period_s, (b[1] - a[1]) / period_s]);
        i += 1;
    }
    (first, out)
}

/// Heading (rad, unwrapped), speed and arc length of a path sampled every [`DT`].
pub fn tangents(c: &[[f64; 2]]) -> (Vec<f64>, Vec<f64>) {
    let n = c.len();
    let mut heading = Vec::with_capacity(n);
    let mut arc = Vec::with_capacity(n);
    let mut s = 0.0;
    let mut prev: Option<f64> = None;
    for i in 0..n {
        let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
        let d = [c[b][0] - c[a][0], c[b][1] - c[a][1]];
        let mut h = d[1].atan2(d[0]);
        if let Some(p) = prev {
            h = p + super::super::wrap_angle(h - p);
        }
        prev = Some(h);
        heading.push(h);
        if i > 0 {
            s += (c[i][0] - c[i - 1][0]).hypot(c[i][1] - c[i - 1][1]);
        }
        arc.push(s);
    }
    (heading, arc)
}

/// `cos nφ, sin nφ` for `n = 1..=order`, then the constant, as one row.
pub fn fourier_row(phi: f64, order: usize, row: &mut Vec<f64>) {
    row.clear();
    row.push(1.0);
    for n in 1..=order {
        let (s, c) = (n as f64 * phi).sin_cos();
        row.push(c);
        row.push(s);
    }
}

/// Phase of each sample for rate `f` (cycles per metre) along arc lengths `s`.
pub fn phases(arc: &[f64], f: f64) -> Vec<f64> {
    arc.iter().map(|s| TAU * f * s).collect()
}

/// Index ranges of at least `min_len` samples around which, from `period` samples before to
/// `period` after, the heading turns by less than `max_turn` and its rate of turn changes by
/// less than `max_bend` (a steady gentle arc is fine; entering or leaving a turn is not).
pub fn steady_runs(
    heading: &[f64],
    period: usize,
    (max_turn, max_bend): (f64, f64),
    min_len: usize,
) -> Vec<std::ops::Range<usize>> {
    let n = heading.len();
    let straight = |i: usize| {
        let (a, b) = (i.saturating_sub(period), (i + period).min(n - 1));
        let bend = (heading[b] - heading[i]) - (heading[i] - heading[a]);
        (heading[b] - heading[a]).abs() < max_turn && bend.abs() < max_bend
    };
    let mut runs = Vec::new();
    let mut i = 0;
    while i < n {
        if !straight(i) {
            i += 1;
            continue;
        }
        let start = i;
        while i < n && straight(i) {
            i += 1;
        }
        if i - start >= min_len.max(1) {
            runs.push(start..i);
        }
    }
    runs
}
