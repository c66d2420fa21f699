//! The population's metrics: per operator, then pooled (the names are `service eval --json`'s).
//!
//! ```text
//! fidelity_ratio_pXX_<skill>  the XX-th percentile over all windows of the skill of r_SC / r_DC
//! sc_better_share_<skill>     operators whose median window ratio of the skill is below 1
//! fidelity_floor_pXX_<skill>  the same percentile of r_I / r_DC, the operator's intended path
//!                             fitted alike (`fidelity`): what following the route exactly
//!                             without any fast departure scores
//! floor_better_share_<skill>  operators whose median floor ratio of the skill is below 1
//! fx_<mode>_<skill>           mean F_x over the skill's segments of the straight-route
//!                             operators (φ = 0 is then true); `_all` over every operator
//! fx_floor_<skill>            the same of the operator's intended path over the same
//!                             segments: what following the operator's drift of amplitude and
//!                             frequency exactly, without tremor, bias or lag, scores
//! plan_speed_max_ratio        largest plan speed of any shared cycle / the plan speed limit
//! speed_cv_pXX (per skill)    the XX-th percentile over settled SC pattern periods of the
//!                             robot's path-speed coefficient of variation (`speed`)
//! ```

use serde::Serialize;

use control_core::error::{CoreError, CoreResult};
use control_core::measures::MeasureConfig;
use control_core::mpc::Assist;
use control_core::skill::{builtin_skills, Skill};

use super::super::metrics::{mean, VIOLATION_TOL};
use super::super::session::{SessionSpec, SessionTrace};
use super::fidelity::{tremor_acceleration, window_fidelity, WindowFidelity};
use super::measure::{per_min, percentile, ratio, recognition, tracks, Recognition, SETTLE_S};
use super::segments::segment_fx;
use super::speed::period_speed_cv;
use super::{Population, PopulationOperator, Steering};

/// One operator's row of the table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OperatorMetrics {
    pub label: String,
    pub steering: Steering,
    pub turn_curvature: f64,
    pub amplitude_m: f64,
    pub frequency_hz: f64,
    pub speed_mps: f64,
    pub skills: String,
    pub ident_accuracy: f64,
    pub ident_accuracy_turns: f64,
    pub ident_accuracy_straights: f64,
    pub switches: usize,
    /// Delay of each true switch (s; a missed one counts as its segment).
    pub switch_delays_s: Vec<f64>,
    pub switch_delay_max_s: f64,
    pub unrecognised: usize,
    pub false_switches_per_min: f64,
    /// Median window ratio `r_SC / r_DC` per skill (NaN without windows of it).
    pub fidelity_ratio_wave: f64,
    pub fidelity_ratio_cycloid: f64,
    pub fidelity_ratio_line: f64,
    /// Median window floor ratio `r_I / r_DC` per skill.
    pub fidelity_floor_wave: f64,
    pub fidelity_floor_cycloid: f64,
    /// High-frequency acceleration RMS, SC over DC.
    pub tremor_ratio: f64,
    pub plan_speed_max_mps: f64,
    pub violations_dc: usize,
    pub violations_sc: usize,
}

