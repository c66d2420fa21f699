//! Development probes of the population benchmark: `#[ignore]`d tests that print what a
//! question needs (per window, per switch, per operator), run by name, e.g.
//! `POP_OPS=open/3 cargo test --release -p simulation fidelity_probe -- --ignored --nocapture`.
//! The controller's settings come from the environment ([`knobbed_mpc`]). They assert nothing.

use super::tests::{shipped, shipped_operators, small_subset};
use super::*;
use crate::experiments::session::{run_session, CycleRecord, SessionSpec, SessionTrace};
use crate::experiments::tests::run_all;
use control_core::mpc::Mode;

#[test]
#[ignore]
fn debug_fidelity() {
    let p = small_subset();
    let ops = p.operators().unwrap();
    let sessions = p.sessions(&ops[1..2], &MpcConfig::default()).unwrap();
    let traces = run_all(&sessions);
    let skills = control_core::skill::builtin_skills();
    for w in fidelity::window_fidelity(&traces[0], &traces[1], &skills, 1.5, 2.0, 2.0) {
        println!("{w:?}");
    }
    for c in traces[1].cycles.iter().step_by(10).take(70) {
        println!(
            "{:.2} {:?} dc {:?} sc {:?} mode {:?} id {:?} truth {:?}",
            c.t,
            c.command,
            traces[0].cycles[(c.t * 50.0).round() as usize].executed,
            c.executed,
            c.mode,
            c.detail.identified,
            c.truth
        );
    }
}

/// The operator labels `POP_OPS` names, comma-separated (the probes' selection).
fn pop_ops() -> Vec<String> {
    let ops = std::env::var("POP_OPS").expect("POP_OPS names the operators, e.g. open/3");
    ops.split(',').map(String::from).collect()
}

/// The development probes' controller: the default, with the settings the environment names
/// (`PHI0`, `PHI1`, `RECENCY`, `REG`, `TIE`, `NO_LIMITS`, `NO_CUT`, and the plain numbers below).
fn knobbed_mpc() -> MpcConfig {
    let mut mpc = MpcConfig::default();
    let knob = |name: &str| std::env::var(name).ok().map(|v| v.parse::<f64>().unwrap());
    if let Some(v) = knob("PHI0") {
        mpc.estimation.path_bounds.phi0 = (-v, v);
    }
    if let Some(v) = knob("PHI1") {
        mpc.estimation.path_bounds.phi1 = (-v, v);
    }
    if let Some(v) = knob("RECENCY") {
        mpc.estimation.recency = Some(v);
    }
    if let Some(v) = knob("REG") {
        let r = &mut mpc.estimation.regularization;
        (r.v0, r.alpha, r.phi0, r.phi1, r.rho) = (v, v, v, v, v);
    }
    if let Some(v) = knob("RESTART_INTERVAL") {
        mpc.estimation.restart.interval = v as usize;
    }
    if let Some(v) = knob("QP_BUDGET") {
        mpc.optimization.sqp.max_qp_solves = v as usize;
    }
    if std::env::var("TIE").is_ok() {
        mpc.tie_heading = true;
    }
    if std::env::var("NO_CUT").is_ok() {
        mpc.misfit.cut_window = false;
    }
    if std::env::var("NO_LIMITS").is_ok() {
        mpc.plan_limits = control_core::mpc::PlanLimits {
            max_speed: 1e3,
            max_acceleration: 1e6,
            operator_speed_factor: 1e3,
            operator_speed_floor: 1e3,
        };
    }
    let id = &mut mpc.identification;
    let plain: [(&str, &mut f64); 21] = [
        ("POOR_FIT", &mut mpc.estimation.restart.poor_fit),
        ("IMPROVEMENT", &mut mpc.estimation.restart.improvement),
        ("WINDOW", &mut mpc.estimation.window),
        ("REG_RHO", &mut mpc.estimation.regularization.rho),
        ("GAIN", &mut id.evidence_gain),
        ("CORR", &mut id.correlation_time),
        ("THRESHOLD", &mut id.switch_threshold),
        ("Q", &mut id.switch_probability),
        ("COMPLEXITY", &mut id.complexity_weight),
        ("MISFIT", &mut mpc.misfit.drop),
        ("MISFIT_TAU", &mut mpc.misfit.level_time_s),
        ("MISFIT_LONGEST", &mut mpc.misfit.longest_s),
        ("PAUSE_MIN", &mut mpc.pause_min),
        ("MINCONF", &mut mpc.min_confidence),
        ("JUNCTION", &mut mpc.junction_s),
        ("REG_V0", &mut mpc.estimation.regularization.v0),
        ("CUT_MARGIN", &mut mpc.misfit.cut_margin_s),
        ("CUT_MIN", &mut mpc.misfit.cut_min_s),
        ("PLAN_WINDOW", &mut mpc.plan_window.window_s),
        ("PLAN_RECENCY", &mut mpc.plan_window.recency_s),
        ("GRID_HZ", &mut mpc.estimation.grid_hz),
    ];
    for (name, field) in plain {
        if let Some(v) = knob(name) {
            *field = v;
        }
    }
    mpc
}

