//! Tests of the MPC state machine on noiseless streamed operators.

use super::*;
use crate::constraints::Board;
use crate::profile::VelocityProfile;
use crate::skill::{builtin_skills, Cycloid, SkillPattern, Wave};

const DT: f64 = 0.02;

/// The operator's intended command at absolute time `t` for a skill started at `t = 0`.
fn operator(skill: &dyn SkillPattern, theta: &[f64], t: f64) -> Sample {
    Sample {
        t,
        h: model::command(skill, theta, t),
    }
}

fn wave_theta() -> Vec<f64> {
    vec![0.12, 0.0, 0.0, 0.0, 0.05, 6.0, 0.5]
}

fn controller(cfg: MpcConfig) -> MpcController {
    MpcController::new(builtin_skills(), cfg, [0.0, 0.0], 0.0).unwrap()
}

/// A controller in direct control from the first sample.
fn direct_controller() -> MpcController {
    controller(MpcConfig {
        assist: Assist::Direct,
        warmup: Some(Assist::Direct),
        ..MpcConfig::default()
    })
}

fn env_free() -> Environment {
    Environment::unconstrained()
}

/// Runs `cycles` cycles of 20 ms; `sample_at(k)` gives cycle k's new sample (or none).
fn run(
    mpc: &mut MpcController,
    env: &Environment,
    cycles: usize,
    mut sample_at: impl FnMut(usize) -> Option<Sample>,
    mut check: impl FnMut(usize, &MpcOutput, &MpcOutput),
) -> Vec<Sample> {
    let mut samples = Vec::new();
    for k in 0..cycles {
        if let Some(s) = sample_at(k) {
            samples.push(s);
        }
        let before = mpc.last().clone();
        let input = MpcInput {
            now: k as f64 * DT,
            samples: &samples,
            enabled: true,
            hold: false,
            env,
            commit_until: None,
        };
        let out = mpc.step(&input, &mut ()).unwrap().clone();
        check(k, &before, &out);
    }
    samples
}

/// The plan always starts where the previous one was at its start time.
fn assert_continuous(before: &MpcOutput, out: &MpcOutput) {
    let (p, _) = before.sample(out.t_c);
    let d = (p[0] - out.positions[0][0]).hypot(p[1] - out.positions[0][1]);
    assert!(d < 1e-9, "position jumped by {d} m at t = {}", out.t_c);
}

#[test]
fn starts_in_hold_then_warms_up_then_shares_and_recognises_the_wave() {
    let mut mpc = controller(MpcConfig::default());
    let (wave, th) = (Wave, wave_theta());
    let mut modes = Vec::new();
    run(
        &mut mpc,
        &env_free(),
        200,
        |k| (k >= 5).then(|| operator(&wave, &th, k as f64 * DT)),
        |k, before, out| {
            assert_continuous(before, out);
            if k < 5 {
                assert_eq!(out.hold_reason, Some(HoldReason::NoInput));
            }
            modes.push(out.mode);
        },
    );
    let first_shared = modes.iter().position(|m| *m == Mode::Shared).unwrap();
    // 1.5 s window after the first sample at cycle 5.
    assert!((79..=82).contains(&first_shared), "{first_shared}");
    assert!(modes[6..first_shared]
        .iter()
        .all(|m| *m == Mode::MinimalIntervention));
    let out = mpc.last();
    assert_eq!(out.mode, Mode::Shared);
    assert_eq!(mpc.skills()[out.skill.unwrap()].name(), "wave");
    // Unconstrained: the plan is the operator's own prediction.
    assert_eq!(out.theta_hat, out.theta_star);
    assert_eq!(out.status, PlanStatus::Unconstrained);
}

