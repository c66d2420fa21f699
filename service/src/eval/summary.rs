//! The evaluation's summary: the `--json` keys (the population's, then the paper's experiments
//! prefixed `iv_*`), built from the measured experiments, and its human-readable form.
//!
//! Contract: pure; a figure an experiment did not produce is `None` or NaN, never a panic.

use serde::Serialize;
use simulation::experiments::population::PopulationMetrics;
use simulation::experiments::SuiteMetrics;

use crate::bench::Percentiles;

/// The one-line summary. Field names are the JSON keys: the operator population's
/// (`ident_accuracy`, `switch_delay_p50_s`, `fx_sc_wave`, ..., `violations_sc`, and the
/// per-operator table `operators`), then the paper's experiments, prefixed `iv_*`.
#[derive(Clone, Debug, Serialize)]
pub struct EvalSummary {
    /// The operator population (see `simulation::experiments::population`).
    #[serde(flatten)]
    pub population: PopulationMetrics,
    /// IV-B: mean recognition delay of the switch over the recognised seeds (s).
    pub iv_b_switch_delay_s: Option<f64>,
    pub iv_b_switch_delay_max_s: Option<f64>,
    /// Seeds whose switch was recognised, of all.
    pub iv_b_switch_recognised: usize,
    pub iv_b_switch_sessions: usize,
    /// IV-B: identification accuracy of the settled shared-control cycles.
    pub iv_b_ident_accuracy: f64,
    /// The same with the standard scenario's tight turns (see the core's `GENTLE_TURNS`).
    pub iv_b_ident_accuracy_tight_turns: f64,
    /// IV-E: mean `F_x` per mode and skill (m²/s).
    pub iv_e_fx_dc_wave: f64,
    pub iv_e_fx_sc_wave: f64,
    pub iv_e_fx_dc_cycloid: f64,
    pub iv_e_fx_sc_cycloid: f64,
    /// IV-E: mean `F_h` per skill (m²/s³), the same commands in both modes.
    pub fh_wave: f64,
    pub fh_cycloid: f64,
    /// IV-C + IV-D: cycles whose robot samples left a true constraint, per mode.
    pub iv_cd_violations_dc: usize,
    pub iv_cd_violations_mi: usize,
    pub iv_cd_violations_sc: usize,
    /// IV-C + IV-D: deepest violation per mode (m).
    pub max_depth_dc_m: f64,
    pub max_depth_mi_m: f64,
    pub max_depth_sc_m: f64,
    /// IV-C: pattern amplitude kept (robot path over direct-control path), MI and SC.
    pub amplitude_kept_mi: Option<f64>,
    pub amplitude_kept_sc: Option<f64>,
    /// IV-D: minimum signed clearance to the moving edge per mode (m).
    pub edge_clearance_dc_m: Option<f64>,
    pub edge_clearance_mi_m: Option<f64>,
    pub edge_clearance_sc_m: Option<f64>,
    /// Latency sweep at 200 ms each way: RMS velocity error (m/s), compensated or not.
    pub latency_200ms_velocity_error_comp: Option<f64>,
    pub latency_200ms_velocity_error_nocomp: Option<f64>,
    /// MPC step wall time over the shared-control sessions (µs).
    /// Learned skills: the skills, and the five-skill population (`learned.md`).
    pub learned: Option<super::learned::LearnedSummary>,
    /// The velocity profile: both timing laws on a subset of the population (`profile.md`).
    pub velocity_profile: Option<super::profile::ProfileSummary>,
    pub cycle_us_p50: f64,
    pub cycle_us_p99: f64,
    pub cycle_us_max: f64,
    pub sessions: usize,
    pub simulated_s: f64,
    pub wall_s: f64,
}

