//! From a Cartesian pattern `D(φ)` to the skill's polar form `Σ(φ) (cos Ω, sin Ω)`.
//!
//! Damped Gauss–Newton (Levenberg–Marquardt) on the coefficients of `Σ` and `Ω − w φ`, over a
//! uniform grid of one period, from three starts: a weave (constant `Ω` along the pattern's
//! principal axis, `w = 0`) and loops each way (`w = ±1`). A roughness penalty `λ n² c_n²` on
//! `Ω`'s harmonics keeps `Ω` smooth where `Σ` passes through zero and leaves `Ω` undetermined.

use std::f64::consts::TAU;

use nalgebra::{DMatrix, DVector};

use super::cartesian::CartesianFit;
use crate::skill::periodic::{Fourier, PhaseShape, Series};
use crate::skill::wrap_angle;

const GRID: usize = 256;
const ITERATIONS: usize = 60;
/// Roughness weight of `Ω`'s harmonics, relative to the pattern's mean square.
const ROUGHNESS: f64 = 1e-4;

struct Problem {
    phi: Vec<f64>,
    target: Vec<[f64; 2]>,
    order: usize,
    winding: i32,
    lambda: f64,
}

fn coefficients(s: &Series, order: usize) -> Vec<f64> {
    let mut v = vec![s.mean];
    for n in 0..order {
        v.push(s.cos.get(n).copied().unwrap_or(0.0));
        v.push(s.sin.get(n).copied().unwrap_or(0.0));
    }
    v
}

fn series(v: &[f64], order: usize) -> Series {
    Series {
        mean: v[0],
        cos: (0..order).map(|n| v[1 + 2 * n]).collect(),
        sin: (0..order).map(|n| v[2 + 2 * n]).collect(),
    }
}

/// The discrete Fourier series of samples on the uniform grid.
fn analyse(x: &[f64], order: usize) -> Series {
    let g = x.len() as f64;
    let mut s = Series {
        mean: x.iter().sum::<f64>() / g,
        ..Series::default()
    };
    for n in 1..=order {
        let (mut a, mut b) = (0.0, 0.0);
        for (i, &v) in x.iter().enumerate() {
            let (sn, cn) = (TAU * (n * i) as f64 / g).sin_cos();
            a += v * cn;
            b += v * sn;
        }
        s.cos.push(2.0 * a / g);
        s.sin.push(2.0 * b / g);
    }
    s
}

impl Problem {
    fn shape(&self, x: &[f64]) -> Fourier {
        let k = 2 * self.order + 1;
        Fourier {
            sigma: series(&x[..k], self.order),
            omega: series(&x[k..], self.order),
            winding: self.winding,
        }
    }

    /// Residuals (grid, then roughness) and optionally their Jacobian.
    fn residuals(&self, x: &[f64], jac: Option<&mut DMatrix<f64>>) -> DVector<f64> {
        let k = 2 * self.order + 1;
        let shape = self.shape(x);
        let mut r = DVector::zeros(2 * GRID + 2 * self.order);
        let mut jac = jac;
        for (i, (&p, t)) in self.phi.iter().zip(&self.target).enumerate() {
            let sg = shape.sigma(p)[0];
            let om = shape.omega(p)[0];
            let (so, co) = om.sin_cos();
            r[2 * i] = sg * co - t[0];
            r[2 * i + 1] = sg * so - t[1];
            if let Some(j) = jac.as_deref_mut() {
                for c in 0..k {
                    let basis = match c {
                        0 => 1.0,
                        c if c % 2 == 1 => (c.div_ceil(2) as f64 * p).cos(),
                        c => ((c / 2) as f64 * p).sin(),
                    };
                    j[(2 * i, c)] = basis * co;
                    j[(2 * i + 1, c)] = basis * so;
                    j[(2 * i, k + c)] = -sg * basis * so;
                    j[(2 * i + 1, k + c)] = sg * basis * co;
                }
            }
        }
        let w = self.lambda.sqrt();
        for n in 0..self.order {
            for part in 0..2 {
                let row = 2 * GRID + 2 * n + part;
                let c = k + 1 + 2 * n + part;
                r[row] = w * (n + 1) as f64 * x[c];
                if let Some(j) = jac.as_deref_mut() {
                    j[(row, c)] = w * (n + 1) as f64;
                }
            }
        }
        r
    }

