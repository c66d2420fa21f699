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
//! `k` runs on its skill's search thread (one per skill, kept for the controller's life), on a copy of the estimator holding cycle `k`'s window, while the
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

use std::sync::mpsc::{channel, Receiver, Sender};

use super::search::SearchJob;
use super::window::{window_settings, Gridded};
use super::{Found, Sample, SkillEstimate, SkillEstimator, WarmFit, Window};
use crate::error::{CoreError, CoreResult};

/// One skill's search thread, kept for the controller's life: a search hands it a copy of the
/// estimator and gets its answer on the next cycle. (Started once rather than per search:
/// a thread's start-up, about 130 µs of system time under `strace` here, was paid in every
/// cycle that started a search, 13 % of the benchmark's cycles.)
#[derive(Debug)]
struct Worker {
    jobs: Sender<(SkillEstimator, SearchJob)>,
    answers: Receiver<CoreResult<Found>>,
}

impl Worker {
    fn start() -> std::io::Result<Self> {
        let (jobs, inbox) = channel::<(SkillEstimator, SearchJob)>();
        let (outbox, answers) = channel();
        std::thread::Builder::new()
            .name("skill-search".into())
            .spawn(move || {
                // Ends when the controller drops its end of either channel.
                while let Ok((worker, job)) = inbox.recv() {
                    if outbox.send(worker.search_alone(job)).is_err() {
                        break;
                    }
                }
            })?;
        Ok(Self { jobs, answers })
    }
}

/// Where and how many cold searches run (one per controller, beside its estimators).
#[derive(Debug)]
pub struct Searches {
    budget: usize,
    background: bool,
    /// Per skill, its search thread (started on its first search).
    workers: Vec<Option<Worker>>,
    /// Per skill, whether a search started last cycle awaits its answer.
    pending: Vec<bool>,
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
            workers: Vec::new(),
            pending: Vec::new(),
            failed: Vec::new(),
        }
    }

    /// At most `budget` searches per cycle, each on its skill's thread, answered the next cycle.
    pub fn background(budget: usize) -> Self {
        Self {
            background: true,
            ..Self::inline(budget)
        }
    }

    /// The searches `cfg` asks for: its [`EstimatorConfig::searches_per_cycle`] (0: no budget),
    /// in the background when [`EstimatorConfig::background_search`].
    pub fn for_config(cfg: &super::EstimatorConfig) -> Self {
        let budget = match cfg.searches_per_cycle {
            0 => usize::MAX,
            b => b,
        };
        if cfg.background_search {
            Self::background(budget)
        } else {
            Self::inline(budget)
        }
    }

    /// Forgets the searches in flight, as when the estimators restart: a thread with a search
    /// in flight is let go (it finishes on its own and its answer is dropped), so that no
    /// stale answer reaches a later cycle; idle threads are kept.
    pub fn clear(&mut self) {
        for (worker, pending) in self.workers.iter_mut().zip(&self.pending) {
            if *pending {
                *worker = None;
            }
        }
        self.pending.clear();
        self.failed.clear();
    }

    /// Waits for last cycle's searches and hands each answer to its estimator.
    fn collect(&mut self, estimators: &mut [SkillEstimator]) {
        self.failed.resize_with(estimators.len(), || None);
        self.workers.resize_with(estimators.len(), || None);
        for (((e, pending), failed), worker) in estimators
            .iter_mut()
            .zip(&mut self.pending)
            .zip(&mut self.failed)
            .zip(&mut self.workers)
        {
            if !std::mem::take(pending) {
                *failed = None;
                continue;
            }
            // A search that failed (or whose thread died) leaves the warm fit as it was.
            let answer = worker.as_ref().map(|w| w.answers.recv());
            *failed = match answer {
                Some(Ok(Ok(found))) => {
                    e.adopt(found);
                    None
                }
                Some(Ok(Err(error))) => Some(error),
                Some(Err(_)) | None => {
                    *worker = None;
                    Some(CoreError::Solver("the background search panicked".into()))
                }
            };
        }
    }

    /// Hands `e`'s cold search to skill `i`'s thread, starting it if need be; false when no
    /// thread can take it (the caller then searches inline).
    fn start(&mut self, i: usize, e: &SkillEstimator, fit: &WarmFit) -> bool {
        let worker = &mut self.workers[i];
        if worker.is_none() {
            *worker = Worker::start().ok();
        }
        let Some(w) = worker else {
            return false;
        };
        if w.jobs.send((e.clone(), fit.search_job())).is_err() {
            *worker = None;
            return false;
        }
        self.pending[i] = true;
        true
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
    searches.pending.resize(estimators.len(), false);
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
    wanting.truncate(searches.budget);
    estimators
        .iter_mut()
        .zip(begun)
        .enumerate()
        .map(|(i, (e, fit))| {
            let failed = searches.failed.get_mut(i).and_then(Option::take);
            let fit = fit?;
            let search = wanting.contains(&i);
            e.deferred = if fit.wants_search() && !search {
                e.deferred + 1
            } else {
                0
            };
            if search && searches.background && searches.start(i, e, &fit) {
                return match (e.complete(fit, false), failed) {
                    (Err(CoreError::Deferred { .. }), Some(error)) => Err(error),
                    (result, _) => result,
                };
            }
            e.complete(fit, search)
        })
        .collect()
}
