//! Measures of a session trace: violations and clearances, switch recognition, identification
//! accuracy, fit measures of the executed path and of the commands, tracking errors.

use control_core::error::{CoreError, CoreResult};
use control_core::measures::{fit_measure_h, fit_measure_x, FitMeasure, MeasureConfig};
use control_core::model::RHO;
use control_core::mpc::Mode;
use control_core::skill::SkillPattern;

use control_core::constraints::Environment;

use super::session::{CycleRecord, SessionTrace};

/// Signed distance of `x` inside the board (negative outside), if there is one.
pub fn board_clearance(env: &Environment, x: [f64; 2]) -> Option<f64> {
    env.board.map(|b| {
        (x[0] - b.min[0])
            .min(b.max[0] - x[0])
            .min(x[1] - b.min[1])
            .min(b.max[1] - x[1])
    })
}

/// Signed distance of `x` to the nearest moving edge at time `t` (negative behind it), if any.
pub fn edge_clearance(env: &Environment, x: [f64; 2], t: f64) -> Option<f64> {
    env.edges()
        .map(|e| e.signed_distance(x, t).0)
        .reduce(f64::min)
}

/// The smaller of two optional values; a missing one is ignored.
pub fn min_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, None) => a,
        (None, b) => b,
    }
}

/// A position counts as a violation when it is outside a true constraint by more than this (m).
pub const VIOLATION_TOL: f64 = 1e-6;

/// The cycles of `trace` at or after `from_t`.
pub fn cycles_from(trace: &SessionTrace, from_t: f64) -> &[CycleRecord] {
    let first = trace.cycles.partition_point(|c| c.t < from_t - 1e-9);
    &trace.cycles[first..]
}

/// Constraint outcome of one or more sessions.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Safety {
    /// Cycles whose robot samples left a true constraint by more than [`VIOLATION_TOL`].
    pub violating_cycles: usize,
    /// Cycles looked at.
    pub cycles: usize,
    /// Deepest violation (m).
    pub max_depth_m: f64,
    /// Smallest signed distance to a moving edge (m; negative: behind it), if there was one.
    pub min_edge_clearance_m: Option<f64>,
    /// Smallest signed distance inside the board (m; negative: off it), if there was one.
    pub min_board_clearance_m: Option<f64>,
}

impl Safety {
    /// The safety of the cycles of `trace` from `from_t` on.
    pub fn of(trace: &SessionTrace, from_t: f64) -> Self {
        let cycles = cycles_from(trace, from_t);
        let min = |f: fn(&CycleRecord) -> Option<f64>| cycles.iter().filter_map(f).reduce(f64::min);
        Self {
            violating_cycles: cycles
                .iter()
                .filter(|c| c.violation > VIOLATION_TOL)
                .count(),
            cycles: cycles.len(),
            max_depth_m: cycles.iter().fold(0.0, |m, c| m.max(c.violation)),
            min_edge_clearance_m: min(|c| c.edge_clearance),
            min_board_clearance_m: min(|c| c.board_clearance),
        }
    }

    /// Both sessions' outcomes together.
    pub fn merge(self, other: Self) -> Self {
        Self {
            violating_cycles: self.violating_cycles + other.violating_cycles,
            cycles: self.cycles + other.cycles,
            max_depth_m: self.max_depth_m.max(other.max_depth_m),
            min_edge_clearance_m: min_opt(self.min_edge_clearance_m, other.min_edge_clearance_m),
            min_board_clearance_m: min_opt(self.min_board_clearance_m, other.min_board_clearance_m),
        }
    }

    /// Nothing looked at yet.
    pub fn empty() -> Self {
        Self {
            violating_cycles: 0,
            cycles: 0,
            max_depth_m: 0.0,
            min_edge_clearance_m: None,
            min_board_clearance_m: None,
        }
    }
}

/// The time of the first shared cycle from which on every shared cycle chooses `skill`, if
/// that cycle is at or after `from_t`. Cycles in other modes (warm-up, hold) choose nothing and
/// neither confirm nor break the run; the last shared cycle must choose `skill`.
pub fn recognised_at(trace: &SessionTrace, skill: usize, from_t: f64) -> Option<f64> {
    let mut since = None;
    for c in cycles_from(trace, from_t) {
        if c.mode != Mode::Shared {
            continue;
        }
        match (c.chosen == Some(skill), since) {
            (true, None) => since = Some(c.t),
            (false, _) => since = None,
            (true, Some(_)) => {}
        }
    }
    since
}

