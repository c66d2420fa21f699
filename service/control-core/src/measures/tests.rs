use super::*;
use crate::model::command;
use crate::skill::{wrap_angle, Cycloid, Wave};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn trial(
    skill: &dyn SkillPattern,
    theta: &[f64],
    x0: [f64; 2],
    secs: f64,
) -> (Vec<f64>, Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let times: Vec<f64> = (0..(secs * 50.0) as usize)
        .map(|k| 3.0 + k as f64 * 0.02)
        .collect();
    let tau: Vec<f64> = times.iter().map(|t| t - times[0]).collect();
    let mut ev = PathEval::default();
    evaluate_path(skill, theta, x0, &tau, false, &mut ev);
    let h = tau.iter().map(|&t| command(skill, theta, t)).collect();
    (times, h, ev.x)
}

#[test]
fn noiseless_trials_fit_exactly_and_recover_the_pattern() {
    for (skill, theta) in [
        (
            &Wave as &dyn SkillPattern,
            vec![0.1, 0.6, 0.0, 0.0, 0.05, 9.0, 1.0],
        ),
        (
            &Cycloid as &dyn SkillPattern,
            vec![0.08, -2.0, 0.0, 0.0, 0.04, -11.0, -2.5],
        ),
    ] {
        let (times, h, x) = trial(skill, &theta, [0.3, -0.1], 20.0);
        let fh = fit_measure_h(skill, &times, &h, &MeasureConfig::default()).unwrap();
        let fx = fit_measure_x(skill, &times, &x, &MeasureConfig::default()).unwrap();
        println!(
            "{}: F_h = {:.2e}, F_x = {:.2e}",
            skill.name(),
            fh.value,
            fx.value
        );
        for f in [&fh, &fx] {
            assert!(f.value < 1e-12, "{f:?}");
            assert!((f.theta[V0] - theta[V0]).abs() < 1e-6);
            assert!((f.theta[5] - theta[5]).abs() < 1e-5);
            assert!(wrap_angle(f.theta[6] - theta[6]).abs() < 1e-5);
            assert!((f.duration - 19.98).abs() < 1e-9);
        }
        let s = fx.start.unwrap();
        assert!((s[0] - 0.3).abs() < 1e-6 && (s[1] + 0.1).abs() < 1e-6);
    }
}

/// A polish from near the truth of a noiseless trial ends at the truth; starts of the wrong
/// size or with a NaN are refused.
#[test]
fn a_polish_from_near_the_truth_finds_it_and_bad_starts_are_refused() {
    let theta = vec![0.2, 1.8, 0.0, 0.0, 0.047, 6.5, -0.8];
    let (times, _, x) = trial(&Cycloid, &theta, [0.1, 0.0], 12.0);
    let cfg = MeasureConfig::default();
    let mut near = theta.clone();
    near[4] *= 1.1;
    near[5] *= 0.98;
    let f = polish_measure_x(&Cycloid, &times, &x, &cfg, &near, [0.105, -0.003]).unwrap();
    assert!(f.value < 1e-12, "{f:?}");
    assert!((f.theta[4] - theta[4]).abs() < 1e-6, "{f:?}");
    let s = f.start.unwrap();
    assert!((s[0] - 0.1).abs() < 1e-6 && s[1].abs() < 1e-6);
    assert!(polish_measure_x(&Cycloid, &times, &x, &cfg, &theta[..5], [0.1, 0.0]).is_err());
    let mut nan = theta.clone();
    nan[4] = f64::NAN;
    assert!(polish_measure_x(&Cycloid, &times, &x, &cfg, &nan, [0.1, 0.0]).is_err());
}

/// With white noise of σ per axis at 50 Hz, `F_h ≈ 2σ² · 50` (the residual is the noise), and
/// the wrong skill scores worse.
#[test]
fn noisy_trial_measures_the_noise_and_ranks_skills() {
    let theta = vec![0.1, 0.6, 0.0, 0.0, 0.05, 9.0, 1.0];
    let (times, mut h, _) = trial(&Wave, &theta, [0.0, 0.0], 30.0);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let noise = Normal::new(0.0, 0.02).unwrap();
    for v in &mut h {
        v[0] += noise.sample(&mut rng);
        v[1] += noise.sample(&mut rng);
    }
    let cfg = MeasureConfig::default();
    let fh = fit_measure_h(&Wave, &times, &h, &cfg).unwrap();
    let expected = 2.0 * 0.02f64.powi(2) * 50.0;
    println!(
        "noisy wave: F_h = {:.4} (noise alone {:.4})",
        fh.value, expected
    );
    assert!((fh.value / expected - 1.0).abs() < 0.1, "{fh:?}");
    let wrong = fit_measure_h(&Cycloid, &times, &h, &cfg).unwrap();
    assert!(wrong.value > 5.0 * fh.value, "{wrong:?}");
}

#[test]
fn bad_trials_are_typed_errors() {
    let cfg = MeasureConfig::default();
    let t = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5];
    let h = [[0.1, 0.0]; 6];
    assert!(matches!(
        fit_measure_h(&Wave, &t, &h[..5], &cfg),
        Err(CoreError::WrongLength { .. })
    ));
    assert!(matches!(
        fit_measure_x(&Wave, &t[..3], &h[..3], &cfg),
        Err(CoreError::TooFewSamples { .. })
    ));
    let mut bad = h;
    bad[2][0] = f64::NAN;
    assert!(matches!(
        fit_measure_h(&Wave, &t, &bad, &cfg),
        Err(CoreError::NonFinite { .. })
    ));
    let back = [0.0, 0.1, 0.1, 0.3, 0.4, 0.5];
    assert!(matches!(
        fit_measure_x(&Wave, &back, &h, &cfg),
        Err(CoreError::NotIncreasing { index: 2, .. })
    ));
    let bad_cfg = MeasureConfig {
        max_starts: 0,
        ..Default::default()
    };
    assert!(matches!(
        fit_measure_h(&Wave, &t, &h, &bad_cfg),
        Err(CoreError::InvalidConfig(_))
    ));
    // A constant command is a valid (if boring) trial.
    assert!(fit_measure_h(&Wave, &t, &h, &cfg).is_ok());
}
