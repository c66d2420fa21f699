use std::sync::Arc;

use super::*;
use control_core::model::{self, PathEval, ALPHA, PHI0, PHI1, RHO};
use control_core::skill::{Cycloid, Line, Wave};

const RATE_HZ: f64 = 50.0;

/// Samples `op` at 50 Hz from its session start for `seconds`.
fn run(op: &mut SimOperator, seconds: f64) -> Vec<OperatorSample> {
    let t0 = op.script().session_start();
    let n = (seconds * RATE_HZ).round() as usize;
    (0..=n)
        .map(|j| op.sample(t0 + j as f64 / RATE_HZ).unwrap())
        .collect()
}

/// A script of `skill` alone, without steering.
fn unsteered(skill: Skill, seed: u64, profile: NoviceProfile) -> OperatorScript {
    OperatorScript::single(skill, seed, profile).with_steering(None)
}

/// Samples a script of `skill` alone, without steering (see [`run`]).
fn run_unsteered(
    skill: Skill,
    seed: u64,
    profile: NoviceProfile,
    seconds: f64,
) -> Vec<OperatorSample> {
    run(&mut operator(unsteered(skill, seed, profile)), seconds)
}

/// The clean profile with tremor of RMS `rms_mps` and correlation time `corr_s`.
fn trembling(rms_mps: f64, corr_s: f64) -> NoviceProfile {
    NoviceProfile {
        tremor_rms_mps: rms_mps,
        tremor_corr_s: corr_s,
        ..NoviceProfile::clean()
    }
}

/// The clean profile with pauses at `rate_hz` lasting `mean_s` on average.
fn pausing(rate_hz: f64, mean_s: f64) -> NoviceProfile {
    NoviceProfile {
        pause_rate_hz: rate_hz,
        pause_mean_s: mean_s,
        ..NoviceProfile::clean()
    }
}

fn operator(script: OperatorScript) -> SimOperator {
    SimOperator::new(script).unwrap()
}

fn rms(xs: impl Iterator<Item = [f64; 2]>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for x in xs {
        sum += x[0] * x[0] + x[1] * x[1];
        n += 1;
    }
    (sum / n as f64).sqrt()
}

