//! Every skill's estimate on one window, with a budget of cold searches per cycle, run inline or
//! on a second thread one cycle late.
//!
//! A cold search costs about twenty warm fits. Unbounded, the searches of several skills land in
//! one cycle (every skill starts cold after a hold; the warm-start guards of skills that do not
//! fit the data fire on the same cycles), and that cycle carries the compute tail. With a
//! budget of `b` searches per cycle ([`EstimatorConfig::searches_per_cycle`]):
//!
//! ```text
//! wanting  = { i : skill i's warm fit wants a search },
//! searched = the first b of wanting by (cycles deferred ↓, index ↑)
//! ```
//!
//! A skill outside `searched` keeps its warm fit this cycle and asks again the next; one with no
//! warm fit (a cold start) is [`CoreError::Deferred`] until it has one.
//!
//! In the background ([`EstimatorConfig::background_search`], the default) a search of cycle
//! `k` runs on its own thread, on a copy of the estimator holding cycle `k`'s window, while the
//! cycle goes on with the warm fit. Cycle `k + 1` waits for its answer before anything else,
//! and when the search beat cycle `k`'s warm fit by [`RestartPolicy::improvement`] its solution
//! becomes the prior that cycle `k + 1`'s warm fit starts from:
//!
//! ```text
//! θ̄_{k+1} = propagate(θ_search(t_k), t_{k+1} − t_k)      instead of      propagate(θ_warm(t_k), …)
//! ```
//!
//! Because cycle `k + 1` always waits, what the controller computes depends only on the sequence
//! of calls, never on the threads' timing: the result is deterministic, one cycle later than
//! inline. A thread that cannot be started runs the search inline.
//!
//! The warm fits themselves stay sequential: measured on the 2-core development machine
//! (`bench_estimation` in `estimate/tests.rs`, release, 75-sample windows, wave + cycloid +
//! line), splitting them over two scoped threads gave p50 85 µs against 69 µs sequential and a
//! far worse p99 (thread start-up and a shared machine).
//!
//! [`RestartPolicy::improvement`]: super::RestartPolicy::improvement
//! [`EstimatorConfig::searches_per_cycle`]: super::EstimatorConfig::searches_per_cycle
//! [`EstimatorConfig::background_search`]: super::EstimatorConfig::background_search
//! [`CoreError::Deferred`]: crate::error::CoreError::Deferred

use std::thread::JoinHandle;

use super::window::{window_settings, Gridded};
use super::{Found, Sample, SkillEstimate, SkillEstimator, WarmFit, Window};
use crate::error::{CoreError, CoreResult};

/// Where and how many cold searches run (one per controller, beside its estimators).
#[derive(Debug)]
pub struct Searches {
    budget: usize,
    background: bool,
    /// Per skill, the search started last cycle.
    pending: Vec<Option<JoinHandle<CoreResult<Found>>>>,
    /// Per skill, why last cycle's search failed: a cold start whose search fails reports
    /// that error, as inline, rather than [`CoreError::Deferred`] cycle after cycle (which
    /// would hold identification back for as long as the search keeps failing).
    failed: Vec<Option<CoreError>>,
}

impl Searches {
    /// At most `budget` searches per cycle (`usize::MAX`: no budget), inline.
    pub fn inline(budget: usize) -> Self {
        Self {
            budget,
            background: false,
            pending: Vec::new(),
            failed: Vec::new(),
        }
    }

    /// At most `budget` searches per cycle, each on its own thread, answered the next cycle.
    pub fn background(budget: usize) -> Self {
        Self {
            background: true,
            ..Self::inline(budget)
        }
    }

    /// Forgets the searches in flight (their threads finish on their own; their answers are
    /// dropped), as when the estimators restart.
    pub fn clear(&mut self) {
        self.pending.clear();
        self.failed.clear();
    }

    /// Waits for last cycle's searches and hands each answer to its estimator.
    fn collect(&mut self, estimators: &mut [SkillEstimator]) {
        self.failed.resize_with(estimators.len(), || None);
        for ((e, slot), failed) in estimators
            .iter_mut()
            .zip(&mut self.pending)
            .zip(&mut self.failed)
        {
            // A search that failed (or whose thread died) leaves the warm fit as it was.
            *failed = match slot.take().map(JoinHandle::join) {
                None => None,
                Some(Ok(Ok(found))) => {
                    e.adopt(found);
                    None
                }
                Some(Ok(Err(error))) => Some(error),
                Some(Err(_)) => Some(CoreError::Solver("the background search panicked".into())),
            };
        }
    }
}

/// Runs every estimator on the same window with the cold searches `searches` allows. See the
/// module docs.
pub fn estimate_all(
    estimators: &mut [SkillEstimator],
    searches: &mut Searches,
    window: &[Sample],
    t_c: f64,
    heading: Option<f64>,
    cold: bool,
) -> Vec<CoreResult<SkillEstimate>> {
    searches.collect(estimators);
    searches.pending.resize_with(estimators.len(), || None);
    // Validated and gridded once for all estimators with the first one's window settings (in
    // the controller, every one): the raw window grows with the operator's rate, the grid not.
    let shared = estimators.first().map(|e| {
        (
            window_settings(e.config()),
            Gridded::new(window, t_c, e.config()),
        )
    });
    let begun: Vec<_> = estimators
        .iter_mut()
        .map(|e| match &shared {
            Some((settings, gridded)) if *settings == window_settings(e.config()) => {
                e.begin_on(Window::Gridded(gridded), t_c, heading, cold)
            }
            _ => e.begin(window, t_c, heading, cold),
        })
        .collect();
    let mut wanting: Vec<usize> = begun
        .iter()
        .enumerate()
        .filter(|(_, b)| b.as_ref().is_ok_and(|f| f.wants_search()))
        .map(|(i, _)| i)
        .collect();
    wanting.sort_by_key(|&i| (std::cmp::Reverse(estimators[i].deferred), i));
    let allowed = &wanting[..wanting.len().min(searches.budget)];
    let background = searches.background;
    estimators
        .iter_mut()
        .zip(begun)
        .zip(&mut searches.pending)
        .enumerate()
        .map(|(i, ((e, fit), slot))| {
            let failed = searches.failed.get_mut(i).and_then(Option::take);
            let fit = fit?;
            let search = allowed.contains(&i);
            e.deferred = if fit.wants_search() && !search {
                e.deferred + 1
            } else {
                0
            };
            if search && background {
                if let Ok(handle) = spawn_search(e, &fit) {
                    *slot = Some(handle);
                    return match (e.complete(fit, false), failed) {
                        (Err(CoreError::Deferred { .. }), Some(error)) => Err(error),
                        (result, _) => result,
                    };
                }
            }
            e.complete(fit, search)
        })
        .collect()
}

/// Starts `e`'s cold search on a copy of it (which holds this cycle's window).
fn spawn_search(
    e: &SkillEstimator,
    fit: &WarmFit,
) -> std::io::Result<JoinHandle<CoreResult<Found>>> {
    let worker = e.clone();
    let job = fit.search_job();
    std::thread::Builder::new()
        .name("skill-search".into())
        .spawn(move || worker.search_alone(job))
}