#[test]
fn stale_input_brakes_to_a_stop_and_fresh_input_restarts_the_warm_up() {
    let mut mpc = controller(MpcConfig::default());
    let (cyc, th) = (Cycloid, vec![0.1, 0.3, 0.0, 0.0, 0.04, 10.0, 0.0]);
    let mut hold_at = None;
    let mut resumed_mode = Vec::new();
    run(
        &mut mpc,
        &env_free(),
        400,
        |k| (!(150..250).contains(&k)).then(|| operator(&cyc, &th, k as f64 * DT)),
        |k, before, out| {
            if out.mode == Mode::Hold && hold_at.is_none() && k > 100 {
                hold_at = Some(k);
                assert_eq!(out.hold_reason, Some(HoldReason::InputStale));
            }
            if (165..250).contains(&k) {
                assert_eq!(out.mode, Mode::Hold);
                // Braking: speeds never increase along the hold plan, and it ends at rest.
                let speeds: Vec<f64> = out.velocities.iter().map(|v| v[0].hypot(v[1])).collect();
                assert!(speeds.windows(2).all(|w| w[1] <= w[0] + 1e-12));
                assert!(*speeds.last().unwrap() < 1e-12);
                // The robot stays where it stopped.
                let (p0, _) = before.sample(out.t_c);
                assert!((p0[0] - out.positions[0][0]).abs() < 1e-9);
            }
            if k >= 250 {
                resumed_mode.push(out.mode);
            }
        },
    );
    // Last sample at cycle 149, stale_after 0.25 s → hold by cycle 162 at the latest.
    let hold_at = hold_at.unwrap();
    assert!((150..=163).contains(&hold_at), "{hold_at}");
    assert_eq!(resumed_mode[1], Mode::MinimalIntervention);
    assert_eq!(*resumed_mode.last().unwrap(), Mode::Shared);
}

#[test]
fn deadman_and_external_holds() {
    let mut mpc = controller(MpcConfig::default());
    let (wave, th) = (Wave, wave_theta());
    let samples: Vec<Sample> = (0..50)
        .map(|k| operator(&wave, &th, k as f64 * DT))
        .collect();
    let env = env_free();
    let mut input = MpcInput {
        now: 49.0 * DT,
        samples: &samples,
        enabled: false,
        hold: false,
        env: &env,
        commit_until: None,
    };
    let out = mpc.step(&input, &mut ()).unwrap();
    assert_eq!(out.hold_reason, Some(HoldReason::DeadmanReleased));
    input.enabled = true;
    input.hold = true;
    let out = mpc.step(&input, &mut ()).unwrap();
    assert_eq!(out.hold_reason, Some(HoldReason::External));
    input.hold = false;
    assert_eq!(
        mpc.step(&input, &mut ()).unwrap().mode,
        Mode::MinimalIntervention
    );
}

#[test]
fn a_released_stick_holds_until_it_moves_again() {
    // This operator's pattern runs on through the pause (the simulated novices' stops), so
    // the fits need a few cycles to catch up; without the pause clock it is a whole warm-up.
    // The phase jump at the restart is a misfit, and the window cut (`cut`) then leaves the
    // fits 0.4 s of window to start from, which costs a few cycles more in minimal
    // intervention than the whole window did.
    for (pause_min, cut_window, shared_again) in [
        (0.2, false, 200..215),
        (0.2, true, 200..235),
        (0.0, true, 260..290),
    ] {
        released_stick(pause_min, cut_window, shared_again);
    }
}

/// With `pause_min > 0` the pause is cut out of the estimation clock and shared control goes on
/// at once; with 0 estimation restarts and warms up in minimal intervention.
fn released_stick(pause_min: f64, cut_window: bool, shared_again: std::ops::Range<usize>) {
    let mut cfg = MpcConfig {
        pause_min,
        ..MpcConfig::default()
    };
    cfg.misfit.cut_window = cut_window;
    let mut mpc = controller(cfg);
    let (wave, th) = (Wave, wave_theta());
    let mut reasons = Vec::new();
    run(
        &mut mpc,
        &env_free(),
        300,
        |k| {
            let t = k as f64 * DT;
            let mut s = operator(&wave, &th, t);
            if (100..200).contains(&k) {
                s.h = [0.001, -0.001];
            }
            Some(s)
        },
        |k, before, out| {
            assert_continuous(before, out);
            reasons.push((k, out.mode, out.hold_reason));
        },
    );
    // Released at cycle 100, release_after 0.5 s → hold from cycle 125.
    let held: Vec<usize> = reasons
        .iter()
        .filter(|(_, _, r)| *r == Some(HoldReason::StickReleased))
        .map(|(k, _, _)| *k)
        .collect();
    assert_eq!(held.first(), Some(&125));
    assert_eq!(held.last(), Some(&199));
    let first_shared = (200..300).find(|&k| reasons[k].1 == Mode::Shared);
    assert!(
        first_shared.is_some_and(|k| shared_again.contains(&k)),
        "pause_min {pause_min}, cut {cut_window}: shared again at {first_shared:?}"
    );
}