/// Everything measured on the population.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PopulationMetrics {
    pub operators_n: usize,
    pub ident_accuracy: f64,
    pub ident_accuracy_turns: f64,
    pub ident_accuracy_straights: f64,
    pub switches: usize,
    pub switches_unrecognised: usize,
    pub switch_delay_p50_s: f64,
    pub switch_delay_p95_s: f64,
    pub false_switches_per_min: f64,
    pub fx_dc_wave: f64,
    pub fx_sc_wave: f64,
    pub fx_dc_cycloid: f64,
    pub fx_sc_cycloid: f64,
    pub fx_dc_wave_all: f64,
    pub fx_sc_wave_all: f64,
    pub fx_dc_cycloid_all: f64,
    pub fx_sc_cycloid_all: f64,
    pub fx_floor_wave: f64,
    pub fx_floor_cycloid: f64,
    pub fidelity_ratio_p50_wave: f64,
    pub fidelity_ratio_p90_wave: f64,
    pub fidelity_ratio_p50_cycloid: f64,
    pub fidelity_ratio_p90_cycloid: f64,
    pub fidelity_ratio_p50_wave_turns: f64,
    pub fidelity_ratio_p90_wave_turns: f64,
    pub fidelity_ratio_p50_cycloid_turns: f64,
    pub fidelity_ratio_p90_cycloid_turns: f64,
    /// The same over the windows in which shared control imposed a skill throughout.
    pub fidelity_ratio_p50_wave_shared: f64,
    pub fidelity_ratio_p90_wave_shared: f64,
    pub fidelity_ratio_p50_cycloid_shared: f64,
    pub fidelity_ratio_p90_cycloid_shared: f64,
    /// Share of the windows that are such.
    pub fidelity_shared_share: f64,
    pub sc_better_share_wave: f64,
    pub sc_better_share_cycloid: f64,
    pub fidelity_floor_p50_wave: f64,
    pub fidelity_floor_p90_wave: f64,
    pub fidelity_floor_p50_cycloid: f64,
    pub fidelity_floor_p90_cycloid: f64,
    pub floor_better_share_wave: f64,
    pub floor_better_share_cycloid: f64,
    pub tremor_ratio_p50: f64,
    pub plan_speed_limit_mps: f64,
    pub plan_speed_max_ratio: f64,
    pub violations_dc: usize,
    pub violations_sc: usize,
    /// Per controller skill, in the controller's order.
    pub by_skill: Vec<SkillFigures>,
    pub operators: Vec<OperatorMetrics>,
}

/// The figures of one skill over the population (NaN where none of its cycles or segments).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SkillFigures {
    pub skill: String,
    /// Settled identification accuracy of the cycles meant as this skill.
    pub ident_accuracy: f64,
    /// Median delay of the switches to this skill (s).
    pub switch_delay_p50_s: f64,
    pub switches: usize,
    /// Mean F_x of its segments, straight routes, DC and SC.
    pub fx_dc: f64,
    pub fx_sc: f64,
    /// The same over every operator.
    pub fx_dc_all: f64,
    pub fx_sc_all: f64,
    /// Mean F_x of the operators' intended paths over the same segments, straight routes.
    pub fx_floor: f64,
    /// Path-speed coefficient of variation within a settled SC period: median, p90, count.
    pub speed_cv_p50: f64,
    pub speed_cv_p90: f64,
    pub speed_periods: usize,
}

/// The skill named `name`'s index in `skills`.
fn skill_index(skills: &[Skill], name: &str) -> Option<usize> {
    skills.iter().position(|s| s.name() == name)
}

/// The `q`-quantile of `r_SC / r_DC` over the windows of `skill` that `keep` accepts.
fn window_percentile(
    windows: &[WindowFidelity],
    skill: Option<usize>,
    q: f64,
    keep: &dyn Fn(&WindowFidelity) -> bool,
    of: fn(&WindowFidelity) -> f64,
) -> f64 {
    let v: Vec<f64> = windows
        .iter()
        .filter(|w| Some(w.skill) == skill && keep(w))
        .map(of)
        .collect();
    percentile(&v, q)
}

/// What the operators' rows add up to.
struct Pooled {
    rec: Recognition,
    windows: Vec<WindowFidelity>,
    fx: Vec<(bool, usize, Assist, f64)>,
    /// `(straight, skill, F_x)` of the intended path of each segment.
    fx_floor: Vec<(bool, usize, f64)>,
    /// `(skill, cv)` of every settled SC period.
    speed_cv: Vec<(usize, f64)>,
    tremor: Vec<f64>,
    plan_speed: f64,
    violations: [usize; 2],
}

impl Pooled {
    fn new() -> Self {
        Self {
            rec: Recognition::default(),
            windows: Vec::new(),
            fx: Vec::new(),
            fx_floor: Vec::new(),
            speed_cv: Vec::new(),
            tremor: Vec::new(),
            plan_speed: 0.0,
            violations: [0, 0],
        }
    }

