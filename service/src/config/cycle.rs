//! When the control loop runs a cycle: on fresh input, or on a fixed-rate timer only.
//!
//! The problem: a sample waits for the next tick of a fixed-rate loop, up to one period
//! (20 ms at 50 Hz), before any plan uses it. Driven by samples, a cycle starts as soon as a
//! fresh operator sample is queued, and a timer runs cycles at `rate_hz` while none comes
//! (holds, braking, stale input). Obstacle updates do not start cycles: trackers stream at
//! their camera's rate whether or not anything moved, and the next cycle, at most a sample or
//! a timer period later, takes them in:
//!
//! ```text
//! next cycle = max( earliest input after the last cycle,  last + 1 / max_rate_hz )
//!              or, with no input,  last + (1 + slack) / rate_hz   (slack after an input-driven one)
//! ```
//!
//! `max_rate_hz` bounds a flood. Which to use: `samples` for teleoperation (the default: the
//! lowest latency, cycles at the operator's rate); `timer` where a fixed cadence matters more
//! than latency (a bandwidth-limited robot link, comparisons with fixed-rate controllers).
//! Recordings hold each cycle's time either way, so replay does not depend on the trigger.

use serde::{Deserialize, Serialize};

/// What starts a cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    /// A fresh operator sample, else the `rate_hz` timer.
    Samples,
    /// The `rate_hz` timer only (cycle `k` at `t_0 + k / rate_hz`).
    Timer,
}

/// The loop's trigger and flood bound (`[cycle]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CycleConfig {
    pub trigger: Trigger,
    /// The most cycles per second inputs may start (Hz); at least `rate_hz`.
    pub max_rate_hz: f64,
}

impl Default for CycleConfig {
    fn default() -> Self {
        Self {
            trigger: Trigger::Samples,
            max_rate_hz: 1000.0,
        }
    }
}
