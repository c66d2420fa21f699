//! `service eval`: the paper's experiments (IV-B to IV-E) and a latency sweep, simulated closed
//! loop and faster than real time, with SVG plots and `metrics.json`.
//!
//! The sessions and their measures are the core's (`simulation::experiments`); this shell
//! runs the sessions on worker threads, times every MPC step with the wall clock, writes the
//! figures (drawn with [`crate::plot`]) and the metrics, and builds the one-line summary. No
//! network.

mod plots;
pub mod population;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use control_core::mpc::Assist;
use serde::Serialize;
use simulation::experiments::population::PopulationMetrics;
use simulation::experiments::{
    run_session, Part, SessionSpec, SessionTrace, StepClock, Suite, SuiteMetrics,
};

use crate::bench::Percentiles;

/// Settings of an evaluation run.
#[derive(Clone, Debug)]
pub struct EvalSettings {
    /// Where the plots and `metrics.json` go.
    pub out: PathBuf,
    /// Short sessions and few seeds (a smoke run).
    pub quick: bool,
    /// Worker threads for the sessions.
    pub threads: usize,
    /// The operator population (TOML); `None`: the shipped `config/population.toml`.
    pub population: Option<PathBuf>,
}

impl Default for EvalSettings {
    fn default() -> Self {
        Self {
            out: PathBuf::from("eval-out"),
            quick: false,
            threads: 1,
            population: None,
        }
    }
}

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
    pub cycle_us_p50: f64,
    pub cycle_us_p99: f64,
    pub cycle_us_max: f64,
    pub sessions: usize,
    pub simulated_s: f64,
    pub wall_s: f64,
}

/// Everything written to `metrics.json`.
#[derive(Serialize)]
struct MetricsFile<'a> {
    summary: &'a EvalSummary,
    experiments: &'a SuiteMetrics,
}

/// What a run produced.
#[derive(Clone, Debug)]
pub struct EvalReport {
    pub summary: EvalSummary,
    /// Files written, in order.
    pub files: Vec<PathBuf>,
}

/// Step times of one session, with the wall clock.
struct WallClock {
    begun: Option<Instant>,
    us: Vec<f64>,
}

impl StepClock for WallClock {
    fn step_begins(&mut self) {
        self.begun = Some(Instant::now());
    }
    fn step_ends(&mut self) {
        if let Some(b) = self.begun.take() {
            self.us.push(b.elapsed().as_secs_f64() * 1e6);
        }
    }
}

type SessionResult = Result<(SessionTrace, Vec<f64>), String>;

/// Arguments of `service eval`.
#[derive(Clone, Debug, clap::Args)]
pub struct EvalArgs {
    /// Directory for the plots and metrics.json.
    #[arg(long, default_value = "eval-out")]
    pub out: PathBuf,
    /// Print the summary as one JSON object on the last line.
    #[arg(long)]
    pub json: bool,
    /// Short sessions and few seeds (a smoke run of a few seconds).
    #[arg(long)]
    pub quick: bool,
    /// Worker threads for the sessions. One by default: on a loaded 2-core machine a second
    /// worker hardly shortens the run and it disturbs the step timing.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// The operator population (TOML, see config/population.toml, which is the default).
    #[arg(long)]
    pub population: Option<PathBuf>,
}

