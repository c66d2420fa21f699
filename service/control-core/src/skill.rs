//! Skills: the motion patterns an operator can perform, as data.
//!
//! A skill `S(s; ρ) = σ(s; ρ) R(ω(s; ρ))` is an offset of magnitude `σ` at angle `ω` from the
//! underlying trajectory's tangent (method §1). The solvers never look inside a skill: they ask a
//! [`SkillPattern`] for `σ, ω`, their first two derivatives in `s`, and the derivatives of
//! `σ, σ', ω, ω'` with respect to the skill's own parameters `ρ`. Adding a skill (a figure-eight,
//! a triangle weave) means implementing this trait; no solver changes.
//!
//! Built in (Table I as reconstructed in method §1), with `f` in cycles per metre of path:
//!
//! | skill   | ρ          | σ(s)                | ω(s)         |
//! |---------|------------|---------------------|--------------|
//! | line    | —          | 0                   | 0            |
//! | wave    | (A, f, β)  | `A sin(2π f s + β)` | `π/2`        |
//! | cycloid | (r, f, β)  | `r`                 | `2π f s + β` |
//!
//! Symmetries are removed by [`SkillPattern::canonicalize`]: amplitudes are kept non-negative
//! (`(A, β) ≡ (−A, β + π)`), phases wrapped to `(−π, π]`. The wave keeps `f > 0`
//! (`(f, β) ≡ (−f, π − β)`). The cycloid's `f` is signed on purpose: its sign is the looping
//! direction (counter-clockwise for `f > 0`), which is a real property of the motion.

pub mod file;
pub mod learn;
pub mod periodic;

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::fmt::Debug;
use std::sync::Arc;

/// Largest number of skill parameters `ρ` a skill may have.
pub const MAX_RHO: usize = 6;

/// `σ, ω` and their derivatives at one `s`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PatternJet {
    /// `σ, dσ/ds, d²σ/ds²`.
    pub sigma: [f64; 3],
    /// `ω, dω/ds, d²ω/ds²`.
    pub omega: [f64; 3],
    /// `∂σ/∂ρ_j, ∂σ'/∂ρ_j` for `j < n_params`.
    pub dsigma: [[f64; 2]; MAX_RHO],
    /// `∂ω/∂ρ_j, ∂ω'/∂ρ_j` for `j < n_params`.
    pub domega: [[f64; 2]; MAX_RHO],
}

/// Rough statistics of an operator window, for seeding a cold-start fit.
#[derive(Clone, Debug, PartialEq)]
pub struct SeedHint {
    /// Lateral amplitude of the motion (m), e.g. from the spread of the integrated path.
    pub amplitude: f64,
    /// Candidate spatial frequencies (cycles per metre of underlying path), best first.
    pub frequencies: Vec<f64>,
}

/// A motion pattern around the underlying trajectory. See the module docs.
pub trait SkillPattern: Send + Sync + Debug {
    /// Unique name, as used in configuration and status (`"wave"`).
    fn name(&self) -> &str;
    /// Names of the parameters `ρ`, in order; its length is the skill's `m`.
    fn param_names(&self) -> &[&'static str];
    /// Number of skill parameters `m <= MAX_RHO`.
    fn n_params(&self) -> usize {
        self.param_names().len()
    }
    /// Box bounds for each `ρ_j`, used by estimation and optimisation.
    fn bounds(&self) -> &[(f64, f64)];
    /// Typical magnitude of each `ρ_j`, for scaling regularisers and trust regions.
    fn scales(&self) -> &[f64];
    /// Evaluates the pattern at `s`. `rho.len() == n_params()`.
    fn eval(&self, s: f64, rho: &[f64]) -> PatternJet;
    /// Re-zeroes `s`: afterwards the pattern at `s` equals the old pattern at `s + ds`.
    fn shift(&self, rho: &mut [f64], ds: f64);
    /// Maps `rho` to the canonical representative of its symmetry class.
    fn canonicalize(&self, rho: &mut [f64]);
    /// Starting points for a cold-start fit.
    fn seeds(&self, hint: &SeedHint) -> Vec<[f64; MAX_RHO]>;
    /// Whether the pattern, with these parameters, is (nearly) the same motion as no pattern
    /// (reported with each fit, [`crate::estimate::SkillEstimate::degenerate`]).
    fn is_degenerate(&self, rho: &[f64]) -> bool;

    /// The pattern's period along the path (m of `s`), if it repeats: the velocity profile
    /// ([`crate::profile`]) averages the path speed over one. `None` (the default) for patterns
    /// that do not repeat, such as the line.
    fn period(&self, _rho: &[f64]) -> Option<f64> {
        None
    }
}

/// [`SkillPattern::period`] of an oscillation `ρ = (amplitude, f, phase, …)`: `1 / |f|`.
pub(crate) fn oscillation_period(rho: &[f64]) -> Option<f64> {
    let f = rho.get(1)?.abs();
    (f.is_finite() && f > 1e-9).then(|| 1.0 / f)
}

/// A shared handle to a skill.
pub type Skill = Arc<dyn SkillPattern>;

/// Wraps an angle to `(−π, π]`.
pub fn wrap_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let mut w = a.rem_euclid(TAU);
    if w > PI {
        w -= TAU;
    }
    w
}