/// The whole shipped population (or the file `POP_TOML` names) on two threads, summary printed
/// (a development tool: `cargo test --release -p simulation population_report -- --ignored
/// --nocapture`). `RATE` runs the sessions at another loop and sample rate than 50 Hz (`F_x`
/// and the violation counts are sums over samples, so they scale with it).
#[test]
#[ignore]
fn population_report() {
    let mut p = match std::env::var("POP_TOML") {
        Ok(path) => toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap(),
        Err(_) => shipped(),
    };
    if let Ok(n) = std::env::var("POP_SUBSET") {
        p = p.subset(n.parse().unwrap());
    }
    let ops = p.operators().unwrap();
    let mpc = knobbed_mpc();
    println!("{:?} {:?}", mpc.estimation.path_bounds, mpc.identification);
    let mut sessions = p.sessions(&ops, &mpc).unwrap();
    if let Ok(r) = std::env::var("RATE") {
        for s in &mut sessions {
            s.rate_hz = r.parse().unwrap();
        }
    }
    let traces = run_two_threads(&sessions);
    let m = p
        .evaluate(&ops, &sessions, &traces, mpc.plan_limits.max_speed)
        .unwrap();
    let mut summary = serde_json::to_value(&m).unwrap();
    summary.as_object_mut().unwrap().remove("operators");
    println!("{}", serde_json::to_string_pretty(&summary).unwrap());
    for r in &m.operators {
        println!(
            "{:14} κ {:5.1} A {:.3} f {:.2} v {:.3} {:24} id {:.3} turns {:.3} delay_max {:.2} miss {} false {:.2} fid w {:.2} c {:.2}",
            r.label, r.turn_curvature, r.amplitude_m, r.frequency_hz, r.speed_mps, r.skills,
            r.ident_accuracy, r.ident_accuracy_turns, r.switch_delay_max_s, r.unrecognised,
            r.false_switches_per_min, r.fidelity_ratio_wave, r.fidelity_ratio_cycloid
        );
    }
    let sc: Vec<&SessionTrace> = traces.iter().skip(1).step_by(2).collect();
    // Confident cycles that planned minimal intervention (the misfit watch), near a switch
    // (within 1.5 s after one) and elsewhere.
    let (mut near, mut far, mut n_near, mut n_far) = (0usize, 0usize, 0usize, 0usize);
    for tr in &sc {
        for c in tr.cycles.iter().filter(|c| c.t > SETTLE_S) {
            let is_near = tr.switch_times.iter().any(|&s| c.t >= s && c.t < s + 1.5);
            let confident = c
                .detail
                .identified
                .is_some_and(|i| c.posterior[i] >= mpc.min_confidence);
            let gated = confident && c.mode == Mode::MinimalIntervention;
            if is_near {
                n_near += 1;
                near += gated as usize;
            } else {
                n_far += 1;
                far += gated as usize;
            }
        }
    }
    println!("confident MI cycles: {near} of {n_near} near switches, {far} of {n_far} elsewhere");
    let settings: Vec<_> = [0.5, 0.7, 0.9, 0.97]
        .iter()
        .flat_map(|&th| {
            [0.003, 0.01, 0.03].map(|q| control_core::identify::IdentifierConfig {
                switch_threshold: th,
                switch_probability: q,
                ..mpc.identification
            })
        })
        .collect();
    for d in replay_detector(&sc, &settings, p.turn_threshold, 1.5).unwrap() {
        println!("{d:?}");
    }
}

#[test]
#[ignore]
fn debug_operators() {
    let p = if std::env::var("POP_LEARNED").is_ok() {
        toml::from_str(include_str!("../../../../config/population-learned.toml")).unwrap()
    } else {
        shipped()
    };
    let ops = p.operators().unwrap();
    let names = pop_ops();
    let mpc = knobbed_mpc();
    for op in ops.iter().filter(|o| names.contains(&o.label)) {
        let sessions = p.sessions(std::slice::from_ref(op), &mpc).unwrap();
        let sc = run_session(&sessions[1], &mut ()).unwrap();
        println!(
            "== {} {:?} switches {:?}",
            op.label, op.skills, sc.switch_times
        );
        if std::env::var("POP_EVIDENCE").is_ok() {
            for c in sc.cycles.iter().step_by(5) {
                let ev: Vec<String> = c
                    .detail
                    .evidence
                    .iter()
                    .map(|e| e.map_or("-".into(), |[l, _]| format!("{l:.1}")))
                    .collect();
                println!(
                    "  {:6.2} id {:?} ℓ {}",
                    c.t,
                    c.detail.identified,
                    ev.join(" ")
                );
            }
        }
        let mut last = (None, None, Mode::Hold, false);
        let mut since = 0.0;
        for c in &sc.cycles {
            let key = (c.truth, c.detail.identified, c.mode, c.pausing);
            if key != last {
                println!(
                    "  {:6.2}..: truth {:?} id {:?} {:?} pausing {} κ {:.1} post {:?}",
                    c.t,
                    c.truth,
                    c.detail.identified,
                    c.mode,
                    c.pausing,
                    c.detail.path_curvature,
                    c.posterior
                        .iter()
                        .map(|p| (p * 100.0).round() / 100.0)
                        .collect::<Vec<_>>()
                );
                last = key;
                since = c.t;
            }
        }
        let _ = since;
    }
}

/// Every session on two threads, traces in the sessions' order.
fn run_two_threads(sessions: &[SessionSpec]) -> Vec<SessionTrace> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<SessionTrace>>> = sessions
        .iter()
        .map(|_| std::sync::Mutex::new(None))
        .collect();
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(spec) = sessions.get(i) else { break };
                *slots[i].lock().unwrap() = Some(run_session(spec, &mut ()).unwrap());
            });
        }
    });
    slots
        .into_iter()
        .map(|m| m.into_inner().unwrap().unwrap())
        .collect()
}