/// `service eval`: progress lines, the summary, and with `--json` the JSON line last.
pub fn main(args: EvalArgs) -> ExitCode {
    let settings = EvalSettings {
        out: args.out,
        quick: args.quick,
        threads: args.threads.max(1),
        population: args.population,
    };
    match run(&settings, &|line| println!("{line}")) {
        Ok(report) => {
            println!("{}", describe(&report.summary));
            for f in &report.files {
                println!("wrote {}", f.display());
            }
            if args.json {
                match serde_json::to_string(&report.summary) {
                    Ok(line) => println!("{line}"),
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Runs `sessions` on `threads` workers; `progress` gets a line per finished session.
fn run_all(
    sessions: &[(Part, SessionSpec)],
    threads: usize,
    progress: &(dyn Fn(String) + Sync),
) -> Result<Vec<(SessionTrace, Vec<f64>)>, String> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<SessionResult>>> =
        Mutex::new((0..sessions.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, 16) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some((_, spec)) = sessions.get(i) else {
                    break;
                };
                let started = Instant::now();
                let mut clock = WallClock {
                    begun: None,
                    us: Vec::with_capacity(spec.cycles()),
                };
                let result = run_session(spec, &mut clock)
                    .map(|t| (t, clock.us))
                    .map_err(|e| format!("{}: {e}", spec.label));
                let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                progress(format!(
                    "[{n:>3}/{}] {} ({:.1} s simulated in {:.2} s)",
                    sessions.len(),
                    spec.label,
                    spec.duration_s,
                    started.elapsed().as_secs_f64()
                ));
                if let Ok(mut r) = results.lock() {
                    r[i] = Some(result);
                }
            });
        }
    });
    results
        .into_inner()
        .map_err(|_| "a worker panicked".to_string())?
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err("a session did not run".into())))
        .collect()
}

fn write(out: &Path, name: &str, text: &str, files: &mut Vec<PathBuf>) -> Result<(), String> {
    let path = out.join(name);
    std::fs::write(&path, text).map_err(|e| format!("writing {}: {e}", path.display()))?;
    files.push(path);
    Ok(())
}

fn find<'a>(
    sessions: &[(Part, SessionSpec)],
    traces: &'a [SessionTrace],
    part: Part,
    label: &str,
) -> Result<&'a SessionTrace, String> {
    sessions
        .iter()
        .zip(traces)
        .find(|((p, s), _)| *p == part && s.label == label)
        .map(|(_, t)| t)
        .ok_or_else(|| format!("no session `{label}`"))
}