const PHASE_SEEDS: [f64; 4] = [0.0, FRAC_PI_2, PI, -FRAC_PI_2];
/// Patterns with an amplitude below this (m) are the line skill in disguise.
const DEGENERATE_AMPLITUDE: f64 = 1e-3;

/// [`SkillPattern::shift`] of an oscillation `ρ = (amplitude, f, phase, …)` whose phase is
/// `2π f s + phase`: the phase advances by `2π f Δs`.
fn shift_phase(rho: &mut [f64], ds: f64) {
    rho[2] += TAU * rho[1] * ds;
}

/// [`SkillPattern::canonicalize`] of an oscillation `ρ = (amplitude, f, phase, …)`: a negative
/// amplitude is the positive one half a turn later, and the phase is wrapped.
fn canonicalize_amplitude_phase(rho: &mut [f64]) {
    if rho[0] < 0.0 {
        rho[0] = -rho[0];
        rho[2] += PI;
    }
    rho[2] = wrap_angle(rho[2]);
}

/// No pattern: the robot follows the underlying trajectory.
#[derive(Debug, Clone, Copy, Default)]
pub struct Line;

impl SkillPattern for Line {
    fn name(&self) -> &str {
        "line"
    }
    fn param_names(&self) -> &[&'static str] {
        &[]
    }
    fn bounds(&self) -> &[(f64, f64)] {
        &[]
    }
    fn scales(&self) -> &[f64] {
        &[]
    }
    fn eval(&self, _s: f64, _rho: &[f64]) -> PatternJet {
        PatternJet::default()
    }
    fn shift(&self, _rho: &mut [f64], _ds: f64) {}
    fn canonicalize(&self, _rho: &mut [f64]) {}
    fn seeds(&self, _hint: &SeedHint) -> Vec<[f64; MAX_RHO]> {
        vec![[0.0; MAX_RHO]]
    }
    fn is_degenerate(&self, _rho: &[f64]) -> bool {
        false
    }
}

/// Seeds `(A, sign·f, β)` of a three-parameter skill: the hint's amplitude, each hinted
/// frequency with each of `signs`, and each of [`PHASE_SEEDS`], in that order.
fn amplitude_frequency_phase_seeds(hint: &SeedHint, signs: &[f64]) -> Vec<[f64; MAX_RHO]> {
    let mut out = Vec::new();
    for &f in &hint.frequencies {
        for &sign in signs {
            for &beta in &PHASE_SEEDS {
                let mut rho = [0.0; MAX_RHO];
                rho[..3].copy_from_slice(&[hint.amplitude, sign * f, beta]);
                out.push(rho);
            }
        }
    }
    out
}

/// Side-to-side weave: `σ = A sin(2π f s + β)`, `ω = π/2`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Wave;

impl SkillPattern for Wave {
    fn name(&self) -> &str {
        "wave"
    }
    fn param_names(&self) -> &[&'static str] {
        &["A", "f", "beta"]
    }
    fn bounds(&self) -> &[(f64, f64)] {
        &[(-0.3, 0.3), (0.5, 60.0), (-4.0 * PI, 4.0 * PI)]
    }
    fn scales(&self) -> &[f64] {
        &[0.05, 5.0, 1.0]
    }
    fn eval(&self, s: f64, rho: &[f64]) -> PatternJet {
        let (a, f, beta) = (rho[0], rho[1], rho[2]);
        let k = TAU * f;
        let (sn, cs) = (k * s + beta).sin_cos();
        let mut jet = PatternJet {
            sigma: [a * sn, a * k * cs, -a * k * k * sn],
            omega: [FRAC_PI_2, 0.0, 0.0],
            ..PatternJet::default()
        };
        jet.dsigma[0] = [sn, k * cs];
        jet.dsigma[1] = [a * cs * TAU * s, TAU * a * (cs - k * s * sn)];
        jet.dsigma[2] = [a * cs, -a * k * sn];
        jet
    }
    fn shift(&self, rho: &mut [f64], ds: f64) {
        shift_phase(rho, ds);
    }
    fn canonicalize(&self, rho: &mut [f64]) {
        canonicalize_amplitude_phase(rho);
    }
    fn seeds(&self, hint: &SeedHint) -> Vec<[f64; MAX_RHO]> {
        amplitude_frequency_phase_seeds(hint, &[1.0])
    }
    fn is_degenerate(&self, rho: &[f64]) -> bool {
        rho[0].abs() < DEGENERATE_AMPLITUDE
    }

    fn period(&self, rho: &[f64]) -> Option<f64> {
        oscillation_period(rho)
    }
}

/// Loops around the path: `σ = r`, `ω = 2π f s + β` (counter-clockwise for `f > 0`).
#[derive(Debug, Clone, Copy, Default)]
pub struct Cycloid;

