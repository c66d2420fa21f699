//! Stage marks for the controller's status: the wall-clock time each stage of a cycle took.
//!
//! The only clock reads of a cycle live here and in [`super::Controller::step`]'s compute-time
//! measurement; the core itself never reads a clock, it calls [`StageLaps::lap`] as it passes
//! each stage.

use std::time::{Duration, Instant};

use control_core::mpc::{Stage, StageLaps};

/// Stage marks with a clock, for the core's [`StageLaps`].
pub(crate) struct Laps {
    last: Instant,
    pub(crate) estimate: Option<Duration>,
    pub(crate) identify: Option<Duration>,
    pub(crate) optimize: Option<Duration>,
}

impl Laps {
    pub(crate) fn start() -> Self {
        Self {
            last: Instant::now(),
            estimate: None,
            identify: None,
            optimize: None,
        }
    }
}

impl StageLaps for Laps {
    fn lap(&mut self, stage: Stage) {
        let now = Instant::now();
        let d = Some(now - self.last);
        self.last = now;
        match stage {
            Stage::Estimate => self.estimate = d,
            Stage::Identify => self.identify = d,
            Stage::Optimize => self.optimize = d,
        }
    }
}