    /// The population's metrics from the pooled measures and the operators' `rows`.
    fn metrics(
        &self,
        skills: &[Skill],
        rows: Vec<OperatorMetrics>,
        plan_speed_limit: f64,
    ) -> PopulationMetrics {
        let p = self;
        let fx =
            |straight: bool, skill: &str, mode: Assist| p.fx_mean(skills, straight, skill, mode);
        let pct = |skill: &str, q, keep: &dyn Fn(&WindowFidelity) -> bool, of| {
            window_percentile(&p.windows, skill_index(skills, skill), q, keep, of)
        };
        let ratio_of = WindowFidelity::ratio;
        let fid = |skill: &str, q, turns: bool| pct(skill, q, &|w| w.turning || !turns, ratio_of);
        let fid_shared = |skill: &str, q| pct(skill, q, &|w| w.shared, ratio_of);
        let floor = |skill: &str, q| pct(skill, q, &|_| true, WindowFidelity::floor_ratio);
        let better = |f: fn(&OperatorMetrics) -> f64| {
            let v: Vec<f64> = rows.iter().map(f).filter(|r| r.is_finite()).collect();
            ratio(v.iter().filter(|&&r| r < 1.0).count(), v.len())
        };
        let [ident_accuracy, ident_accuracy_turns, ident_accuracy_straights] = p.rec.accuracies();
        PopulationMetrics {
            operators_n: rows.len(),
            ident_accuracy,
            ident_accuracy_turns,
            ident_accuracy_straights,
            switches: p.rec.delays_s.len(),
            switches_unrecognised: p.rec.unrecognised,
            switch_delay_p50_s: percentile(&p.rec.delays_s, 0.5),
            switch_delay_p95_s: percentile(&p.rec.delays_s, 0.95),
            false_switches_per_min: per_min(p.rec.false_switches, p.rec.steady_s),
            fx_dc_wave: fx(true, "wave", Assist::Direct),
            fx_sc_wave: fx(true, "wave", Assist::Shared),
            fx_dc_cycloid: fx(true, "cycloid", Assist::Direct),
            fx_sc_cycloid: fx(true, "cycloid", Assist::Shared),
            fx_dc_wave_all: fx(false, "wave", Assist::Direct),
            fx_sc_wave_all: fx(false, "wave", Assist::Shared),
            fx_dc_cycloid_all: fx(false, "cycloid", Assist::Direct),
            fx_sc_cycloid_all: fx(false, "cycloid", Assist::Shared),
            fx_floor_wave: p.fx_floor_mean(skills, "wave"),
            fx_floor_cycloid: p.fx_floor_mean(skills, "cycloid"),
            fidelity_ratio_p50_wave: fid("wave", 0.5, false),
            fidelity_ratio_p90_wave: fid("wave", 0.9, false),
            fidelity_ratio_p50_cycloid: fid("cycloid", 0.5, false),
            fidelity_ratio_p90_cycloid: fid("cycloid", 0.9, false),
            fidelity_ratio_p50_wave_turns: fid("wave", 0.5, true),
            fidelity_ratio_p90_wave_turns: fid("wave", 0.9, true),
            fidelity_ratio_p50_cycloid_turns: fid("cycloid", 0.5, true),
            fidelity_ratio_p90_cycloid_turns: fid("cycloid", 0.9, true),
            fidelity_ratio_p50_wave_shared: fid_shared("wave", 0.5),
            fidelity_ratio_p90_wave_shared: fid_shared("wave", 0.9),
            fidelity_ratio_p50_cycloid_shared: fid_shared("cycloid", 0.5),
            fidelity_ratio_p90_cycloid_shared: fid_shared("cycloid", 0.9),
            fidelity_shared_share: ratio(
                p.windows.iter().filter(|w| w.shared).count(),
                p.windows.len(),
            ),
            sc_better_share_wave: better(|r| r.fidelity_ratio_wave),
            sc_better_share_cycloid: better(|r| r.fidelity_ratio_cycloid),
            fidelity_floor_p50_wave: floor("wave", 0.5),
            fidelity_floor_p90_wave: floor("wave", 0.9),
            fidelity_floor_p50_cycloid: floor("cycloid", 0.5),
            fidelity_floor_p90_cycloid: floor("cycloid", 0.9),
            floor_better_share_wave: better(|r| r.fidelity_floor_wave),
            floor_better_share_cycloid: better(|r| r.fidelity_floor_cycloid),
            tremor_ratio_p50: percentile(&p.tremor, 0.5),
            plan_speed_limit_mps: plan_speed_limit,
            plan_speed_max_ratio: p.plan_speed / plan_speed_limit,
            violations_dc: p.violations[0],
            violations_sc: p.violations[1],
            by_skill: p.by_skill(skills),
            operators: rows,
        }
    }

