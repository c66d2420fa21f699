use super::*;
use crate::experiments::session::{SessionSpec, SessionTrace};
use crate::experiments::tests::run_all;

/// The population shipped with the service (`service/config/population.toml`).
pub(crate) fn shipped() -> Population {
    toml::from_str(include_str!("../../../../config/population.toml")).expect("population parses")
}

/// The shipped population's operators that `keep` accepts.
pub(super) fn shipped_operators(
    keep: impl Fn(&PopulationOperator) -> bool,
) -> Vec<PopulationOperator> {
    let mut ops = shipped().operators().expect("the shipped operators");
    ops.retain(|o| keep(o));
    ops
}

/// One operator of each group, 14 s with two switches.
pub(super) fn small_subset() -> Population {
    let mut p = shipped().subset(1);
    p.duration_s = 14.0;
    for g in &mut p.groups {
        g.segment_s = [5.0, 6.0];
    }
    p
}

#[test]
fn the_shipped_population_spans_the_required_ranges() {
    let p = shipped();
    let ops = p.operators().unwrap();
    assert!(ops.len() >= 60, "{} operators", ops.len());
    let span = |f: fn(&PopulationOperator) -> f64, steered: bool| {
        let v: Vec<f64> = ops
            .iter()
            .filter(|o| !steered || o.steering == Steering::Board)
            .map(f)
            .collect();
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    };
    let (k_lo, k_hi) = span(|o| o.turn_curvature, true);
    let (a_lo, a_hi) = span(|o| o.amplitude_m, false);
    let (f_lo, f_hi) = span(|o| o.frequency_hz, false);
    let (v_lo, v_hi) = span(|o| o.speed_mps, false);
    println!("κ {k_lo:.1}–{k_hi:.1}, A {a_lo:.3}–{a_hi:.3}, f {f_lo:.2}–{f_hi:.2}, v {v_lo:.3}–{v_hi:.3}");
    assert!(k_lo < 5.0 && k_hi > 17.0);
    assert!(a_lo < 0.02 && a_hi > 0.055);
    assert!(f_lo < 0.5 && f_hi > 2.5);
    assert!(v_lo < 0.04 && v_hi > 0.22);
    // Loops both ways, all skills, switches.
    let loops: Vec<f64> = ops
        .iter()
        .flat_map(|o| o.script.segments.iter())
        .filter(|s| s.skill.name() == "cycloid")
        .map(|s| s.theta[5].signum())
        .collect();
    assert!(loops.contains(&1.0) && loops.contains(&-1.0));
    assert!(ops.iter().all(|o| o.script.segments.len() >= 3));
    // Deterministic.
    let again = p.operators().unwrap();
    assert_eq!(
        ops[7].script.segments[1].theta,
        again[7].script.segments[1].theta
    );
}

#[test]
fn a_small_subset_runs_and_measures() {
    let p = small_subset();
    let ops = p.operators().unwrap();
    let mpc = MpcConfig::default();
    let sessions = p.sessions(&ops, &mpc).unwrap();
    assert_eq!(sessions.len(), 2 * ops.len());
    let traces = run_all(&sessions);
    let m = p
        .evaluate(&ops, &sessions, &traces, mpc.plan_limits.max_speed)
        .unwrap();
    println!("{m:#?}");
    assert_eq!(m.operators.len(), ops.len());
    assert!(m.switches >= ops.len());
    assert!(m.ident_accuracy.is_finite() && m.switch_delay_p50_s.is_finite());
    assert!(m.fidelity_ratio_p50_wave.is_finite() || m.fidelity_ratio_p50_cycloid.is_finite());
    assert_eq!(m.violations_sc, 0);
    let sc: Vec<&SessionTrace> = traces.iter().skip(1).step_by(2).collect();
    let settings: Vec<_> = [0.6, 0.9]
        .map(|th| control_core::identify::IdentifierConfig {
            switch_threshold: th,
            ..mpc.identification
        })
        .to_vec();
    let points = replay_detector(&sc, &settings, p.turn_threshold, 1.5).unwrap();
    assert_eq!(points.len(), 2);
    // The replay with the controller's own setting reproduces its choices.
    let replayed = measure::replay(sc[0], mpc.identification).unwrap();
    let recorded: Vec<_> = sc[0].cycles.iter().map(|c| c.detail.identified).collect();
    let same = replayed
        .iter()
        .zip(&recorded)
        .filter(|(a, b)| a == b)
        .count();
    assert!(
        same as f64 > 0.95 * recorded.len() as f64,
        "{same}/{}",
        recorded.len()
    );
}