pub(super) fn summarise(
    population: PopulationMetrics,
    m: &SuiteMetrics,
    timing: Percentiles,
    sessions: usize,
    simulated_s: f64,
    wall_s: f64,
) -> EvalSummary {
    let group = |skill: &str, mode: &str| m.user_study.group(skill, mode);
    let fx = |skill: &str, mode: &str| group(skill, mode).map_or(f64::NAN, |g| g.fx_mean);
    let fh = |skill: &str| group(skill, "dc").map_or(f64::NAN, |g| g.fh_mean);
    let safety = |mode: &str| {
        let b = m.boundary.mode(mode).map(|s| s.safety);
        let e = m.edge.mode(mode).map(|s| s.safety);
        match (b, e) {
            (Some(b), Some(e)) => Some(b.merge(e)),
            (b, e) => b.or(e),
        }
    };
    let violations = |mode: &str| safety(mode).map_or(0, |s| s.violating_cycles);
    let depth = |mode: &str| safety(mode).map_or(0.0, |s| s.max_depth_m);
    let clearance = |mode: &str| {
        m.edge
            .mode(mode)
            .and_then(|s| s.safety.min_edge_clearance_m)
    };
    let kept = |mode: &str| m.boundary.mode(mode).and_then(|s| s.amplitude_kept_mean);
    let latency = |compensated: bool| {
        m.latency
            .rows
            .iter()
            .find(|r| r.one_way_ms == 200.0 && r.compensated == compensated)
            .map(|r| r.velocity_error_rms)
    };
    EvalSummary {
        population,
        iv_b_switch_delay_s: m.switch.delay_mean_s,
        iv_b_switch_delay_max_s: m.switch.delay_max_s,
        iv_b_switch_recognised: m.switch.recognised,
        iv_b_switch_sessions: m.switch.sessions,
        iv_b_ident_accuracy: m.switch.accuracy,
        iv_b_ident_accuracy_tight_turns: m.switch_tight_turns.accuracy,
        iv_e_fx_dc_wave: fx("wave", "dc"),
        iv_e_fx_sc_wave: fx("wave", "sc"),
        iv_e_fx_dc_cycloid: fx("cycloid", "dc"),
        iv_e_fx_sc_cycloid: fx("cycloid", "sc"),
        fh_wave: fh("wave"),
        fh_cycloid: fh("cycloid"),
        iv_cd_violations_dc: violations("dc"),
        iv_cd_violations_mi: violations("mi"),
        iv_cd_violations_sc: violations("sc"),
        max_depth_dc_m: depth("dc"),
        max_depth_mi_m: depth("mi"),
        max_depth_sc_m: depth("sc"),
        amplitude_kept_mi: kept("mi"),
        amplitude_kept_sc: kept("sc"),
        edge_clearance_dc_m: clearance("dc"),
        edge_clearance_mi_m: clearance("mi"),
        edge_clearance_sc_m: clearance("sc"),
        latency_200ms_velocity_error_comp: latency(true),
        latency_200ms_velocity_error_nocomp: latency(false),
        learned: None,
        velocity_profile: None,
        cycle_us_p50: timing.p50,
        cycle_us_p99: timing.p99,
        cycle_us_max: timing.max,
        sessions,
        simulated_s,
        wall_s,
    }
}

/// A human-readable summary (several lines).
pub fn describe(s: &EvalSummary) -> String {
    let learned = s.learned.as_ref().map_or(String::new(), |l| {
        let skills: Vec<String> = l
            .by_skill
            .iter()
            .map(|b| {
                format!(
                    "{} {:.1} % (F_x SC/DC {:.2})",
                    b.skill,
                    100.0 * b.ident_accuracy,
                    b.fx_sc / b.fx_dc
                )
            })
            .collect();
        let fits: Vec<String> = l
            .skills
            .iter()
            .map(|k| format!("{} path RMS {:.2} mm", k.name, k.path_rms_mm))
            .collect();
        format!(
            "\nlearned skills ({}): {} operators, identification {:.1} % [{}], switch delay p50 {:.2} s",
            fits.join(", "),
            l.operators_n,
            100.0 * l.ident_accuracy,
            skills.join(", "),
            l.switch_delay_p50_s
        )
    });
    let profile = s.velocity_profile.as_ref().map_or(String::new(), |p| {
        let laws: Vec<String> = p
            .laws
            .iter()
            .map(|l| {
                let cv: Vec<String> = l
                    .skills
                    .iter()
                    .map(|k| format!("{} {:.3}", k.skill, k.speed_cv_p50))
                    .collect();
                format!("{:?} {}", l.profile, cv.join(" "))
            })
            .collect();
        format!(
            "\nvelocity profile (path-speed CV per period, p50): {}",
            laws.join("; ")
        )
    });
    describe_core(s) + &learned + &profile
}

