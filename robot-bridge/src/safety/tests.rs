use super::*;

const T: f64 = 0.002;

fn filter(q: Joints) -> SafetyFilter {
    SafetyFilter::new(SafetyConfig::default(), q).unwrap()
}

/// Runs `n` cycles and checks the per-cycle limits (position, velocity, acceleration, jerk);
/// returns the positions.
#[allow(clippy::needless_range_loop)] // joint-wise checks read several arrays
fn run(f: &mut SafetyFilter, n: usize, demand: impl Fn(usize) -> Demand) -> Vec<Joints> {
    let c = *f.config();
    let mut out = vec![f.q()];
    let (mut v_prev, mut a_prev) = (f.v(), f.a());
    for k in 0..n {
        let s = f.step(&demand(k));
        for j in 0..N_JOINTS {
            let v = (s.q[j] - out.last().unwrap()[j]) / T;
            let a = (v - v_prev[j]) / T;
            assert!(s.q[j].abs() <= c.bound(j) + 1e-12, "position, joint {j}");
            assert!(v.abs() <= c.limits.vel[j] * (1.0 + 1e-9), "velocity");
            assert!(a.abs() <= c.limits.acc[j] * (1.0 + 1e-6), "acc");
            assert!(
                (a - a_prev[j]).abs() / T <= c.jerk[j] * (1.0 + 1e-4) + 1e-3,
                "jerk, cycle {k}, joint {j}: {}",
                (a - a_prev[j]) / T
            );
            a_prev[j] = a;
        }
        v_prev = s.v;
        out.push(s.q);
    }
    out
}

fn plan(k: usize) -> Demand {
    let t = (k + 1) as f64 * T;
    Demand::Track {
        q: [0.3 * (t * 1.5).sin(); N_JOINTS],
        qd: [0.45 * (t * 1.5).cos(); N_JOINTS],
    }
}

#[test]
fn the_default_jerk_is_the_acceleration_over_the_ramp_time() {
    let c = SafetyConfig::default();
    for j in 0..N_JOINTS {
        assert!((c.jerk[j] * DEFAULT_JERK_RAMP_S - c.limits.acc[j]).abs() < 1e-9);
    }
    assert!((c.jerk[0] - 2094.395).abs() < 1e-3, "{}", c.jerk[0]);
    assert!((c.jerk[6] - 7679.45).abs() < 1e-2, "{}", c.jerk[6]);
}

#[test]
fn a_smooth_plan_is_followed_exactly() {
    let mut f = filter([0.0; N_JOINTS]);
    // Starts at rest while the plan moves: after a short join, it is on the plan.
    let q = run(&mut f, 2000, plan);
    for (k, qk) in q.iter().enumerate().skip(400) {
        let t = k as f64 * T;
        assert!((qk[0] - 0.3 * (t * 1.5).sin()).abs() < 1e-9, "cycle {k}");
    }
}

#[test]
fn a_far_target_is_joined_without_overshoot() {
    let mut f = filter([0.0; N_JOINTS]);
    let goal = [1.0; N_JOINTS];
    let q = run(&mut f, 3000, |_| Demand::Track {
        q: goal,
        qd: [0.0; N_JOINTS],
    });
    let peak = q.iter().map(|x| x[0]).fold(f64::MIN, f64::max);
    assert!(peak <= 1.0 + 1e-9, "overshoot {peak}");
    for j in 0..N_JOINTS {
        assert!((q.last().unwrap()[j] - 1.0).abs() < 1e-9);
    }
}

#[test]
fn a_jumping_plan_is_joined_within_the_limits() {
    // Tracking, then the plan jumps by 0.3 rad and goes on moving.
    let mut f = filter([0.0; N_JOINTS]);
    run(&mut f, 1000, plan);
    let q = run(&mut f, 2000, |k| match plan(k + 1000) {
        Demand::Track { q, qd } => Demand::Track {
            q: q.map(|x| x + 0.3),
            qd,
        },
        d => d,
    });
    let t = 3000.0 * T;
    let last = q.last().unwrap()[0];
    assert!((last - 0.3 - 0.3 * (t * 1.5).sin()).abs() < 1e-6, "{last}");
}

#[test]
fn brakes_before_the_limit_and_stops_on_the_bound() {
    // Rush towards a target beyond the limit at full speed.
    let mut f = filter([0.0; N_JOINTS]);
    let q = run(&mut f, 5000, |_| Demand::Track {
        q: [10.0; N_JOINTS],
        qd: [10.0; N_JOINTS],
    });
    let c = SafetyConfig::default();
    for j in 0..N_JOINTS {
        assert!((q.last().unwrap()[j] - c.bound(j)).abs() < 1e-9);
    }
    assert!(f.v().iter().all(|v| v.abs() < 1e-9));
}