/// The skill with the largest window evidence `ℓ` in a cycle, if any skill has evidence.
fn best_evidence(c: &CycleRecord) -> Option<usize> {
    let ev = &c.detail.evidence;
    (0..ev.len())
        .filter_map(|i| ev[i].map(|e| (i, e[0])))
        .max_by(|x, y| x.1.total_cmp(&y.1))
        .map(|x| x.0)
}

/// When, after each true switch in `sc`, the new skill's `ℓ` first leads the old one's, and
/// when it is first the largest of all, three cycles in a row (s after the switch).
fn switch_leads(sc: &[&SessionTrace]) -> (Vec<f64>, Vec<f64>) {
    let (mut over_old, mut largest) = (Vec::new(), Vec::new());
    for c in sc.iter().map(|tr| &tr.cycles) {
        for k in 1..c.len() {
            let (Some(a), Some(b)) = (c[k - 1].truth, c[k].truth) else {
                continue;
            };
            if a == b {
                continue;
            }
            let ell = |j: usize, i: usize| c[j].detail.evidence.get(i).copied().flatten();
            let (mut run_old, mut run_all) = (0, 0);
            let (mut got_old, mut got_all) = (None, None);
            for j in (k..c.len()).take_while(|&j| c[j].truth == Some(b) && c[j].t < c[k].t + 4.0) {
                let leads = matches!((ell(j, b), ell(j, a)), (Some(x), Some(y)) if x[0] > y[0]);
                run_old = if leads { run_old + 1 } else { 0 };
                run_all = if best_evidence(&c[j]) == Some(b) {
                    run_all + 1
                } else {
                    0
                };
                if run_old == 3 {
                    got_old = got_old.or(Some(c[j - 2].t - c[k].t));
                }
                if run_all == 3 {
                    got_all = got_all.or(Some(c[j - 2].t - c[k].t));
                }
            }
            over_old.extend(got_old);
            largest.extend(got_all);
        }
    }
    (over_old, largest)
}

/// Prints the steady cycles (after [`SETTLE_S`], and not within it after a switch) whose largest
/// `ℓ` is not the truth's, in turns and on straights, by pair, and the operators with the most
/// of them, with the pattern's loop ratio `2π A f / v` (a cycloid's loops close above 1).
fn print_steady_confusion(
    sc: &[&SessionTrace],
    ops: &[PopulationOperator],
    skills: &[control_core::skill::Skill],
    turn_threshold: f64,
) {
    let k = skills.len();
    let mut wrong = vec![vec![[0usize; 2]; k]; k];
    let mut steady = [0usize; 2];
    // Per operator: its steady cycles and those read wrong.
    let mut by_operator = vec![[0usize; 2]; sc.len()];
    for (o, tr) in sc.iter().enumerate() {
        for c in tr.cycles.iter().filter(|c| c.t > SETTLE_S) {
            let (Some(truth), Some(best)) = (c.truth, best_evidence(c)) else {
                continue;
            };
            if tr
                .switch_times
                .iter()
                .any(|&s| c.t >= s && c.t < s + SETTLE_S)
            {
                continue;
            }
            let turn = usize::from(c.detail.path_curvature.abs() > turn_threshold);
            steady[turn] += 1;
            by_operator[o][0] += 1;
            if best != truth {
                wrong[truth][best][turn] += 1;
                by_operator[o][1] += 1;
            }
        }
    }
    println!(
        "steady cycles: {} on straights, {} in turns",
        steady[0], steady[1]
    );
    for (t, row) in wrong.iter().enumerate() {
        for (b, n) in row.iter().enumerate().filter(|(_, n)| n[0] + n[1] > 0) {
            println!(
                "  {} read as {}: {} on straights, {} in turns",
                skills[t].name(),
                skills[b].name(),
                n[0],
                n[1]
            );
        }
    }
    let mut worst: Vec<usize> = (0..sc.len()).collect();
    worst.sort_by_key(|&o| std::cmp::Reverse(by_operator[o][1]));
    for &o in worst.iter().take(8) {
        let op = &ops[o];
        println!(
            "  {}: {} of {} steady cycles read wrong; A {:.3} m, f {:.2} Hz, v {:.2} m/s, 2πAf/v {:.2}, {:?}",
            op.label,
            by_operator[o][1],
            by_operator[o][0],
            op.amplitude_m,
            op.frequency_hz,
            op.speed_mps,
            std::f64::consts::TAU * op.amplitude_m * op.frequency_hz / op.speed_mps,
            op.skills
        );
    }
}

/// A run-length detector on the window evidence alone, replayed over `trace` as
/// [`super::measure::replay`] replays the identifier: a skill is chosen once its `ℓ` has been
/// the largest for `n` cycles in a row; a hold that is not a pause forgets the choice.
fn run_length_choices(trace: &SessionTrace, n: usize) -> Vec<Option<usize>> {
    let (mut chosen, mut candidate, mut run) = (None, None, 0usize);
    let mut out = Vec::with_capacity(trace.cycles.len());
    for c in &trace.cycles {
        if c.mode == Mode::Hold {
            if !c.pausing {
                (chosen, candidate, run) = (None, None, 0);
            }
            out.push(None);
            continue;
        }
        if c.detail.evidence.len() == trace.skills.len() {
            let best = best_evidence(c);
            run = if best.is_some() && best == candidate {
                run + 1
            } else {
                1
            };
            candidate = best;
            if run >= n {
                chosen = candidate;
            }
        }
        out.push(chosen);
    }
    out
}

