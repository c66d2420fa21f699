//! The paths the `paths` view draws: the executed path, and the direct-control path, that is
//! the operator's velocity commands `v_k` integrated over receive time `t_k` from the executed
//! point `x_0` where they began: `x_{k+1} = x_k + v_k (t_{k+1} − t_k)`.
//!
//! Contract: pure; each path keeps one board point per [`PATH_POINT_PERIOD_NS`] at most and the
//! newest [`PATH_POINTS`] of them.

use proto::v1;
use std::collections::VecDeque;

use super::{due, PATH_POINTS, PATH_POINT_PERIOD_NS};

/// The board velocity a sample commands under direct control: its velocity while the deadman
/// is held and the velocity finite, else none.
pub fn direct_command(sample: &v1::JoystickSample) -> [f64; 2] {
    match (&sample.velocity, sample.deadman) {
        (Some(v), true) if v.x.is_finite() && v.y.is_finite() => [v.x, v.y],
        _ => [0.0, 0.0],
    }
}

/// A path kept for drawing: board points, one per [`PATH_POINT_PERIOD_NS`] at most.
#[derive(Clone, Debug, Default)]
pub(super) struct Trace {
    pub(super) points: VecDeque<[f64; 2]>,
    last_ns: Option<u64>,
}

impl Trace {
    pub(super) fn push(&mut self, at_ns: u64, x: [f64; 2]) {
        if !due(self.last_ns, at_ns, PATH_POINT_PERIOD_NS) {
            return;
        }
        self.last_ns = Some(at_ns);
        if self.points.len() == PATH_POINTS {
            self.points.pop_front();
        }
        self.points.push_back(x);
    }
}

/// The direct-control path: the operator's velocity commands integrated over receive time.
#[derive(Clone, Debug, Default)]
pub(super) struct DirectControl {
    /// Where the integration stands, and the command and time it continues with.
    state: Option<([f64; 2], [f64; 2], u64)>,
    pub(super) trace: Trace,
}

impl DirectControl {
    /// Takes one sample; `anchor` (the executed point) starts the integration.
    pub(super) fn take(&mut self, at_ns: u64, command: [f64; 2], anchor: Option<[f64; 2]>) {
        let x = match self.state {
            Some((x, v, t)) => {
                let dt = at_ns.saturating_sub(t) as f64 * 1e-9;
                [x[0] + v[0] * dt, x[1] + v[1] * dt]
            }
            None => match anchor {
                Some(a) => a,
                None => return,
            },
        };
        self.state = Some((x, command, at_ns));
        self.trace.push(at_ns, x);
    }
}
