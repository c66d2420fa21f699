use std::sync::Arc;

use super::*;
use crate::model::command;
use crate::skill::periodic::tests::shapes;
use crate::skill::periodic::{Fourier, PhaseSkill};
use crate::skill::{Line, SkillPattern};

const RATE_HZ: f64 = 50.0;

fn demonstration(skill: &dyn SkillPattern, rho: &[f64], seconds: f64) -> (Vec<f64>, Vec<[f64; 2]>) {
    let mut theta = vec![0.12, 0.3, 0.3, 0.0];
    theta.extend_from_slice(rho);
    let times: Vec<f64> = (0..(seconds * RATE_HZ) as usize)
        .map(|i| i as f64 / RATE_HZ)
        .collect();
    let h = times.iter().map(|&t| command(skill, &theta, t)).collect();
    (times, h)
}

fn shaped(shape: Fourier) -> PhaseSkill<Fourier> {
    PhaseSkill::new("truth", shape, (0.0, 0.3), (0.5, 60.0), (0.04, 5.0)).unwrap()
}

#[test]
fn learns_a_figure_eight_and_a_bulging_loop_from_their_commands() {
    for (i, shape) in shapes().into_iter().enumerate() {
        // The learned amplitude is the peak offset, which is A times the shape's peak.
        let peak = shape.peak();
        let truth = shaped(shape);
        let (times, h) = demonstration(&truth, &[0.04, 5.0, 0.7], 20.0);
        let file = learn("eight", &times, &h, &LearnOptions::default()).unwrap();
        let fit = file.fit.clone().unwrap();
        assert!(
            (file.frequency_per_m - 5.0).abs() < 0.05,
            "shape {i}: f = {}",
            file.frequency_per_m
        );
        assert!(
            (file.amplitude_m - 0.04 * peak).abs() < 0.002 * peak,
            "shape {i}: A = {} for {}",
            file.amplitude_m,
            0.04 * peak
        );
        assert!(fit.path_rms_m < 1e-3, "shape {i}: {fit:?}");
        assert!(fit.explained > 0.99, "shape {i}: {fit:?}");
        assert!((fit.v0_mps - 0.12).abs() < 0.005, "shape {i}: {fit:?}");
        // The file is a valid skill and reads back the same.
        let back = SkillFile::parse(&file.to_toml()).unwrap();
        assert_eq!(back.name, "eight");
        assert!(back.skill().is_ok());
    }
}

#[test]
fn pauses_are_cut_out_of_the_clock() {
    let truth = shaped(shapes().remove(0));
    let (mut times, mut h) = demonstration(&truth, &[0.04, 5.0, 0.7], 20.0);
    // Release the stick for 1.5 s in the middle: later samples resume where the motion stopped.
    let cut = times.len() / 2;
    let pause = (1.5 * RATE_HZ) as usize;
    let resumed: Vec<f64> = times[cut..].iter().map(|t| t + 1.5).collect();
    let still: Vec<f64> = (0..pause)
        .map(|k| times[cut] + k as f64 / RATE_HZ)
        .collect();
    times.truncate(cut);
    times.extend(still);
    times.extend(resumed);
    let tail = h.split_off(cut);
    h.extend(std::iter::repeat_n([0.0, 0.0], pause));
    h.extend(tail);
    let file = learn("eight", &times, &h, &LearnOptions::default()).unwrap();
    let fit = file.fit.unwrap();
    assert!(fit.path_rms_m < 1.5e-3, "{fit:?}");
    assert!((fit.duration_s - 20.0).abs() < 0.3, "{fit:?}");
}

#[test]
fn refuses_short_patternless_noisy_and_bad_demonstrations() {
    let opts = LearnOptions::default();
    let truth = shaped(shapes().remove(0));
    let (t, h) = demonstration(&truth, &[0.04, 5.0, 0.7], 3.0);
    assert!(matches!(
        learn("x", &t, &h, &opts),
        Err(LearnError::TooShort { .. })
    ));
    let (t, h) = demonstration(&Line, &[], 20.0);
    let e = learn("x", &t, &h, &opts).unwrap_err();
    assert!(matches!(e, LearnError::NotPeriodic(_)), "{e}");
    // A pattern buried in fast random jitter: deterministic pseudo-noise.
    let (t, mut h) = demonstration(&truth, &[0.01, 5.0, 0.7], 20.0);
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    for v in &mut h {
        for c in v.iter_mut() {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            *c += 0.6 * ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5);
        }
    }
    let e = learn("x", &t, &h, &opts).unwrap_err();
    assert!(
        matches!(e, LearnError::NotPeriodic(_) | LearnError::TooNoisy { .. }),
        "{e}"
    );
    let (t, mut h) = demonstration(&truth, &[0.04, 5.0, 0.7], 20.0);
    h[40][1] = f64::NAN;
    assert!(matches!(
        learn("x", &t, &h, &opts),
        Err(LearnError::Input(_))
    ));
    let mut t2 = t.clone();
    t2[50] = t2[49];
    let h2: Vec<[f64; 2]> = h.iter().map(|v| [v[0], 0.0]).collect();
    assert!(matches!(
        learn("x", &t2, &h2, &opts),
        Err(LearnError::Input(_))
    ));
    // A last sample far in the future: refused on the span, not resampled over it.
    let mut t3 = t.clone();
    *t3.last_mut().unwrap() = 1e10;
    let e = learn("x", &t3, &h2, &opts).unwrap_err();
    assert!(e.to_string().contains("demonstration span"), "{e}");
    let _ = Arc::new(truth);
}
