//! Test-only stand-in for the simulated operator: a seeded stream of joystick samples.
//!
//! The operator moves along a path of constant curvature `κ` at speed `v0` and performs, per
//! segment of time, a line, a wave (`σ = A sin φ` on the normal) or a loop (offset `r e(α + φ)`),
//! with pattern phase `φ̇ = 2π ν(t)`. Amplitude and frequency drift slowly (sinusoidally, by a
//! relative `drift`), tremor is AR(1) coloured noise, and a constant bias is added. The command
//! is the exact time derivative of that position. Minimal on purpose; the real operator model
//! lives elsewhere.

use super::Sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::TAU;

#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Pattern {
    Line,
    Wave,
    /// Loops, counter-clockwise when `ccw`.
    Cycloid {
        ccw: bool,
    },
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct Segment {
    /// Start time (s); a segment lasts until the next one starts.
    pub start: f64,
    pub pattern: Pattern,
    /// Wave amplitude or loop radius (m).
    pub amplitude: f64,
    /// Temporal pattern frequency (Hz).
    pub nu: f64,
}

#[derive(Clone, Debug)]
pub(crate) struct Operator {
    pub v0: f64,
    pub alpha0: f64,
    /// Path curvature (1/m).
    pub kappa: f64,
    pub segments: Vec<Segment>,
    /// Tremor standard deviation (m/s) and AR(1) coefficient per sample.
    pub tremor_std: f64,
    pub tremor_ar: f64,
    pub bias: [f64; 2],
    /// Relative drift of amplitude and frequency, and its period (s).
    pub drift: f64,
    pub drift_period: f64,
    /// Sample rate (Hz).
    pub rate: f64,
}

impl Operator {
    /// A random single-pattern operator in the test ranges: `v0 ∈ [0.05, 0.2]` m/s, amplitude
    /// `[0.03, 0.08]` m, `ν ∈ [0.6, 1.4]` Hz, `|κ| ≤ 0.5` 1/m, bias up to 0.01 m/s per axis.
    pub fn random(rng: &mut ChaCha8Rng, pattern: Pattern, noisy: bool) -> Self {
        let noise = if noisy { 1.0 } else { 0.0 };
        Self {
            v0: rng.random_range(0.05..0.2),
            alpha0: rng.random_range(-3.1..3.1),
            kappa: rng.random_range(-0.5..0.5),
            segments: vec![Segment {
                start: 0.0,
                pattern,
                amplitude: rng.random_range(0.03..0.08),
                nu: rng.random_range(0.6..1.4),
            }],
            tremor_std: 0.02 * noise,
            tremor_ar: 0.8,
            bias: [
                noise * rng.random_range(-0.01..0.01),
                noise * rng.random_range(-0.01..0.01),
            ],
            drift: 0.15 * noise,
            drift_period: rng.random_range(5.0..9.0),
            rate: 50.0,
        }
    }

    /// Samples over `[0, duration)`.
    pub fn stream(&self, duration: f64, seed: u64) -> Vec<Sample> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let dt = 1.0 / self.rate;
        let c_amp: f64 = rng.random_range(0.0..TAU);
        let c_nu: f64 = rng.random_range(0.0..TAU);
        let mut phase: f64 = rng.random_range(0.0..TAU);
        let mut tremor = [0.0; 2];
        let innovation = (1.0 - self.tremor_ar * self.tremor_ar).sqrt() * self.tremor_std;
        let n = (duration * self.rate).round() as usize;
        let mut out = Vec::with_capacity(n);
        for k in 0..n {
            let t = k as f64 * dt;
            let seg = self
                .segments
                .iter()
                .rev()
                .find(|s| s.start <= t)
                .unwrap_or(&self.segments[0]);
            let wd = TAU / self.drift_period;
            let drift_amp = 1.0 + self.drift * (wd * t + c_amp).sin();
            let d_drift_amp = self.drift * wd * (wd * t + c_amp).cos();
            let (amp, d_amp) = (seg.amplitude * drift_amp, seg.amplitude * d_drift_amp);
            let nu = seg.nu * (1.0 + self.drift * (0.7 * wd * t + c_nu).sin());
            let phase_rate = TAU * nu;
            let alpha = self.alpha0 + self.kappa * self.v0 * t;
            let tangent = [alpha.cos(), alpha.sin()];
            let normal = [-tangent[1], tangent[0]];
            let mut u = [self.v0 * tangent[0], self.v0 * tangent[1]];
            match seg.pattern {
                Pattern::Line => {}
                Pattern::Wave => {
                    let (s, c) = phase.sin_cos();
                    let sigma = amp * s;
                    let d_sigma = d_amp * s + amp * phase_rate * c;
                    for d in 0..2 {
                        u[d] += -sigma * self.kappa * self.v0 * tangent[d] + d_sigma * normal[d];
                    }
                }
                Pattern::Cycloid { ccw } => {
                    let w = if ccw { phase } else { -phase };
                    let w_rate = if ccw { phase_rate } else { -phase_rate };
                    let psi = alpha + w;
                    let (e, p) = ([psi.cos(), psi.sin()], [-psi.sin(), psi.cos()]);
                    for d in 0..2 {
                        u[d] += d_amp * e[d] + amp * (w_rate + self.kappa * self.v0) * p[d];
                    }
                }
            }
            for (d, tr) in tremor.iter_mut().enumerate() {
                let xi: f64 = StandardNormal.sample(&mut rng);
                *tr = self.tremor_ar * *tr + innovation * xi;
                u[d] += *tr + self.bias[d];
            }
            out.push(Sample { t, h: u });
            phase += phase_rate * dt;
        }
        out
    }
}