#[test]
fn direct_control_integrates_the_stick() {
    let mut mpc = direct_controller();
    let h = [0.1, -0.05];
    run(
        &mut mpc,
        &env_free(),
        100,
        |k| {
            Some(Sample {
                t: k as f64 * DT,
                h,
            })
        },
        |_, before, out| {
            assert_continuous(before, out);
            assert_eq!(out.mode, Mode::Direct);
        },
    );
    // From rest at the origin, 99 cycles of a constant command.
    let out = mpc.last();
    let t = 99.0 * DT;
    assert!((out.positions[0][0] - h[0] * t).abs() < 1e-9);
    assert!((out.positions[0][1] - h[1] * t).abs() < 1e-9);
}

/// The board of the board tests: it ends at y = 0.52, below the top peaks of their wave.
fn board_below_the_wave() -> (Board, Environment) {
    let board = Board {
        min: [-0.5, -0.2],
        max: [0.5, 0.52],
    };
    let env = Environment {
        board: Some(board),
        ..Environment::unconstrained()
    };
    (board, env)
}

#[test]
fn shared_control_keeps_the_board_and_the_pattern() {
    // The operator's wave runs around a circle of radius 0.25 m (centre (0, 0.25)) whose top
    // peaks reach y = 0.54; the board ends at y = 0.52, so the top of every lap needs the plan
    // to bend down while keeping the wave.
    let (board, env) = board_below_the_wave();
    let mut mpc = controller(MpcConfig::default());
    let th = vec![0.1, 0.0, 4.0, 0.0, 0.04, 6.0, 0.0];
    let (mut shared, mut wave, mut kept, mut constrained) = (0, 0, 0, 0);
    run(
        &mut mpc,
        &env,
        1000,
        |k| Some(operator(&Wave, &th, k as f64 * DT)),
        |_, before, out| {
            assert_continuous(before, out);
            // Every mode keeps the board (warm-up is minimal intervention).
            for p in &out.positions {
                assert!(p[1] <= board.max[1] + 1e-6, "{p:?} in {:?}", out.mode);
            }
            if out.mode != Mode::Shared {
                return;
            }
            shared += 1;
            assert_ne!(out.status, PlanStatus::Infeasible);
            if out.skill != Some(1) {
                return;
            }
            wave += 1;
            if out.status == PlanStatus::Feasible {
                constrained += 1;
            }
            let (hat, star) = (
                out.theta_hat.as_ref().unwrap(),
                out.theta_star.as_ref().unwrap(),
            );
            let within = |k: usize| (star[k] - hat[k]).abs() <= 0.1 * hat[k].abs() + 1e-9;
            if within(4) && within(5) {
                kept += 1;
            }
        },
    );
    println!(
        "{shared} shared cycles, wave chosen in {wave}, {constrained} constrained, \
         A and f within 10 % of the fit in {kept}"
    );
    assert!(shared > 900);
    assert!(wave * 100 >= shared * 95, "{wave} of {shared}");
    assert!(
        constrained > 50,
        "the boundary was hardly in the way: {constrained}"
    );
    assert!(kept * 100 >= wave * 90, "{kept} of {wave}");
}

#[test]
fn bad_input_is_an_error_and_changes_nothing() {
    let mut mpc = controller(MpcConfig::default());
    let env = env_free();
    let bad = [Sample {
        t: 0.0,
        h: [f64::NAN, 0.0],
    }];
    for (now, samples) in [(f64::NAN, &[][..]), (0.0, &bad[..])] {
        let input = MpcInput {
            now,
            samples,
            enabled: true,
            hold: false,
            env: &env,
            commit_until: None,
        };
        assert!(mpc.step(&input, &mut ()).is_err());
    }
    assert_eq!(mpc.last().mode, Mode::Hold);
    let bad_cfg = MpcConfig {
        warmup: Some(Assist::Shared),
        ..MpcConfig::default()
    };
    assert!(MpcController::new(builtin_skills(), bad_cfg, [0.0; 2], 0.0).is_err());
    assert!(MpcController::new(vec![], MpcConfig::default(), [0.0; 2], 0.0).is_err());
}

#[test]
fn the_step_is_deterministic() {
    let run_once = || {
        let mut mpc = controller(MpcConfig::default());
        let th = vec![0.12, 0.5, 1.0, 0.0, 0.05, 8.0, 1.0];
        let mut outs = Vec::new();
        run(
            &mut mpc,
            &env_free(),
            120,
            |k| Some(operator(&Cycloid, &th, k as f64 * DT)),
            |_, _, out| outs.push(out.clone()),
        );
        outs
    };
    assert_eq!(run_once(), run_once());
}

