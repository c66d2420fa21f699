//! Periodic skills given by their shape over one pattern period.
//!
//! A [`PhaseShape`] is a pattern over its phase `φ`: a signed, unit-peak offset `Σ(φ)` at angle
//! `Ω(φ)` from the underlying tangent, `Σ(φ + 2π) = Σ(φ)` and `Ω(φ + 2π) = Ω(φ) + 2π w` for an
//! integer winding `w` (0 for weaves, ±1 for loops). A [`PhaseSkill`] places it on the path
//! with `ρ = (A, f, β)`:
//!
//! ```text
//! φ(s) = 2π f s + β          σ(s) = A Σ(φ(s))          ω(s) = Ω(φ(s))
//! σ' = A k Σ'   σ'' = A k² Σ''   ω' = k Ω'   ω'' = k² Ω''      k = 2π f
//! ∂σ/∂A = Σ     ∂σ/∂f = 2π s A Σ'     ∂σ/∂β = A Σ'
//! ∂σ'/∂A = k Σ'   ∂σ'/∂f = 2π A (Σ' + k s Σ'')   ∂σ'/∂β = A k Σ''    (ω likewise, without A)
//! ```
//!
//! so a learned or hand-written pattern can be rescaled in amplitude (`A`, metres of peak offset)
//! and rate (`f`, cycles per metre) by the estimator, like the built-in wave. The wave itself is
//! `Σ = sin φ, Ω = π/2`. A signed `Σ` lets a pattern pass through the path (a figure-eight,
//! a zig-zag) with a smooth `Ω`.
//!
//! [`Fourier`] is the shape a learner fits: truncated Fourier series of `Σ` and of `Ω − w φ`.
//!
//! Contract: pure; [`PhaseSkill::new`] refuses bounds that are not finite and increasing, and
//! [`Fourier::validate`] coefficients that are not finite or a shape with no amplitude.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::fmt::Debug;

use serde::{Deserialize, Serialize};

use super::{shift_phase, wrap_angle, PatternJet, SeedHint, SkillPattern, MAX_RHO};
use crate::error::{CoreError, CoreResult};

/// A pattern over its phase: `Σ, Σ', Σ''` and `Ω, Ω', Ω''` at `φ` (derivatives in `φ`).
pub trait PhaseShape: Send + Sync + Debug {
    /// `[Σ, dΣ/dφ, d²Σ/dφ²]`, with `max |Σ| = 1` over a period.
    fn sigma(&self, phi: f64) -> [f64; 3];
    /// `[Ω, dΩ/dφ, d²Ω/dφ²]`.
    fn omega(&self, phi: f64) -> [f64; 3];
}

/// Phase seeds of a cold start: a shape has no symmetry to fold the phase onto a half turn.
const PHASE_SEEDS: usize = 8;
/// Peak offsets below this (m) are no pattern.
const DEGENERATE_AMPLITUDE: f64 = 1e-3;
/// Parameter names: `A` and `f` so that simulated drift and reports treat them as the wave's.
const PARAM_NAMES: [&str; 3] = ["A", "f", "beta"];

/// A skill `ρ = (A, f, β)` made of a [`PhaseShape`]. See the module docs.
#[derive(Debug, Clone)]
pub struct PhaseSkill<S> {
    name: String,
    shape: S,
    bounds: [(f64, f64); 3],
    scales: [f64; 3],
}

impl<S: PhaseShape> PhaseSkill<S> {
    /// A skill named `name` with amplitude bounds `amplitude` (m, `0 <= lo < hi`) and rate
    /// bounds `frequency` (cycles per metre, `0 < lo < hi`); `scale` is a typical `(A, f)`.
    pub fn new(
        name: &str,
        shape: S,
        amplitude: (f64, f64),
        frequency: (f64, f64),
        scale: (f64, f64),
    ) -> CoreResult<Self> {
        if name.is_empty() {
            return Err(CoreError::InvalidConfig("a skill needs a name".into()));
        }
        let ordered = |(lo, hi): (f64, f64)| lo.is_finite() && hi.is_finite() && lo < hi;
        if !ordered(amplitude) || amplitude.0 < 0.0 {
            return Err(CoreError::InvalidConfig(format!(
                "skill `{name}`: amplitude bounds must be finite with 0 <= lo < hi, got {amplitude:?}"
            )));
        }
        if !ordered(frequency) || frequency.0 <= 0.0 {
            return Err(CoreError::InvalidConfig(format!(
                "skill `{name}`: frequency bounds must be finite with 0 < lo < hi, got {frequency:?}"
            )));
        }
        if !(scale.0 > 0.0 && scale.1 > 0.0 && scale.0.is_finite() && scale.1.is_finite()) {
            return Err(CoreError::InvalidConfig(format!(
                "skill `{name}`: scales must be positive and finite, got {scale:?}"
            )));
        }
        Ok(Self {
            name: name.to_owned(),
            shape,
            bounds: [amplitude, frequency, (-4.0 * PI, 4.0 * PI)],
            scales: [scale.0, scale.1, 1.0],
        })
    }

