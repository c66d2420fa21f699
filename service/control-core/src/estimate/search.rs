//! The cold search: seeds from the window's dominant oscillations, ranked by their initial cost,
//! the best few polished by LM, the lowest data cost kept (module docs of the parent),
//!
//! ```text
//! seeds:  v0 = ‖drift‖, α_c = ∠drift (or the tied heading), φ0 = φ1 = 0,
//!         ρ from SkillPattern::seeds(amplitude / (2π ν), frequency ν / v0),   projected on the box
//! ```
//!
//! and the same search on a copy of the estimator for a background thread ([`Found`]).
//!
//! Contract: deterministic for a given loaded window; no seeds is [`CoreError::Solver`].

use super::{dominant_oscillations, Previous, SkillEstimator, Solved, WarmFit};
use crate::error::{CoreError, CoreResult};
use crate::model::{self, n_theta, ALPHA, PHI0, PHI1, V0};
use crate::skill::SeedHint;
use std::f64::consts::TAU;

/// What a cold search on another thread needs besides the estimator's copy.
#[derive(Debug)]
pub(super) struct SearchJob {
    t_c: f64,
    heading: Option<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    weight_sum: f64,
    /// The data cost of the warm fit it competes with; `None` on a cold start.
    warm_cost: Option<f64>,
}

/// A background search's answer ([`SkillEstimator::adopt`]).
#[derive(Debug)]
pub struct Found {
    t_c: f64,
    theta: Vec<f64>,
    mean_squared_residual: f64,
    /// Whether it beat the warm fit (always, on a cold start).
    replaces: bool,
}

impl WarmFit {
    pub(super) fn search_job(&self) -> SearchJob {
        SearchJob {
            t_c: self.t_c,
            heading: self.heading,
            lo: self.lo.clone(),
            hi: self.hi.clone(),
            weight_sum: self.weight_sum,
            warm_cost: self.warm.as_ref().map(|w| w.data_cost),
        }
    }
}

impl SkillEstimator {
    /// The cold search of [`SkillEstimator::complete`] on a copy of the estimator made after
    /// [`SkillEstimator::begin`] (its buffers hold that window), for another thread.
    pub(super) fn search_alone(mut self, job: SearchJob) -> CoreResult<Found> {
        let found = self.search(&job.lo, &job.hi, job.heading)?;
        let replaces = job
            .warm_cost
            .is_none_or(|w| found.data_cost < (1.0 - self.cfg.restart.improvement) * w);
        let mut theta = found.theta;
        model::canonicalize(self.skill.as_ref(), &mut theta);
        Ok(Found {
            t_c: job.t_c,
            theta,
            mean_squared_residual: found.data_cost / job.weight_sum,
            replaces,
        })
    }

    /// Takes a background search's answer: the search counts as done, and a solution that beat
    /// the warm fit of its cycle becomes the prior of the next warm fit.
    pub(super) fn adopt(&mut self, found: Found) {
        self.cycles_since_search = 0;
        if found.replaces {
            self.prev = Some(Previous {
                t_c: found.t_c,
                theta: found.theta,
                mean_squared_residual: found.mean_squared_residual,
            });
        }
    }

    /// Cold search: seeds from the periodogram ranked by initial data cost; the best few get
    /// `screen_iterations` of LM each, and the lowest of those is finished.
    pub(super) fn search(
        &mut self,
        lo: &[f64],
        hi: &[f64],
        heading: Option<f64>,
    ) -> CoreResult<Solved> {
        let starts = self.cold_starts(lo, hi, heading);
        let mut best: Option<Solved> = None;
        let mut iterations = 0;
        for start in starts {
            let s = self.solve_from(&start, None, lo, hi, self.cfg.screen_iterations)?;
            iterations += s.iterations;
            if best.as_ref().is_none_or(|b| s.data_cost < b.data_cost) {
                best = Some(s);
            }
        }
        let mut best = best.ok_or_else(|| CoreError::Solver("no cold-start seeds".into()))?;
        if !best.converged {
            let start = std::mem::take(&mut best.theta);
            best = self.solve_from(&start, None, lo, hi, self.cfg.lsq.max_iterations)?;
            iterations += best.iterations;
        }
        best.iterations = iterations;
        Ok(best)
    }

    /// Candidate starts (projected onto the bounds), best `max_starts` by initial cost.
    fn cold_starts(&mut self, lo: &[f64], hi: &[f64], heading: Option<f64>) -> Vec<Vec<f64>> {
        let skill = self.skill.as_ref();
        let n = n_theta(skill);
        let m = skill.n_params();
        let peaks = dominant_oscillations(
            &self.tau,
            &self.h,
            &self.w,
            self.cfg.frequency_range,
            self.cfg.n_frequencies,
        );
        let mut candidates: Vec<Vec<f64>> = Vec::new();
        for p in &peaks {
            let v0 = p.drift[0].hypot(p.drift[1]);
            let mut path = [0.0; 4];
            path[V0] = v0.clamp(lo[V0], hi[V0]);
            path[ALPHA] = heading.unwrap_or_else(|| p.drift[1].atan2(p.drift[0]));
            path[PHI0] = 0.0f64.clamp(lo[PHI0], hi[PHI0]);
            path[PHI1] = 0.0f64.clamp(lo[PHI1], hi[PHI1]);
            let hint = SeedHint {
                amplitude: p.amplitude / (TAU * p.nu),
                frequencies: vec![p.nu / path[V0]],
            };
            for rho in skill.seeds(&hint) {
                let mut th = path.to_vec();
                th.extend_from_slice(&rho[..m]);
                for j in 0..n {
                    th[j] = th[j].clamp(lo[j], hi[j]);
                }
                candidates.push(th);
            }
        }
        let mut r = std::mem::take(&mut self.r);
        let scored = crate::lsq::rank_starts(&self.problem(None), candidates, &mut r);
        self.r = r;
        scored
            .into_iter()
            .take(self.cfg.max_starts)
            .map(|(_, th)| th)
            .collect()
    }
}
