//! `service bench`: the full control cycle on synthetic operator data, timed per stage.
//!
//! Each cycle: the simulated operator's new sample joins the window; the MPC step estimates
//! every skill, identifies, optimises with the board boundary and the moving edge of
//! [`Scenario`] active; IK turns the horizon into joints. The plan is executed exactly, so the
//! run is closed loop, deterministic in its outcome, and faster than real time. Wall-clock time is
//! measured only here, at the edge, around the pure core calls.
//!
//! Scale: `skills` beyond the three built-ins adds slanted waves ([`SlantedWave`], distinct
//! patterns that cost what a learned skill of that shape would). The operator streams at the
//! loop rate unless `sample_rate_hz` says faster (the cycle's cost should not follow it: the
//! estimation window is averaged onto a fixed grid), and a cycle longer than the period is a
//! deadline miss. Cycles are paced at the
//! loop rate unless `paced` is off: a cold search runs on the second core between cycles.
//! `keep_out` adds keep-out polygons to the scenario; beside one, most cycles are constrained
//! and each takes more SQP iterations (the skill's bend, and minimal intervention when shared
//! control falls back to it).

use std::time::{Duration, Instant};

use control_core::constraints::Environment;
use control_core::estimate::Sample;
use control_core::ik::{BoardFrame, IkConfig, IkSolver, DEMO_PREFERRED_POSTURE, DEMO_STANDOFF};
use control_core::joint_plan::JointPlanner;
use control_core::lwr::LwrModel;
use control_core::mpc::{Mode, MpcConfig, MpcController, MpcInput, MpcOutput};
use control_core::optimize::PlanStatus;
use control_core::skill::{builtin_skills, PatternJet, SeedHint, Skill, SkillPattern, MAX_RHO};
use serde::Serialize;
use simulation::operator_model::{NoviceProfile, SimOperator};

use crate::controller::laps::Laps;

use simulation::scenario::Scenario;

/// Settings of a benchmark run.
#[derive(Clone, Debug)]
pub struct BenchSettings {
    /// Control cycles to run.
    pub cycles: usize,
    /// Loop rate (Hz).
    pub rate_hz: f64,
    /// The operator's sample rate (Hz, at least the loop rate); `None`: the loop rate.
    pub sample_rate_hz: Option<f64>,
    /// Operator seed.
    pub seed: u64,
    /// Skills estimated every cycle: the built-ins, then their twins (1 to [`MAX_SKILLS`]).
    pub skills: usize,
    /// After the built-ins, the two learned skills (figure8, zigzag, learned from the
    /// simulated expert) before the twins.
    pub learned: bool,
    /// The controller's settings (`service bench --config`: a service configuration's `[mpc]`;
    /// `--velocity-profile` sets its timing law).
    pub mpc: MpcConfig,
    /// Start cycle `k` no earlier than `k / rate_hz` after the first, as the service does (a
    /// cold search of cycle `k` runs on the second core until cycle `k + 1`); unpaced, cycles
    /// run back to back and wait for those searches.
    pub paced: bool,
    /// Keep-out zones added to the scenario's board and moving edge (the polygons' own margins
    /// kept), as a tracker would report them.
    pub keep_out: Vec<control_core::constraints::Polygon>,
}

/// The most skills a benchmark runs.
pub const MAX_SKILLS: usize = 12;

/// The wave with its oscillation slanted by `gamma` from the lateral direction
/// (`ω = π/2 + γ`): a diagonal zig-zag, the scale benchmark's stand-in for a learned skill. It
/// costs what the wave costs and is a different pattern, so the operator's waves do not make it
/// ambiguous.
#[derive(Debug)]
pub struct SlantedWave {
    wave: Skill,
    gamma: f64,
    name: String,
}

impl SlantedWave {
    /// The wave slanted by `gamma` (rad), named `wave+45` for 45°.
    pub fn new(gamma: f64) -> Self {
        let wave = builtin_skills()
            .into_iter()
            .find(|s| s.name() == "wave")
            .expect("the wave is built in");
        Self {
            wave,
            gamma,
            name: format!("wave{:+.0}", gamma.to_degrees()),
        }
    }
}