    /// The shape.
    pub fn shape(&self) -> &S {
        &self.shape
    }
}

impl<S: PhaseShape> SkillPattern for PhaseSkill<S> {
    fn name(&self) -> &str {
        &self.name
    }
    fn param_names(&self) -> &[&'static str] {
        &PARAM_NAMES
    }
    fn bounds(&self) -> &[(f64, f64)] {
        &self.bounds
    }
    fn scales(&self) -> &[f64] {
        &self.scales
    }
    fn eval(&self, s: f64, rho: &[f64]) -> PatternJet {
        let (a, f, beta) = (rho[0], rho[1], rho[2]);
        let k = TAU * f;
        let phi = k * s + beta;
        let [sg, sg1, sg2] = self.shape.sigma(phi);
        let [om, om1, om2] = self.shape.omega(phi);
        let mut jet = PatternJet {
            sigma: [a * sg, a * k * sg1, a * k * k * sg2],
            omega: [om, k * om1, k * k * om2],
            ..PatternJet::default()
        };
        jet.dsigma[0] = [sg, k * sg1];
        jet.dsigma[1] = [TAU * s * a * sg1, TAU * a * (sg1 + k * s * sg2)];
        jet.dsigma[2] = [a * sg1, a * k * sg2];
        jet.domega[1] = [TAU * s * om1, TAU * (om1 + k * s * om2)];
        jet.domega[2] = [om1, k * om2];
        jet
    }
    fn shift(&self, rho: &mut [f64], ds: f64) {
        shift_phase(rho, ds);
    }
    fn canonicalize(&self, rho: &mut [f64]) {
        rho[2] = wrap_angle(rho[2]);
    }
    /// Every hinted rate and half of it (a figure-eight's strongest oscillation may be its
    /// along-path one, at twice the pattern's rate), at eight phases.
    fn seeds(&self, hint: &SeedHint) -> Vec<[f64; MAX_RHO]> {
        let mut out = Vec::new();
        for &f in &hint.frequencies {
            for rate in [f, 0.5 * f] {
                for i in 0..PHASE_SEEDS {
                    let mut rho = [0.0; MAX_RHO];
                    let beta = wrap_angle(TAU * i as f64 / PHASE_SEEDS as f64);
                    rho[..3].copy_from_slice(&[hint.amplitude, rate, beta]);
                    out.push(rho);
                }
            }
        }
        out
    }
    fn is_degenerate(&self, rho: &[f64]) -> bool {
        rho[0].abs() < DEGENERATE_AMPLITUDE
    }

    fn period(&self, rho: &[f64]) -> Option<f64> {
        super::oscillation_period(rho)
    }
}

/// A truncated Fourier series `c0 + Σ_n (a_n cos nφ + b_n sin nφ)`, `n = 1..=N`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Series {
    /// `c0`.
    pub mean: f64,
    /// `a_1 … a_N`.
    pub cos: Vec<f64>,
    /// `b_1 … b_N` (as many as `cos`).
    pub sin: Vec<f64>,
}

impl Series {
    /// Value and first two derivatives in `φ`.
    pub fn eval(&self, phi: f64) -> [f64; 3] {
        let mut out = [self.mean, 0.0, 0.0];
        // cos nφ, sin nφ by the angle-addition recurrence (one sin_cos per evaluation).
        let (s1, c1) = phi.sin_cos();
        let (mut sn, mut cn) = (s1, c1);
        for (i, (&a, &b)) in self.cos.iter().zip(&self.sin).enumerate() {
            let n = (i + 1) as f64;
            out[0] += a * cn + b * sn;
            out[1] += n * (b * cn - a * sn);
            out[2] -= n * n * (a * cn + b * sn);
            (sn, cn) = (sn * c1 + cn * s1, cn * c1 - sn * s1);
        }
        out
    }

    /// Number of harmonics `N`.
    pub fn order(&self) -> usize {
        self.cos.len()
    }

    fn validate(&self, field: &str) -> CoreResult<()> {
        if self.cos.len() != self.sin.len() {
            return Err(CoreError::InvalidConfig(format!(
                "{field}: `cos` has {} coefficients and `sin` {}; they must match",
                self.cos.len(),
                self.sin.len()
            )));
        }
        if !self.mean.is_finite() {
            return Err(CoreError::InvalidConfig(format!(
                "{field}.mean is not finite"
            )));
        }
        for (part, v) in [("cos", &self.cos), ("sin", &self.sin)] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(CoreError::InvalidConfig(format!(
                    "{field}.{part}[{i}] is not finite"
                )));
            }
        }
        Ok(())
    }
}