impl SkillPattern for Cycloid {
    fn name(&self) -> &str {
        "cycloid"
    }
    fn param_names(&self) -> &[&'static str] {
        &["r", "f", "beta"]
    }
    fn bounds(&self) -> &[(f64, f64)] {
        &[(-0.3, 0.3), (-60.0, 60.0), (-4.0 * PI, 4.0 * PI)]
    }
    fn scales(&self) -> &[f64] {
        &[0.05, 5.0, 1.0]
    }
    fn eval(&self, s: f64, rho: &[f64]) -> PatternJet {
        let (r, f, beta) = (rho[0], rho[1], rho[2]);
        let mut jet = PatternJet {
            sigma: [r, 0.0, 0.0],
            omega: [TAU * f * s + beta, TAU * f, 0.0],
            ..PatternJet::default()
        };
        jet.dsigma[0] = [1.0, 0.0];
        jet.domega[1] = [TAU * s, TAU];
        jet.domega[2] = [1.0, 0.0];
        jet
    }
    fn shift(&self, rho: &mut [f64], ds: f64) {
        shift_phase(rho, ds);
    }
    fn canonicalize(&self, rho: &mut [f64]) {
        canonicalize_amplitude_phase(rho);
    }
    fn seeds(&self, hint: &SeedHint) -> Vec<[f64; MAX_RHO]> {
        // Loops either way round.
        amplitude_frequency_phase_seeds(hint, &[1.0, -1.0])
    }
    fn is_degenerate(&self, rho: &[f64]) -> bool {
        rho[0].abs() < DEGENERATE_AMPLITUDE || rho[1].abs() < 0.1
    }

    fn period(&self, rho: &[f64]) -> Option<f64> {
        oscillation_period(rho)
    }
}

/// The built-in skills, in a fixed order: line, wave, cycloid.
pub fn builtin_skills() -> Vec<Skill> {
    vec![Arc::new(Line), Arc::new(Wave), Arc::new(Cycloid)]
}

/// Looks up a built-in skill by name.
pub fn builtin_skill(name: &str) -> Option<Skill> {
    builtin_skills().into_iter().find(|s| s.name() == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of σ, σ', ω, ω' in s and in ρ match the jet.
    #[test]
    fn pattern_derivatives_match_finite_differences() {
        let h = 1e-6;
        for skill in builtin_skills() {
            let m = skill.n_params();
            let rho: Vec<f64> = [0.04, 7.0, 0.7][..m].to_vec();
            for &s in &[-0.12, -0.03, 0.0, 0.05, 0.2] {
                let jet = skill.eval(s, &rho);
                let jp = skill.eval(s + h, &rho);
                let jm = skill.eval(s - h, &rho);
                for d in 0..2 {
                    let fd_sigma = (jp.sigma[d] - jm.sigma[d]) / (2.0 * h);
                    let fd_omega = (jp.omega[d] - jm.omega[d]) / (2.0 * h);
                    assert!(
                        (fd_sigma - jet.sigma[d + 1]).abs() < 1e-5,
                        "{}",
                        skill.name()
                    );
                    assert!(
                        (fd_omega - jet.omega[d + 1]).abs() < 1e-5,
                        "{}",
                        skill.name()
                    );
                }
                for j in 0..m {
                    let mut rp = rho.clone();
                    let mut rm = rho.clone();
                    rp[j] += h;
                    rm[j] -= h;
                    let (p, q) = (skill.eval(s, &rp), skill.eval(s, &rm));
                    for d in 0..2 {
                        let fd_s = (p.sigma[d] - q.sigma[d]) / (2.0 * h);
                        let fd_w = (p.omega[d] - q.omega[d]) / (2.0 * h);
                        assert!((fd_s - jet.dsigma[j][d]).abs() < 1e-5);
                        assert!((fd_w - jet.domega[j][d]).abs() < 1e-5);
                    }
                }
            }
        }
    }

    #[test]
    fn shift_and_canonicalize_preserve_the_motion() {
        for skill in builtin_skills() {
            let m = skill.n_params();
            let rho: Vec<f64> = [-0.04, 7.0, 2.9][..m].to_vec();
            let ds = 0.013;
            let mut shifted = rho.clone();
            skill.shift(&mut shifted, ds);
            skill.canonicalize(&mut shifted);
            for &s in &[-0.1, 0.0, 0.07] {
                let a = skill.eval(s + ds, &rho);
                let b = skill.eval(s, &shifted);
                // Same offset vector σ·(cos ω, sin ω) up to rounding.
                let va = (a.sigma[0] * a.omega[0].cos(), a.sigma[0] * a.omega[0].sin());
                let vb = (b.sigma[0] * b.omega[0].cos(), b.sigma[0] * b.omega[0].sin());
                assert!((va.0 - vb.0).abs() < 1e-12 && (va.1 - vb.1).abs() < 1e-12);
            }
            if m > 0 {
                assert!(shifted[0] >= 0.0 && shifted[2].abs() <= PI);
            }
        }
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-10.0, -PI, -1.0, 0.0, PI, 3.5, 100.0] {
            let w = wrap_angle(a);
            assert!(w > -PI - 1e-12 && w <= PI + 1e-12);
            assert!(((a - w) / TAU - ((a - w) / TAU).round()).abs() < 1e-9);
        }
    }
}