impl SkillPattern for SlantedWave {
    fn name(&self) -> &str {
        &self.name
    }
    fn param_names(&self) -> &[&'static str] {
        self.wave.param_names()
    }
    fn bounds(&self) -> &[(f64, f64)] {
        self.wave.bounds()
    }
    fn scales(&self) -> &[f64] {
        self.wave.scales()
    }
    fn eval(&self, s: f64, rho: &[f64]) -> PatternJet {
        let mut jet = self.wave.eval(s, rho);
        jet.omega[0] += self.gamma;
        jet
    }
    fn shift(&self, rho: &mut [f64], ds: f64) {
        self.wave.shift(rho, ds)
    }
    fn canonicalize(&self, rho: &mut [f64]) {
        self.wave.canonicalize(rho)
    }
    fn seeds(&self, hint: &SeedHint) -> Vec<[f64; MAX_RHO]> {
        self.wave.seeds(hint)
    }
    fn is_degenerate(&self, rho: &[f64]) -> bool {
        self.wave.is_degenerate(rho)
    }
}

/// The slants of the benchmark's extra skills, in order (degrees).
const SLANTS_DEG: [f64; MAX_SKILLS - 3] =
    [45.0, -45.0, 60.0, -60.0, 30.0, -30.0, 75.0, -75.0, 90.0];

/// `n` skills: the built-ins in order, with `learned` the learned figure8 and zigzag, then
/// slanted waves `wave+45`, `wave-45`, `wave+60`, …
pub fn skill_set(n: usize, learned: bool) -> Result<Vec<Skill>, String> {
    if !(1..=MAX_SKILLS).contains(&n) {
        return Err(format!("--skills must be in 1..={MAX_SKILLS}, got {n}"));
    }
    let mut skills = builtin_skills();
    if learned {
        for name in simulation::demonstrations::NAMES {
            let file = simulation::demonstrations::learned(name).map_err(|e| e.to_string())?;
            skills.push(file.skill().map_err(|e| e.to_string())?);
        }
    }
    skills.truncate(n);
    for deg in SLANTS_DEG.iter().take(n.saturating_sub(skills.len())) {
        skills.push(std::sync::Arc::new(SlantedWave::new(deg.to_radians())));
    }
    Ok(skills)
}

impl Default for BenchSettings {
    fn default() -> Self {
        Self {
            cycles: 3000,
            rate_hz: 50.0,
            sample_rate_hz: None,
            seed: 7,
            skills: 3,
            learned: false,
            mpc: MpcConfig::default(),
            paced: true,
            keep_out: Vec::new(),
        }
    }
}

/// Percentiles of a set of durations, in µs.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
    pub n: usize,
}

impl Percentiles {
    /// Nearest-rank percentiles of `samples` (µs).
    pub fn of(samples: &mut [f64]) -> Self {
        if samples.is_empty() {
            return Self::default();
        }
        samples.sort_by(f64::total_cmp);
        let rank = |q: f64| {
            let i = ((q * samples.len() as f64).ceil() as usize).clamp(1, samples.len());
            samples[i - 1]
        };
        Self {
            p50: rank(0.50),
            p99: rank(0.99),
            max: samples[samples.len() - 1],
            n: samples.len(),
        }
    }
}

/// What a run measured. Field names are the JSON keys.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    pub cycles: usize,
    pub rate_hz: f64,
    /// The operator's sample rate (Hz).
    pub sample_rate_hz: f64,
    pub skills: usize,
    /// Keep-out zones in the scenario (`BenchSettings::keep_out`).
    pub keep_out_zones: usize,
    /// Cycles that took longer than the period `1 / rate_hz`.
    pub deadline_misses: usize,
    pub shared_cycles: usize,
    pub constrained_cycles: usize,
    pub infeasible_cycles: usize,
    pub ik_failures: usize,
    /// Plan points (SC and MI plans) outside the true constraints by more than 1e-6.
    pub violations: usize,
    /// Shared cycles whose chosen skill is the one the operator meant.
    pub ident_accuracy: f64,
    pub qp_solves_mean: f64,
    pub cycle_us_p50: f64,
    pub cycle_us_p99: f64,
    pub cycle_us_max: f64,
    pub estimate_us_p50: f64,
    pub estimate_us_p99: f64,
    pub identify_us_p50: f64,
    pub optimize_us_p50: f64,
    pub optimize_us_p99: f64,
    pub ik_us_p50: f64,
    pub ik_us_p99: f64,
    /// Time spent in cycles over simulated time (the loop's duty).
    pub realtime_factor: f64,
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

/// Plan points outside `env` by more than 1e-6.
fn count_violations(env: &Environment, times: &[f64], positions: &[[f64; 2]]) -> usize {
    times
        .iter()
        .zip(positions)
        .skip(1)
        .filter(|(t, x)| env.position_violation(**x, **t) > 1e-6)
        .count()
}

