//! `F_x` per segment of a pair of runs of one operator (direct and shared control), on equal
//! terms for the three paths compared:
//!
//! ```text
//! F_x(path) = min over starts θ₀ ∈ {multi-start, the other two paths' optima} of the fit from θ₀
//! ```
//!
//! Contract: pure; a fit's error is the caller's error.

use control_core::error::CoreResult;
use control_core::measures::{fit_measure_x, polish_measure_x, MeasureConfig};
use control_core::skill::Skill;

use super::super::session::{CycleRecord, SessionTrace};

/// `F_x` of one segment: the direct-control robot, the shared-control robot, and the
/// operator's intended path (from the direct-control run, whose operator no controller steered).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct SegmentFx {
    pub dc: f64,
    pub sc: f64,
    pub intended: f64,
}

/// The segments of `skill` in a pair of runs of one operator: from `window` into each segment
/// between switches, the cycles meant as `skill` (at least 100 in both runs, at the same times).
///
/// The three paths of a segment are compared, so each fit also starts from the others' optima
/// ([`polish_measure_x`]): a long drifting pattern has local minima, and one run's fit ending
/// in one would otherwise count as that controller's fault.
pub(super) fn segment_fx(
    dc: &SessionTrace,
    sc: &SessionTrace,
    skill: usize,
    pattern: &Skill,
    window: f64,
    cfg: &MeasureConfig,
) -> CoreResult<Vec<SegmentFx>> {
    let end = sc.cycles.last().map_or(0.0, |c| c.t);
    let mut bounds = vec![sc.cycles.first().map_or(0.0, |c| c.t)];
    bounds.extend(sc.switch_times.iter().copied().filter(|&s| s < end));
    bounds.push(end + 1e-9);
    let mut out = Vec::new();
    for seg in bounds.windows(2) {
        let (cd, cs) = (
            segment_cycles(dc, seg, window, skill),
            segment_cycles(sc, seg, window, skill),
        );
        let same_times = cd.len() == cs.len() && cd.iter().zip(&cs).all(|(a, b)| a.t == b.t);
        if cs.len() < 100 || !same_times {
            continue;
        }
        let t: Vec<f64> = cs.iter().map(|c| c.t).collect();
        let paths: [Vec<[f64; 2]>; 3] = [
            cd.iter().map(|c| c.executed).collect(),
            cs.iter().map(|c| c.executed).collect(),
            cd.iter().map(|c| c.intended_position).collect(),
        ];
        let mut fits = Vec::with_capacity(3);
        for x in &paths {
            fits.push(fit_measure_x(pattern.as_ref(), &t, x, cfg)?);
        }
        let mut value = [0.0; 3];
        for (i, x) in paths.iter().enumerate() {
            value[i] = fits[i].value;
            for j in (0..3).filter(|&j| j != i) {
                // Path j's optimum, moved by the offset between the paths' first points.
                let Some(x0) = fits[j].start else { continue };
                let x0 = [
                    x0[0] + x[0][0] - paths[j][0][0],
                    x0[1] + x[0][1] - paths[j][0][1],
                ];
                let f = polish_measure_x(pattern.as_ref(), &t, x, cfg, &fits[j].theta, x0)?;
                value[i] = value[i].min(f.value);
            }
        }
        out.push(SegmentFx {
            dc: value[0],
            sc: value[1],
            intended: value[2],
        });
    }
    Ok(out)
}

/// The cycles of `trace` meant as `skill` in `seg`, from `window` into it.
pub(super) fn segment_cycles<'a>(
    trace: &'a SessionTrace,
    seg: &[f64],
    window: f64,
    skill: usize,
) -> Vec<&'a CycleRecord> {
    trace
        .cycles
        .iter()
        .filter(|c| c.t >= seg[0] + window && c.t < seg[1] && c.truth == Some(skill))
        .collect()
}
