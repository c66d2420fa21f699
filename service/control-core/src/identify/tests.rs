use super::*;
use crate::estimate::synth::{Operator, Pattern, Segment};
use crate::estimate::{estimate_all, EstimatorConfig, Sample, Searches, SkillEstimator};
use crate::skill::builtin_skills;
use crate::testing::with;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const LINE: usize = 0;
const WAVE: usize = 1;
const CYCLOID: usize = 2;

fn truth_index(p: Pattern) -> usize {
    match p {
        Pattern::Line => LINE,
        Pattern::Wave => WAVE,
        Pattern::Cycloid { .. } => CYCLOID,
    }
}

/// Streams `samples` through estimation (warm after the first cycle) and identification, one
/// cycle per sample once a full window exists. Returns `(t_c, chosen, posterior)` per cycle.
fn run_stream(
    samples: &[Sample],
    est_cfg: &EstimatorConfig,
    id_cfg: IdentifierConfig,
) -> Vec<(f64, Option<usize>, Vec<f64>)> {
    let mut ests: Vec<SkillEstimator> = builtin_skills()
        .into_iter()
        .map(|s| SkillEstimator::new(s, est_cfg.clone()).unwrap())
        .collect();
    let mut id = Identifier::new(ests.len(), id_cfg).unwrap();
    let first = samples.iter().position(|s| s.t >= est_cfg.window).unwrap();
    let mut out = Vec::new();
    for end in first..samples.len() {
        let window = &samples[end.saturating_sub(100)..=end];
        let t_c = samples[end].t;
        let fits = estimate_all(
            &mut ests,
            &mut Searches::inline(usize::MAX),
            window,
            t_c,
            None,
            end == first,
        );
        let r = id.update_results(&fits, 0.02).unwrap();
        out.push((t_c, r.chosen, r.posterior));
    }
    out
}

/// Noisy single-skill streams (tremor: AR(1) with σ = 0.02 m/s and coefficient 0.8 at 50 Hz;
/// ±15 % sinusoidal drift of amplitude and frequency; bias up to 0.01 m/s per axis; amplitude
/// 0.03–0.08 m, ν 0.6–1.4 Hz, v0 0.05–0.2 m/s, |κ| ≤ 0.5 1/m): after 1.5 s of shared control
/// the chosen skill is the true one in ≥ 95 % of windows.
#[test]
fn identifies_the_true_skill_on_noisy_streams() {
    let patterns = [
        Pattern::Line,
        Pattern::Wave,
        Pattern::Cycloid { ccw: true },
        Pattern::Cycloid { ccw: false },
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (mut hits, mut total) = (0usize, 0usize);
    for pattern in patterns {
        let (mut h, mut n) = (0usize, 0usize);
        for seed in 0..8 {
            let op = Operator::random(&mut rng, pattern, true);
            let samples = op.stream(8.0, seed);
            let run = run_stream(
                &samples,
                &EstimatorConfig::default(),
                IdentifierConfig::default(),
            );
            for (t, chosen, _) in &run {
                if *t >= 3.0 {
                    n += 1;
                    h += usize::from(*chosen == Some(truth_index(pattern)));
                }
            }
        }
        println!(
            "{pattern:?}: true skill chosen in {h}/{n} = {:.1} % of windows",
            100.0 * h as f64 / n as f64
        );
        hits += h;
        total += n;
    }
    let rate = hits as f64 / total as f64;
    println!("overall: {hits}/{total} = {:.1} %", 100.0 * rate);
    assert!(rate >= 0.95, "identification rate {rate}");
}

/// A streamed wave → cycloid switch at 10 s is recognised: the chosen skill becomes the cycloid
/// and stays so to the end (6 s later). Prints the delay per seed.
#[test]
fn recognises_a_wave_to_cycloid_switch() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let t_switch = 10.0;
    let mut delays = Vec::new();
    let mut false_switches = 0;
    for seed in 0..10 {
        let mut op = Operator::random(&mut rng, Pattern::Wave, true);
        op.segments.push(Segment {
            start: t_switch,
            pattern: Pattern::Cycloid {
                ccw: rng.random_bool(0.5),
            },
            amplitude: rng.random_range(0.03..0.08),
            nu: rng.random_range(0.6..1.4),
        });
        let samples = op.stream(16.0, 100 + seed);
        let run = run_stream(
            &samples,
            &EstimatorConfig::default(),
            IdentifierConfig::default(),
        );
        // Wrong choices while the wave is settled (from 3 s until the switch).
        false_switches += run
            .iter()
            .filter(|(t, c, _)| *t >= 3.0 && *t < t_switch && *c != Some(WAVE))
            .count();
        let last_wrong = run
            .iter()
            .rposition(|(_, c, _)| *c != Some(CYCLOID))
            .map_or(0, |i| i + 1);
        let recognised_at = run.get(last_wrong).map(|r| r.0);
        match recognised_at {
            Some(t) if t >= t_switch => delays.push(t - t_switch),
            Some(t) => panic!("cycloid chosen before the switch, from {t}"),
            None => panic!("seed {seed}: switch never recognised"),
        }
    }
    let mut sorted = delays.clone();
    sorted.sort_by(f64::total_cmp);
    println!(
        "switch recognition delay (s): {:?}; median {:.2}, max {:.2}; wrong choices before the switch: {false_switches}",
        delays.iter().map(|d| (d * 100.0).round() / 100.0).collect::<Vec<_>>(),
        sorted[sorted.len() / 2],
        sorted[sorted.len() - 1]
    );
    assert!(sorted[sorted.len() - 1] < 2.0);
}

