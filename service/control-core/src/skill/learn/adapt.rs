//! Re-fitting a learned shape's amplitude and phase period by period, as the estimator does
//! every cycle: an operator's drift in amplitude and rate is not part of the pattern.

use super::super::periodic::{Fourier, PhaseShape};

/// The shape's offset `(along, lateral)` at `φ`, for unit amplitude.
pub fn offset(shape: &Fourier, phi: f64) -> [f64; 2] {
    let (s, w) = (shape.sigma(phi)[0], shape.omega(phi)[0]);
    [s * w.cos(), s * w.sin()]
}

/// Per-sample amplitude and phase shift, interpolated between one fit per block.
#[derive(Clone, Debug)]
pub struct Local {
    /// Amplitude of each sample (m).
    pub amplitude: Vec<f64>,
    /// Phase shift of each sample (rad).
    pub shift: Vec<f64>,
}

impl Local {
    /// Sum of squared distances between the offsets and the shape so placed (m²).
    pub fn rss(&self, shape: &Fourier, phi: &[f64], d: &[[f64; 2]]) -> f64 {
        (0..d.len())
            .map(|i| {
                let m = offset(shape, phi[i] + self.shift[i]);
                let a = self.amplitude[i];
                (d[i][0] - a * m[0]).powi(2) + (d[i][1] - a * m[1]).powi(2)
            })
            .sum()
    }
}

/// Phase shifts tried, then refined by a parabola through the best three (rad).
const SHIFT_SPAN: f64 = 0.8;
const SHIFT_STEPS: usize = 33;

/// Best `(amplitude, shift, rss)` of the shape against offsets `d` at phases `phi`.
fn fit_block(shape: &Fourier, phi: &[f64], d: &[[f64; 2]]) -> (f64, f64, f64) {
    let eval = |delta: f64| -> (f64, f64) {
        let (mut dm, mut mm, mut dd) = (0.0, 0.0, 0.0);
        for (p, v) in phi.iter().zip(d) {
            let m = offset(shape, p + delta);
            dm += v[0] * m[0] + v[1] * m[1];
            mm += m[0] * m[0] + m[1] * m[1];
            dd += v[0] * v[0] + v[1] * v[1];
        }
        let a = if mm > 0.0 { dm / mm } else { 0.0 };
        (a, dd - a * dm)
    };
    let step = 2.0 * SHIFT_SPAN / (SHIFT_STEPS - 1) as f64;
    let costs: Vec<f64> = (0..SHIFT_STEPS)
        .map(|k| eval(-SHIFT_SPAN + k as f64 * step).1)
        .collect();
    let best = (0..SHIFT_STEPS)
        .min_by(|&a, &b| costs[a].total_cmp(&costs[b]))
        .unwrap_or(SHIFT_STEPS / 2);
    let mut delta = -SHIFT_SPAN + best as f64 * step;
    if best > 0 && best + 1 < SHIFT_STEPS {
        let (a, b, c) = (costs[best - 1], costs[best], costs[best + 1]);
        let denom = a - 2.0 * b + c;
        if denom > 0.0 {
            delta += step * (0.5 * (a - c) / denom).clamp(-0.5, 0.5);
        }
    }
    let (a, rss) = eval(delta);
    (a, delta, rss)
}

/// Amplitude and phase fitted over blocks of `block` samples, linearly interpolated between
/// the blocks' centres (held beyond the first and last).
pub fn per_block(shape: &Fourier, phi: &[f64], d: &[[f64; 2]], block: usize) -> Local {
    let n = d.len();
    let block = block.clamp(1, n.max(1));
    let mut centres = Vec::new();
    let mut fits = Vec::new();
    let mut start = 0;
    while start < n {
        let end = (start + block).min(n);
        // A short last block joins its predecessor's fit.
        if end - start < block / 2 && !fits.is_empty() {
            break;
        }
        let (a, delta, _) = fit_block(shape, &phi[start..end], &d[start..end]);
        centres.push(0.5 * (start + end - 1) as f64);
        fits.push((a, delta));
        start = end;
    }
    let mut local = Local {
        amplitude: Vec::with_capacity(n),
        shift: Vec::with_capacity(n),
    };
    let mut k = 0;
    for i in 0..n {
        let x = i as f64;
        while k + 1 < centres.len() && centres[k + 1] <= x {
            k += 1;
        }
        let (a, delta) = if k + 1 < centres.len() && x > centres[k] {
            let w = (x - centres[k]) / (centres[k + 1] - centres[k]);
            let (p, q) = (fits[k], fits[k + 1]);
            (p.0 + w * (q.0 - p.0), p.1 + w * (q.1 - p.1))
        } else {
            fits[k]
        };
        local.amplitude.push(a);
        local.shift.push(delta);
    }
    local
}