/// What the cycles of a run measured so far: stage times (µs) and outcome counts.
#[derive(Default)]
struct Tally {
    cycle: Vec<f64>,
    est: Vec<f64>,
    ident: Vec<f64>,
    opt: Vec<f64>,
    ik: Vec<f64>,
    shared: usize,
    constrained: usize,
    infeasible: usize,
    ik_failures: usize,
    violations: usize,
    correct: usize,
    qp_solves: usize,
    planned: usize,
}

impl Tally {
    /// Adds one cycle's stage times: the whole cycle, IK, then the MPC laps that ran.
    fn record_times(&mut self, begin: Instant, ik_start: Instant, end: Instant, laps: &Laps) {
        self.cycle.push(us(end - begin));
        self.ik.push(us(end - ik_start));
        if let Some(d) = laps.estimate {
            self.est.push(us(d));
        }
        if let Some(d) = laps.identify {
            self.ident.push(us(d));
        }
        if let Some(d) = laps.optimize {
            self.opt.push(us(d));
        }
    }

    /// Adds one cycle's outcome: IK, plan status and violations, and whether the shared
    /// skill is the one the operator meant.
    fn record_outcome(
        &mut self,
        out: &MpcOutput,
        ik_ok: bool,
        env: &Environment,
        skills: &[Skill],
        meant: &Skill,
    ) {
        self.ik_failures += usize::from(!ik_ok);
        if matches!(out.mode, Mode::Shared | Mode::MinimalIntervention) {
            self.planned += 1;
            self.qp_solves += out.qp_solves;
            self.violations += count_violations(env, &out.times, &out.positions);
            match out.status {
                PlanStatus::Feasible => self.constrained += 1,
                PlanStatus::Infeasible => self.infeasible += 1,
                PlanStatus::Unconstrained => {}
            }
        }
        if out.mode == Mode::Shared {
            self.shared += 1;
            if out.skill.map(|i| skills[i].name()) == Some(meant.name()) {
                self.correct += 1;
            }
        }
    }

    /// The report of a run of `settings` with period `dt`.
    fn report(mut self, settings: &BenchSettings, dt: f64) -> BenchReport {
        let compute = self.cycle.iter().sum::<f64>() * 1e-6;
        let deadline_misses = self.cycle.iter().filter(|&&c| c > 1e6 * dt).count();
        let (c, e, i, o, j) = (
            Percentiles::of(&mut self.cycle),
            Percentiles::of(&mut self.est),
            Percentiles::of(&mut self.ident),
            Percentiles::of(&mut self.opt),
            Percentiles::of(&mut self.ik),
        );
        let (shared, correct, planned) = (self.shared, self.correct, self.planned);
        BenchReport {
            cycles: settings.cycles,
            rate_hz: settings.rate_hz,
            sample_rate_hz: settings.sample_rate_hz.unwrap_or(settings.rate_hz),
            skills: settings.skills,
            keep_out_zones: settings.keep_out.len(),
            deadline_misses,
            shared_cycles: shared,
            constrained_cycles: self.constrained,
            infeasible_cycles: self.infeasible,
            ik_failures: self.ik_failures,
            violations: self.violations,
            ident_accuracy: if shared > 0 {
                correct as f64 / shared as f64
            } else {
                0.0
            },
            qp_solves_mean: if planned > 0 {
                self.qp_solves as f64 / planned as f64
            } else {
                0.0
            },
            cycle_us_p50: c.p50,
            cycle_us_p99: c.p99,
            cycle_us_max: c.max,
            estimate_us_p50: e.p50,
            estimate_us_p99: e.p99,
            identify_us_p50: i.p50,
            optimize_us_p50: o.p50,
            optimize_us_p99: o.p99,
            ik_us_p50: j.p50,
            ik_us_p99: j.p99,
            realtime_factor: compute / (settings.cycles as f64 * dt),
        }
    }
}

/// The joint planner of the demo board with the default LWR and IK settings.
fn demo_joint_planner() -> Result<JointPlanner, String> {
    let solver =
        IkSolver::new(LwrModel::default(), IkConfig::default()).map_err(|e| e.to_string())?;
    Ok(JointPlanner::new(
        solver,
        BoardFrame::demo(),
        DEMO_STANDOFF,
        DEMO_PREFERRED_POSTURE,
    ))
}