#[test]
fn a_hold_at_the_board_edge_brakes_along_the_plan_and_stays_on_the_board() {
    // The wave of `shared_control_keeps_the_board_and_the_pattern`, bent down at the top of
    // every lap by the board's edge; the operator stops at different points of the lap.
    let (board, env) = board_below_the_wave();
    let th = vec![0.3, 0.0, 4.0, 0.0, 0.04, 6.0, 0.0];
    let mut holds = 0;
    for stop_at in (300..420).step_by(6) {
        let mut mpc = controller(MpcConfig::default());
        run(
            &mut mpc,
            &env,
            stop_at + 80,
            |k| (k < stop_at).then(|| operator(&Wave, &th, k as f64 * DT)),
            |k, before, out| {
                assert_continuous(before, out);
                if k >= stop_at && out.mode == Mode::Hold {
                    holds += 1;
                    for p in &out.positions {
                        assert!(
                            board.min[1] - 1e-6 <= p[1] && p[1] <= board.max[1] + 1e-6,
                            "hold after {stop_at}: {p:?}"
                        );
                    }
                }
            },
        );
    }
    assert!(holds > 20 * 50, "{holds}");
}

#[test]
fn direct_control_is_direct_from_the_first_sample() {
    let cfg = MpcConfig {
        assist: Assist::Direct,
        ..MpcConfig::default()
    };
    assert_eq!(cfg.warmup_mode(), Assist::Direct);
    let mut mpc = controller(cfg);
    let mut modes = Vec::new();
    run(
        &mut mpc,
        &env_free(),
        20,
        |k| Some(operator(&Wave, &wave_theta(), k as f64 * DT)),
        |_, _, out| modes.push(out.mode),
    );
    assert!(modes.iter().all(|m| *m == Mode::Direct), "{modes:?}");
    // The assisted modes still warm up in minimal intervention unless told otherwise.
    assert_eq!(
        MpcConfig::default().warmup_mode(),
        Assist::MinimalIntervention
    );
}

/// A plan never runs faster than the limit, nor much faster than the operator, and shared
/// control imposes the skill only when it is confident.
#[test]
fn plans_keep_the_speed_limits_and_the_confidence_gate() {
    let th = wave_theta();
    let fastest = (0..500)
        .map(|k| {
            let h = operator(&Wave, &th, k as f64 * DT).h;
            h[0].hypot(h[1])
        })
        .fold(0.0, f64::max);
    let cfg = MpcConfig {
        plan_limits: PlanLimits {
            max_speed: 0.8 * fastest,
            ..PlanLimits::default()
        },
        min_confidence: 0.9,
        ..MpcConfig::default()
    };
    let mut mpc = controller(cfg);
    let mut shared = 0;
    run(
        &mut mpc,
        &env_free(),
        300,
        |k| Some(operator(&Wave, &th, k as f64 * DT)),
        |_, _, out| {
            if out.mode == Mode::Shared {
                shared += 1;
                assert!(out.confidence >= 0.9, "{}", out.confidence);
                assert!(out.identified.is_some());
            }
            if matches!(out.mode, Mode::Shared | Mode::MinimalIntervention) {
                for (j, v) in out.velocities.iter().enumerate() {
                    assert!(
                        v[0].hypot(v[1]) <= 0.8 * fastest + 1e-6,
                        "{j} {v:?} {:?} {:?} limit {}",
                        out.mode,
                        out.status,
                        0.8 * fastest
                    );
                }
            }
        },
    );
    assert!(shared > 100, "{shared} shared cycles");
}

