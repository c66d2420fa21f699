use super::*;
use crate::model::{evaluate_path, PathEval};
use crate::skill::{Cycloid, Line, Wave};

/// Real speeds between consecutive points of the re-timed path (m/s).
fn retimed_speeds(skill: &dyn SkillPattern, theta: &[f64], v_p: f64, horizon: f64) -> Vec<f64> {
    let dt = 0.002;
    let real: Vec<f64> = (0..=(horizon / dt).round() as usize)
        .map(|k| k as f64 * dt)
        .collect();
    let (mut model, mut rate) = (Vec::new(), Vec::new());
    retime(skill, theta, v_p, &real, &mut model, &mut rate);
    let mut ev = PathEval::default();
    evaluate_path(skill, theta, [0.0, 0.0], &model, false, &mut ev);
    ev.x.windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) / dt)
        .collect()
}

fn spread(v: &[f64]) -> f64 {
    let (lo, hi) = v
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    (hi - lo) / (hi + lo) * 2.0
}

#[test]
fn a_retimed_wave_moves_at_constant_speed_straight_and_in_a_turn() {
    for phi0 in [0.0, 8.0] {
        let theta = [0.12, 0.3, phi0, 0.0, 0.04, 5.0, 0.7];
        let speeds = retimed_speeds(&Wave, &theta, 0.15, 1.0);
        assert!(
            spread(&speeds) < 2e-3,
            "φ0 {phi0}: spread {}",
            spread(&speeds)
        );
        assert!((speeds[0] - 0.15).abs() < 1e-3, "{}", speeds[0]);
        // Under the underlying law the same wave swings by a factor 1.6.
        let mut ev = PathEval::default();
        let times: Vec<f64> = (0..=500).map(|k| k as f64 * 0.002).collect();
        evaluate_path(&Wave, &theta, [0.0; 2], &times, false, &mut ev);
        let under: Vec<f64> = ev.u.iter().map(|u| u[0].hypot(u[1])).collect();
        assert!(spread(&under) > 0.3, "{}", spread(&under));
    }
}

#[test]
fn the_rates_turn_model_velocities_into_real_ones() {
    let theta = [0.1, 0.0, 3.0, 0.0, 0.03, 9.0, -1.0];
    let real = [0.0, 0.1, 0.35, 0.7];
    let (mut model, mut rate) = (Vec::new(), Vec::new());
    retime(&Cycloid, &theta, 0.2, &real, &mut model, &mut rate);
    let mut ev = PathEval::default();
    evaluate_path(&Cycloid, &theta, [0.0; 2], &model, false, &mut ev);
    for (u, r) in ev.u.iter().zip(&rate) {
        let speed = u[0].hypot(u[1]) * r;
        assert!((speed - 0.2).abs() < 1e-9, "{speed}");
    }
    assert!(model.windows(2).all(|w| w[1] > w[0]));
}

#[test]
fn the_mean_factor_is_the_patterns_length_per_metre() {
    // A wave: L̄ = (1/P) ∫ √(1 + (2π f A cos)²), by a fine midpoint rule.
    let (a, f) = (0.04, 5.0);
    let k = std::f64::consts::TAU * f;
    let n = 100_000;
    let exact = (0..n)
        .map(|i| {
            let s = (i as f64 + 0.5) / n as f64 / f;
            (1.0 + (k * a * (k * s).cos()).powi(2)).sqrt()
        })
        .sum::<f64>()
        / n as f64;
    let t = pattern_timing(&Wave, &[a, f, 0.0]).unwrap();
    assert!((t.period - 0.2).abs() < 1e-12);
    assert!(
        (t.mean_factor - exact).abs() < 1e-4 * exact,
        "{} {exact}",
        t.mean_factor
    );
    assert!(pattern_timing(&Line, &[]).is_none());
}

/// The steady lead locks the robot's phase to the operator's: as the operator's phase runs
/// through a period, the robot's position `Δ + ℓ*(Δ)` advances along the path at a constant
/// rate, and the lead has zero mean.
#[test]
fn the_steady_lead_is_phase_locked_and_has_zero_mean() {
    for (skill, rho) in [
        (&Wave as &dyn SkillPattern, [0.04, 5.0, 0.4]),
        (&Cycloid, [0.03, 8.0, -2.0]),
    ] {
        let base = pattern_timing(skill, &rho).unwrap();
        let n = 40;
        let mut leads = Vec::new();
        let mut robot = Vec::new();
        for i in 0..n {
            let delta = base.period * i as f64 / n as f64;
            let mut shifted = rho;
            skill.shift(&mut shifted, delta);
            let lead = pattern_timing(skill, &shifted).unwrap().steady_lead;
            leads.push(lead);
            robot.push(delta + lead);
        }
        let mean = leads.iter().sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 2e-3 * base.period,
            "{} mean lead {mean}",
            skill.name()
        );
        // Path length from the robot's first position to each later one, on the straight
        // pattern: L̄ times the operator's progress.
        let mut theta = vec![1.0, 0.0, 0.0, 0.0];
        theta.extend_from_slice(&rho);
        let length = |a: f64, b: f64| {
            let m = 4000;
            let h = (b - a) / m as f64;
            (0..m)
                .map(|i| {
                    let g = state_derivative(skill, &theta, a + (i as f64 + 0.5) * h);
                    g[0].hypot(g[1]) * h
                })
                .sum::<f64>()
        };
        for i in 1..n {
            let delta = base.period * i as f64 / n as f64;
            let got = length(robot[0], robot[i]);
            let want = base.mean_factor * delta;
            assert!(
                (got - want).abs() < 5e-3 * base.period,
                "{} at {i}: {got} vs {want}",
                skill.name()
            );
        }
    }
}

#[test]
fn the_lead_correction_is_bounded() {
    let t = pattern_timing(&Wave, &[0.04, 5.0, 0.0]).unwrap();
    let v = path_speed(0.1, &t, t.steady_lead);
    assert!((v - 0.1 * t.mean_factor).abs() < 1e-15);
    let behind = path_speed(0.1, &t, t.steady_lead - 10.0);
    assert!((behind / v - (1.0 + LEAD_GAIN_CAP)).abs() < 1e-12);
}

#[test]
fn without_speed_the_timing_is_the_identity() {
    let real = [0.0, 0.5, 1.0];
    let (mut model, mut rate) = (Vec::new(), Vec::new());
    retime(
        &Wave,
        &[0.0, 0.0, 0.0, 0.0, 0.04, 5.0, 0.0],
        0.1,
        &real,
        &mut model,
        &mut rate,
    );
    assert_eq!(model, real);
    assert_eq!(rate, [1.0; 3]);
    // A line at v_p = v0 is its own timing.
    retime(
        &Line,
        &[0.1, 0.2, 1.0, 0.0],
        0.1,
        &real,
        &mut model,
        &mut rate,
    );
    for (m, r) in model.iter().zip(&real) {
        assert!((m - r).abs() < 1e-12);
    }
}