/// How soon the window evidence itself tells a switch, against how often it misleads, on the
/// shipped population's SC sessions under [`knobbed_mpc`] (`--ignored --nocapture`): the leads
/// after each switch ([`switch_leads`]), the steady cycles read wrong
/// ([`print_steady_confusion`]), and a run-length detector on the evidence alone
/// ([`run_length_choices`]) measured as the population's figures are, for comparison with the
/// identifier's.
#[test]
#[ignore]
fn evidence_lead_probe() {
    let p = shipped();
    let ops = p.operators().unwrap();
    let mpc = knobbed_mpc();
    let sessions = p.sessions(&ops, &mpc).unwrap();
    let traces = run_two_threads(&sessions);
    let sc: Vec<&SessionTrace> = traces.iter().skip(1).step_by(2).collect();
    let (over_old, largest) = switch_leads(&sc);
    println!(
        "new skill's ℓ leads the old one's: p50 {:.2} p95 {:.2} s ({} switches); the largest of all: p50 {:.2} p95 {:.2} s ({})",
        percentile(&over_old, 0.5),
        percentile(&over_old, 0.95),
        over_old.len(),
        percentile(&largest, 0.5),
        percentile(&largest, 0.95),
        largest.len()
    );
    print_steady_confusion(&sc, &ops, &sessions[0].skills, p.turn_threshold);
    let window = SETTLE_S;
    for n in [3usize, 5, 8, 12, 16, 20, 25, 30, 40] {
        let total = super::measure::recognition_of(&sc, p.turn_threshold, window, |trace| {
            Ok(run_length_choices(trace, n))
        })
        .unwrap();
        println!(
            "run-length detector, {n:2} cycles: accuracy {:.3}, delay p50 {:.2} p95 {:.2} s, {:.2} false switches a minute",
            total.correct as f64 / total.settled as f64,
            percentile(&total.delays_s, 0.5),
            percentile(&total.delays_s, 0.95),
            60.0 * total.false_switches as f64 / total.steady_s
        );
    }
}

