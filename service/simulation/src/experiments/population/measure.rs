//! Measures of the population's sessions, per operator and in aggregate.
//!
//! Recognition is judged on the identifier's choice `i_k` (whatever the plan's mode), over the
//! shared-control session's active cycles (not holding, past the warm-up):
//!
//! ```text
//! settled     cycles ≥ t_w after the last true switch         accuracy = #(i_k = truth_k) / #settled
//! in a turn   |κ_intended| > κ_turn somewhere in the last t_w  (the window the fits saw)
//! delay       per true switch at t_s to skill j: the first t ≥ t_s from which every active
//!             cycle for CONFIRM_S (or to the next switch) has i_k = j, minus t_s; a switch
//!             never recognised counts as its whole segment (censored, and counted)
//! false       changes of i_k between active cycles in [t_s + t_w, next switch), other than the
//! switches    recognition itself, per minute of that steady time (a wrong choice that comes
//!             and goes counts twice)
//! ```
//!
//! The same measures run on a replay of the identifier over the recorded evidence with other
//! settings ([`replay_detector`]); the estimator's fits do not depend on the identifier except
//! for the cold restart after a recognised switch, so the replay is close to, not exactly,
//! the closed loop.

use serde::Serialize;

use control_core::error::CoreResult;
use control_core::identify::{Identifier, IdentifierConfig};
use control_core::mpc::Mode;

use super::super::session::SessionTrace;

/// The settling time `t_w` the recognition measures skip after each true switch, and the span
/// of intended path before a cycle that decides whether it is "in a turn" (s). It is the
/// default estimation window, but fixed: a controller with another window is judged over the
/// same cycles.
pub const SETTLE_S: f64 = 1.5;

/// How long the new skill must be chosen without a break for a switch to count as recognised
/// (s).
pub const CONFIRM_S: f64 = 1.0;

/// One cycle as the recognition measures see it.
#[derive(Clone, Copy, Debug)]
pub(super) struct Track {
    pub t: f64,
    pub active: bool,
    pub identified: Option<usize>,
    pub truth: Option<usize>,
    pub turning: bool,
}

/// The recognition outcome of one session (or replay).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Recognition {
    pub correct: usize,
    pub settled: usize,
    pub correct_turns: usize,
    pub settled_turns: usize,
    /// Delays of the true switches (s); unrecognised ones count as their segment.
    pub delays_s: Vec<f64>,
    pub unrecognised: usize,
    pub false_switches: usize,
    pub steady_s: f64,
    /// `[correct, settled]` by the true skill's index.
    pub by_truth: std::collections::BTreeMap<usize, [usize; 2]>,
    /// `(skill switched to, delay)` of each true switch, as in `delays_s`.
    pub delays_to: Vec<(usize, f64)>,
}

impl Recognition {
    pub(super) fn add(&mut self, o: &Recognition) {
        self.correct += o.correct;
        self.settled += o.settled;
        self.correct_turns += o.correct_turns;
        self.settled_turns += o.settled_turns;
        self.delays_s.extend_from_slice(&o.delays_s);
        self.unrecognised += o.unrecognised;
        self.false_switches += o.false_switches;
        self.steady_s += o.steady_s;
        for (k, [c, n]) in &o.by_truth {
            let e = self.by_truth.entry(*k).or_default();
            e[0] += c;
            e[1] += n;
        }
        self.delays_to.extend_from_slice(&o.delays_to);
    }

    /// Settled identification accuracy: overall, in turns, and on the straights.
    pub(super) fn accuracies(&self) -> [f64; 3] {
        [
            ratio(self.correct, self.settled),
            ratio(self.correct_turns, self.settled_turns),
            ratio(
                self.correct - self.correct_turns,
                self.settled - self.settled_turns,
            ),
        ]
    }
}

/// The tracks of a shared-control trace: `turn_threshold` (1/m), `window` = `t_w` (s).
pub(super) fn tracks(trace: &SessionTrace, turn_threshold: f64, window: f64) -> Vec<Track> {
    let start = trace.cycles.first().map_or(0.0, |c| c.t);
    let mut last_turn = f64::NEG_INFINITY;
    trace
        .cycles
        .iter()
        .map(|c| {
            if c.detail.path_curvature.abs() > turn_threshold {
                last_turn = c.t;
            }
            Track {
                t: c.t,
                active: c.mode != Mode::Hold && c.t - start >= window,
                identified: c.detail.identified,
                truth: c.truth,
                turning: c.t - last_turn <= window,
            }
        })
        .collect()
}

