//! Simulated operators through the client's script source: seeded determinism, and commands
//! that fit the intended skill within the profile's stated noise.

use control_core::model;
use operator_client::script::{ProfilePreset, ScriptConfig, ScriptSource};
use operator_client::source::CommandSource;
use simulation::operator_model::NoviceProfile;

fn config(seed: u64, profile: ProfilePreset) -> ScriptConfig {
    ScriptConfig {
        seed,
        profile,
        duration_s: Some(30.0),
        switch_s: 15.0,
        ..ScriptConfig::default()
    }
}

/// Runs a source as the stream would, waking at `wake(k)` stream seconds; returns (t, velocity).
fn run(source: &mut ScriptSource, wake: impl Fn(f64) -> f64) -> Vec<(f64, [f64; 2])> {
    let mut out = Vec::new();
    let mut now = 0.0;
    while let Some(t) = source.next_due(now) {
        out.push((t, source.command_at(t).unwrap().velocity));
        now = wake(t);
    }
    out
}

#[test]
fn same_seed_same_commands_whatever_the_wake_pattern_and_another_seed_differs() {
    let on_time = run(
        &mut ScriptSource::new(&config(7, ProfilePreset::Novice)).unwrap(),
        |t| t,
    );
    assert_eq!(on_time.len(), 30 * 50 + 1);
    let again = run(
        &mut ScriptSource::new(&config(7, ProfilePreset::Novice)).unwrap(),
        |t| t,
    );
    assert_eq!(on_time, again, "bit-identical");
    // A stream that oversleeps now and then skips grid points but agrees on the ones it sends.
    let late = run(
        &mut ScriptSource::new(&config(7, ProfilePreset::Novice)).unwrap(),
        |t| {
            if ((t * 50.0).round() as u64).is_multiple_of(7) {
                t + 0.05
            } else {
                t
            }
        },
    );
    assert!(late.len() < on_time.len());
    for (t, v) in &late {
        let k = (t * 50.0).round() as usize;
        assert_eq!(on_time[k], (*t, *v));
    }
    let other = run(
        &mut ScriptSource::new(&config(8, ProfilePreset::Novice)).unwrap(),
        |t| t,
    );
    let differing = on_time
        .iter()
        .zip(&other)
        .filter(|(a, b)| a.1 != b.1)
        .count();
    assert!(differing > on_time.len() / 2, "{differing}");
}

#[test]
fn a_clean_operator_commands_exactly_the_model_of_the_meant_skill() {
    let mut source = ScriptSource::new(&config(3, ProfilePreset::Clean)).unwrap();
    let mut now = 0.0;
    let mut meant = Vec::new();
    while let Some(t) = source.next_due(now) {
        let c = source.command_at(t).unwrap();
        let s = source.last_sample().unwrap();
        let u = model::command(s.skill.as_ref(), &s.theta, 0.0);
        assert!((c.velocity[0] - u[0]).abs() < 1e-9 && (c.velocity[1] - u[1]).abs() < 1e-9);
        assert!(c.deadman);
        meant.push((t, s.skill.name().to_string()));
        now = t;
    }
    // Wave until the switch, cycloid after it (the clean profile has no lag).
    assert!(meant.iter().all(|(t, s)| (*t < 15.0) == (s == "wave")));
}

#[test]
fn novice_commands_stay_within_the_stated_noise_of_the_intention() {
    let profile = NoviceProfile::novice();
    // Tremor and bias are the departures from the intention outside pauses:
    // E|h − intended|² = σ_n² + |b|² (saturation only clips further).
    let stated = profile.tremor_rms_mps.hypot(profile.bias_mps);
    for seed in [1, 2, 3] {
        let mut source = ScriptSource::new(&config(seed, ProfilePreset::Novice)).unwrap();
        let (mut sum_sq, mut n, mut sum_u) = (0.0, 0usize, 0.0);
        let mut now = 0.0;
        while let Some(t) = source.next_due(now) {
            let c = source.command_at(t).unwrap();
            let s = source.last_sample().unwrap();
            now = t;
            if s.pausing {
                continue;
            }
            let d = [c.velocity[0] - s.intended[0], c.velocity[1] - s.intended[1]];
            sum_sq += d[0] * d[0] + d[1] * d[1];
            sum_u += s.intended[0].hypot(s.intended[1]).powi(2);
            n += 1;
        }
        let rms = (sum_sq / n as f64).sqrt();
        let rms_u = (sum_u / n as f64).sqrt();
        // A 30 s realisation of a 0.15 s correlated process: within a factor of two.
        assert!(
            rms > 0.5 * stated && rms < 2.0 * stated,
            "seed {seed}: {rms} vs {stated}"
        );
        // The noise is a small part of the command (the skill is what is left).
        assert!(rms < 0.2 * rms_u, "seed {seed}: {rms} vs command {rms_u}");
    }
}

#[test]
fn bad_scripts_are_refused_with_a_reason() {
    let unknown = ScriptConfig {
        skills: vec!["spiral".into()],
        ..ScriptConfig::default()
    };
    assert!(ScriptSource::new(&unknown)
        .err()
        .unwrap()
        .0
        .contains("spiral"));
    let empty = ScriptConfig {
        skills: vec![],
        ..ScriptConfig::default()
    };
    assert!(ScriptSource::new(&empty).is_err());
    let no_rate = ScriptConfig {
        rate_hz: 0.0,
        ..ScriptConfig::default()
    };
    assert!(ScriptSource::new(&no_rate).is_err());
    assert!(ProfilePreset::parse("grandmaster").is_err());
}
