//! Re-arming after a controller fallback: the command-mode request is withdrawn, which
//! acknowledges the fault, and asked again as [`Rearm`](super::Rearm) says: once long enough
//! withdrawn, the link quality good for a while and the arm settled on the controller's
//! position.
//!
//! Contract: a fallback is noted only when command mode is lost while asked for; the request
//! stays withdrawn until every condition holds at once.

use control_core::lwr::N_JOINTS;

use super::BridgeCore;
use crate::fri::{Measurement, State};
use crate::safety::Joints;

/// A withdrawn command-mode request (see [`Rearm`](super::Rearm)).
#[derive(Clone, Copy, Debug)]
pub(super) struct Withdrawn {
    /// Robot time of the fallback.
    since: f64,
    /// Since when the link quality has been good enough.
    steady_since: Option<f64>,
}

impl BridgeCore {
    /// A forced fallback (command mode lost while asked for, also seen only when the link
    /// comes back): withdraw, which acknowledges the fault, and ask again as
    /// [`Rearm`](super::Rearm) says.
    pub(super) fn note_fallback(&mut self, m: &Measurement, t: f64) {
        let was_command = self.status.fri_state == State::Command;
        if was_command && m.intf.state != State::Command && self.status.requesting {
            self.status.counters.fallbacks += 1;
            self.withdrawn = Some(Withdrawn {
                since: t,
                steady_since: None,
            });
        }
    }

    /// Ends a withdrawal when [`Rearm`](super::Rearm) allows: long enough withdrawn, the link steady, the
    /// arm settled on the controller's position.
    pub(super) fn update_withdrawal(&mut self, m: &Measurement, mirror: Joints, t: f64) {
        let Some(w) = self.withdrawn.as_mut() else {
            return;
        };
        let Some(r) = self.config.rearm else {
            return;
        };
        if m.intf.quality >= r.quality {
            w.steady_since.get_or_insert(t);
        } else {
            w.steady_since = None;
        }
        let measured = m.data.msr_jnt_pos;
        let settled =
            (0..N_JOINTS).all(|j| (f64::from(measured[j]) - mirror[j]).abs() <= r.settle_rad);
        let steady = w.steady_since.is_some_and(|s| t - s >= r.steady_s);
        if t - w.since >= r.withdraw_s && steady && settled {
            self.withdrawn = None;
        }
    }
}