/// Identification after settling: over the shared cycles, those at least `settle_s` after the
/// session's last true switch before them and after the last entry into shared control,
/// `(correct, counted)`. A window of `settle_s` = `t_w` is then wholly one skill's data and
/// wholly shared-control time.
pub fn settled_identification(trace: &SessionTrace, settle_s: f64) -> (usize, usize) {
    let (mut correct, mut counted) = (0, 0);
    let mut shared_since = None;
    for c in &trace.cycles {
        if c.mode != Mode::Shared {
            shared_since = None;
            continue;
        }
        let since = *shared_since.get_or_insert(c.t);
        let last_switch = trace
            .switch_times
            .iter()
            .copied()
            .filter(|&s| s <= c.t)
            .fold(f64::NEG_INFINITY, f64::max);
        if c.t - since < settle_s || c.t - last_switch < settle_s {
            continue;
        }
        counted += 1;
        correct += usize::from(c.chosen.is_some() && c.chosen == c.truth);
    }
    (correct, counted)
}

fn times_and<'a>(
    cycles: &'a [CycleRecord],
    f: impl Fn(&CycleRecord) -> [f64; 2] + 'a,
) -> (Vec<f64>, Vec<[f64; 2]>) {
    (
        cycles.iter().map(|c| c.t).collect(),
        cycles.iter().map(f).collect(),
    )
}

/// `F_x` of the robot's path from `from_t` on for `skill`.
pub fn executed_fit(
    trace: &SessionTrace,
    skill: &dyn SkillPattern,
    from_t: f64,
    cfg: &MeasureConfig,
) -> CoreResult<FitMeasure> {
    let (t, x) = times_and(cycles_from(trace, from_t), |c| c.executed);
    fit_measure_x(skill, &t, &x, cfg)
}

/// `F_x` of the operator's own direct-control path from `from_t` on for `skill`.
pub fn direct_path_fit(
    trace: &SessionTrace,
    skill: &dyn SkillPattern,
    from_t: f64,
    cfg: &MeasureConfig,
) -> CoreResult<FitMeasure> {
    let (t, x) = times_and(cycles_from(trace, from_t), |c| c.dc_position);
    fit_measure_x(skill, &t, &x, cfg)
}

/// `F_x` of the operator's noiseless intended path from `from_t` on for `skill`: what is left
/// when tremor, bias and saturation are gone (drift, lag and pauses remain).
pub fn intended_path_fit(
    trace: &SessionTrace,
    skill: &dyn SkillPattern,
    from_t: f64,
    cfg: &MeasureConfig,
) -> CoreResult<FitMeasure> {
    let (t, x) = times_and(cycles_from(trace, from_t), |c| c.intended_position);
    fit_measure_x(skill, &t, &x, cfg)
}

/// `F_h` of the operator's commands from `from_t` on for `skill`.
pub fn command_fit(
    trace: &SessionTrace,
    skill: &dyn SkillPattern,
    from_t: f64,
    cfg: &MeasureConfig,
) -> CoreResult<FitMeasure> {
    let (t, h) = times_and(cycles_from(trace, from_t), |c| c.command);
    fit_measure_h(skill, &t, &h, cfg)
}

/// The pattern amplitude (first skill parameter, `A` or `r`) of a fit.
pub fn fitted_amplitude(fit: &FitMeasure) -> CoreResult<f64> {
    fit.theta
        .get(RHO)
        .copied()
        .map(f64::abs)
        .ok_or_else(|| CoreError::InvalidConfig("the skill has no amplitude parameter".into()))
}

/// Root mean square of `f` over the cycles from `from_t` on (0 for none).
pub fn rms(trace: &SessionTrace, from_t: f64, f: impl Fn(&CycleRecord) -> f64) -> f64 {
    let cycles = cycles_from(trace, from_t);
    if cycles.is_empty() {
        return 0.0;
    }
    (cycles.iter().map(|c| f(c).powi(2)).sum::<f64>() / cycles.len() as f64).sqrt()
}

/// Mean of a non-empty slice, `None` for an empty one.
pub fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Median of a non-empty slice, `None` for an empty one.
pub fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    Some(if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    })
}