/// Most harmonics a shape may have: enough for a zig-zag's corners to 0.5 % of its amplitude.
pub const MAX_ORDER: usize = 16;

/// A shape of truncated Fourier series: `Σ(φ) = sigma(φ)`, `Ω(φ) = winding φ + omega(φ)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fourier {
    /// `Σ`, scaled to a peak of 1 by [`Fourier::normalized`].
    pub sigma: Series,
    /// `Ω − winding φ` (rad).
    pub omega: Series,
    /// Turns of the offset about the path per period (0 for a weave).
    #[serde(default)]
    pub winding: i32,
}

impl Fourier {
    /// Checks the coefficients (`field` prefixes the names in errors): finite, at most
    /// [`MAX_ORDER`] harmonics, `|winding| <= 2`, and a pattern that is not all zero.
    pub fn validate(&self, field: &str) -> CoreResult<()> {
        self.sigma.validate(&format!("{field}.sigma"))?;
        self.omega.validate(&format!("{field}.omega"))?;
        for (part, s) in [("sigma", &self.sigma), ("omega", &self.omega)] {
            if s.order() > MAX_ORDER {
                return Err(CoreError::InvalidConfig(format!(
                    "{field}.{part}: {} harmonics, at most {MAX_ORDER}",
                    s.order()
                )));
            }
        }
        if !(-2..=2).contains(&self.winding) {
            return Err(CoreError::InvalidConfig(format!(
                "{field}.winding = {} is outside [-2, 2]",
                self.winding
            )));
        }
        if self.peak() < 1e-6 {
            return Err(CoreError::InvalidConfig(format!(
                "{field}.sigma: the pattern has zero amplitude"
            )));
        }
        Ok(())
    }

    /// Largest `|Σ|` over a period, on a fine grid.
    pub fn peak(&self) -> f64 {
        const GRID: usize = 720;
        (0..GRID)
            .map(|i| self.sigma.eval(TAU * i as f64 / GRID as f64)[0].abs())
            .fold(0.0, f64::max)
    }

    /// The same shape with `Σ` divided by its peak, and the peak.
    pub fn normalized(mut self) -> (Self, f64) {
        let peak = self.peak();
        if peak > 0.0 {
            self.sigma.mean /= peak;
            self.sigma.cos.iter_mut().for_each(|c| *c /= peak);
            self.sigma.sin.iter_mut().for_each(|c| *c /= peak);
        }
        (self, peak)
    }

    /// The built-in wave as a shape: `Σ = sin φ`, `Ω = π/2` (used to check this module
    /// against [`super::Wave`]).
    pub fn wave() -> Self {
        Self {
            sigma: Series {
                mean: 0.0,
                cos: vec![0.0],
                sin: vec![1.0],
            },
            omega: Series {
                mean: FRAC_PI_2,
                cos: vec![],
                sin: vec![],
            },
            winding: 0,
        }
    }
}