    /// Mean `F_x` of `skill`'s sessions under `mode` (NaN without any), on straight routes
    /// only when `straight`.
    fn fx_mean(&self, skills: &[Skill], straight: bool, skill: &str, mode: Assist) -> f64 {
        let i = skill_index(skills, skill);
        let v: Vec<f64> = self
            .fx
            .iter()
            .filter(|(s, k, m, _)| (*s || !straight) && Some(*k) == i && *m == mode)
            .map(|f| f.3)
            .collect();
        mean(&v).unwrap_or(f64::NAN)
    }

    /// Mean `F_x` of `skill`'s intended paths on straight routes (NaN without any).
    fn fx_floor_mean(&self, skills: &[Skill], skill: &str) -> f64 {
        let i = skill_index(skills, skill);
        let v: Vec<f64> = self
            .fx_floor
            .iter()
            .filter(|(s, k, _)| *s && Some(*k) == i)
            .map(|f| f.2)
            .collect();
        mean(&v).unwrap_or(f64::NAN)
    }

    /// Each skill's figures: recognition, switch delays, `F_x`, speed variation.
    fn by_skill(&self, skills: &[Skill]) -> Vec<SkillFigures> {
        let p = self;
        let fx =
            |straight: bool, skill: &str, mode: Assist| p.fx_mean(skills, straight, skill, mode);
        skills
            .iter()
            .enumerate()
            .map(|(i, sk)| {
                let [c, n] = p.rec.by_truth.get(&i).copied().unwrap_or_default();
                let of_skill = |pairs: &[(usize, f64)]| -> Vec<f64> {
                    pairs.iter().filter(|(k, _)| *k == i).map(|d| d.1).collect()
                };
                let delays = of_skill(&p.rec.delays_to);
                let cv = of_skill(&p.speed_cv);
                let name = sk.name();
                SkillFigures {
                    speed_cv_p50: percentile(&cv, 0.5),
                    speed_cv_p90: percentile(&cv, 0.9),
                    speed_periods: cv.len(),
                    skill: name.to_owned(),
                    ident_accuracy: ratio(c, n),
                    switch_delay_p50_s: percentile(&delays, 0.5),
                    switches: delays.len(),
                    fx_dc: fx(true, name, Assist::Direct),
                    fx_sc: fx(true, name, Assist::Shared),
                    fx_dc_all: fx(false, name, Assist::Direct),
                    fx_sc_all: fx(false, name, Assist::Shared),
                    fx_floor: p.fx_floor_mean(skills, name),
                }
            })
            .collect()
    }
}

impl Population {
    /// Measures the traces of [`Population::sessions`] (same order) for `operators`;
    /// `plan_speed_limit` is the configured limit (m/s) the plans' speeds are compared with.
    pub fn evaluate(
        &self,
        operators: &[PopulationOperator],
        sessions: &[SessionSpec],
        traces: &[SessionTrace],
        plan_speed_limit: f64,
    ) -> CoreResult<PopulationMetrics> {
        if traces.len() != 2 * operators.len() || sessions.len() != traces.len() {
            return Err(CoreError::InvalidConfig(format!(
                "population: {} traces for {} operators",
                traces.len(),
                operators.len()
            )));
        }
        let window = SETTLE_S;
        let skills = sessions
            .first()
            .map_or_else(builtin_skills, |s| s.skills.clone());
        let fx_cfg = MeasureConfig::default();
        let mut pooled = Pooled::new();
        let mut rows = Vec::new();
        for (op, pair) in operators.iter().zip(traces.chunks(2)) {
            let (dc, sc) = (&pair[0], &pair[1]);
            rows.push(self.operator_row(op, dc, sc, &skills, window, &fx_cfg, &mut pooled)?);
        }
        Ok(pooled.metrics(&skills, rows, plan_speed_limit))
    }

