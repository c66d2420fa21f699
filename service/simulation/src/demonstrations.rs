//! Patterns that are not built in, for simulated experts to demonstrate (issue 16).
//!
//! - **figure8**: Gerono's lemniscate about the path, lateral `sin φ` and along-path
//!   `½ sin 2φ`, i.e. the offset `sin φ (cos φ, 1)`. In the skill's polar form
//!   `Σ = sin φ √(1 + cos² φ)` (signed; its peak is 1, since `sin²φ (1 + cos²φ) = 1 − cos⁴φ`)
//!   and `Ω = atan2(1, cos φ)`, which stays in `(0, π)`, so the pattern passes through the
//!   path with a smooth angle.
//! - **zigzag**: a triangle wave across the path, `Σ = (2/π) asin(sin φ)`, `Ω = π/2`: straight
//!   strokes with sharp corners (welding's triangle weave).
//!
//! Both are [`PhaseShape`]s with exact derivatives (the zigzag's second derivative is zero
//! between its corners), placed on the path by [`PhaseSkill`] with `ρ = (A, f, β)`: the same
//! family a learned skill has, but analytic, so a learner is scored against the truth.
//!
//! Contract: pure.

use std::f64::consts::{FRAC_PI_2, PI};
use std::sync::Arc;

use control_core::error::{CoreError, CoreResult};
use control_core::skill::file::SkillFile;
use control_core::skill::learn::{learn, LearnOptions};
use control_core::skill::periodic::{PhaseShape, PhaseSkill};
use control_core::skill::Skill;

use crate::operator_model::{
    NoviceProfile, OperatorScript, Segment, SimOperator, SteeringRegion, STANDARD_HEADING,
    STANDARD_START, STANDARD_V0,
};

/// Peak offset the experts demonstrate at (m) and their rate (cycles per metre): a 4 cm
/// pattern every 20 cm of path, like the standard wave's 5 /m.
pub const EXPERT_AMPLITUDE_M: f64 = 0.04;
/// See [`EXPERT_AMPLITUDE_M`].
pub const EXPERT_FREQUENCY_PER_M: f64 = 5.0;
/// Names of the demonstration patterns.
pub const NAMES: [&str; 2] = ["figure8", "zigzag"];

/// Gerono's lemniscate about the path. See the module docs.
#[derive(Clone, Copy, Debug, Default)]
pub struct FigureEight;

impl PhaseShape for FigureEight {
    fn sigma(&self, phi: f64) -> [f64; 3] {
        let (sn, cs) = phi.sin_cos();
        let g = (1.0 + cs * cs).sqrt();
        let g1 = -sn * cs / g;
        let g2 = -(2.0 * phi).cos() / g - (sn * cs).powi(2) / (g * g * g);
        [sn * g, cs * g + sn * g1, -sn * g + 2.0 * cs * g1 + sn * g2]
    }
    fn omega(&self, phi: f64) -> [f64; 3] {
        let (sn, cs) = phi.sin_cos();
        let q = 1.0 + cs * cs;
        [1f64.atan2(cs), sn / q, cs * (3.0 - cs * cs) / (q * q)]
    }
}

/// A triangle wave across the path. See the module docs.
#[derive(Clone, Copy, Debug, Default)]
pub struct ZigZag;

impl PhaseShape for ZigZag {
    fn sigma(&self, phi: f64) -> [f64; 3] {
        let (sn, cs) = phi.sin_cos();
        let slope = if cs >= 0.0 { 2.0 / PI } else { -2.0 / PI };
        [(2.0 / PI) * sn.asin(), slope, 0.0]
    }
    fn omega(&self, _phi: f64) -> [f64; 3] {
        [FRAC_PI_2, 0.0, 0.0]
    }
}

/// The shape of the demonstration pattern named `name` (one of [`NAMES`]).
pub fn demonstration_shape(name: &str) -> Option<Box<dyn PhaseShape>> {
    match name {
        "figure8" => Some(Box::new(FigureEight)),
        "zigzag" => Some(Box::new(ZigZag)),
        _ => None,
    }
}