impl PhaseShape for Fourier {
    fn sigma(&self, phi: f64) -> [f64; 3] {
        self.sigma.eval(phi)
    }
    fn omega(&self, phi: f64) -> [f64; 3] {
        let [o, o1, o2] = self.omega.eval(phi);
        let w = f64::from(self.winding);
        [o + w * phi, o1 + w, o2]
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::skill::{Wave, MAX_RHO};

    /// A figure-eight: `Σ = sin φ`, `Ω = π/2 + 0.8 cos φ` (the wave with a nodding angle),
    /// and a loop with a bulge (`w = 1`).
    pub fn shapes() -> Vec<Fourier> {
        let mut eight = Fourier::wave();
        eight.omega.cos = vec![0.8];
        eight.omega.sin = vec![0.0];
        let bulge = Fourier {
            sigma: Series {
                mean: 0.8,
                cos: vec![0.1, 0.0],
                sin: vec![0.0, 0.1],
            },
            omega: Series {
                mean: 0.3,
                cos: vec![0.0, 0.2],
                sin: vec![0.1, 0.0],
            },
            winding: 1,
        };
        vec![eight, bulge]
    }

    fn skill(shape: Fourier) -> PhaseSkill<Fourier> {
        PhaseSkill::new("learned", shape, (0.0, 0.3), (0.5, 60.0), (0.04, 5.0)).unwrap()
    }

    #[test]
    fn the_wave_as_a_shape_is_the_built_in_wave() {
        let shaped = skill(Fourier::wave());
        let rho = [0.04, 7.0, 0.7];
        for s in [-0.2, -0.01, 0.0, 0.13] {
            let (a, b) = (shaped.eval(s, &rho), Wave.eval(s, &rho));
            for d in 0..3 {
                assert!((a.sigma[d] - b.sigma[d]).abs() < 1e-12);
                assert!((a.omega[d] - b.omega[d]).abs() < 1e-12);
            }
            for j in 0..3 {
                for d in 0..2 {
                    assert!((a.dsigma[j][d] - b.dsigma[j][d]).abs() < 1e-12);
                    assert!((a.domega[j][d] - b.domega[j][d]).abs() < 1e-12);
                }
            }
        }
    }

    /// Central differences in `s` and in `ρ` match the jet, for shapes with harmonics and a
    /// winding.
    #[test]
    fn shaped_derivatives_match_finite_differences() {
        let h = 1e-6;
        for shape in shapes() {
            let sk = skill(shape);
            let rho = [0.04, 6.0, 0.4];
            for s in [-0.12, 0.0, 0.07] {
                let jet = sk.eval(s, &rho);
                let (p, m) = (sk.eval(s + h, &rho), sk.eval(s - h, &rho));
                for d in 0..2 {
                    let fd_s = (p.sigma[d] - m.sigma[d]) / (2.0 * h);
                    let fd_w = (p.omega[d] - m.omega[d]) / (2.0 * h);
                    assert!((fd_s - jet.sigma[d + 1]).abs() < 1e-4 * (1.0 + fd_s.abs()));
                    assert!((fd_w - jet.omega[d + 1]).abs() < 1e-4 * (1.0 + fd_w.abs()));
                }
                for j in 0..3 {
                    let (mut rp, mut rm) = (rho, rho);
                    rp[j] += h;
                    rm[j] -= h;
                    let (p, m) = (sk.eval(s, &rp), sk.eval(s, &rm));
                    for d in 0..2 {
                        let fd_s = (p.sigma[d] - m.sigma[d]) / (2.0 * h);
                        let fd_w = (p.omega[d] - m.omega[d]) / (2.0 * h);
                        assert!((fd_s - jet.dsigma[j][d]).abs() < 1e-5 * (1.0 + fd_s.abs()));
                        assert!((fd_w - jet.domega[j][d]).abs() < 1e-5 * (1.0 + fd_w.abs()));
                    }
                }
            }
        }
    }

    #[test]
    fn shift_moves_the_pattern_along_the_path() {
        for shape in shapes() {
            let sk = skill(shape);
            let rho = [0.04, 6.0, 2.9];
            let mut shifted = rho;
            sk.shift(&mut shifted, 0.05);
            sk.canonicalize(&mut shifted);
            assert!(shifted[2].abs() <= PI);
            for s in [-0.1, 0.0, 0.07] {
                let (a, b) = (sk.eval(s + 0.05, &rho), sk.eval(s, &shifted));
                let va = (a.sigma[0] * a.omega[0].cos(), a.sigma[0] * a.omega[0].sin());
                let vb = (b.sigma[0] * b.omega[0].cos(), b.sigma[0] * b.omega[0].sin());
                assert!((va.0 - vb.0).abs() < 1e-12 && (va.1 - vb.1).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn seeds_cover_half_rates_and_eight_phases() {
        let sk = skill(Fourier::wave());
        let seeds = sk.seeds(&SeedHint {
            amplitude: 0.03,
            frequencies: vec![8.0],
        });
        assert_eq!(seeds.len(), 16);
        assert!(seeds.iter().any(|r| r[1] == 4.0));
        assert!(seeds
            .iter()
            .all(|r| r[0] == 0.03 && r[3..MAX_RHO] == [0.0; 3]));
    }

    #[test]
    fn bad_bounds_and_shapes_are_refused() {
        let f = Fourier::wave;
        assert!(PhaseSkill::new("", f(), (0.0, 0.3), (1.0, 9.0), (0.1, 1.0)).is_err());
        assert!(PhaseSkill::new("x", f(), (0.0, f64::INFINITY), (1.0, 9.0), (0.1, 1.0)).is_err());
        assert!(PhaseSkill::new("x", f(), (0.0, 0.3), (0.0, 9.0), (0.1, 1.0)).is_err());
        assert!(PhaseSkill::new("x", f(), (0.0, 0.3), (9.0, 1.0), (0.1, 1.0)).is_err());
        let mut zero = f();
        zero.sigma.sin = vec![0.0];
        assert!(zero
            .validate("shape")
            .unwrap_err()
            .to_string()
            .contains("zero amplitude"));
        let mut nan = f();
        nan.omega.cos = vec![f64::NAN];
        nan.omega.sin = vec![0.0];
        let e = nan.validate("shape").unwrap_err().to_string();
        assert!(e.contains("shape.omega.cos[0]"), "{e}");
    }
}
