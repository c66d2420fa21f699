//! Pattern measures of an executed path that also work for an operator who steers.
//!
//! - **Local pattern fidelity.** The executed path is cut into consecutive windows of `w`
//!   seconds that lie inside one skill segment (after the warm-up). Each window is fitted with
//!   the segment's true skill over a free clothoid (`measures::local_fit_x`), and scored by the
//!   RMS residual `r = √(Σ_k ‖x(s_k; θ̂) − x_k‖² / N)`. The paper's `F_x` holds `φ = 0` over a
//!   whole trial, so it measures the route as much as the pattern; a 2 s window with its own
//!   clothoid measures the pattern. Shared control is compared with direct control on the
//!   same window of the same commands: `r_SC / r_DC`.
//! - **The floor.** The operator's intended path (the simulation's truth: steering and the
//!   pattern's slow drift, without tremor, bias, lag or pauses) is fitted the same way:
//!   `r_I / r_DC` is what a controller scores that removes every fast departure and follows the
//!   operator's route exactly. Where the route curves more than one clothoid can follow in a
//!   window, `r_I` is the larger part of `r_DC`, and no controller that keeps to the route can
//!   score far below it.
//! - **Tremor left.** The RMS of the executed acceleration above 4 Hz: the second difference
//!   of the 50 Hz positions, less its moving average over a quarter period of 4 Hz.
//!
//! Contract: pure; a window whose fit fails is skipped (never a panic).

use control_core::measures::{local_fit_x, MeasureConfig};
use control_core::skill::SkillPattern;

use super::super::session::SessionTrace;

/// One window's residual RMS under direct and shared control.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct WindowFidelity {
    /// Index of the true skill.
    pub skill: usize,
    /// Start of the window (s).
    pub t: f64,
    /// Whether the intended path turned (|κ| above the threshold) in it.
    pub turning: bool,
    /// Whether shared control imposed a skill in every cycle of it (no warm-up, hold, or
    /// minimal-intervention fallback): the pattern's fidelity once recognised.
    pub shared: bool,
    pub rms_dc_m: f64,
    pub rms_sc_m: f64,
    /// The intended path's residual (NaN where its fit failed).
    pub rms_intended_m: f64,
}

impl WindowFidelity {
    /// `r_SC / r_DC`.
    pub fn ratio(&self) -> f64 {
        self.rms_sc_m / self.rms_dc_m.max(1e-9)
    }

    /// `r_I / r_DC`: the floor's ratio.
    pub fn floor_ratio(&self) -> f64 {
        self.rms_intended_m / self.rms_dc_m.max(1e-9)
    }
}

/// The fidelity settings: a cheaper solve than the whole-trial measures (2 s windows).
pub fn local_config() -> MeasureConfig {
    let mut cfg = MeasureConfig::default();
    cfg.lsq.max_iterations = 60;
    cfg.lsq.gtol = 1e-8;
    cfg.lsq.xtol = 1e-8;
    cfg.lsq.ftol = 1e-9;
    cfg.screen_iterations = 8;
    cfg.n_frequencies = 2;
    cfg.max_starts = 3;
    cfg.frequency_range = (0.3, 4.0);
    cfg
}

fn rms_of_fit(
    skill: &dyn SkillPattern,
    t: &[f64],
    x: &[[f64; 2]],
    cfg: &MeasureConfig,
) -> Option<f64> {
    let fit = local_fit_x(skill, t, x, cfg).ok()?;
    let r = (fit.value * fit.duration / t.len() as f64).sqrt();
    r.is_finite().then_some(r)
}

/// The windows of a (DC, SC) pair of traces of the same commands. `skills` are the traces'
/// skills in index order, `from_t` the end of the warm-up, `window_s` the window length.
pub fn window_fidelity(
    dc: &SessionTrace,
    sc: &SessionTrace,
    skills: &[control_core::skill::Skill],
    from_t: f64,
    window_s: f64,
    turn_threshold: f64,
) -> Vec<WindowFidelity> {
    let cfg = local_config();
    let n = dc.cycles.len().min(sc.cycles.len());
    let mut out = Vec::new();
    let mut k = dc.cycles.partition_point(|c| c.t < from_t);
    while k < n {
        let t0 = dc.cycles[k].t;
        let end = dc.cycles[k..n].partition_point(|c| c.t < t0 + window_s) + k;
        if end >= n || end - k < 20 {
            break;
        }
        let truth = dc.cycles[k].truth;
        let same = dc.cycles[k..end].iter().all(|c| c.truth == truth);
        match truth {
            Some(skill) if same => {
                let t: Vec<f64> = dc.cycles[k..end].iter().map(|c| c.t).collect();
                let xd: Vec<[f64; 2]> = dc.cycles[k..end].iter().map(|c| c.executed).collect();
                let xs: Vec<[f64; 2]> = sc.cycles[k..end].iter().map(|c| c.executed).collect();
                let xi: Vec<[f64; 2]> = dc.cycles[k..end]
                    .iter()
                    .map(|c| c.intended_position)
                    .collect();
                let turning = dc.cycles[k..end]
                    .iter()
                    .any(|c| c.detail.path_curvature.abs() > turn_threshold);
                let shared = sc.cycles[k..end]
                    .iter()
                    .all(|c| c.mode == control_core::mpc::Mode::Shared);
                let pattern = skills[skill].as_ref();
                if let (Some(d), Some(s)) = (
                    rms_of_fit(pattern, &t, &xd, &cfg),
                    rms_of_fit(pattern, &t, &xs, &cfg),
                ) {
                    out.push(WindowFidelity {
                        skill,
                        t: t0,
                        turning,
                        shared,
                        rms_dc_m: d,
                        rms_sc_m: s,
                        rms_intended_m: rms_of_fit(pattern, &t, &xi, &cfg).unwrap_or(f64::NAN),
                    });
                }
                k = end;
            }
            // Straddles a switch: start again at the next segment.
            _ => {
                let next = dc.cycles[k..n].iter().position(|c| c.truth != truth);
                k += next.unwrap_or(n - k).max(1);
            }
        }
    }
    out
}

/// RMS of the executed acceleration above about 4 Hz from `from_t` on (m/s²).
pub fn tremor_acceleration(trace: &SessionTrace, from_t: f64) -> f64 {
    let c = &trace.cycles[trace.cycles.partition_point(|c| c.t < from_t)..];
    if c.len() < 20 {
        return 0.0;
    }
    let dt = c[1].t - c[0].t;
    let acc: Vec<[f64; 2]> = (1..c.len() - 1)
        .map(|k| {
            let a = |d: usize| {
                (c[k + 1].executed[d] - 2.0 * c[k].executed[d] + c[k - 1].executed[d]) / (dt * dt)
            };
            [a(0), a(1)]
        })
        .collect();
    // A centred moving average over a quarter period of 4 Hz passes what is slower.
    let half = ((0.125 / dt).round() as usize).max(1);
    let mut sum = 0.0;
    let mut n = 0usize;
    for k in half..acc.len().saturating_sub(half) {
        let mut avg = [0.0; 2];
        for a in &acc[k - half..=k + half] {
            avg[0] += a[0];
            avg[1] += a[1];
        }
        let m = (2 * half + 1) as f64;
        let hp = [acc[k][0] - avg[0] / m, acc[k][1] - avg[1] / m];
        sum += hp[0] * hp[0] + hp[1] * hp[1];
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt()
    }
}