/// The demonstration pattern named `name` (one of [`NAMES`]) as a skill.
pub fn demonstration_skill(name: &str) -> Option<Skill> {
    let amplitude = (0.0, 0.3);
    let frequency = (1.0, 25.0);
    let scale = (EXPERT_AMPLITUDE_M, EXPERT_FREQUENCY_PER_M);
    let skill: Skill = match name {
        "figure8" => {
            Arc::new(PhaseSkill::new(name, FigureEight, amplitude, frequency, scale).ok()?)
        }
        "zigzag" => Arc::new(PhaseSkill::new(name, ZigZag, amplitude, frequency, scale).ok()?),
        _ => return None,
    };
    Some(skill)
}

/// A simulated expert ([`NoviceProfile::expert`]) demonstrating `skill` at
/// [`EXPERT_AMPLITUDE_M`] and [`EXPERT_FREQUENCY_PER_M`] from the standard start and heading,
/// along an arc of `curvature` (1/m; 0 is a straight line), or kept to the standard board
/// (turning at its edges, as `operator-client script` does) with `steered`.
pub fn expert_script(skill: Skill, seed: u64, curvature: f64, steered: bool) -> OperatorScript {
    let theta = vec![
        STANDARD_V0,
        STANDARD_HEADING,
        curvature,
        0.0,
        EXPERT_AMPLITUDE_M,
        EXPERT_FREQUENCY_PER_M,
        1.0,
    ];
    OperatorScript {
        segments: vec![Segment::given(0.0, skill, theta)],
        profile: NoviceProfile::expert(),
        seed,
        start: STANDARD_START,
        steering: steered.then(SteeringRegion::standard_board),
    }
}

/// Samples `(t, h)` of `script` at `rate_hz` for `seconds`, with the executed path `∫ h dt`.
pub type Demonstration = (Vec<f64>, Vec<[f64; 2]>, Vec<[f64; 2]>);

/// Runs `script` for `seconds` at `rate_hz`: times, commands and direct-control positions.
pub fn demonstrate(
    script: OperatorScript,
    seconds: f64,
    rate_hz: f64,
) -> CoreResult<Demonstration> {
    if !(seconds > 0.0 && rate_hz > 0.0 && seconds * rate_hz <= 1e7) {
        return Err(CoreError::InvalidConfig(format!(
            "a demonstration of {seconds} s at {rate_hz} Hz"
        )));
    }
    let mut op = SimOperator::new(script)?;
    let n = (seconds * rate_hz).round() as usize;
    let (mut t, mut h, mut x) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::new());
    for i in 0..n {
        let s = op.sample(i as f64 / rate_hz)?;
        t.push(s.t);
        h.push(s.h);
        x.push(s.dc_position);
    }
    Ok((t, h, x))
}

/// Seed of the expert whose demonstration [`learned`] learns from.
pub const EXPERT_SEED: u64 = 1;
/// Length of that demonstration (s) and its sample rate (Hz).
pub const DEMONSTRATION_S: f64 = 20.0;
const DEMONSTRATION_HZ: f64 = 50.0;