/// The probes' population: `text`'s first `PROBE_N` operators of each group (default 2).
fn probe_population(text: &str) -> (Population, Vec<PopulationOperator>) {
    let n: usize = std::env::var("PROBE_N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    let p: Population = toml::from_str(text).unwrap();
    let p = p.subset(n);
    let ops = p.operators().unwrap();
    (p, ops)
}

/// Runs and measures a probe's sessions under `mpc`.
fn probe_run(
    p: &Population,
    ops: &[PopulationOperator],
    mpc: &MpcConfig,
) -> (Vec<SessionSpec>, Vec<SessionTrace>, PopulationMetrics) {
    let sessions = p.sessions(ops, mpc).unwrap();
    let traces = run_all(&sessions);
    let m = p
        .evaluate(ops, &sessions, &traces, mpc.plan_limits.max_speed)
        .unwrap();
    (sessions, traces, m)
}

/// Issue 16's figures on a subset of the learned-skills population (`service eval` runs all
/// of it), under [`knobbed_mpc`]: run with `--ignored --nocapture`; `PROBE_DETAIL` adds each
/// operator's settled accuracy per skill.
#[test]
#[ignore]
fn learned_population_probe() {
    let (p, ops) = probe_population(include_str!("../../../../config/population-learned.toml"));
    let mpc = knobbed_mpc();
    let (sessions, traces, m) = probe_run(&p, &ops, &mpc);
    println!(
        "ident {:.3} switch p50 {:.2} false/min {:.2} viol sc {}",
        m.ident_accuracy, m.switch_delay_p50_s, m.false_switches_per_min, m.violations_sc
    );
    for s in &m.by_skill {
        println!("{s:?}");
    }
    // Confusion of the shared cycles: truth -> detail.identified counts.
    let k = sessions[0].skills.len();
    let mut conf = vec![vec![0usize; k + 1]; k];
    for tr in traces.iter().skip(1).step_by(2) {
        for c in &tr.cycles {
            if let Some(t) = c.truth {
                conf[t][c.detail.identified.unwrap_or(k)] += 1;
            }
        }
    }
    for (t, row) in conf.iter().enumerate() {
        println!("{} -> {row:?}", sessions[0].skills[t].name());
    }
    if std::env::var("PROBE_DETAIL").is_ok() {
        let window = super::SETTLE_S;
        for (tr, op) in traces.iter().skip(1).step_by(2).zip(&ops) {
            let rec = super::measure::recognition(
                &super::measure::tracks(tr, p.turn_threshold, window),
                &tr.switch_times,
                window,
            );
            let by: Vec<String> = rec
                .by_truth
                .iter()
                .map(|(k, [c, n])| format!("{} {c}/{n}", sessions[0].skills[*k].name()))
                .collect();
            println!(
                "  {} κ {:.1} A {:.3} f {:.2} v {:.2} λ {:.1}/m {:?}: {}",
                op.label,
                op.turn_curvature,
                op.amplitude_m,
                op.frequency_hz,
                op.speed_mps,
                op.frequency_hz / op.speed_mps,
                op.skills,
                by.join(", ")
            );
        }
    }
}

/// Issue 16's velocity profile on a subset of the standard population, under both laws: run
/// with `--ignored --nocapture` (`PROBE_N` operators per group, default 2).
#[test]
#[ignore]
fn velocity_profile_probe() {
    use control_core::profile::VelocityProfile;
    let (p, ops) = probe_population(include_str!("../../../../config/population.toml"));
    let mut runs = Vec::new();
    for profile in [VelocityProfile::Underlying, VelocityProfile::Path] {
        let mpc = MpcConfig {
            velocity_profile: profile,
            ..MpcConfig::default()
        };
        let (sessions, traces, m) = probe_run(&p, &ops, &mpc);
        println!(
            "{profile:?}: ident {:.3} switch p50 {:.2} false/min {:.2} viol sc {} fid wave p50 {:.2} cyc p50 {:.2} speed max ratio {:.2}",
            m.ident_accuracy,
            m.switch_delay_p50_s,
            m.false_switches_per_min,
            m.violations_sc,
            m.fidelity_ratio_p50_wave,
            m.fidelity_ratio_p50_cycloid,
            m.plan_speed_max_ratio
        );
        for s in &m.by_skill {
            println!(
                "  {}: cv p50 {:.3} p90 {:.3} ({} periods) fx dc {:.4} sc {:.4} (all {:.4} {:.4})",
                s.skill,
                s.speed_cv_p50,
                s.speed_cv_p90,
                s.speed_periods,
                s.fx_dc,
                s.fx_sc,
                s.fx_dc_all,
                s.fx_sc_all
            );
        }
        // Relocks of a lead that strayed (the previous cycle was re-timed too).
        let (mut strayed, mut relocks, mut timed) = (0, 0, 0);
        for tr in traces.iter().skip(1).step_by(2) {
            for w in tr.cycles.windows(2) {
                if let Some(t) = w[1].detail.timing {
                    timed += 1;
                    relocks += usize::from(t.relocked);
                    strayed += usize::from(t.relocked && w[0].detail.timing.is_some());
                }
            }
        }
        println!("  re-timed cycles {timed}, relocks {relocks}, of which strayed {strayed}");
        if std::env::var("PROBE_DETAIL").is_ok() {
            for (tr, op) in traces.iter().skip(1).step_by(2).zip(&ops) {
                let from = tr.cycles[0].t + super::SETTLE_S;
                let cv = super::period_speed_cv(tr, 2, 1.0 / op.frequency_hz, from);
                let bad: Vec<String> = cv.iter().map(|c| format!("{c:.2}")).collect();
                println!(
                    "  {} {:?} κ {:.1} A {:.3} f {:.2} v {:.2}: {}",
                    op.label,
                    op.steering,
                    op.turn_curvature,
                    op.amplitude_m,
                    op.frequency_hz,
                    op.speed_mps,
                    bad.join(" ")
                );
            }
        }
        runs.push((sessions, traces));
    }
    // The re-timed robot's shape against the one the paper's law drew on the same commands.
    let window = super::SETTLE_S;
    for (i, name) in [(1, "wave"), (2, "cycloid")] {
        let mut d = Vec::new();
        for ((a, b), op) in runs[1]
            .1
            .iter()
            .zip(&runs[0].1)
            .skip(1)
            .step_by(2)
            .zip(&ops)
        {
            let from = a.cycles[0].t + window;
            d.extend(super::shape_distances(a, b, i, 1.0 / op.frequency_hz, from));
        }
        println!(
            "{name}: shape RMS against the underlying law's p50 {:.2} p90 {:.2} max {:.2} mm ({} periods)",
            1e3 * percentile(&d, 0.5),
            1e3 * percentile(&d, 0.9),
            1e3 * percentile(&d, 1.0),
            d.len()
        );
    }
}

/// Per-window fidelity of the operators `POP_OPS` names, with how `θ*` moved inside each window
/// (mean ± std per entry); with `PROBE_RES`, the pointwise residuals (mm) of the shared windows
/// in which SC scored worse than 1.3 × DC (a development tool).
#[test]
#[ignore]
fn fidelity_probe() {
    let p = shipped();
    let names = pop_ops();
    let mpc = knobbed_mpc();
    let skills = control_core::skill::builtin_skills();
    let w_s = p.fidelity_window_s;
    for op in p
        .operators()
        .unwrap()
        .iter()
        .filter(|o| names.contains(&o.label))
    {
        let sessions = p.sessions(std::slice::from_ref(op), &mpc).unwrap();
        let dc = run_session(&sessions[0], &mut ()).unwrap();
        let sc = run_session(&sessions[1], &mut ()).unwrap();
        println!("== {} {:?}", op.label, op.skills);
        for w in fidelity::window_fidelity(&dc, &sc, &skills, SETTLE_S, w_s, p.turn_threshold) {
            let inside = |c: &&CycleRecord| c.t >= w.t && c.t < w.t + w_s;
            let (cs, cd): (Vec<_>, Vec<_>) = (
                sc.cycles.iter().filter(inside).collect(),
                dc.cycles.iter().filter(inside).collect(),
            );
            let th: Vec<&Vec<f64>> = cs
                .iter()
                .filter(|c| c.chosen == Some(w.skill))
                .filter_map(|c| c.detail.theta_star.as_ref())
                .collect();
            let n = th.len().max(1) as f64;
            let stats: Vec<String> = (0..th.first().map_or(0, |t| t.len()))
                .map(|d| {
                    let m = th.iter().map(|t| t[d]).sum::<f64>() / n;
                    let s = (th.iter().map(|t| (t[d] - m).powi(2)).sum::<f64>() / n).sqrt();
                    format!("{m:.3}±{s:.3}")
                })
                .collect();
            println!(
                "{:6.2} skill {} turn {} shared {} floor {:.2} dc {:.2} sc {:.2} mm (SC/DC {:.2}) θ* {}",
                w.t,
                w.skill,
                w.turning,
                w.shared,
                w.rms_intended_m * 1e3,
                w.rms_dc_m * 1e3,
                w.rms_sc_m * 1e3,
                w.ratio(),
                stats.join(" ")
            );
            if std::env::var("PROBE_RES").is_err() || !w.shared || w.ratio() <= 1.3 {
                continue;
            }
            let t: Vec<f64> = cd.iter().map(|c| c.t).collect();
            let residuals = |x: Vec<[f64; 2]>| -> Vec<f64> {
                let pattern = skills[w.skill].as_ref();
                let cfg = fidelity::local_config();
                let fit = control_core::measures::local_fit_x(pattern, &t, &x, &cfg).unwrap();
                let tau: Vec<f64> = t.iter().map(|v| v - t[0]).collect();
                let mut ev = control_core::model::PathEval::default();
                let start = fit.start.unwrap();
                control_core::model::evaluate_path(
                    pattern, &fit.theta, start, &tau, false, &mut ev,
                );
                ev.x.iter()
                    .zip(&x)
                    .map(|(a, b)| 1e3 * (a[0] - b[0]).hypot(a[1] - b[1]))
                    .collect()
            };
            let rs = residuals(cs.iter().map(|c| c.executed).collect());
            let rd = residuals(cd.iter().map(|c| c.executed).collect());
            let ri = residuals(cd.iter().map(|c| c.intended_position).collect());
            for k in (0..rs.len().min(cs.len())).step_by(4) {
                let th = cs[k].detail.theta_star.as_deref().unwrap_or(&[]);
                let at = |j: usize| th.get(j).copied().unwrap_or(f64::NAN);
                println!(
                    "    {:6.2} residual sc {:5.2} dc {:5.2} intended {:5.2} {:?} θ* v0 {:.3} φ0 {:.2} φ1 {:.1}",
                    cs[k].t, rs[k], rd[k], ri[k], cs[k].status, at(0), at(2), at(3)
                );
            }
        }
    }
}

/// Fidelity against its floor by operator group, skill and whether SC imposed the skill
/// throughout (a development tool: `POP_SUBSET=n` for fewer operators).
#[test]
#[ignore]
fn fidelity_floor_probe() {
    let mut p = shipped();
    if let Ok(n) = std::env::var("POP_SUBSET") {
        p = p.subset(n.parse().unwrap());
    }
    let ops = p.operators().unwrap();
    let mpc = knobbed_mpc();
    let sessions = p.sessions(&ops, &mpc).unwrap();
    let traces = run_all(&sessions);
    let skills = control_core::skill::builtin_skills();
    let mut rows: Vec<(String, usize, bool, WindowFidelity)> = Vec::new();
    for (op, pair) in ops.iter().zip(traces.chunks(2)) {
        let group = op.label.split('/').next().unwrap().to_string();
        let start = pair[1].cycles[0].t + measure::SETTLE_S;
        for w in fidelity::window_fidelity(
            &pair[0],
            &pair[1],
            &skills,
            start,
            p.fidelity_window_s,
            p.turn_threshold,
        ) {
            rows.push((group.clone(), w.skill, w.shared, w));
        }
    }
    for group in ["board", "open", "struggling", "all"] {
        for skill in [1, 2] {
            for shared in [true, false] {
                let sel: Vec<&WindowFidelity> = rows
                    .iter()
                    .filter(|r| (group == "all" || r.0 == group) && r.1 == skill && r.2 == shared)
                    .map(|r| &r.3)
                    .collect();
                let q = |f: &dyn Fn(&WindowFidelity) -> f64, x: f64| {
                    measure::percentile(&sel.iter().map(|w| f(w)).collect::<Vec<_>>(), x)
                };
                println!(
                    "{group:10} skill {skill} shared {shared:5} n {:4}  sc/dc {:.2} {:.2}  floor {:.2} {:.2}  sc/floor {:.2} {:.2}  dc {:.2}mm",
                    sel.len(),
                    q(&|w| w.ratio(), 0.5), q(&|w| w.ratio(), 0.9),
                    q(&|w| w.floor_ratio(), 0.5), q(&|w| w.floor_ratio(), 0.9),
                    q(&|w| w.rms_sc_m / w.rms_intended_m, 0.5), q(&|w| w.rms_sc_m / w.rms_intended_m, 0.9),
                    q(&|w| w.rms_dc_m * 1e3, 0.5),
                );
            }
        }
    }
}

/// Per segment `F_x` of the straight-route operators under SC with the default controller and
/// with the knobbed one, with the knobbed run's confident minimal-intervention cycles (a
/// development tool).
#[test]
#[ignore]
fn fx_probe() {
    let p = shipped();
    let ops = shipped_operators(|o| o.steering == Steering::None);
    let skills = control_core::skill::builtin_skills();
    let cfg = control_core::measures::MeasureConfig::default();
    let (base, knobbed) = (MpcConfig::default(), knobbed_mpc());
    for op in &ops {
        let run = |mpc: &MpcConfig| -> Vec<SessionTrace> {
            p.sessions(std::slice::from_ref(op), mpc)
                .unwrap()
                .iter()
                .map(|s| run_session(s, &mut ()).unwrap())
                .collect()
        };
        let (a, b) = (run(&base), run(&knobbed));
        for (i, pattern) in skills.iter().enumerate().skip(1) {
            let fa = segments::segment_fx(&a[0], &a[1], i, pattern, SETTLE_S, &cfg).unwrap();
            let fb = segments::segment_fx(&b[0], &b[1], i, pattern, SETTLE_S, &cfg).unwrap();
            let gated = b[1]
                .cycles
                .iter()
                .filter(|c| c.truth == Some(i) && c.mode == Mode::MinimalIntervention)
                .filter(|c| {
                    c.detail
                        .identified
                        .is_some_and(|k| c.posterior[k] >= knobbed.min_confidence)
                })
                .count();
            for (x, y) in fa.iter().zip(&fb) {
                println!(
                    "{:10} {} fx DC {:.4} SC {:.4} -> {:.4} ({:+.0} %) intended {:.4} confident MI cycles {gated}",
                    op.label,
                    pattern.name(),
                    x.dc,
                    x.sc,
                    y.sc,
                    100.0 * (y.sc / x.sc - 1.0),
                    x.intended,
                );
            }
        }
    }
}

/// Per switch of a subset: how long the old skill was still imposed, when the misfit watch
/// fired, and the old skill's evidence every other cycle (`*` misfit, `o` the old skill
/// imposed; a development tool).
#[test]
#[ignore]
fn misfit_switch_probe() {
    let p = shipped().subset(2);
    let ops = p.operators().unwrap();
    let on = MpcConfig::default();
    for op in &ops {
        let sessions = p.sessions(std::slice::from_ref(op), &on).unwrap();
        let tr = run_session(&sessions[1], &mut ()).unwrap();
        for &s in &tr.switch_times {
            let c: Vec<_> = tr
                .cycles
                .iter()
                .filter(|c| c.t >= s && c.t < s + 1.5)
                .collect();
            let new = c.last().and_then(|c| c.truth);
            let before = tr
                .cycles
                .iter()
                .rev()
                .find(|c| c.t < s)
                .and_then(|c| c.truth);
            let old_n = c
                .iter()
                .filter(|c| c.chosen.is_some() && c.chosen == before)
                .count();
            let first_misfit = c.iter().find(|c| c.detail.misfit).map(|c| c.t - s);
            let ev: Vec<String> = c
                .iter()
                .take(20)
                .step_by(2)
                .map(|c| {
                    let l = before
                        .and_then(|b| c.detail.evidence.get(b).copied().flatten())
                        .map_or(f64::NAN, |e| e[0]);
                    format!(
                        "{:.0}{}",
                        l,
                        if c.detail.misfit {
                            "*"
                        } else if c.chosen == before && c.chosen.is_some() {
                            "o"
                        } else {
                            ""
                        }
                    )
                })
                .collect();
            println!(
                "{:10} {:5.2} {:?}->{:?} old {old_n:3} first misfit {:?} ℓ_old {}",
                op.label,
                s,
                before,
                new,
                first_misfit,
                ev.join(" ")
            );
        }
    }
}

/// The shipped population's shared-control sessions under [`knobbed_mpc`].
fn knobbed_sc_traces() -> Vec<SessionTrace> {
    let p = shipped();
    let ops = p.operators().unwrap();
    let sessions = p.sessions(&ops, &knobbed_mpc()).unwrap();
    let sc: Vec<SessionSpec> = sessions.into_iter().skip(1).step_by(2).collect();
    run_all(&sc)
}

/// The identifier's changes of choice over the population, true (to the true skill within 3 s of
/// a true switch) or false, and whether the misfit watch fired in the second before each (a
/// development tool).
#[test]
#[ignore]
fn switch_misfit_probe() {
    let traces = knobbed_sc_traces();
    let mut counts = std::collections::BTreeMap::<(bool, bool, bool), usize>::new();
    let mut pairs = std::collections::BTreeMap::<_, usize>::new();
    for tr in &traces {
        for (k, w) in tr.cycles.windows(2).enumerate() {
            let (a, b) = (&w[0], &w[1]);
            if a.detail.identified.is_none()
                || a.detail.identified == b.detail.identified
                || b.t < SETTLE_S
            {
                continue;
            }
            let real = tr.switch_times.iter().any(|&s| b.t >= s && b.t < s + 3.0)
                && b.detail.identified == b.truth;
            let from = tr.cycles[..=k + 1]
                .iter()
                .rev()
                .take_while(|c| c.t > b.t - 1.0);
            let fired = from.clone().any(|c| c.detail.misfit);
            let to_line = b.detail.identified == Some(0);
            *counts.entry((real, fired, to_line)).or_default() += 1;
            if !real {
                let key = (a.detail.identified, b.detail.identified, b.truth);
                *pairs.entry(key).or_default() += 1;
            }
        }
    }
    for ((real, fired, to_line), n) in counts {
        println!("true {real:5} misfit before {fired:5} to line {to_line:5}: {n}");
    }
    let name = |i: Option<usize>| i.map_or("-", |i| ["line", "wave", "cycloid"][i.min(2)]);
    for ((from, to, truth), n) in pairs {
        println!(
            "false: {} -> {} (truth {}): {n}",
            name(from),
            name(to),
            name(truth)
        );
    }
}

/// The executed velocity's change per cycle where the mode changes and where it does not, over
/// the population's SC sessions (a development tool: how bumpless the mode changes are).
#[test]
#[ignore]
fn mode_change_probe() {
    let traces = knobbed_sc_traces();
    let mut by_kind = std::collections::BTreeMap::<String, Vec<f64>>::new();
    let dvdt = |a: &CycleRecord, b: &CycleRecord| {
        (b.executed_velocity[0] - a.executed_velocity[0])
            .hypot(b.executed_velocity[1] - a.executed_velocity[1])
            / (b.t - a.t)
    };
    for tr in &traces {
        for w in tr.cycles.windows(8).filter(|w| w[0].t > SETTLE_S) {
            let (a, b) = (&w[1], &w[2]);
            let kind = if a.mode == b.mode {
                "same".to_string()
            } else {
                format!("{:?}->{:?}", a.mode, b.mode)
            };
            if a.mode != b.mode {
                // The largest step over the change and the five cycles after it.
                let after = w[1..].windows(2).map(|p| dvdt(&p[0], &p[1]));
                by_kind
                    .entry(format!("{kind} (+5 cycles, max)"))
                    .or_default()
                    .push(after.fold(0.0, f64::max));
            }
            by_kind.entry(kind).or_default().push(dvdt(a, b));
        }
    }
    let min_conf = knobbed_mpc().min_confidence;
    let mut why = std::collections::BTreeMap::<&str, usize>::new();
    for c in traces.iter().flat_map(|t| &t.cycles) {
        if c.mode != Mode::MinimalIntervention || c.t <= SETTLE_S {
            continue;
        }
        let confident = c
            .detail
            .identified
            .is_some_and(|k| c.posterior.get(k).is_some_and(|&p| p >= min_conf));
        let reason = match (confident, c.detail.misfit) {
            (false, _) => "MI: no confident skill",
            (true, true) => "MI: misfit",
            (true, false) => "MI: no admissible bend",
        };
        *why.entry(reason).or_default() += 1;
    }
    println!("{why:?}");
    for (kind, v) in by_kind {
        println!(
            "{kind:40} n {:6} |Δv|/Δt p50 {:6.2} p90 {:6.2} p99 {:6.2} max {:6.2} m/s²",
            v.len(),
            measure::percentile(&v, 0.5),
            measure::percentile(&v, 0.9),
            measure::percentile(&v, 0.99),
            v.iter().copied().fold(0.0, f64::max)
        );
    }
}

/// Per straight-route segment of `POP_OPS`' operators: `F_x` and its fitted `θ` for the DC and
/// SC robots and the intended path, then per second of the SC segment the mean `θ*` the
/// plans imposed and the robot's and the intended path's speeds (a development tool).
#[test]
#[ignore]
fn fx_segment_probe() {
    let p = shipped();
    let want = pop_ops();
    let ops = shipped_operators(|o| want.contains(&o.label));
    let skills = control_core::skill::builtin_skills();
    let cfg = control_core::measures::MeasureConfig::default();
    let mpc = knobbed_mpc();
    for op in &ops {
        let sessions = p.sessions(std::slice::from_ref(op), &mpc).unwrap();
        let (dc, sc) = (
            run_session(&sessions[0], &mut ()).unwrap(),
            run_session(&sessions[1], &mut ()).unwrap(),
        );
        for (i, pattern) in skills.iter().enumerate().skip(1) {
            let end = sc.cycles.last().map_or(0.0, |c| c.t);
            let mut bounds = vec![sc.cycles[0].t];
            bounds.extend(sc.switch_times.iter().copied());
            bounds.push(end);
            for seg in bounds.windows(2) {
                let pick = |tr| segments::segment_cycles(tr, seg, SETTLE_S, i);
                let (cd, cs) = (pick(&dc), pick(&sc));
                if cs.len() < 100 {
                    continue;
                }
                let fit = |c: &[&CycleRecord], f: fn(&CycleRecord) -> [f64; 2]| {
                    let t: Vec<f64> = c.iter().map(|c| c.t).collect();
                    let x: Vec<[f64; 2]> = c.iter().map(|c| f(c)).collect();
                    control_core::measures::fit_measure_x(pattern.as_ref(), &t, &x, &cfg).unwrap()
                };
                println!(
                    "{} {} {:.1}-{:.1} s",
                    op.label,
                    pattern.name(),
                    seg[0],
                    seg[1]
                );
                for (what, f) in [
                    ("dc", fit(&cd, |c| c.executed)),
                    ("sc", fit(&cs, |c| c.executed)),
                    ("intended", fit(&cs, |c| c.intended_position)),
                ] {
                    let th: Vec<String> = f.theta.iter().map(|v| format!("{v:.4}")).collect();
                    println!("  {what:9} F_x {:.4} theta [{}]", f.value, th.join(", "));
                }
                for chunk in cs.chunks(50) {
                    let th: Vec<&Vec<f64>> = chunk
                        .iter()
                        .filter_map(|c| c.detail.theta_star.as_ref())
                        .collect();
                    let mean_of =
                        |k: usize| th.iter().map(|t| t[k]).sum::<f64>() / th.len().max(1) as f64;
                    let speed = |f: fn(&CycleRecord) -> [f64; 2]| {
                        chunk.iter().map(|c| f(c)[0].hypot(f(c)[1])).sum::<f64>()
                            / chunk.len() as f64
                    };
                    let shared = chunk.iter().filter(|c| c.mode == Mode::Shared).count();
                    println!(
                        "  t {:5.1} shared {shared:2} chosen-right {:2} theta* v0 {:.3} r {:.4} f {:.2} | speed robot {:.3} intended {:.3}",
                        chunk[0].t,
                        chunk.iter().filter(|c| c.chosen == Some(i)).count(),
                        mean_of(0),
                        mean_of(4),
                        mean_of(5),
                        speed(|c| c.executed_velocity),
                        speed(|c| c.intended_velocity),
                    );
                }
            }
        }
    }
}