fn describe_core(s: &EvalSummary) -> String {
    let opt = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
    let p = &s.population;
    format!(
        "population ({} operators): identification {:.1} % (turns {:.1} %, straights {:.1} %); switch delay p50 {:.2} s p95 {:.2} s ({} of {} switches never recognised); false switches {:.2}/min\n\
         population fidelity SC/DC wave p50 {:.2} p90 {:.2}, cycloid p50 {:.2} p90 {:.2}; SC better for {:.0} % (wave), {:.0} % (cycloid) of operators; floor (the intended path) wave p50 {:.2} p90 {:.2}, cycloid p50 {:.2} p90 {:.2}, better for {:.0} % / {:.0} %; F_x straight routes wave DC {:.4} SC {:.4} intended {:.4}, cycloid DC {:.4} SC {:.4} intended {:.4}; plan speed max {:.2} of the limit; SC violations {}\n\
         IV-B switch: recognised in {}/{} sessions, delay mean {} s (max {} s); settled identification {:.1} % (tight turns {:.1} %)\n\
         IV-C/D violations (cycles): DC {}  MI {}  SC {}; deepest DC {:.1} mm  MI {:.1} mm  SC {:.1} mm; amplitude kept MI {}  SC {}\n\
         IV-E F_x wave DC {:.4}  SC {:.4}; cycloid DC {:.4}  SC {:.4} (m²/s); F_h wave {:.3}, cycloid {:.3} (m²/s³)\n\
         latency 200 ms each way: velocity error {} (compensated) vs {} m/s (not)\n\
         MPC step p50 {:.0} µs  p99 {:.0} µs  max {:.0} µs; {} sessions, {:.0} s simulated in {:.1} s",
        p.operators_n, 100.0 * p.ident_accuracy, 100.0 * p.ident_accuracy_turns,
        100.0 * p.ident_accuracy_straights, p.switch_delay_p50_s, p.switch_delay_p95_s,
        p.switches_unrecognised, p.switches, p.false_switches_per_min,
        p.fidelity_ratio_p50_wave, p.fidelity_ratio_p90_wave, p.fidelity_ratio_p50_cycloid,
        p.fidelity_ratio_p90_cycloid, 100.0 * p.sc_better_share_wave,
        100.0 * p.sc_better_share_cycloid, p.fidelity_floor_p50_wave, p.fidelity_floor_p90_wave,
        p.fidelity_floor_p50_cycloid, p.fidelity_floor_p90_cycloid,
        100.0 * p.floor_better_share_wave, 100.0 * p.floor_better_share_cycloid, p.fx_dc_wave, p.fx_sc_wave, p.fx_floor_wave,
        p.fx_dc_cycloid, p.fx_sc_cycloid, p.fx_floor_cycloid, p.plan_speed_max_ratio, p.violations_sc,
        s.iv_b_switch_recognised, s.iv_b_switch_sessions, opt(s.iv_b_switch_delay_s), opt(s.iv_b_switch_delay_max_s),
        100.0 * s.iv_b_ident_accuracy, 100.0 * s.iv_b_ident_accuracy_tight_turns,
        s.iv_cd_violations_dc, s.iv_cd_violations_mi, s.iv_cd_violations_sc,
        1e3 * s.max_depth_dc_m, 1e3 * s.max_depth_mi_m, 1e3 * s.max_depth_sc_m,
        opt(s.amplitude_kept_mi), opt(s.amplitude_kept_sc),
        s.iv_e_fx_dc_wave, s.iv_e_fx_sc_wave, s.iv_e_fx_dc_cycloid, s.iv_e_fx_sc_cycloid, s.fh_wave, s.fh_cycloid,
        opt(s.latency_200ms_velocity_error_comp), opt(s.latency_200ms_velocity_error_nocomp),
        s.cycle_us_p50, s.cycle_us_p99, s.cycle_us_max, s.sessions, s.simulated_s, s.wall_s,
    )
}