/// Sleeps until `t` seconds after `wall`, if that is still ahead.
fn pace(wall: Instant, t: f64) {
    // Slept, as the service's loop waits for its next input: the figures include what
    // an idle core costs on waking (cold caches, a lower clock), `--unpaced` leaves it out.
    let due = wall + Duration::from_secs_f64(t);
    if let Some(wait) = due.checked_duration_since(Instant::now()) {
        std::thread::sleep(wait);
    }
}

/// Runs the benchmark.
pub fn run(settings: &BenchSettings) -> Result<BenchReport, String> {
    let scenario = Scenario::default();
    let script = scenario.operator(settings.seed, NoviceProfile::novice());
    let start = script.start;
    let mut operator = SimOperator::new(script).map_err(|e| e.to_string())?;
    let skills = skill_set(settings.skills, settings.learned)?;
    let cfg = settings.mpc.clone();
    let mut mpc = MpcController::new(skills.clone(), cfg, start, 0.0).map_err(|e| e.to_string())?;
    let mut joints = demo_joint_planner()?;
    let dt = 1.0 / settings.rate_hz;
    let keep = mpc.config().history_s();
    let mut window: Vec<Sample> = Vec::new();
    let sample_dt = 1.0 / settings.sample_rate_hz.unwrap_or(settings.rate_hz);
    if sample_dt > dt {
        return Err(format!(
            "the operator's sample rate ({} Hz) must be at least the loop rate ({} Hz)",
            1.0 / sample_dt,
            settings.rate_hz
        ));
    }
    let mut next_sample = 0u64;
    let mut tally = Tally::default();
    let wall = Instant::now();
    for k in 0..settings.cycles {
        let t = k as f64 * dt;
        // Every operator sample up to this cycle (one a cycle at the loop rate, the same times).
        let mut s = None;
        while next_sample as f64 * sample_dt <= t + 1e-9 * dt {
            let ts = next_sample as f64 * sample_dt;
            let sample = operator.sample(ts).map_err(|e| e.to_string())?;
            window.push(Sample { t: ts, h: sample.h });
            s = Some(sample);
            next_sample += 1;
        }
        let s = match s {
            Some(s) => s,
            None => operator.sample(t).map_err(|e| e.to_string())?,
        };
        let first = window.partition_point(|x| x.t < t - keep);
        window.drain(..first);
        let mut env = scenario.environment(t);
        env.obstacles
            .extend(settings.keep_out.iter().cloned().map(Into::into));
        if settings.paced {
            pace(wall, t);
        }

        let begin = Instant::now();
        let mut laps = Laps::start();
        let input = MpcInput {
            now: t,
            samples: &window,
            enabled: true,
            hold: false,
            env: &env,
            commit_until: None,
        };
        let out = mpc.step(&input, &mut laps).map_err(|e| e.to_string())?;
        let ik_start = Instant::now();
        let ik_ok = joints.plan(&out.times, &out.positions).is_ok();
        let end = Instant::now();

        tally.record_times(begin, ik_start, end, &laps);
        tally.record_outcome(out, ik_ok, &env, &skills, &s.skill);
    }
    Ok(tally.report(settings, dt))
}

/// A human-readable summary.
pub fn describe(r: &BenchReport) -> String {
    format!(
        "{} cycles at {} Hz (samples at {} Hz), {} skills, {} keep-out zones, {} deadline misses ({} shared, {} constrained, {} infeasible, {} IK failures, {} violations, identification {:.1} %)\n\
         cycle     p50 {:>8.1} µs   p99 {:>8.1} µs   max {:>8.1} µs\n\
         estimate  p50 {:>8.1} µs   p99 {:>8.1} µs\n\
         identify  p50 {:>8.1} µs\n\
         optimize  p50 {:>8.1} µs   p99 {:>8.1} µs   ({:.2} QPs per plan)\n\
         ik        p50 {:>8.1} µs   p99 {:>8.1} µs\n\
         cycles took {:.3} of real time",
        r.cycles, r.rate_hz, r.sample_rate_hz, r.skills, r.keep_out_zones, r.deadline_misses, r.shared_cycles, r.constrained_cycles, r.infeasible_cycles,
        r.ik_failures, r.violations, 100.0 * r.ident_accuracy,
        r.cycle_us_p50, r.cycle_us_p99, r.cycle_us_max,
        r.estimate_us_p50, r.estimate_us_p99,
        r.identify_us_p50,
        r.optimize_us_p50, r.optimize_us_p99, r.qp_solves_mean,
        r.ik_us_p50, r.ik_us_p99,
        r.realtime_factor,
    )
}

#[cfg(test)]
mod tests;