/// After a true switch to a pattern: cycles that still imposed the old skill, and cycles in which
/// the misfit watch fired; away from switches (1.5 s after each): cycles in which it fired, and
/// all cycles.
fn misfit_counts(traces: &[SessionTrace]) -> (usize, usize, usize, usize) {
    let (mut old, mut near, mut misfits, mut steady) = (0, 0, 0, 0);
    for tr in traces {
        let mut previous = None;
        let mut truth = None;
        for c in &tr.cycles {
            if c.truth != truth {
                (previous, truth) = (truth, c.truth);
            }
            let since = tr.switch_times.iter().rev().find(|&&s| s <= c.t);
            match since {
                // To the line, the old pattern's fit shrinks to the line (no misfit to see).
                Some(&s) if c.t < s + SETTLE_S && truth != Some(0) => {
                    old += usize::from(c.chosen.is_some() && c.chosen == previous);
                    near += usize::from(c.detail.misfit);
                }
                Some(&s) if c.t < s + SETTLE_S => {}
                _ if c.t > SETTLE_S => {
                    steady += 1;
                    misfits += usize::from(c.detail.misfit);
                }
                _ => {}
            }
        }
    }
    (old, near, misfits, steady)
}

#[test]
fn the_misfit_watch_stops_imposing_the_old_skill_after_a_switch_and_is_quiet_elsewhere() {
    let p = shipped().subset(2);
    let ops = p.operators().unwrap();
    let run = |mpc: &MpcConfig| -> Vec<SessionTrace> {
        let sessions = p.sessions(&ops, mpc).unwrap();
        let sc: Vec<SessionSpec> = sessions.into_iter().skip(1).step_by(2).collect();
        run_all(&sc)
    };
    let on = MpcConfig::default();
    let mut off = on.clone();
    off.misfit.drop = 0.0;
    let (old_on, near_on, misfits_on, steady) = misfit_counts(&run(&on));
    let (old_off, near_off, misfits_off, _) = misfit_counts(&run(&off));
    println!("old skill imposed after switches: {old_on} (watch off {old_off}); misfits away from switches {misfits_on} of {steady}");
    assert_eq!(misfits_off + near_off, 0);
    // Each misfit cycle is flagged (`MpcOutput::misfit`, the status's `misfit`).
    assert!(near_on > 20, "{near_on}");
    assert!(old_off > 100, "{old_off}");
    // Measured 136 against 236: the rest are switches the old skill's fit does not notice (a
    // slow, small wave after a line, which a clothoid absorbs as curvature).
    assert!(10 * old_on < 7 * old_off, "{old_on} vs {old_off}");
    assert!(misfits_on * 200 < steady, "{misfits_on} of {steady}");
}

/// `F_x` of a long drifting pattern has local minima. On this straight-route cycloid (open/12's
/// second cycloid segment) the plain multi-start fitted the shared-control robot's path at half
/// its radius, scoring it 3× its direct-control run; started also from the other paths' optima,
/// every path's value is at most its plain fit's, and that one's falls to near the others'.
#[test]
fn segment_fx_gives_each_path_the_others_optima_as_starts() {
    let p = shipped();
    let op = shipped_operators(|o| o.label == "open/12");
    let traces = run_all(&p.sessions(&op, &MpcConfig::default()).unwrap());
    let (dc, sc) = (&traces[0], &traces[1]);
    let skills = control_core::skill::builtin_skills();
    let cycloid = &skills[2];
    let cfg = control_core::measures::MeasureConfig::default();
    let segments = segments::segment_fx(dc, sc, 2, cycloid, SETTLE_S, &cfg).unwrap();
    assert_eq!(segments.len(), 2, "{segments:?}");
    let plain = |tr: &SessionTrace, lo: f64, hi: f64| {
        let c: Vec<_> = tr
            .cycles
            .iter()
            .filter(|c| c.t >= lo && c.t < hi && c.truth == Some(2))
            .collect();
        let t: Vec<f64> = c.iter().map(|c| c.t).collect();
        let x: Vec<[f64; 2]> = c.iter().map(|c| c.executed).collect();
        control_core::measures::fit_measure_x(cycloid.as_ref(), &t, &x, &cfg)
            .unwrap()
            .value
    };
    let last = sc.switch_times.iter().copied().fold(0.0, f64::max);
    let end = sc.cycles.last().unwrap().t + 1e-9;
    let (dc_plain, sc_plain) = (
        plain(dc, last + SETTLE_S, end),
        plain(sc, last + SETTLE_S, end),
    );
    let s = segments[1];
    println!("plain DC {dc_plain:.4} SC {sc_plain:.4}; seeded {s:?}");
    assert!(s.dc <= dc_plain && s.sc <= sc_plain);
    assert!(
        sc_plain > 2.0 * dc_plain,
        "the local minimum is no longer hit"
    );
    assert!(s.sc < 1.25 * s.dc, "{s:?}");
}
