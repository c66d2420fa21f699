//! Bumpless re-entry: the controller leaves command mode while the plan moves the arm (a forced
//! fallback, the KRL program stopping, a link cut) or while the bridge holds, the arm stops and
//! is moved in monitor mode; on re-entry the bridge's first target is where the arm is, the
//! plans made before are not followed, a plan made afterwards is joined, and every target stays
//! inside the position, velocity, acceleration and jerk limits. Prints the figures.

// Joint-wise checks index several arrays by the same joint.
#![allow(clippy::needless_range_loop)]

mod common;
use common::*;

use control_core::lwr::N_JOINTS;
use proto::v1::{ClockEcho, JointPlan};
use robot_bridge::bridge::{BridgeConfig, IdleReason};
use robot_bridge::fri::State;
use robot_bridge::plan::PlanRejection;

/// How long the modelled service lags the bridge's joint states (s).
const SEEN_LAG: f64 = 0.01;

/// A plan as the service sends it: made from the joint state it saw `SEEN_LAG` ago (its echo),
/// one second of `f` from now.
fn service_plan(l: &Loop, seq: u64, f: &dyn Fn(f64) -> ([f64; 7], [f64; 7])) -> JointPlan {
    let mut p = plan(seq, l.now(), 26, 0.04, f);
    p.joint_state_echo = Some(ClockEcho {
        origin_stamp_s: l.now() - SEEN_LAG,
        received_s: l.now() - SEEN_LAG,
        origin_seq: seq,
    });
    p
}

/// Runs `n` cycles offering a plan of `f` every 10 cycles (20 ms); returns the next seq.
fn stream(l: &mut Loop, mut seq: u64, n: usize, f: &dyn Fn(f64) -> ([f64; 7], [f64; 7])) -> u64 {
    for i in 0..n {
        if i % 10 == 0 {
            let p = service_plan(l, seq, f);
            let _ = l
                .core
                .offer_plan_bytes(&proto::Message::encode_to_vec(&p), l.now());
            seq += 1;
        }
        l.cycle(true);
    }
    seq
}

fn max_diff(a: &[f64; N_JOINTS], b: &[f64; N_JOINTS]) -> f64 {
    (0..N_JOINTS)
        .map(|j| (a[j] - b[j]).abs())
        .fold(0.0, f64::max)
}

/// What happened at one re-entry.
#[derive(Debug)]
struct Reentry {
    /// |first target − measured joints| (rad), largest joint.
    first_step: f64,
    /// Largest |target − measured at re-entry| before a plan made afterwards was due (rad).
    drift_while_holding: f64,
    /// Largest per-cycle step of the targets in the 2 s after re-entry (rad).
    largest_step: f64,
}

/// The re-entry after cycle `after`: the first answer carrying a target.
fn reentry(l: &Loop, after: usize) -> Reentry {
    let left = l
        .records
        .iter()
        .position(|r| r.k > after && !r.commanding)
        .expect("left command mode");
    let first = left
        + l.records[left..]
            .iter()
            .position(|r| r.commanding)
            .expect("re-entered");
    let r = l.records[first];
    let hold = l.records[first..]
        .iter()
        .take(5) // 10 ms: before any plan made after it can be due
        .map(|x| max_diff(&x.sent, &r.measured))
        .fold(0.0, f64::max);
    let window = &l.records[first..(first + 1000).min(l.records.len())];
    let largest_step = window
        .windows(2)
        .filter(|w| w[0].commanding && w[1].commanding && w[0].k + 1 == w[1].k)
        .map(|w| max_diff(&w[1].sent, &w[0].sent))
        .fold(0.0, f64::max);
    Reentry {
        first_step: max_diff(&r.sent, &r.measured),
        drift_while_holding: hold,
        largest_step,
    }
}

/// The arm moved by `d` in monitor mode (the KRL program or a hand).
fn drift(l: &mut Loop, d: f64) {
    let q = l.sim.q();
    l.sim
        .krl_move(std::array::from_fn(|j| q[j] + d))
        .expect("in monitor mode");
}