/// Under `velocity_profile = "path"` the robot draws the operator's wave at a constant speed
/// along it, where the paper's law swings with the pattern; the pattern and its period stay.
#[test]
fn the_path_profile_draws_the_wave_at_constant_speed() {
    let (wave, th) = (Wave, wave_theta());
    let mut figures = Vec::new();
    for profile in [VelocityProfile::Underlying, VelocityProfile::Path] {
        let mut mpc = controller(MpcConfig {
            velocity_profile: profile,
            ..MpcConfig::default()
        });
        let mut points = Vec::new();
        run(
            &mut mpc,
            &env_free(),
            500,
            |k| Some(operator(&wave, &th, k as f64 * DT)),
            |k, before, out| {
                assert_continuous(before, out);
                if k >= 250 {
                    assert_eq!(out.mode, Mode::Shared, "{profile:?} at {k}");
                    points.push(out.positions[0]);
                }
            },
        );
        let speeds: Vec<f64> = points
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) / DT)
            .collect();
        let mean = speeds.iter().sum::<f64>() / speeds.len() as f64;
        let var = speeds.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / speeds.len() as f64;
        let (lo, hi) = points.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
            (lo.min(p[1]), hi.max(p[1]))
        });
        let lateral = 0.5 * (hi - lo);
        let progress = points.last().unwrap()[0] - points[0][0];
        figures.push((var.sqrt() / mean, mean, lateral, progress));
    }
    println!("(CV, mean speed, half peak-to-peak, progress): {figures:?}");
    let [(cv_u, mean_u, lat_u, prog_u), (cv_p, mean_p, lat_p, prog_p)] = figures[..] else {
        unreachable!()
    };
    assert!(cv_u > 0.2, "underlying CV {cv_u}");
    assert!(cv_p < 0.02, "path CV {cv_p}");
    // The same motion otherwise: mean speed, amplitude and progress along the wave.
    assert!((mean_p / mean_u - 1.0).abs() < 0.05, "{mean_p} vs {mean_u}");
    assert!((lat_p - lat_u).abs() < 0.003, "{lat_p} vs {lat_u}");
    assert!((prog_p - prog_u).abs() < 0.03, "{prog_p} vs {prog_u}");
}

#[test]
fn an_inadmissible_plan_gives_way_to_braking_only_where_braking_violates_less() {
    // Direct control along +x for a second: the last plan runs straight on at 0.1 m/s.
    let mut mpc = direct_controller();
    let h = [0.1, 0.0];
    let samples = run(
        &mut mpc,
        &env_free(),
        50,
        |k| {
            Some(Sample {
                t: k as f64 * DT,
                h,
            })
        },
        |_, _, _| {},
    );
    let now = 49.0 * DT;
    let input = MpcInput {
        now,
        samples: &samples,
        enabled: true,
        hold: false,
        env: &env_free(),
        commit_until: None,
    };
    let (start, _) = mpc.last().sample(now);
    let (grid, last) = (mpc.config().optimization.grid(), mpc.last().clone());
    // A flagged best effort from there with a constant velocity `u`.
    let best_effort = |u: [f64; 2]| MpcOutput {
        mode: Mode::MinimalIntervention,
        status: PlanStatus::Infeasible,
        times: grid.iter().map(|&t| now + t).collect(),
        positions: grid
            .iter()
            .map(|&t| [start[0] + u[0] * t, start[1] + u[1] * t])
            .collect(),
        velocities: vec![u; grid.len()],
        ..last.clone()
    };
    let zone = |v: Vec<[f64; 2]>| Environment {
        obstacles: vec![crate::constraints::Polygon::fixed(v).into()],
        ..Environment::unconstrained()
    };

    // A zone beside the straight path, which the best effort swerves into: the plan brakes
    // along the straight path instead, clear of it, to a stop.
    let beside = zone(vec![[0.10, 0.03], [0.25, 0.03], [0.25, 0.10], [0.10, 0.10]]);
    let out = mpc.admissible_or_brake(&input, &beside, best_effort([0.1, 0.06]));
    assert_eq!(out.mode, Mode::Hold);
    assert_eq!(out.hold_reason, Some(HoldReason::NoAdmissiblePlan));
    assert_eq!(out.max_violation, 0.0);
    assert_eq!(out.positions[0], start);
    assert!(out.positions.iter().all(|p| p[1] == start[1]));
    assert_eq!(*out.velocities.last().unwrap(), [0.0, 0.0]);

    // A zone across the straight path 2 mm ahead, and a best effort that turns away from it
    // in time: braking would run in (1 cm to stop from 0.1 m/s), so the best effort stands.
    let ahead = zone(vec![
        [start[0] + 0.002, -0.05],
        [0.25, -0.05],
        [0.25, 0.02],
        [start[0] + 0.002, 0.02],
    ]);
    let turn = best_effort([0.0, 0.1]);
    let out = mpc.admissible_or_brake(&input, &ahead, turn.clone());
    assert_eq!(out, turn);
}

