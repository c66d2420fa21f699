//! Linear least squares of the offsets in the path's frame on a Fourier basis in the phase, and
//! the search for the rate and order that explain them best.

use nalgebra::{DMatrix, DVector};

use super::signal::{fourier_row, phases};
use crate::skill::periodic::Series;

/// A Cartesian pattern: along-path and lateral offsets as series in `φ`.
#[derive(Clone, Debug)]
pub struct CartesianFit {
    /// Along the underlying tangent (m).
    pub along: Series,
    /// To the left of it (m).
    pub lateral: Series,
    /// Sum of squared residuals (m²).
    pub rss: f64,
}

impl CartesianFit {
    /// Offset `(along, lateral)` at `φ`.
    pub fn at(&self, phi: f64) -> [f64; 2] {
        [self.along.eval(phi)[0], self.lateral.eval(phi)[0]]
    }
}

fn series(coef: &DVector<f64>, order: usize) -> Series {
    Series {
        mean: coef[0],
        cos: (0..order).map(|n| coef[1 + 2 * n]).collect(),
        sin: (0..order).map(|n| coef[2 + 2 * n]).collect(),
    }
}

/// Best series of `order` harmonics for offsets `d` at phases `phi`.
pub fn fit(phi: &[f64], d: &[[f64; 2]], order: usize) -> Option<CartesianFit> {
    let k = 2 * order + 1;
    let mut ata = DMatrix::<f64>::zeros(k, k);
    let mut atb = DMatrix::<f64>::zeros(k, 2);
    let mut row = Vec::with_capacity(k);
    for (&p, v) in phi.iter().zip(d) {
        fourier_row(p, order, &mut row);
        for a in 0..k {
            atb[(a, 0)] += row[a] * v[0];
            atb[(a, 1)] += row[a] * v[1];
            for b in a..k {
                ata[(a, b)] += row[a] * row[b];
            }
        }
    }
    for a in 0..k {
        for b in 0..a {
            ata[(a, b)] = ata[(b, a)];
        }
        // A whisker of ridge keeps a short record's high harmonics solvable.
        ata[(a, a)] += 1e-9 * phi.len() as f64;
    }
    let sol = ata.cholesky()?.solve(&atb);
    let (cx, cy) = (sol.column(0).into_owned(), sol.column(1).into_owned());
    let mut out = CartesianFit {
        along: series(&cx, order),
        lateral: series(&cy, order),
        rss: 0.0,
    };
    out.rss = phi
        .iter()
        .zip(d)
        .map(|(&p, v)| {
            let m = out.at(p);
            (m[0] - v[0]).powi(2) + (m[1] - v[1]).powi(2)
        })
        .sum();
    Some(out)
}

/// Order used while searching the rate: enough harmonics for sharp patterns.
const SEARCH_ORDER: usize = 6;
/// The rate is searched within this relative distance of the period's estimate.
const RATE_SPAN: f64 = 0.15;
const RATE_GRID: usize = 61;

/// The rate (cycles per metre) near `f0` whose fit leaves the least residual.
pub fn refine_rate(arc: &[f64], d: &[[f64; 2]], f0: f64) -> f64 {
    let rss = |f: f64| fit(&phases(arc, f), d, SEARCH_ORDER).map_or(f64::INFINITY, |c| c.rss);
    let (lo, hi) = (f0 * (1.0 - RATE_SPAN), f0 * (1.0 + RATE_SPAN));
    let step = (hi - lo) / (RATE_GRID - 1) as f64;
    let (mut best, mut best_rss) = (f0, f64::INFINITY);
    for i in 0..RATE_GRID {
        let f = lo + i as f64 * step;
        let r = rss(f);
        if r < best_rss {
            (best, best_rss) = (f, r);
        }
    }
    // Golden section inside the best grid cell's neighbourhood.
    let (mut a, mut b) = (best - step, best + step);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
    let (mut r1, mut r2) = (rss(x1), rss(x2));
    for _ in 0..30 {
        if r1 < r2 {
            (b, x2, r2) = (x2, x1, r1);
            x1 = b - g * (b - a);
            r1 = rss(x1);
        } else {
            (a, x1, r1) = (x1, x2, r2);
            x2 = a + g * (b - a);
            r2 = rss(x2);
        }
    }
    0.5 * (a + b)
}

/// The order in `1..=max_order` with the least Bayesian information criterion, and its fit.
pub fn select_order(phi: &[f64], d: &[[f64; 2]], max_order: usize) -> Option<CartesianFit> {
    let m = 2.0 * phi.len() as f64;
    let mut best: Option<(f64, CartesianFit)> = None;
    for order in 1..=max_order {
        let Some(c) = fit(phi, d, order) else {
            continue;
        };
        let k = 2.0 * (2 * order + 1) as f64;
        let bic = m * (c.rss.max(1e-300) / m).ln() + k * m.ln();
        if best.as_ref().is_none_or(|(b, _)| bic < *b) {
            best = Some((bic, c));
        }
    }
    best.map(|(_, c)| c)
}