    #[allow(clippy::too_many_arguments)]
    fn operator_row(
        &self,
        op: &PopulationOperator,
        dc: &SessionTrace,
        sc: &SessionTrace,
        skills: &[Skill],
        window: f64,
        fx_cfg: &MeasureConfig,
        pooled: &mut Pooled,
    ) -> CoreResult<OperatorMetrics> {
        let start = sc.cycles.first().map_or(0.0, |c| c.t);
        let rec = recognition(
            &tracks(sc, self.turn_threshold, window),
            &sc.switch_times,
            window,
        );
        let windows = window_fidelity(
            dc,
            sc,
            skills,
            start + window,
            self.fidelity_window_s,
            self.turn_threshold,
        );
        let median = |name: &str, of: fn(&WindowFidelity) -> f64| {
            window_percentile(&windows, skill_index(skills, name), 0.5, &|_| true, of)
        };
        let median_ratio = |name: &str| median(name, WindowFidelity::ratio);
        let straight = op.steering == Steering::None;
        for (i, pattern) in skills.iter().enumerate() {
            if pattern.n_params() == 0 {
                continue;
            }
            for f in segment_fx(dc, sc, i, pattern, window, fx_cfg)? {
                pooled.fx.push((straight, i, dc.assist, f.dc));
                pooled.fx.push((straight, i, sc.assist, f.sc));
                pooled.fx_floor.push((straight, i, f.intended));
            }
            let period = 1.0 / op.frequency_hz;
            for cv in period_speed_cv(sc, i, period, start + window) {
                pooled.speed_cv.push((i, cv));
            }
        }
        let tremor_dc = tremor_acceleration(dc, start + window);
        let tremor_sc = tremor_acceleration(sc, start + window);
        let tremor_ratio = tremor_sc / tremor_dc.max(1e-12);
        pooled.tremor.push(tremor_ratio);
        let plan_speed = sc
            .cycles
            .iter()
            .filter(|c| c.mode != control_core::mpc::Mode::Hold)
            .map(|c| c.detail.plan_speed_max)
            .fold(0.0, f64::max);
        pooled.plan_speed = pooled.plan_speed.max(plan_speed);
        let violations = |t: &SessionTrace| {
            t.cycles
                .iter()
                .filter(|c| c.violation > VIOLATION_TOL)
                .count()
        };
        let (vd, vs) = (violations(dc), violations(sc));
        pooled.violations[0] += vd;
        pooled.violations[1] += vs;
        let [ident_accuracy, ident_accuracy_turns, ident_accuracy_straights] = rec.accuracies();
        let row = OperatorMetrics {
            label: op.label.clone(),
            steering: op.steering,
            turn_curvature: op.turn_curvature,
            amplitude_m: op.amplitude_m,
            frequency_hz: op.frequency_hz,
            speed_mps: op.speed_mps,
            skills: op.skills.join(">"),
            ident_accuracy,
            ident_accuracy_turns,
            ident_accuracy_straights,
            switches: rec.delays_s.len(),
            switch_delays_s: rec.delays_s.clone(),
            switch_delay_max_s: rec.delays_s.iter().copied().fold(f64::NAN, f64::max),
            unrecognised: rec.unrecognised,
            false_switches_per_min: per_min(rec.false_switches, rec.steady_s),
            fidelity_ratio_wave: median_ratio("wave"),
            fidelity_ratio_cycloid: median_ratio("cycloid"),
            fidelity_ratio_line: median_ratio("line"),
            fidelity_floor_wave: median("wave", WindowFidelity::floor_ratio),
            fidelity_floor_cycloid: median("cycloid", WindowFidelity::floor_ratio),
            tremor_ratio,
            plan_speed_max_mps: plan_speed,
            violations_dc: vd,
            violations_sc: vs,
        };
        pooled.rec.add(&rec);
        pooled.windows.extend(windows);
        Ok(row)
    }
}