/// With `junction_s`, each assisted plan leaves its start with the previous plan's velocity:
/// from rest, the warm-up's first plan starts at rest instead of at the stick's velocity, every
/// junction is continuous in position and velocity, and the plans reach the stick's command
/// after the junction time. Without it, the first plan starts at the stick's velocity.
#[test]
fn the_junction_makes_consecutive_plans_continuous_in_velocity() {
    let h = [0.15, 0.05];
    let stick = |k: usize| {
        Some(Sample {
            t: k as f64 * DT,
            h,
        })
    };
    let starts = |junction: f64| {
        let mut mpc = controller(MpcConfig {
            junction_s: junction,
            ..MpcConfig::default()
        });
        let mut firsts = Vec::new();
        run(&mut mpc, &env_free(), 20, stick, |_, before, out| {
            assert_continuous(before, out);
            if out.mode == Mode::MinimalIntervention {
                let (_, v_before) = before.sample(out.t_c);
                firsts.push((
                    v_before,
                    out.sample(out.t_c).1,
                    out.sample(out.t_c + 0.12).1,
                ));
            }
        });
        firsts
    };
    let stepped = starts(0.0);
    assert_eq!(stepped[0].1, h);
    let smooth = starts(0.1);
    assert_eq!(smooth[0].0, [0.0, 0.0]);
    for (before, start, later) in &smooth {
        let d = (before[0] - start[0]).hypot(before[1] - start[1]);
        assert!(d < 1e-12, "velocity stepped by {d} m/s");
        assert_eq!(*later, h);
    }
    for bad in [-0.1, f64::NAN, 2.0] {
        let cfg = MpcConfig {
            junction_s: bad,
            ..MpcConfig::default()
        };
        assert!(cfg.validate().is_err(), "{bad}");
    }
}

/// `plan_window`: shared control bends its own, longer fit of the chosen skill (so the plans
/// differ from the default's while identification is the same), plans stay continuous, and bad
/// settings are refused.
#[test]
fn a_plan_window_bends_its_own_fit_and_bad_settings_are_refused() {
    let (wave, th) = (Wave, wave_theta());
    let plan_window = |window_s| MpcConfig {
        plan_window: PlanWindowConfig {
            window_s,
            recency_s: 0.8,
        },
        ..MpcConfig::default()
    };
    // A tremor, so that the two windows' fits differ.
    let tremulous = |k: usize| {
        let t = k as f64 * DT;
        let mut s = operator(&wave, &th, t);
        s.h[0] += 0.01 * (37.0 * t).sin();
        s.h[1] += 0.01 * (23.0 * t).cos();
        Some(s)
    };
    let mut runs = Vec::new();
    for cfg in [MpcConfig::default(), plan_window(2.5)] {
        let mut mpc = controller(cfg);
        let mut shared = Vec::new();
        run(&mut mpc, &env_free(), 300, tremulous, |k, before, out| {
            assert_continuous(before, out);
            if out.mode == Mode::Shared {
                shared.push((k, out.identified, out.theta_star.clone()));
            }
        });
        runs.push(shared);
    }
    let (short, long) = (&runs[0], &runs[1]);
    assert!(
        short.len() > 150 && long.len() > 150,
        "{} {}",
        short.len(),
        long.len()
    );
    assert!(
        long.iter().all(|(_, id, _)| *id == Some(1)),
        "the wave throughout"
    );
    let differ = short
        .iter()
        .zip(long)
        .filter(|(a, b)| a.0 == b.0 && a.2 != b.2)
        .count();
    let gap = short
        .iter()
        .zip(long)
        .filter_map(|(a, b)| Some((a.2.as_ref()?[0] - b.2.as_ref()?[0]).abs()))
        .fold(0.0, f64::max);
    assert!(
        differ > 100,
        "only {differ} plans differ (largest v0 gap {gap})"
    );
    for (w, r) in [
        (1.0, 0.8),
        (f64::NAN, 0.8),
        (2.5, 0.0),
        (20.0, 0.8),
        (-1.0, 0.8),
    ] {
        let mut cfg = plan_window(w);
        cfg.plan_window.recency_s = r;
        assert!(cfg.validate().is_err(), "window {w}, recency {r}");
    }
    assert_eq!(MpcConfig::default().history_s(), 2.0);
    assert_eq!(plan_window(3.0).history_s(), 3.5);
}