fn diff(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// How far `p` lies outside the standard board (negative: inside).
fn outside_board(p: [f64; 2]) -> f64 {
    (p[0].abs() - 0.3).max(p[1].abs() - 0.2)
}

fn same(a: &OperatorSample, b: &OperatorSample) -> bool {
    let bits = |x: [f64; 2]| [x[0].to_bits(), x[1].to_bits()];
    a.t.to_bits() == b.t.to_bits()
        && bits(a.h) == bits(b.h)
        && bits(a.intended) == bits(b.intended)
        && bits(a.dc_position) == bits(b.dc_position)
        && bits(a.intended_position) == bits(b.intended_position)
        && a.theta
            .iter()
            .map(|x| x.to_bits())
            .eq(b.theta.iter().map(|x| x.to_bits()))
        && a.segment == b.segment
        && a.pausing == b.pausing
}

#[test]
fn same_seed_gives_the_same_stream_and_other_seeds_differ() {
    let script =
        |seed| OperatorScript::wave_then_cycloid(DEFAULT_SWITCH_S, seed, NoviceProfile::poor());
    let a = run(&mut operator(script(7)), 40.0);
    let b = run(&mut operator(script(7)), 40.0);
    assert!(a.iter().zip(&b).all(|(x, y)| same(x, y)));
    let c = run(&mut operator(script(8)), 40.0);
    let differing = a.iter().zip(&c).filter(|(x, y)| x.h != y.h).count();
    assert!(
        differing as f64 > 0.95 * a.len() as f64,
        "{differing} of {}",
        a.len()
    );
}

/// A sample depends on its time only: extra, repeated and irregular requests in between do not
/// change the samples at the common times.
#[test]
fn samples_do_not_depend_on_the_call_pattern() {
    let script = OperatorScript::wave_then_cycloid(10.0, 3, NoviceProfile::poor());
    let regular = run(&mut operator(script.clone()), 30.0);
    let mut op = operator(script);
    let mut extra = 0.0137;
    for s in &regular {
        while extra < s.t {
            op.sample(extra).unwrap();
            extra += 0.0137 + 0.011 * (extra * 7.3).sin().abs();
        }
        let again = op.sample(s.t).unwrap();
        assert!(same(s, &again), "at t = {}", s.t);
        assert!(same(s, &op.sample(s.t).unwrap()), "repeat at t = {}", s.t);
    }
}

/// Without noise, lag or steering the commands are exactly the model's, segment by segment, and
/// the intended position is the model's path.
#[test]
fn a_clean_operator_commands_the_model() {
    let wave: Skill = Arc::new(Wave);
    let cycloid: Skill = Arc::new(Cycloid);
    let th_wave = vec![0.12, 0.3, 2.0, -1.5, 0.05, 5.0, 2.0];
    let th_cycloid = vec![0.1, -1.0, 0.5, 0.0, 0.04, -8.0, 0.5];
    let script = OperatorScript {
        segments: vec![
            Segment::given(1.0, wave.clone(), th_wave.clone()),
            Segment::given(6.0, cycloid.clone(), th_cycloid.clone()),
        ],
        profile: NoviceProfile::clean(),
        seed: 1,
        start: [0.1, -0.1],
        steering: None,
    };
    let samples = run(&mut operator(script), 9.0);
    let mut path = PathEval::default();
    let times: Vec<f64> = samples
        .iter()
        .filter(|s| s.t < 6.0)
        .map(|s| s.t - 1.0)
        .collect();
    model::evaluate_path(&Wave, &th_wave, [0.1, -0.1], &times, false, &mut path);
    for (j, s) in samples.iter().enumerate() {
        let (skill, theta, t_seg, seg) = if s.t < 6.0 {
            (&wave, &th_wave, 1.0, 0)
        } else {
            (&cycloid, &th_cycloid, 6.0, 1)
        };
        let u = model::command(skill.as_ref(), theta, s.t - t_seg);
        assert!(s.h == s.intended && !s.pausing);
        assert_eq!(s.segment, seg);
        assert!(
            (u[0] - s.h[0]).abs() < 1e-9 && (u[1] - s.h[1]).abs() < 1e-9,
            "t = {}: {u:?} vs {:?}",
            s.t,
            s.h
        );
        if s.t < 6.0 {
            let x = path.x[j];
            assert!((x[0] - s.intended_position[0]).abs() < 1e-9);
            assert!((x[1] - s.intended_position[1]).abs() < 1e-9);
            // The trapezoid on the 2 ms grid stays within a few µm of it.
            assert!(
                (x[0] - s.dc_position[0]).abs() < 2e-5,
                "{x:?} {:?}",
                s.dc_position
            );
        }
        // The ground truth θ describes the command at t.
        let g = model::command(s.skill.as_ref(), &s.theta, 0.0);
        assert_eq!(g, s.intended);
    }
}

/// The lag delays the whole script, including its switches; before the first segment's start
/// the operator is already moving (the first segment extends back).
#[test]
fn lag_delays_commands_and_switches() {
    let lag = 0.3;
    let profile = NoviceProfile {
        lag_s: lag,
        ..NoviceProfile::clean()
    };
    let mut script = OperatorScript::wave_then_cycloid(5.0, 2, profile).with_steering(None);
    script.segments[1].path = PathStart::Given;
    let mut op = operator(script.clone());
    assert_eq!(op.command_switch_times(), vec![5.0 + lag]);
    for s in run(&mut op, 8.0) {
        let (seg, t_seg) = if s.t < 5.0 + lag { (0, 0.0) } else { (1, 5.0) };
        let skill = &script.segments[seg].skill;
        let u = model::command(
            skill.as_ref(),
            &script.segments[seg].theta,
            s.t - lag - t_seg,
        );
        assert_eq!(s.segment, seg, "t = {}", s.t);
        assert!(
            (u[0] - s.h[0]).abs() < 1e-9 && (u[1] - s.h[1]).abs() < 1e-9,
            "t = {}",
            s.t
        );
    }
}

/// At a continuing switch the heading carries over, the commanded position is continuous, and
/// the underlying path's point moves as little as the new pattern allows.
#[test]
fn switches_continue_the_path() {
    for profile in [NoviceProfile::clean(), NoviceProfile::novice()] {
        for seed in 0..4 {
            let mut op = operator(OperatorScript::wave_then_cycloid(
                DEFAULT_SWITCH_S,
                seed,
                profile,
            ));
            let t_switch = op.command_switch_times()[0];
            run(&mut op, t_switch - 0.1);
            let before = op.sample(t_switch - 1e-9).unwrap();
            let after = op.sample(t_switch).unwrap();
            assert_eq!(
                (before.skill.name(), after.skill.name()),
                ("wave", "cycloid")
            );
            let turn = model::heading(&before.theta, 0.0).0 - after.theta[ALPHA];
            assert!(control_core::skill::wrap_angle(turn).abs() < 1e-6, "{turn}");
            // Curvature carries over too (up to one tick of steering).
            assert!((after.theta[PHI0] - before.theta[PHI0]).abs() < 0.2);
            assert!((after.theta[PHI1] - before.theta[PHI1]).abs() < 0.2);
            let jump = diff(after.intended_position, before.intended_position);
            assert!(jump[0].abs() < 1e-6 && jump[1].abs() < 1e-6);
            // The wave's offset magnitude before, the cycloid's (its radius) after.
            let wave_offset = diff(before.intended_position, before.path_position);
            let wave_offset = wave_offset[0].hypot(wave_offset[1]);
            let radius = after.theta[RHO];
            let moved = diff(after.path_position, before.path_position);
            let moved = moved[0].hypot(moved[1]);
            assert!(
                moved <= (radius - wave_offset).abs() + 1e-3,
                "path point moved {moved} for offsets {wave_offset} → {radius}"
            );
        }
    }
}

/// The tremor is an OU process with the profile's RMS and correlation time.
#[test]
fn tremor_has_the_stated_rms_and_correlation_time() {
    let samples = run_unsteered(Arc::new(Wave), 11, trembling(0.015, 0.15), 400.0);
    let noise: Vec<[f64; 2]> = samples.iter().map(|s| diff(s.h, s.intended)).collect();
    let measured = rms(noise.iter().copied());
    assert!(
        (measured / 0.015 - 1.0).abs() < 0.08,
        "tremor RMS {measured}"
    );
    // Autocorrelation at one correlation time (7.5 samples: interpolate 7 and 8) ≈ e^-1.
    let corr_at = |lag: usize| {
        let (mut num, mut den) = (0.0, 0.0);
        for j in 0..noise.len() - lag {
            num += noise[j][0] * noise[j + lag][0] + noise[j][1] * noise[j + lag][1];
            den += noise[j][0] * noise[j][0] + noise[j][1] * noise[j][1];
        }
        num / den
    };
    let rho = 0.5 * (corr_at(7) + corr_at(8));
    assert!(
        (rho - (-1.0f64).exp()).abs() < 0.06,
        "correlation at τ_n: {rho}"
    );
}

/// Each preset's commands fit the intended skill within its stated noise: RMS(h − intended)
/// is the RMS of tremor and bias (pauses left out), and the expert is within a few mm/s of the
/// script's own model command.
#[test]
fn presets_fit_the_intended_skill_within_their_noise() {
    for (profile, tolerance) in [
        (NoviceProfile::expert(), 0.15),
        (NoviceProfile::novice(), 0.12),
        (NoviceProfile::poor(), 0.12),
    ] {
        let expected = profile.tremor_rms_mps.hypot(profile.bias_mps);
        let mut measured = Vec::new();
        for seed in 0..4 {
            let script = OperatorScript::wave_then_cycloid(DEFAULT_SWITCH_S, seed, profile);
            let samples = run(&mut operator(script), 120.0);
            let active = samples.iter().filter(|s| !s.pausing);
            measured.push(rms(active.map(|s| diff(s.h, s.intended))));
        }
        for m in &measured {
            assert!(
                (m / expected - 1.0).abs() < tolerance,
                "{profile:?}: RMS(h − intended) {measured:?}, expected {expected}"
            );
        }
    }
    // Without drift (which moves the intention itself, and with frequency drift the phase), the
    // expert's commands stay within a few mm/s of the script's own model command.
    let steady_expert = NoviceProfile {
        amplitude_drift: 0.0,
        frequency_drift: 0.0,
        ..NoviceProfile::expert()
    };
    let script = unsteered(Arc::new(Wave), 5, steady_expert);
    let theta = script.segments[0].theta.clone();
    let lag = script.profile.lag_s;
    let samples = run(&mut operator(script), 60.0);
    let err = rms(samples
        .iter()
        .map(|s| diff(s.h, model::command(&Wave, &theta, s.t - lag))));
    assert!(err < 0.003, "expert vs the model command: {err} m/s");
}

/// Over 120 s the direct-control point of the steering operator stays on the 0.6 × 0.4 m
/// board: expert and novice always, poor within a few centimetres.
#[test]
fn steering_keeps_the_direct_control_point_on_the_board() {
    for (profile, allowed) in [
        (NoviceProfile::expert(), 0.0),
        (NoviceProfile::novice(), 0.0),
        (NoviceProfile::poor(), 0.06),
    ] {
        for seed in 100..106 {
            let script = OperatorScript::wave_then_cycloid(DEFAULT_SWITCH_S, seed, profile);
            let samples = run(&mut operator(script), 120.0);
            let worst = samples
                .iter()
                .map(|s| outside_board(s.dc_position))
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(
                worst <= allowed,
                "{profile:?} seed {seed}: {worst} m outside"
            );
        }
    }
}

/// Without steering a scripted straight path runs into the boundary.
#[test]
fn an_unsteered_path_runs_straight_off_the_board() {
    let script = OperatorScript::straight_line(4, NoviceProfile::novice());
    let heading = script.segments[0].theta[ALPHA];
    let samples = run(&mut operator(script), 10.0);
    assert!(samples
        .iter()
        .all(|s| s.theta[ALPHA] == control_core::skill::wrap_angle(heading)));
    let last = samples.last().unwrap();
    assert!(last.dc_position[0] < -0.5, "{:?}", last.dc_position);
    assert!(last.path_position[1].abs() < 1e-12);
}

/// Pauses start at the configured rate (per second of commanding), last the configured mean
/// (plus the re-grab ramp), and release the stick completely.
#[test]
fn pauses_occur_at_the_configured_rate() {
    let samples = run_unsteered(Arc::new(Line), 21, pausing(0.1, 1.0), 3000.0);
    let (mut starts, mut paused, mut released) = (0usize, 0usize, 0usize);
    for w in samples.windows(2) {
        if w[1].pausing && !w[0].pausing {
            starts += 1;
        }
        if w[1].pausing {
            paused += 1;
            if w[1].h == [0.0, 0.0] {
                released += 1;
            }
        }
    }
    let paused_s = paused as f64 / RATE_HZ;
    let commanding_s = 3000.0 - paused_s;
    let rate = starts as f64 / commanding_s;
    let mean = paused_s / starts as f64;
    assert!(
        (rate / 0.1 - 1.0).abs() < 0.2,
        "rate {rate} Hz from {starts} pauses"
    );
    assert!(
        (mean / (1.0 + PAUSE_RAMP_S) - 1.0).abs() < 0.1,
        "mean pause {mean} s"
    );
    // All but the two ramps of each pause has the stick fully released.
    let released_s = released as f64 / RATE_HZ;
    assert!(released_s > paused_s - starts as f64 * 2.5 * PAUSE_RAMP_S);
}

/// A pause stops the pattern where it is: afterwards the direct-control point is still on the
/// intended path.
#[test]
fn a_pause_stops_the_pattern_and_it_resumes_from_there() {
    let samples = run_unsteered(Arc::new(Cycloid), 9, pausing(0.2, 1.5), 60.0);
    assert!(samples.iter().any(|s| s.pausing));
    for s in &samples {
        let gap = diff(s.dc_position, s.intended_position);
        assert!(gap[0].hypot(gap[1]) < 1e-3, "t = {}: {gap:?}", s.t);
    }
}

/// Switching one behaviour on leaves the others' realisations alone (one stream each): with
/// tremor in both, adding a bias shifts every command by exactly the bias.
#[test]
fn behaviours_have_independent_streams() {
    let tremor = trembling(0.02, 0.1);
    let biased = NoviceProfile {
        bias_mps: 0.01,
        ..tremor
    };
    let script = |p| unsteered(Arc::new(Wave), 13, p);
    let a = run(&mut operator(script(tremor)), 20.0);
    let mut op_b = operator(script(biased));
    let bias = op_b.bias();
    assert!((bias[0].hypot(bias[1]) - 0.01).abs() < 1e-15);
    let b = run(&mut op_b, 20.0);
    for (x, y) in a.iter().zip(&b) {
        let d = diff(y.h, x.h);
        assert!((d[0] - bias[0]).abs() < 1e-12 && (d[1] - bias[1]).abs() < 1e-12);
    }
}

/// Amplitude and frequency drift wander within their bounds and do move.
#[test]
fn drift_is_bounded_and_relative() {
    let profile = NoviceProfile {
        amplitude_drift: 0.15,
        frequency_drift: 0.10,
        drift_time_s: 10.0,
        ..NoviceProfile::clean()
    };
    let script = unsteered(Arc::new(Wave), 17, profile);
    let base = script.segments[0].theta.clone();
    let samples = run(&mut operator(script), 300.0);
    let (mut a_lo, mut a_hi, mut f_lo, mut f_hi) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in &samples {
        let (a, f) = (s.theta[RHO] / base[RHO], s.theta[RHO + 1] / base[RHO + 1]);
        (a_lo, a_hi, f_lo, f_hi) = (a_lo.min(a), a_hi.max(a), f_lo.min(f), f_hi.max(f));
    }
    assert!(
        a_lo >= 0.85 - 1e-12 && a_hi <= 1.15 + 1e-12,
        "{a_lo} {a_hi}"
    );
    assert!(
        f_lo >= 0.90 - 1e-12 && f_hi <= 1.10 + 1e-12,
        "{f_lo} {f_hi}"
    );
    assert!(
        a_hi - a_lo > 0.15 && f_hi - f_lo > 0.1,
        "{a_lo} {a_hi} {f_lo} {f_hi}"
    );
}

/// Each axis saturates at the joystick's maximum, and the cycloid reaches it.
#[test]
fn the_joystick_saturates_per_axis() {
    let profile = NoviceProfile {
        max_speed_mps: 0.3,
        ..NoviceProfile::clean()
    };
    let script = OperatorScript::single(Arc::new(Cycloid), 1, profile);
    let samples = run(&mut operator(script), 20.0);
    let peak = samples
        .iter()
        .map(|s| s.h[0].abs().max(s.h[1].abs()))
        .fold(0.0, f64::max);
    assert_eq!(peak, 0.3);
    assert!(samples.iter().any(|s| s.intended[0].abs() > 0.35));
}

#[test]
fn bad_scripts_are_typed_errors() {
    let good = OperatorScript::wave_then_cycloid(DEFAULT_SWITCH_S, 0, NoviceProfile::novice());
    assert!(good.validate().is_ok());
    let check = |script: OperatorScript, expected: fn(&CoreError) -> bool| {
        let err = script.validate().unwrap_err();
        assert!(expected(&err), "{err:?}");
        assert_eq!(SimOperator::new(script).unwrap_err(), err);
    };
    let mut s = good.clone();
    s.segments.clear();
    check(s, |e| matches!(e, CoreError::TooFewSamples { .. }));
    let mut s = good.clone();
    s.segments[1].start_s = -1.0;
    check(s, |e| {
        matches!(e, CoreError::NotIncreasing { index: 1, .. })
    });
    let mut s = good.clone();
    s.segments[1].start_s = s.segments[0].start_s;
    check(s, |e| {
        matches!(e, CoreError::NotIncreasing { index: 1, .. })
    });
    let mut s = good.clone();
    s.segments[0].start_s = f64::NAN;
    check(s, |e| matches!(e, CoreError::NonFinite { .. }));
    let mut s = good.clone();
    s.segments[0].theta[RHO] = f64::INFINITY;
    check(s, |e| matches!(e, CoreError::NonFinite { .. }));
    let mut s = good.clone();
    s.segments[1].theta.pop();
    check(s, |e| {
        matches!(
            e,
            CoreError::WrongLength {
                expected: 7,
                got: 6,
                ..
            }
        )
    });
    let mut s = good.clone();
    s.segments[0].theta[0] = -0.1;
    check(s, |e| matches!(e, CoreError::OutOfRange { .. }));
    let mut s = good.clone();
    s.profile.tremor_rms_mps = -0.01;
    check(s, |e| matches!(e, CoreError::OutOfRange { .. }));
    let mut s = good.clone();
    s.profile.tremor_corr_s = 0.0;
    check(s, |e| matches!(e, CoreError::OutOfRange { .. }));
    let mut s = good.clone();
    s.profile.lag_s = 5.0;
    check(s, |e| matches!(e, CoreError::OutOfRange { .. }));
    let mut s = good.clone();
    s.profile.pause_mean_s = 0.0;
    check(s, |e| matches!(e, CoreError::OutOfRange { .. }));
    let mut s = good.clone();
    s.start = [0.0, f64::NAN];
    check(s, |e| matches!(e, CoreError::NonFinite { .. }));
    let mut s = good.clone();
    s.steering = Some(SteeringRegion::new([0.3, -0.2], [0.3, 0.2]));
    check(s, |e| matches!(e, CoreError::InvalidConfig(_)));
    let mut s = good.clone();
    s.steering = Some(SteeringRegion {
        band_m: 0.0,
        ..SteeringRegion::standard_board()
    });
    check(s, |e| matches!(e, CoreError::OutOfRange { .. }));
    let err = Segment::named(0.0, "spiral", vec![0.1, 0.0, 0.0, 0.0], PathStart::Given);
    assert!(matches!(err, Err(CoreError::Unknown { kind: "skill", .. })));
    let seg = Segment::named(0.0, "line", vec![0.1, 0.0, 0.0, 0.0], PathStart::Given).unwrap();
    assert_eq!(seg.skill.name(), "line");
}

/// Repeated times, long jumps, tick-aligned and sub-tick times all work; times that go back, are
/// not finite or fall outside the session are refused.
#[test]
fn weird_but_valid_times_do_not_panic() {
    let script = OperatorScript::wave_then_cycloid(DEFAULT_SWITCH_S, 5, NoviceProfile::poor());
    let mut op = operator(script);
    let a = op.sample(0.0).unwrap();
    assert!(same(&a, &op.sample(0.0).unwrap()));
    for t in [
        1e-12,
        2e-12,
        TICK_S,
        TICK_S + 1e-15,
        3.0 * TICK_S,
        20.25,
        20.25,
    ] {
        let s = op.sample(t).unwrap();
        assert!(s.h.iter().chain(&s.dc_position).all(|x| x.is_finite()));
    }
    let far = op.sample(3600.0).unwrap();
    assert!(far
        .h
        .iter()
        .chain(&far.dc_position)
        .chain(&far.theta)
        .all(|x| x.is_finite()));
    assert_eq!(far.skill.name(), "cycloid");
    assert!(
        outside_board(far.dc_position) < 0.1,
        "{:?}",
        far.dc_position
    );
    assert!(matches!(
        op.sample(3599.0),
        Err(CoreError::NotIncreasing { .. })
    ));
    assert!(matches!(
        op.sample(f64::NAN),
        Err(CoreError::NonFinite { .. })
    ));
    assert!(matches!(
        op.sample(MAX_SESSION_S + 1.0),
        Err(CoreError::OutOfRange { .. })
    ));
    // The refused calls did not disturb the operator.
    assert!(op.sample(3600.5).is_ok());
    let mut late = operator(OperatorScript {
        segments: vec![Segment::given(
            100.0,
            Arc::new(Line),
            vec![0.1, 0.0, 0.0, 0.0],
        )],
        ..OperatorScript::straight_line(0, NoviceProfile::clean())
    });
    assert!(matches!(
        late.sample(99.0),
        Err(CoreError::OutOfRange { .. })
    ));
    assert_eq!(late.sample(101.0).unwrap().h, [0.1, 0.0]);
}
