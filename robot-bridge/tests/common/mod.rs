//! The one harness of the bridge-core tests: the pure simulated controller and the bridge core in
//! lock step (no sockets), plans, and the limit checks on what was sent.

// Joint-wise checks index several arrays by the same joint; not every test uses every helper.
#![allow(clippy::needless_range_loop, dead_code, unused_imports)]

use control_core::lwr::N_JOINTS;
use proto::v1::{Header, JointPlan};
use proto::Message;
use robot_bridge::bridge::{BridgeConfig, BridgeCore};
use robot_bridge::fri::{State, COMMAND_SIZE};
use robot_bridge::safety::SafetyConfig;
use robot_bridge::sim::{Answer, Fault, SimConfig, SimController, Transition};

pub const T: f64 = 0.002;
/// Robot clock at cycle 0 (any epoch works).
pub const T0: f64 = 1000.0;
pub const LATENCY: f64 = 0.0003;

/// The simulator's start posture.
pub const HOME: [f64; N_JOINTS] = [0.0, 0.5, 0.0, -1.0, 0.0, 0.5, 0.0];

pub use test_support::build::points;
pub use test_support::proptest_cases as cases;

/// One cycle as the bridge saw it.
#[derive(Clone, Copy, Debug)]
pub struct Record {
    pub k: usize,
    /// The joints sent (f32 on the wire), and whether they were the bridge's own target.
    pub sent: [f64; N_JOINTS],
    pub commanding: bool,
    /// The controller was in command mode in the measurement answered.
    pub in_command: bool,
    /// The arm's joints at the measurement.
    pub measured: [f64; N_JOINTS],
}

/// The controller and the bridge in lock step: the answer to cycle k arrives `LATENCY` later.
pub struct Loop {
    pub sim: SimController,
    pub core: BridgeCore,
    pub k: usize,
    pending: Option<([u8; COMMAND_SIZE], f64)>,
    /// Answers that carried a target: (cycle, joints).
    pub commanded: Vec<(usize, [f64; N_JOINTS])>,
    /// Every answer sent while the controller was in command mode: (cycle, joints).
    pub in_command: Vec<(usize, [f64; N_JOINTS])>,
    /// Measured joints per cycle.
    pub measured: Vec<[f64; N_JOINTS]>,
    /// Every answered cycle.
    pub records: Vec<Record>,
    /// The controller's forced fallbacks.
    pub faults: Vec<Fault>,
}

impl Loop {
    pub fn new(config: BridgeConfig) -> Self {
        Self::with_sim(config, SimConfig::default())
    }

    pub fn with_sim(config: BridgeConfig, sim: SimConfig) -> Self {
        Self {
            sim: SimController::new(sim).unwrap(),
            core: BridgeCore::new(config).unwrap(),
            k: 0,
            pending: None,
            commanded: Vec::new(),
            in_command: Vec::new(),
            measured: Vec::new(),
            records: Vec::new(),
            faults: Vec::new(),
        }
    }

    pub fn now(&self) -> f64 {
        T0 + self.k as f64 * T
    }

    /// One cycle; `answer` false loses the answer.
    pub fn cycle(&mut self, answer: bool) {
        self.cycle_with(answer, true);
    }

    /// One cycle; `measure` false loses the measurement on its way to the bridge (so there is
    /// no answer either), `answer` false loses the answer.
    pub fn cycle_with(&mut self, answer: bool, measure: bool) {
        let now = self.k as f64 * T;
        let answers: Vec<Answer> = self
            .pending
            .iter()
            .map(|(b, at)| Answer {
                bytes: b,
                arrival: *at,
            })
            .collect();
        let out = self.sim.cycle(now, &answers).unwrap();
        if let Some(Transition::Fallback(f)) = out.transition {
            self.faults.push(f);
        }
        self.pending = None;
        self.measured.push(self.sim.q());
        if measure {
            let reply = self.core.on_datagram(&out.datagram, self.now()).unwrap();
            let sent = reply.command.cmd.jnt_pos.map(f64::from);
            let in_command = out.measurement.intf.state == State::Command;
            if reply.commanding {
                self.commanded.push((self.k, sent));
            }
            if in_command {
                self.in_command.push((self.k, sent));
            }
            self.records.push(Record {
                k: self.k,
                sent,
                commanding: reply.commanding,
                in_command,
                measured: out.measurement.data.msr_jnt_pos.map(f64::from),
            });
            if answer {
                self.pending = Some((reply.datagram, now + LATENCY));
            }
        }
        self.k += 1;
    }

    pub fn cycles(&mut self, n: usize) {
        for _ in 0..n {
            self.cycle(true);
        }
    }