    fn solve(&self, start: Vec<f64>) -> (f64, Vec<f64>) {
        let n = start.len();
        let mut x = start;
        let mut jac = DMatrix::zeros(2 * GRID + 2 * self.order, n);
        let mut r = self.residuals(&x, Some(&mut jac));
        let mut cost = r.norm_squared();
        let mut mu = 1e-3;
        for _ in 0..ITERATIONS {
            let jtj = jac.transpose() * &jac;
            let jtr = jac.transpose() * &r;
            let mut a = jtj.clone();
            for d in 0..n {
                a[(d, d)] += mu * (jtj[(d, d)] + 1e-12);
            }
            let Some(chol) = a.cholesky() else {
                mu *= 10.0;
                continue;
            };
            let step = chol.solve(&(-jtr));
            let trial: Vec<f64> = x.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
            let rt = self.residuals(&trial, None);
            let ct = rt.norm_squared();
            if ct < cost {
                let done = cost - ct < 1e-14 * cost.max(1e-30);
                x = trial;
                r = self.residuals(&x, Some(&mut jac));
                cost = ct;
                mu = (mu * 0.3).max(1e-9);
                if done {
                    break;
                }
            } else {
                mu *= 10.0;
                if mu > 1e8 {
                    break;
                }
            }
        }
        (cost, x)
    }
}

/// The polar shape of `order` harmonics nearest to `cart`, and its RMS distance from it (m).
pub fn to_polar(cart: &CartesianFit, order: usize) -> Option<(Fourier, f64)> {
    let phi: Vec<f64> = (0..GRID).map(|i| TAU * i as f64 / GRID as f64).collect();
    let target: Vec<[f64; 2]> = phi.iter().map(|&p| cart.at(p)).collect();
    let mean_sq = target
        .iter()
        .map(|t| t[0] * t[0] + t[1] * t[1])
        .sum::<f64>()
        / GRID as f64;
    // Principal axis of the offsets: the direction of a weave.
    let (sxx, syy, sxy) = target.iter().fold((0.0, 0.0, 0.0), |(a, b, c), t| {
        (a + t[0] * t[0], b + t[1] * t[1], c + t[0] * t[1])
    });
    let axis = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let mut best: Option<(f64, Fourier)> = None;
    for winding in [0, 1, -1] {
        // Ω's start: the axis, or the offsets' own angle less the winding (circular mean).
        let omega0 = if winding == 0 {
            axis
        } else {
            let (s, c) = phi.iter().zip(&target).fold((0.0, 0.0), |(s, c), (&p, t)| {
                let a = t[1].atan2(t[0]) - f64::from(winding) * p;
                (s + a.sin(), c + a.cos())
            });
            s.atan2(c)
        };
        let proj: Vec<f64> = phi
            .iter()
            .zip(&target)
            .map(|(&p, t)| {
                let om = omega0 + f64::from(winding) * p;
                t[0] * om.cos() + t[1] * om.sin()
            })
            .collect();
        let sigma = analyse(&proj, order);
        let omega = Series {
            mean: wrap_angle(omega0),
            ..Series::default()
        };
        let problem = Problem {
            phi: phi.clone(),
            target: target.clone(),
            order,
            winding,
            lambda: ROUGHNESS * mean_sq * GRID as f64,
        };
        let mut start = coefficients(&sigma, order);
        start.extend(coefficients(&omega, order));
        let (cost, x) = problem.solve(start);
        if best.as_ref().is_none_or(|(c, _)| cost < *c) {
            best = Some((cost, problem.shape(&x)));
        }
    }
    let (_, shape) = best?;
    let rms = (phi
        .iter()
        .zip(&target)
        .map(|(&p, t)| {
            let (sg, om) = (shape.sigma(p)[0], shape.omega(p)[0]);
            (sg * om.cos() - t[0]).powi(2) + (sg * om.sin() - t[1]).powi(2)
        })
        .sum::<f64>()
        / GRID as f64)
        .sqrt();
    Some((shape, rms))
}