/// Runs the experiments, writes the figures and `metrics.json` into `settings.out`.
pub fn run(
    settings: &EvalSettings,
    progress: &(dyn Fn(String) + Sync),
) -> Result<EvalReport, String> {
    let wall = Instant::now();
    let suite = if settings.quick {
        Suite::quick()
    } else {
        Suite::standard()
    };
    let suite_sessions = suite.sessions().map_err(|e| e.to_string())?;
    let n_suite = suite_sessions.len();
    let pop = population::load(settings.population.as_deref(), settings.quick)?;
    // The controller as `service run` has it by default.
    let mpc = crate::config::ServiceConfig::default().mpc;
    let (operators, pop_sessions) = population::tagged(&pop, &mpc)?;
    let all: Vec<(Part, SessionSpec)> = suite_sessions.into_iter().chain(pop_sessions).collect();
    progress(format!(
        "eval: {} sessions ({} of {} operators) on {} threads",
        all.len(),
        all.len() - n_suite,
        operators.len(),
        settings.threads
    ));
    let results = run_all(&all, settings.threads, progress)?;
    let (all_traces, times): (Vec<SessionTrace>, Vec<Vec<f64>>) = results.into_iter().unzip();
    let (sessions, pop_sessions) = all.split_at(n_suite);
    let (traces, pop_traces) = all_traces.split_at(n_suite);
    std::fs::create_dir_all(&settings.out)
        .map_err(|e| format!("creating {}: {e}", settings.out.display()))?;
    let mut files = Vec::new();
    progress("eval: measuring the population (recognition, fidelity, F_x)".into());
    let pop_metrics = population::measure(
        &pop,
        &operators,
        pop_sessions,
        pop_traces,
        &mpc,
        &settings.out,
        &mut files,
    )?;
    progress("eval: measuring (F_h, F_x fits)".into());
    let metrics = suite
        .evaluate(sessions, traces)
        .map_err(|e| e.to_string())?;

    let mut shared_us: Vec<f64> = all
        .iter()
        .zip(&times)
        .filter(|((_, s), _)| s.assist() == Assist::Shared)
        .flat_map(|(_, t)| t.iter().copied())
        .collect();
    let all_shared_us = shared_us.clone();
    let timing = Percentiles::of(&mut shared_us);
    let simulated_s: f64 = all.iter().map(|(_, s)| s.duration_s).sum();
    let out = settings.out.as_path();

    // Figures.
    let first_seed = |seeds: &[u64]| seeds.first().copied().unwrap_or(1);
    let e = first_seed(&suite.edge.seeds);
    let b = first_seed(&suite.boundary.seeds);
    let bskill = suite.boundary.skills.first().cloned().unwrap_or_default();
    let boundary = ["dc", "mi", "sc"].map(|m| {
        find(
            sessions,
            traces,
            Part::Boundary,
            &format!("boundary {bskill} seed {b} {m}"),
        )
    });
    let [bdc, bmi, bsc] = boundary;
    write(
        out,
        "trajectories.svg",
        &plots::trajectories(
            find(sessions, traces, Part::Edge, &format!("edge seed {e} dc"))?,
            find(sessions, traces, Part::Edge, &format!("edge seed {e} sc"))?,
            &suite.edge.scenario,
            suite.edge.duration_s.min(20.0),
            [bdc?, bmi?, bsc?],
            &suite.boundary.board,
        ),
        &mut files,
    )?;
    let s = first_seed(&suite.switch.seeds);
    let st = first_seed(&suite.switch_tight_turns.seeds);
    let recognised =
        |m: &simulation::experiments::SwitchMetrics| m.runs.first().and_then(|r| r.recognised_s);
    write(
        out,
        "posterior.svg",
        &plots::posterior(&[
            (
                "IV-B skill posterior, wave → cycloid (gentle turns at the board's edges)",
                find(sessions, traces, Part::Switch, &format!("switch seed {s}"))?,
                recognised(&metrics.switch),
            ),
            (
                "the same with the standard scenario's tight turns (15 1/m)",
                find(
                    sessions,
                    traces,
                    Part::SwitchTightTurns,
                    &format!("switch tight turns seed {st}"),
                )?,
                recognised(&metrics.switch_tight_turns),
            ),
        ]),
        &mut files,
    )?;
    write(
        out,
        "user_study.svg",
        &plots::user_study(&metrics.user_study),
        &mut files,
    )?;
    write(
        out,
        "violations.svg",
        &plots::violations(&metrics.boundary, &metrics.edge),
        &mut files,
    )?;
    write(
        out,
        "latency.svg",
        &plots::latency(&metrics.latency),
        &mut files,
    )?;
    write(
        out,
        "cycle_times.svg",
        &plots::cycle_times(&all_shared_us, timing.p50, timing.p99),
        &mut files,
    )?;

    let summary = summarise(
        pop_metrics,
        &metrics,
        timing,
        all.len(),
        simulated_s,
        wall.elapsed().as_secs_f64(),
    );
    let json = serde_json::to_string_pretty(&MetricsFile {
        summary: &summary,
        experiments: &metrics,
    })
    .map_err(|e| e.to_string())?;
    write(out, "metrics.json", &json, &mut files)?;
    Ok(EvalReport { summary, files })
}

fn summarise(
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
    let opt = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
    let p = &s.population;
    format!(
        "population ({} operators): identification {:.1} % (turns {:.1} %, straights {:.1} %); switch delay p50 {:.2} s p95 {:.2} s ({} of {} switches never recognised); false switches {:.2}/min\n\
         population fidelity SC/DC wave p50 {:.2} p90 {:.2}, cycloid p50 {:.2} p90 {:.2}; SC better for {:.0} % (wave), {:.0} % (cycloid) of operators; F_x straight routes wave DC {:.4} SC {:.4}, cycloid DC {:.4} SC {:.4}; plan speed max {:.2} of the limit; SC violations {}\n\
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
        100.0 * p.sc_better_share_cycloid, p.fx_dc_wave, p.fx_sc_wave, p.fx_dc_cycloid,
        p.fx_sc_cycloid, p.plan_speed_max_ratio, p.violations_sc,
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

#[cfg(test)]
mod tests;
