//! The window on a fixed grid, so that a fit's cost does not grow with the operator's rate.
//!
//! With the grid step `Δ = 1 / grid_hz` and the window's anchor `t_c`, bin `j` holds the samples
//! with `round((t_c − t_k) / Δ) = j` (bins centred on the grid points `t_c − jΔ`, so a stream at
//! the grid's rate keeps one sample per bin despite rounding), and becomes one sample at the
//! bins' mean time and mean command:
//!
//! ```text
//! t̄_j = mean_{k ∈ j} t_k,   h̄_j = mean_{k ∈ j} h_k
//! ```
//!
//! A 500 Hz stream on the default 50 Hz grid is averaged ten to one (a 20 ms box filter, which
//! passes a 3 Hz pattern at 99.4 % of its amplitude); a 50 Hz stream is left as it is.
//!
//! Contract: the input is in increasing time order, none after `t_c` (the estimator has
//! validated it); the output is in strictly increasing time order, one sample per non-empty bin.

use super::Sample;

/// Averages `samples` onto the grid of step `dt` anchored at `t_c`, into `out`.
pub fn onto_grid(samples: &[Sample], t_c: f64, dt: f64, out: &mut Vec<Sample>) {
    out.clear();
    // (bin, Σt, Σh, n) of the bin being filled.
    let mut bin: Option<(i64, f64, [f64; 2], f64)> = None;
    let mean = |(_, t, h, n): (i64, f64, [f64; 2], f64)| Sample {
        t: t / n,
        h: [h[0] / n, h[1] / n],
    };
    for s in samples {
        let j = ((t_c - s.t) / dt).round() as i64;
        match &mut bin {
            Some((bj, t, h, n)) if *bj == j => {
                *t += s.t;
                h[0] += s.h[0];
                h[1] += s.h[1];
                *n += 1.0;
            }
            _ => {
                if let Some(b) = bin.take() {
                    out.push(mean(b));
                }
                bin = Some((j, s.t, s.h, 1.0));
            }
        }
    }
    if let Some(b) = bin {
        out.push(mean(b));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream(rate: f64, seconds: f64, t0: f64) -> Vec<Sample> {
        let n = (rate * seconds) as usize;
        (0..=n)
            .map(|k| {
                let t = t0 + k as f64 / rate;
                Sample {
                    t,
                    h: [(3.0 * t).sin(), t],
                }
            })
            .collect()
    }

    #[test]
    fn a_stream_at_the_grid_rate_is_left_as_it_is() {
        for t0 in [0.0, 12.345, 1.0e5 + 0.01] {
            let s = stream(50.0, 1.5, t0);
            let mut out = Vec::new();
            onto_grid(&s, s.last().unwrap().t, 0.02, &mut out);
            assert_eq!(out, s);
        }
    }

    #[test]
    fn a_faster_stream_is_averaged_to_one_sample_per_bin() {
        let s = stream(500.0, 1.5, 3.0);
        let t_c = s.last().unwrap().t;
        let mut out = Vec::new();
        onto_grid(&s, t_c, 0.02, &mut out);
        assert_eq!(out.len(), 76);
        assert!(out.windows(2).all(|w| w[1].t > w[0].t));
        // The newest bin holds the newest sample and those up to half a step older (5 or 6,
        // as rounding puts the one exactly half a step away).
        let newest = out.last().unwrap().t;
        assert!(
            newest <= t_c - 0.004 + 1e-9 && newest >= t_c - 0.005 - 1e-9,
            "{}",
            t_c - newest
        );
        for o in &out {
            // h[1] = t is linear: its mean is the mean time.
            assert!((o.h[1] - o.t).abs() < 1e-9);
            assert!((o.h[0] - (3.0 * o.t).sin()).abs() < 2e-3);
        }
    }

    #[test]
    fn an_empty_window_stays_empty() {
        let mut out = vec![Sample {
            t: 0.0,
            h: [0.0; 2],
        }];
        onto_grid(&[], 1.0, 0.02, &mut out);
        assert!(out.is_empty());
    }
}