/// After re-entry: the old plans are refused, the bridge holds where the arm is, then joins a
/// plan made from the arm's position and follows it; everything inside the limits.
fn rejoin_and_check(l: &mut Loop, seq: u64, left_at: usize, what: &str) {
    assert!(l.until_command(3000), "{what}: no re-entry");
    let s = l.core.status().clone();
    assert_eq!(s.reason, IdleReason::Resynchronised, "{what}");
    let refused_before = s.plan_counters.rejected(PlanRejection::BeforeResync);
    // The old service's plans (made before it saw the re-entry) are refused for SEEN_LAG.
    let old = |t: f64| wave(t);
    let seq = stream(l, seq, 4, &old);
    let refused = l
        .core
        .status()
        .plan_counters
        .rejected(PlanRejection::BeforeResync);
    assert!(refused > refused_before, "{what}: old plans not refused");
    // Then plans made from where the arm is: a wave anchored at the re-entry position.
    let anchor = s.resync_measured;
    let t0 = l.now();
    let (w0, _) = wave(t0);
    let fresh = move |t: f64| {
        let (q, qd) = wave(t);
        (std::array::from_fn(|j| anchor[j] + q[j] - w0[j]), qd)
    };
    stream(l, seq, 1000, &fresh);
    let r = reentry(l, left_at);
    let c = l.core.config().safety;
    let peaks = check_limits(&l.commanded, 0, &c).unwrap_or_else(|e| panic!("{what}: {e}"));
    // Tracking the fresh plan at the end (measured vs plan, within the servo's lag).
    let (q_end, _) = fresh(l.now() - T);
    let err = max_diff(&l.sim.q(), &q_end);
    println!(
        "{what}: first target − measured {:.2e} rad, held within {:.2e} rad of it, \
         largest step {:.2e} rad/cycle, peaks v {:.3} a {:.3} j {:.3} of the limits \
         (f32 rounding included), tracking error after 2 s {:.1e} rad",
        r.first_step,
        r.drift_while_holding,
        r.largest_step,
        peaks.velocity,
        peaks.acceleration,
        peaks.jerk,
        err
    );
    assert!(r.first_step < 2e-3, "{what}: {r:?}");
    assert!(r.drift_while_holding < 2e-3, "{what}: {r:?}");
    assert!(err < 5e-3, "{what}: tracking error {err}");
    assert!(
        l.faults
            .iter()
            .all(|f| matches!(f, robot_bridge::sim::Fault::Timing { .. })),
        "{what}: {:?}",
        l.faults
    );
}

#[test]
fn a_fallback_during_motion_reenters_where_the_arm_is() {
    for d in [0.0, 0.02, 0.3] {
        let mut l = Loop::new(BridgeConfig::default());
        assert!(l.until_command(500));
        let seq = stream(&mut l, 1, 500, &wave);
        // Five answers lost: the controller falls back and stops the arm.
        let left = l.k;
        (0..5).for_each(|_| l.cycle(false));
        l.cycles(5);
        assert_eq!(l.sim.state(), State::Monitor);
        assert_eq!(l.core.status().reason, IdleReason::ControllerFallback);
        drift(&mut l, d);
        rejoin_and_check(
            &mut l,
            seq,
            left,
            &format!("fallback in motion, drift {d} rad"),
        );
    }
}

#[test]
fn a_fallback_during_a_hold_reenters_where_the_arm_is() {
    let mut l = Loop::new(BridgeConfig::default());
    assert!(l.until_command(500));
    let seq = stream(&mut l, 1, 300, &wave);
    l.cycles(1200); // the last plan ends: the bridge stops and holds
    assert_eq!(l.core.status().reason, IdleReason::PlanEnded);
    let left = l.k;
    (0..5).for_each(|_| l.cycle(false));
    l.cycles(5);
    assert_eq!(l.sim.state(), State::Monitor);
    drift(&mut l, -0.1);
    rejoin_and_check(&mut l, seq, left, "fallback in a hold, drift -0.1 rad");
}

#[test]
fn the_krl_program_leaving_command_mode_and_a_link_cut_reenter_where_the_arm_is() {
    let mut l = Loop::new(BridgeConfig::default());
    assert!(l.until_command(500));
    let seq = stream(&mut l, 1, 500, &wave);
    let left = l.k;
    l.sim.krl_stop();
    l.cycles(5);
    assert_eq!(l.sim.state(), State::Monitor);
    drift(&mut l, 0.05);
    rejoin_and_check(
        &mut l,
        seq + 100,
        left,
        "KRL stop in motion, drift 0.05 rad",
    );

    let left = l.k;
    (0..100).for_each(|_| l.cycle_with(false, false));
    l.core.link_lost();
    assert_eq!(l.core.status().reason, IdleReason::LinkLost);
    rejoin_and_check(&mut l, seq + 400, left, "link cut 0.2 s in motion");
}

#[test]
fn rearming_waits_for_the_link_quality() {
    let mut l = Loop::new(BridgeConfig::default());
    assert!(l.until_command(500));
    stream(&mut l, 1, 200, &wave);
    (0..5).for_each(|_| l.cycle(false));
    // A bad link: every third answer lost, for 1 s. The bridge does not ask again meanwhile.
    let mut asked = 0;
    for i in 0..500 {
        l.cycle(i % 3 != 0);
        asked += usize::from(l.core.status().requesting);
    }
    assert_eq!(asked, 0, "asked for command mode on a bad link");
    assert_eq!(l.sim.state(), State::Monitor);
    // The link heals: the bridge asks again after the quality has been steady.
    let healed = l.k;
    assert!(l.until_command(2000));
    let secs = (l.k - healed) as f64 * T;
    println!("command mode again {secs:.3} s after the link healed");
    assert!(secs < 1.0, "{secs}");
}