#[test]
fn the_active_bound_is_named() {
    // Follow a plan that runs past the position limit faster than the velocity limit: first the
    // jerk bound, then the velocity bound, then the braking distance to the position bound
    // decide.
    let mut f = filter([0.0; N_JOINTS]);
    let steps: Vec<SafetyStep> = (0..5000)
        .map(|k| {
            let t = (k + 1) as f64 * T;
            f.step(&Demand::Track {
                q: [3.0 * t; N_JOINTS],
                qd: [3.0; N_JOINTS],
            })
        })
        .collect();
    let first = |p: fn(&SafetyStep) -> bool| steps.iter().position(p).unwrap_or(usize::MAX);
    let jerk = first(|s| s.jerk_limited);
    let vel = first(|s| s.velocity_limited);
    let brk = first(|s| s.braking_limited);
    assert_eq!(jerk, 0);
    assert!(
        jerk < vel && vel < brk && brk < steps.len(),
        "{jerk} {vel} {brk}"
    );
    assert!(steps.last().unwrap().clamped_target);
    // A demand to accelerate beyond the limit meets the acceleration bound.
    let mut f = filter([0.0; N_JOINTS]);
    let hit = (0..100).any(|k| {
        let t = (k + 1) as f64 * T;
        f.step(&Demand::Track {
            q: [50.0 * t * t; N_JOINTS],
            qd: [100.0 * t; N_JOINTS],
        })
        .acceleration_limited
    });
    assert!(hit);
}

#[test]
fn stop_decelerates_at_the_stop_fraction_ramped_at_the_jerk_limit_and_holds() {
    let mut f = filter([0.0; N_JOINTS]);
    run(&mut f, 600, |k| Demand::Track {
        q: [(k + 1) as f64 * T; N_JOINTS],
        qd: [1.0; N_JOINTS],
    });
    let v0 = f.v()[0];
    assert!((v0 - 1.0).abs() < 1e-6, "{v0}");
    let c = SafetyConfig::default();
    let cycles = run(&mut f, 2000, |_| Demand::Stop)
        .windows(2)
        .take_while(|w| w[1][0] != w[0][0])
        .count();
    let a_stop = c.stop_fraction * c.limits.acc[0];
    let expected = (v0 / a_stop + a_stop / c.jerk[0]) / T;
    assert!(
        (cycles as f64 - expected).abs() <= 2.0,
        "{cycles} vs {expected}"
    );
    let s = f.step(&Demand::Stop);
    assert!(s.at_rest);
}

#[test]
fn switching_between_track_and_stop_keeps_the_jerk_limit() {
    let mut f = filter([0.0; N_JOINTS]);
    // Alternate every 37 cycles between a fast plan and a stop.
    run(&mut f, 3000, |k| {
        if (k / 37) % 2 == 0 {
            plan(k)
        } else {
            Demand::Stop
        }
    });
}

#[test]
fn non_finite_demands_stop_and_are_reported() {
    let mut f = filter([0.1; N_JOINTS]);
    let mut q = [0.5; N_JOINTS];
    q[3] = f64::NAN;
    let s = f.step(&Demand::Track {
        q,
        qd: [0.0; N_JOINTS],
    });
    assert!(s.rejected_non_finite && s.at_rest);
    assert_eq!(s.q, [0.1; N_JOINTS]);
    assert!(f.reset([f64::INFINITY; N_JOINTS]).is_err());
    assert_eq!(f.q(), [0.1; N_JOINTS]);
}

#[test]
fn a_start_outside_the_bound_only_moves_inwards() {
    let c = SafetyConfig::default();
    let mut start = [0.0; N_JOINTS];
    start[1] = c.limits.pos[1] - 0.1 * c.position_margin;
    let mut f = filter(start);
    for _ in 0..100 {
        let s = f.step(&Demand::Track {
            q: [2.0; N_JOINTS],
            qd: [0.0; N_JOINTS],
        });
        assert!(s.q[1] <= start[1]);
    }
}

#[test]
fn bad_configurations_are_refused() {
    let mut jerk = SafetyConfig::default().jerk;
    jerk[2] = 0.0;
    for c in [
        SafetyConfig {
            cycle_time: 0.0,
            ..SafetyConfig::default()
        },
        SafetyConfig {
            stop_fraction: f64::NAN,
            ..SafetyConfig::default()
        },
        SafetyConfig {
            position_margin: -1.0,
            ..SafetyConfig::default()
        },
        SafetyConfig {
            jerk,
            ..SafetyConfig::default()
        },
        SafetyConfig {
            tracking_time_constant_s: f64::INFINITY,
            ..SafetyConfig::default()
        },
    ] {
        assert!(SafetyFilter::new(c, [0.0; N_JOINTS]).is_err());
    }
}