/// The skill file learned from a 20 s straight demonstration of pattern `name` by the simulated
/// expert ([`expert_script`], seed [`EXPERT_SEED`]), named `name`.
pub fn learned(name: &str) -> CoreResult<SkillFile> {
    let skill = demonstration_skill(name).ok_or_else(|| CoreError::Unknown {
        kind: "demonstration pattern",
        name: name.to_owned(),
    })?;
    let script = expert_script(skill, EXPERT_SEED, 0.0, false);
    let (t, h, _) = demonstrate(script, DEMONSTRATION_S, DEMONSTRATION_HZ)?;
    learn(name, &t, &h, &LearnOptions::default())
        .map_err(|e| CoreError::InvalidConfig(format!("learning {name}: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences in `φ` match both shapes' derivatives (away from the zigzag's
    /// corners), and the figure-eight's offset is Gerono's `sin φ (cos φ, 1)`.
    #[test]
    fn shapes_are_what_they_claim() {
        let h = 1e-6;
        for phi in [-2.9, -1.2, -0.4, 0.3, 0.9, 2.0, 2.8] {
            for shape in [&FigureEight as &dyn PhaseShape, &ZigZag] {
                let (s, w) = (shape.sigma(phi), shape.omega(phi));
                let (sp, sm) = (shape.sigma(phi + h), shape.sigma(phi - h));
                let (wp, wm) = (shape.omega(phi + h), shape.omega(phi - h));
                for d in 0..2 {
                    assert!(((sp[d] - sm[d]) / (2.0 * h) - s[d + 1]).abs() < 1e-6);
                    assert!(((wp[d] - wm[d]) / (2.0 * h) - w[d + 1]).abs() < 1e-6);
                }
            }
            let (s, w) = (FigureEight.sigma(phi)[0], FigureEight.omega(phi)[0]);
            let want = [phi.sin() * phi.cos(), phi.sin()];
            assert!((s * w.cos() - want[0]).abs() < 1e-12 && (s * w.sin() - want[1]).abs() < 1e-12);
        }
        assert!((ZigZag.sigma(FRAC_PI_2)[0] - 1.0).abs() < 1e-12);
        for name in NAMES {
            assert_eq!(demonstration_skill(name).unwrap().name(), name);
        }
        assert!(demonstration_skill("wave").is_none());
    }

    /// Issue 16: each pattern learned from a 20 s expert demonstration reproduces the
    /// expert's path within 2 mm RMS, with the demonstrated rate and amplitude.
    #[test]
    fn experts_demonstrations_are_learned_within_two_millimetres() {
        for name in NAMES {
            for curvature in [0.0, 2.0] {
                for seed in 1..=2 {
                    let skill = demonstration_skill(name).unwrap();
                    let (t, h, _) =
                        demonstrate(expert_script(skill, seed, curvature, false), 20.0, 50.0)
                            .unwrap();
                    let file = learn(name, &t, &h, &LearnOptions::default());
                    let file = match file {
                        Ok(f) => f,
                        Err(e) => panic!("{name} curvature {curvature} seed {seed}: {e}"),
                    };
                    let fit = file.fit.clone().unwrap();
                    eprintln!(
                        "{name} curvature {curvature} seed {seed}: rms {:.2} mm, explained {:.4}, f {:.3}, A {:.4}, order {}, fitted {:.1} s",
                        1e3 * fit.path_rms_m,
                        fit.explained,
                        file.frequency_per_m,
                        file.amplitude_m,
                        file.shape.sigma.order(),
                        fit.fitted_s
                    );
                    assert!(fit.path_rms_m <= 2e-3, "{name}: {fit:?}");
                    assert!(fit.explained > 0.99, "{name}: {fit:?}");
                    assert!((file.frequency_per_m / EXPERT_FREQUENCY_PER_M - 1.0).abs() < 0.03);
                    assert!((file.amplitude_m / EXPERT_AMPLITUDE_M - 1.0).abs() < 0.12);
                    assert!(file.skill().is_ok());
                }
            }
        }
    }

    /// Kept to the standard board, the simulated operator circles at 8–15 /m (radius 7–12 cm,
    /// about the pattern's size): there is no steady stretch to learn from, and the learner
    /// says so rather than fit the turns.
    #[test]
    fn a_demonstration_that_only_turns_is_refused() {
        use control_core::skill::learn::LearnError;
        for name in NAMES {
            let skill = demonstration_skill(name).unwrap();
            let (t, h, _) = demonstrate(expert_script(skill, 1, 0.0, true), 20.0, 50.0).unwrap();
            match learn(name, &t, &h, &LearnOptions::default()) {
                Err(LearnError::TooShort { unit, .. }) => assert!(unit.contains("steady")),
                other => panic!("{name}: {other:?}"),
            }
        }
    }
}
