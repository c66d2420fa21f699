//! The simulated controller's configuration ([`SimConfig`]): its cycle, answer deadline, joint
//! limits, servo, statistics window, quality thresholds, handshake and start, with the defaults
//! of a KUKA LWR at the FRI default cycle.
//!
//! Contract: [`SimConfig::validate`] checks every field's range and returns the first
//! violation as a [`CoreError`]; a controller is only made from a valid configuration.

use control_core::lwr::JointLimits;
use control_core::{CoreError, CoreResult};

use super::{within, QualityThresholds};
use crate::fri::{KrlRequest, Quality, LBR_MNJ};

/// Configuration of the simulated controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimConfig {
    /// Nominal cycle time `T` (s), in `[0.001, 0.1]`; reported as both desired sample times.
    pub cycle_time: f64,
    /// Largest latency of an answer that still counts for its cycle (s), in `(0, T]`.
    pub answer_deadline: f64,
    /// Joint limits the controller enforces: the controller rows of `control_core::lwr` (the
    /// controller, not the planner, is what is simulated here).
    pub limits: JointLimits,
    /// Servo bandwidth `ω` (rad/s), in `(0, 400]`.
    pub servo_bandwidth: f64,
    /// Cycles of the statistics window, `>= 1`.
    pub stats_window: usize,
    pub quality: QualityThresholds,
    /// Quality required for the switch to command mode.
    pub handshake_quality: Quality,
    /// Consecutive cycles of at least `handshake_quality` before the switch, `>= 1`.
    pub handshake_cycles: u32,
    /// Command mode is kept while quality is at least this.
    pub keep_command_quality: Quality,
    /// How the remote asks for command mode.
    pub krl_request: KrlRequest,
    /// Joint positions at start (rad), inside the limits.
    pub initial_q: [f64; LBR_MNJ],
    /// Drive power at start.
    pub power_on: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            cycle_time: crate::fri::DEFAULT_CYCLE_S,
            answer_deadline: crate::fri::DEFAULT_CYCLE_S,
            limits: JointLimits::controller(),
            servo_bandwidth: 60.0,
            stats_window: 100,
            quality: QualityThresholds::default(),
            handshake_quality: Quality::Perfect,
            handshake_cycles: 50,
            keep_command_quality: Quality::Ok,
            krl_request: KrlRequest::default(),
            initial_q: [0.0, 0.5, 0.0, -1.0, 0.0, 0.5, 0.0],
            power_on: true,
        }
    }
}

impl SimConfig {
    /// Checks every field's range (see the field docs).
    pub fn validate(&self) -> CoreResult<()> {
        self.limits.validate()?;
        self.quality.validate()?;
        let range = |what, value: f64, min, max| {
            if !value.is_finite() {
                Err(CoreError::NonFinite { what })
            } else if value < min || value > max {
                Err(CoreError::OutOfRange {
                    what,
                    value,
                    min,
                    max,
                })
            } else {
                Ok(())
            }
        };
        range("cycle_time", self.cycle_time, 0.001, 0.1)?;
        range(
            "answer_deadline",
            self.answer_deadline,
            1e-6,
            self.cycle_time,
        )?;
        range("servo_bandwidth", self.servo_bandwidth, 1e-3, 400.0)?;
        if self.stats_window == 0 || self.handshake_cycles == 0 {
            return Err(CoreError::InvalidConfig(
                "stats_window and handshake_cycles must be >= 1".into(),
            ));
        }
        for (j, &q) in self.initial_q.iter().enumerate() {
            if !q.is_finite() {
                return Err(CoreError::NonFinite { what: "initial_q" });
            }
            if !within(&self.limits, j, q) {
                return Err(CoreError::OutOfRange {
                    what: "initial_q",
                    value: q,
                    min: -self.limits.pos[j],
                    max: self.limits.pos[j],
                });
            }
        }
        Ok(())
    }
}