/// The measures of the module docs over `tracks` with the true switches at `switches`.
pub(super) fn recognition(tracks: &[Track], switches: &[f64], window: f64) -> Recognition {
    let mut r = Recognition::default();
    let end = tracks.last().map_or(0.0, |c| c.t);
    let last_switch = |t: f64| {
        switches
            .iter()
            .copied()
            .filter(|&s| s <= t)
            .fold(f64::NEG_INFINITY, f64::max)
    };
    for c in tracks.iter().filter(|c| c.active) {
        if c.t - last_switch(c.t) < window {
            continue;
        }
        let ok = c.identified.is_some() && c.identified == c.truth;
        r.settled += 1;
        r.correct += usize::from(ok);
        if let Some(truth) = c.truth {
            let e = r.by_truth.entry(truth).or_default();
            e[0] += usize::from(ok);
            e[1] += 1;
        }
        if c.turning {
            r.settled_turns += 1;
            r.correct_turns += usize::from(ok);
        }
    }
    // Segments: [start, s_1), [s_1, s_2), ...; the first has no switch to recognise.
    let first = tracks.first().map_or(0.0, |c| c.t);
    let mut bounds = vec![first];
    bounds.extend(switches.iter().copied().filter(|&s| s > first && s < end));
    bounds.push(end + 1e-9);
    for (i, seg) in bounds.windows(2).enumerate() {
        let (a, b) = (seg[0], seg[1]);
        let cycles: Vec<&Track> = tracks
            .iter()
            .filter(|c| c.active && c.t >= a && c.t < b)
            .collect();
        let Some(truth) = cycles.iter().find_map(|c| c.truth) else {
            continue;
        };
        // The recognition: the first cycle from which the true skill is chosen for CONFIRM_S
        // (or to the segment's end); later departures are false switches.
        let run_start = (0..cycles.len())
            .find(|&k| {
                cycles[k..]
                    .iter()
                    .take_while(|c| c.t < cycles[k].t + CONFIRM_S)
                    .all(|c| c.identified == Some(truth))
            })
            .unwrap_or(cycles.len());
        let recognised = cycles.get(run_start).map(|c| c.t);
        if i > 0 {
            let delay = recognised.map_or(b - a, |t| t - a);
            r.delays_s.push(delay);
            r.delays_to.push((truth, delay));
            r.unrecognised += usize::from(recognised.is_none());
        }
        let steady_from = if i > 0 { a + window } else { a };
        r.steady_s += (b.min(end) - steady_from).max(0.0);
        let mut prev: Option<usize> = None;
        for (k, c) in cycles.iter().enumerate() {
            if let (Some(p), Some(n)) = (prev, c.identified) {
                let is_recognition = k == run_start;
                if p != n && c.t >= steady_from && !is_recognition {
                    r.false_switches += 1;
                }
            }
            if c.identified.is_some() {
                prev = c.identified;
            }
        }
    }
    r
}

/// The identifier replayed over a trace's recorded evidence with `cfg`: the choice per cycle.
/// A hold resets it, as in the controller, except the operator's pauses (the controller resumes
/// after those); cycles without evidence leave it as it is.
pub(super) fn replay(
    trace: &SessionTrace,
    cfg: IdentifierConfig,
) -> CoreResult<Vec<Option<usize>>> {
    let mut id = Identifier::new(trace.skills.len(), cfg)?;
    let mut out = Vec::with_capacity(trace.cycles.len());
    for c in &trace.cycles {
        if c.mode == Mode::Hold {
            if !c.pausing {
                id.reset();
            }
            out.push(None);
        } else if c.detail.evidence.len() == trace.skills.len() {
            out.push(id.filter(&c.detail.evidence)?.chosen);
        } else {
            out.push(c.detail.identified);
        }
    }
    Ok(out)
}

/// One setting of the detector and what it gave on the population.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectorPoint {
    pub switch_probability: f64,
    pub switch_threshold: f64,
    pub evidence_gain: f64,
    pub switch_delay_p50_s: f64,
    pub switch_delay_p95_s: f64,
    pub false_switches_per_min: f64,
    pub ident_accuracy: f64,
}

/// The detector's delay / false-switch trade-off over `settings`, replayed on the
/// shared-control traces `sc` (see [`replay`]).
pub fn replay_detector(
    sc: &[&SessionTrace],
    settings: &[IdentifierConfig],
    turn_threshold: f64,
    window: f64,
) -> CoreResult<Vec<DetectorPoint>> {
    let mut out = Vec::new();
    for cfg in settings {
        let total = recognition_of(sc, turn_threshold, window, |trace| replay(trace, *cfg))?;
        out.push(DetectorPoint {
            switch_probability: cfg.switch_probability,
            switch_threshold: cfg.switch_threshold,
            evidence_gain: cfg.evidence_gain,
            switch_delay_p50_s: percentile(&total.delays_s, 0.5),
            switch_delay_p95_s: percentile(&total.delays_s, 0.95),
            false_switches_per_min: per_min(total.false_switches, total.steady_s),
            ident_accuracy: ratio(total.correct, total.settled),
        });
    }
    Ok(out)
}

/// The measures of [`recognition`], summed over the traces `sc`, of the choices `choose` makes
/// per cycle of each trace in place of the recorded ones.
pub(super) fn recognition_of(
    sc: &[&SessionTrace],
    turn_threshold: f64,
    window: f64,
    mut choose: impl FnMut(&SessionTrace) -> CoreResult<Vec<Option<usize>>>,
) -> CoreResult<Recognition> {
    let mut total = Recognition::default();
    for trace in sc {
        let mut tr = tracks(trace, turn_threshold, window);
        for (t, c) in tr.iter_mut().zip(choose(trace)?) {
            t.identified = c;
        }
        total.add(&recognition(&tr, &trace.switch_times, window));
    }
    Ok(total)
}

pub(super) fn per_min(n: usize, seconds: f64) -> f64 {
    if seconds > 0.0 {
        60.0 * n as f64 / seconds
    } else {
        0.0
    }
}

pub(super) fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 {
        f64::NAN
    } else {
        a as f64 / b as f64
    }
}

/// The `p`-quantile (linear between order statistics), NaN for no values.
pub fn percentile(v: &[f64], p: f64) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let pos = p.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    s[lo] + (pos - lo as f64) * (s[hi] - s[lo])
}
