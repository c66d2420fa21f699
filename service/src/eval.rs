//! `service eval`: the paper's experiments (IV-B to IV-E) and a latency sweep, simulated closed
//! loop and faster than real time, with SVG plots and `metrics.json`.
//!
//! The sessions and their measures are the core's (`simulation::experiments`); this shell
//! runs the sessions on worker threads, times every MPC step with the wall clock, writes the
//! figures (drawn with [`crate::plot`]) and the metrics, and builds the one-line summary. No
//! network.

pub mod learned;
mod plots;
pub mod population;
pub mod profile;
mod summary;

use summary::summarise;
pub use summary::{describe, EvalSummary};

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use control_core::mpc::Assist;
use serde::Serialize;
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
    /// The learned-skills population; `None`: `config/population-learned.toml`.
    pub learned_population: Option<PathBuf>,
}

impl Default for EvalSettings {
    fn default() -> Self {
        Self {
            out: PathBuf::from("eval-out"),
            quick: false,
            threads: 1,
            population: None,
            learned_population: None,
        }
    }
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
    /// The learned-skills population (TOML, see config/population-learned.toml, the default).
    #[arg(long)]
    pub learned_population: Option<PathBuf>,
}

/// `service eval`: progress lines, the summary, and with `--json` the JSON line last.
pub fn main(args: EvalArgs) -> ExitCode {
    let settings = EvalSettings {
        out: args.out,
        quick: args.quick,
        threads: args.threads.max(1),
        population: args.population,
        learned_population: args.learned_population,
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

/// The figures: trajectories, the posterior at a switch, the user study, violations, latency
/// and cycle times.
fn write_figures(
    suite: &Suite,
    (sessions, traces): (&[(Part, SessionSpec)], &[SessionTrace]),
    metrics: &SuiteMetrics,
    all_shared_us: &[f64],
    timing: &Percentiles,
    out: &Path,
    files: &mut Vec<PathBuf>,
) -> Result<(), String> {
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
        files,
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
        files,
    )?;
    write(
        out,
        "user_study.svg",
        &plots::user_study(&metrics.user_study),
        files,
    )?;
    write(
        out,
        "violations.svg",
        &plots::violations(&metrics.boundary, &metrics.edge),
        files,
    )?;
    write(out, "latency.svg", &plots::latency(&metrics.latency), files)?;
    write(
        out,
        "cycle_times.svg",
        &plots::cycle_times(all_shared_us, timing.p50, timing.p99),
        files,
    )?;
    Ok(())
}

/// Every session of a run, in the order they run: the suite's, the population's, the learned
/// skills' population's and the velocity profile's other law.
struct Queue {
    suite: Suite,
    population: simulation::experiments::population::Population,
    /// The controller as `service run` has it by default.
    mpc: control_core::mpc::MpcConfig,
    operators: Vec<simulation::experiments::population::PopulationOperator>,
    learned: learned::LearnedPart,
    /// The velocity profile's operators (a subset of the population's).
    profile: (
        simulation::experiments::population::Population,
        Vec<simulation::experiments::population::PopulationOperator>,
    ),
    all: Vec<(Part, SessionSpec)>,
    /// Sessions of the first three parts (the rest are the profile's).
    lens: [usize; 3],
}

fn queue(settings: &EvalSettings, progress: &(dyn Fn(String) + Sync)) -> Result<Queue, String> {
    let suite = if settings.quick {
        Suite::quick()
    } else {
        Suite::standard()
    };
    let suite_sessions = suite.sessions().map_err(|e| e.to_string())?;
    let population = population::load(settings.population.as_deref(), settings.quick)?;
    let mpc = crate::config::ServiceConfig::default().mpc;
    let skills = population.controller_skills().map_err(|e| e.to_string())?;
    let (operators, pop_sessions) = population::tagged(&population, &mpc, &skills)?;
    let (learned, learned_sessions) = learned::sessions(
        settings.learned_population.as_deref(),
        settings.quick,
        &mpc,
        progress,
    )?;
    let (profile_pop, profile_ops, profile_sessions) = profile::sessions(&population, &mpc)?;
    let lens = [
        suite_sessions.len(),
        pop_sessions.len(),
        learned_sessions.len(),
    ];
    let all = suite_sessions
        .into_iter()
        .chain(pop_sessions)
        .chain(learned_sessions)
        .chain(profile_sessions)
        .collect();
    Ok(Queue {
        suite,
        population,
        mpc,
        operators,
        learned,
        profile: (profile_pop, profile_ops),
        all,
        lens,
    })
}

/// `all` cut into consecutive parts of `lens` items, and the rest.
fn cut<T>(all: &[T], lens: [usize; 3]) -> [&[T]; 4] {
    let (a, rest) = all.split_at(lens[0]);
    let (b, rest) = rest.split_at(lens[1]);
    let (c, d) = rest.split_at(lens[2]);
    [a, b, c, d]
}

/// The wall-clock time of every shared-control session's MPC steps (µs).
fn shared_cycle_us(sessions: &[(Part, SessionSpec)], times: &[Vec<f64>]) -> Vec<f64> {
    sessions
        .iter()
        .zip(times)
        .filter(|((_, s), _)| s.assist() == Assist::Shared)
        .flat_map(|(_, t)| t.iter().copied())
        .collect()
}

/// Runs the experiments, writes the figures and `metrics.json` into `settings.out`.
pub fn run(
    settings: &EvalSettings,
    progress: &(dyn Fn(String) + Sync),
) -> Result<EvalReport, String> {
    let wall = Instant::now();
    let q = queue(settings, progress)?;
    let all = &q.all;
    progress(format!(
        "eval: {} sessions ({} of {} operators) on {} threads",
        all.len(),
        all.len() - q.lens[0],
        q.operators.len(),
        settings.threads
    ));
    let results = run_all(all, settings.threads, progress)?;
    let (all_traces, times): (Vec<SessionTrace>, Vec<Vec<f64>>) = results.into_iter().unzip();
    let [sessions, pop_sessions, learned_sessions, profile_sessions] = cut(all, q.lens);
    let [traces, pop_traces, learned_traces, profile_traces] = cut(&all_traces, q.lens);
    let (suite, pop, mpc, operators) = (&q.suite, &q.population, &q.mpc, &q.operators);
    std::fs::create_dir_all(&settings.out)
        .map_err(|e| format!("creating {}: {e}", settings.out.display()))?;
    let mut files = Vec::new();
    progress("eval: measuring the population (recognition, fidelity, F_x)".into());
    let pop_metrics = population::measure(
        pop,
        operators,
        pop_sessions,
        pop_traces,
        mpc,
        &settings.out,
        &mut files,
    )?;
    progress("eval: measuring the learned skills' population".into());
    let learned_summary = learned::measure(
        &q.learned,
        learned_sessions,
        learned_traces,
        mpc,
        &settings.out,
        &mut files,
    )?;
    progress("eval: measuring the velocity profile (both timing laws)".into());
    let profile_summary = profile::report(
        (&q.profile.0, &q.profile.1),
        (operators, pop_sessions, pop_traces),
        (profile_sessions, profile_traces),
        mpc,
        &settings.out,
        &mut files,
    )?;
    progress("eval: measuring (F_h, F_x fits)".into());
    let metrics = suite
        .evaluate(sessions, traces)
        .map_err(|e| e.to_string())?;

    let all_shared_us = shared_cycle_us(all, &times);
    let timing = Percentiles::of(&mut all_shared_us.clone());
    let simulated_s: f64 = all.iter().map(|(_, s)| s.duration_s).sum();

    write_figures(
        suite,
        (sessions, traces),
        &metrics,
        &all_shared_us,
        &timing,
        &settings.out,
        &mut files,
    )?;

    let mut summary = summarise(
        pop_metrics,
        &metrics,
        timing,
        all.len(),
        simulated_s,
        wall.elapsed().as_secs_f64(),
    );
    summary.learned = Some(learned_summary);
    summary.velocity_profile = Some(profile_summary);
    let json = serde_json::to_string_pretty(&MetricsFile {
        summary: &summary,
        experiments: &metrics,
    })
    .map_err(|e| e.to_string())?;
    write(&settings.out, "metrics.json", &json, &mut files)?;
    Ok(EvalReport { summary, files })
}

#[cfg(test)]
mod tests;