fn fit(data_cost: f64, n_theta: usize, degenerate: bool) -> SkillEstimate {
    SkillEstimate {
        theta: vec![0.0; n_theta],
        data_cost,
        reg_cost: 0.0,
        weight_sum: 1.5,
        signal_energy: 1.0,
        n_samples: 75,
        iterations: 1,
        converged: true,
        searched: false,
        degenerate,
    }
}

#[test]
fn penalty_prefers_the_simpler_skill_on_a_tie_and_hysteresis_holds() {
    let mut id = Identifier::new(3, IdentifierConfig::default()).unwrap();
    let (line, wave, cyc) = (
        fit(1e-3, 4, false),
        fit(1e-3, 7, false),
        fit(5e-2, 7, false),
    );
    let r = id
        .update(&[Some(&line), Some(&wave), Some(&cyc)], 0.02)
        .unwrap();
    assert_eq!(r.chosen, Some(LINE));
    assert!(!r.switched);
    // Wave becomes a little better: the posterior moves, the choice holds until the threshold.
    let better_wave = fit(2e-4, 7, false);
    let mut switched_at = None;
    for i in 0..200 {
        let r = id
            .update(&[Some(&line), Some(&better_wave), Some(&cyc)], 0.02)
            .unwrap();
        assert!((r.posterior.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        if r.switched {
            assert!(r.posterior[WAVE] >= IdentifierConfig::default().switch_threshold);
            switched_at = Some(i);
            break;
        }
        assert_eq!(r.chosen, Some(LINE));
    }
    assert!(switched_at.is_some_and(|i| i > 0));
}

#[test]
fn failed_fits_get_no_mass_and_degenerate_ones_lose_to_the_line_gradually() {
    let mut id = Identifier::new(3, IdentifierConfig::default()).unwrap();
    let line = fit(1e-2, 4, false);
    let wave = fit(1e-3, 7, false);
    let r = id.update(&[Some(&line), Some(&wave), None], 0.02).unwrap();
    assert_eq!(r.posterior[CYCLOID], 0.0);
    assert_eq!(r.log_evidence[CYCLOID], None);
    for _ in 0..50 {
        id.update(&[Some(&line), Some(&wave), None], 0.02).unwrap();
    }
    assert_eq!(id.chosen(), Some(WAVE));
    // The wave's fit collapses to no pattern: it fits as the line does and pays for its three
    // extra parameters. Its mass does not vanish at once; the line takes over within a second.
    let degenerate = fit(1e-2, 7, true);
    let r = id
        .update(&[Some(&line), Some(&degenerate), None], 0.02)
        .unwrap();
    assert!(r.log_evidence[WAVE].is_some());
    assert!(r.posterior[WAVE] > 0.9, "{:?}", r.posterior);
    assert_eq!(r.chosen, Some(WAVE));
    let mut line_at = None;
    for i in 1..=100 {
        let r = id
            .update(&[Some(&line), Some(&degenerate), None], 0.02)
            .unwrap();
        if r.chosen == Some(LINE) {
            line_at = Some(i);
            break;
        }
    }
    assert!(line_at.is_some_and(|i| i > 1 && i <= 50), "{line_at:?}");
    // No evidence at all: the posterior only diffuses, nothing is chosen anew.
    let mut fresh = Identifier::new(3, IdentifierConfig::default()).unwrap();
    let r = fresh.update(&[None, None, None], 0.02).unwrap();
    assert_eq!(r.chosen, None);
    assert!(r.posterior.iter().all(|p| (p - 1.0 / 3.0).abs() < 1e-12));
}

#[test]
fn bad_identifier_input_is_a_typed_error() {
    let mut id = Identifier::new(3, IdentifierConfig::default()).unwrap();
    let f = fit(1e-3, 4, false);
    assert!(matches!(
        id.update(&[Some(&f)], 0.02),
        Err(CoreError::WrongLength { .. })
    ));
    assert!(matches!(
        id.update(&[None, None, None], f64::NAN),
        Err(CoreError::OutOfRange { .. })
    ));
    assert!(matches!(
        id.update(&[None, None, None], -1.0),
        Err(CoreError::OutOfRange { .. })
    ));
    assert!(Identifier::new(0, IdentifierConfig::default()).is_err());
    for bad in [
        with(|c: &mut IdentifierConfig| c.switch_probability = 0.0),
        with(|c: &mut IdentifierConfig| c.switch_threshold = 1.0),
        with(|c: &mut IdentifierConfig| c.noise_floor = f64::NAN),
        with(|c: &mut IdentifierConfig| c.correlation_time = 0.0),
        with(|c: &mut IdentifierConfig| c.complexity_weight = -1.0),
        with(|c: &mut IdentifierConfig| c.evidence_gain = f64::INFINITY),
    ] {
        assert!(
            matches!(bad.validate(), Err(CoreError::InvalidConfig(_))),
            "{bad:?}"
        );
    }
    // Deterministic: the same inputs give the same posterior.
    let mut a = Identifier::new(3, IdentifierConfig::default()).unwrap();
    let mut b = a.clone();
    let w = fit(2e-3, 7, false);
    let ra = a.update(&[Some(&f), Some(&w), None], 0.02).unwrap();
    let rb = b.update(&[Some(&f), Some(&w), None], 0.02).unwrap();
    assert_eq!(ra, rb);
}