    /// Runs until the controller is in command mode (at most `n` cycles); whether it got there.
    pub fn until_command(&mut self, n: usize) -> bool {
        for _ in 0..n {
            if self.sim.state() == State::Command && self.core.status().commanding {
                return true;
            }
            self.cycle(true);
        }
        self.sim.state() == State::Command
    }

    pub fn offer(&mut self, plan: &JointPlan) {
        let now = self.now();
        self.core
            .offer_plan_bytes(&plan.encode_to_vec(), now)
            .unwrap();
    }
}

pub fn plan(
    seq: u64,
    t0: f64,
    n: usize,
    dt: f64,
    q: impl Fn(f64) -> ([f64; 7], [f64; 7]),
) -> JointPlan {
    JointPlan {
        header: Some(Header {
            stamp_s: t0,
            seq,
            sender: "service".into(),
        }),
        points: points(t0, n, dt, q),
        robot_clock_offset_s: 0.0,
        ..JointPlan::default()
    }
}

/// `n` plan points from `t0`, `dt` apart, with the joints `q(t)` gives (no board point).
/// A smooth motion around the simulator's start posture.
pub fn wave(t: f64) -> ([f64; 7], [f64; 7]) {
    let w = 2.0;
    let s = t - T0;
    let q = std::array::from_fn(|j| HOME[j] + 0.2 * (w * s).sin() * (j as f64 * 0.3 + 0.5));
    let qd = std::array::from_fn(|j| 0.2 * w * (w * s).cos() * (j as f64 * 0.3 + 0.5));
    (q, qd)
}

/// The largest per-cycle differences seen, as fractions of the limits (with the f32 rounding of
/// the wire included).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Peaks {
    pub velocity: f64,
    pub acceleration: f64,
    pub jerk: f64,
}

/// Rounding allowed on the wire's f32 joints: position, and the first, second and third
/// differences (each difference of values rounded to ±1.2e-7 rad).
const TOL: [f64; 4] = [1e-6, 3e-7, 6e-7, 1.2e-6];

/// Checks the answers from cycle `from` on: position bound (a run of consecutive cycles that
/// starts beyond it, at the controller's position, may only move inwards), and over runs of
/// consecutive cycles the per-cycle velocity, acceleration and jerk, with room for f32
/// rounding. Returns the peaks.
pub fn check_limits(
    answers: &[(usize, [f64; N_JOINTS])],
    from: usize,
    c: &SafetyConfig,
) -> Result<Peaks, String> {
    let mut peaks = Peaks::default();
    // The last positions of the current run of consecutive cycles (newest first).
    let mut run: Vec<[f64; N_JOINTS]> = Vec::new();
    let mut last_k: Option<usize> = None;
    for &(k, q) in answers.iter().filter(|(k, _)| *k >= from) {
        if last_k.is_none_or(|l| l + 1 != k) {
            run.clear();
        }
        for j in 0..N_JOINTS {
            // A run starts where the controller holds the arm, which may lie between the bound
            // and the limit (the arm overshot the bound while the controller stopped it): from
            // there the targets may only move inwards.
            let outwards = run
                .first()
                .is_none_or(|p: &[f64; N_JOINTS]| q[j].abs() > p[j].abs());
            let beyond = q[j].abs() > c.bound(j) + TOL[0];
            if q[j].abs() > c.limits.pos[j] || (beyond && outwards && !run.is_empty()) {
                return Err(format!("cycle {k}: joint {j} at {} beyond the bound", q[j]));
            }
        }
        last_k = Some(k);
        run.insert(0, q);
        run.truncate(4);
        for j in 0..N_JOINTS {
            let d: Vec<f64> = run.iter().map(|x| x[j]).collect();
            let limits = [
                c.limits.vel[j] * T,
                c.limits.acc[j] * T * T,
                c.jerk[j] * T * T * T,
            ];
            let diffs = [
                d.get(1).map(|_| d[0] - d[1]),
                d.get(2).map(|_| d[0] - 2.0 * d[1] + d[2]),
                d.get(3).map(|_| d[0] - 3.0 * d[1] + 3.0 * d[2] - d[3]),
            ];
            for (i, (diff, limit)) in diffs.iter().zip(limits).enumerate() {
                let Some(diff) = diff else { continue };
                let ratio = diff.abs() / limit;
                let peak = match i {
                    0 => &mut peaks.velocity,
                    1 => &mut peaks.acceleration,
                    _ => &mut peaks.jerk,
                };
                *peak = peak.max(ratio);
                if diff.abs() > limit + TOL[i + 1] {
                    let what = ["velocity", "acceleration", "jerk"][i];
                    return Err(format!("cycle {k}: joint {j} {what} {} x the limit", ratio));
                }
            }
        }
    }
    Ok(peaks)
}
