//! The bridge core against the (pure) simulated controller, without sockets or zenoh: mirroring,
//! the handshake, tracking, the stop at a plan's end, link loss, shutdown, dropped datagrams, and
//! the property that no sequence of plans makes the commands leave the limits.

// Joint-wise checks index several arrays by the same joint.
#![allow(clippy::needless_range_loop)]

use control_core::lwr::N_JOINTS;
use proto::Message;
use robot_bridge::bridge::{Activity, BridgeConfig, BridgeCore, IdleReason, SourceRefusal};
use robot_bridge::fri::{FriErrorKind, State};
use robot_bridge::safety::SafetyConfig;
use robot_bridge::sim::{Fault, SimConfig, SimController};

mod common;
use common::*;

#[test]
fn mirrors_in_monitor_mode_then_reaches_command_mode_and_holds() {
    let mut l = Loop::new(BridgeConfig::default());
    l.cycles(30);
    assert_eq!(l.sim.state(), State::Monitor);
    assert!(l.commanded.is_empty(), "no target before command mode");
    assert!(l.core.status().requesting);
    assert_eq!(l.core.status().reason, IdleReason::MonitorMode);
    assert!(!l.core.status().commanding);
    l.cycles(100);
    assert_eq!(l.sim.state(), State::Command);
    assert!(l.core.status().krl_ack);
    // No plan: holds where it is.
    assert_eq!(l.core.status().activity, Activity::Holding);
    assert_eq!(l.core.status().reason, IdleReason::NoPlan);
    assert!(l.core.status().commanding);
    let (_, last) = l.commanded.last().unwrap();
    for j in 0..N_JOINTS {
        assert!((last[j] - HOME[j]).abs() < 1e-6);
    }
}

#[test]
fn tracks_a_plan_and_stops_at_its_end_within_the_acceleration_limits() {
    let mut l = Loop::new(BridgeConfig::default());
    l.cycles(100);
    let start = l.k;
    // Plans of 1 s horizon every 20 ms for 3 s, then none.
    for i in 0..150 {
        let t = l.now();
        l.offer(&plan(i + 1, t, 26, 0.04, wave));
        l.cycles(10);
        let s = l.core.status();
        assert_eq!(
            (s.activity, s.reason),
            (Activity::Tracking, IdleReason::None)
        );
        // 26 knots 40 ms apart: 1 s from the plan's start, 10 cycles of it played.
        assert_eq!(s.plan.seq, i + 1);
        assert!(
            (s.plan.remaining_s - (1.0 - 10.0 * T)).abs() < 0.01,
            "{:?}",
            s.plan
        );
        assert!(!s.plan.pending);
    }
    let cut = l.k;
    l.cycles(1500);
    // Tracking: the measured arm vs the plan at the same robot time, once joined.
    let mut worst: f64 = 0.0;
    for k in (start + 200)..cut {
        let (q, _) = wave(T0 + k as f64 * T);
        for j in 0..N_JOINTS {
            worst = worst.max((l.measured[k][j] - q[j]).abs());
        }
    }
    println!("tracking error (measured - plan): max {:.2e} rad", worst);
    assert!(worst < 2e-3, "tracking error {worst}");
    // After the cut the last plan runs out ~1 s later; then a stop within the limits and a hold.
    assert_eq!(l.core.status().activity, Activity::Holding);
    assert_eq!(l.core.status().reason, IdleReason::PlanEnded);
    assert_eq!(l.core.status().plan.remaining_s, 0.0);
    let c = l.core.config().safety;
    check_limits(&l.in_command, 0, &c).unwrap();
    assert!(l.sim.qd().iter().all(|v| v.abs() < 1e-3), "at rest");
    assert_eq!(l.sim.counters().faults, 0);
}

#[test]
fn link_loss_stops_commanding_and_restarts_from_the_controllers_position() {
    let mut l = Loop::new(BridgeConfig::default());
    l.cycles(100);
    let t = l.now();
    l.offer(&plan(1, t, 100, 0.04, wave));
    l.cycles(200);
    assert_eq!(l.core.status().activity, Activity::Tracking);
    // Silence longer than the link timeout (the controller is not cycled).
    l.core.link_lost();
    assert!(!l.core.status().link_up);
    assert_eq!(l.core.status().reason, IdleReason::LinkLost);
    assert_eq!(l.core.status().counters.link_losses, 1);
    // Three lost answers in a row: the controller falls back, the bridge mirrors.
    for _ in 0..4 {
        l.cycle(false);
    }
    l.cycles(5);
    assert_eq!(l.sim.state(), State::Monitor);
    assert_eq!(l.core.status().activity, Activity::Mirroring);
    assert_eq!(l.core.status().reason, IdleReason::ControllerFallback);
    assert_eq!(l.sim.counters().faults, 1);
}

#[test]
fn shutdown_brakes_then_releases_command_mode() {
    let mut l = Loop::new(BridgeConfig::default());
    l.cycles(100);
    let t = l.now();
    l.offer(&plan(1, t, 100, 0.04, wave));
    l.cycles(300);
    l.core.begin_shutdown();
    l.cycle(true);
    assert_eq!(l.core.status().reason, IdleReason::ShuttingDown);
    let mut n = 0;
    while !l.core.shutdown_complete() && n < 2000 {
        l.cycle(true);
        n += 1;
    }
    assert!(l.core.shutdown_complete());
    assert_eq!(l.sim.state(), State::Monitor);
    assert_eq!(l.sim.counters().faults, 0);
    assert!(
        l.sim.qd().iter().all(|v| v.abs() < 0.05),
        "{:?}",
        l.sim.qd()
    );
}

#[test]
fn malformed_datagrams_are_dropped_and_counted() {
    let mut core = BridgeCore::new(BridgeConfig::default()).unwrap();
    let mut sim = SimController::new(SimConfig::default()).unwrap();
    let good = sim.cycle(0.0, &[]).unwrap().datagram;
    assert!(core.on_datagram(&good[..100], 0.0).is_err());
    let mut wrong_id = good;
    wrong_id[6] = 0x05;
    assert!(core.on_datagram(&wrong_id, 0.0).is_err());
    let mut nan = good;
    nan[216..220].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(core.on_datagram(&nan, 0.0).is_err());
    assert!(core.on_datagram(&good, 0.0).is_ok());
    let c = core.status().counters;
    assert_eq!(c.dropped(FriErrorKind::WrongSize), 1);
    assert_eq!(c.dropped(FriErrorKind::WrongDatagramId), 1);
    assert_eq!(c.dropped(FriErrorKind::NonFinite), 1);
    assert_eq!((c.total_dropped(), c.answers), (3, 1));
    // A duplicate is answered but advances nothing.
    assert!(core.on_datagram(&good, 0.001).is_ok());
    assert_eq!(core.status().counters.duplicates, 1);
}

#[test]
fn only_the_controller_is_answered() {
    let controller: std::net::SocketAddr = "192.168.0.10:49938".parse().unwrap();
    let impostor: std::net::SocketAddr = "192.168.0.66:49938".parse().unwrap();
    let mut core = BridgeCore::new(BridgeConfig::default()).unwrap();
    let mut sim = SimController::new(SimConfig::default()).unwrap();
    let mut at = |k: u32| {
        (
            sim.cycle(f64::from(k) * 0.002, &[]).unwrap().datagram,
            f64::from(k) * 0.002,
        )
    };
    let (d, t) = at(0);
    core.on_datagram_from(&d, controller, t).unwrap();
    // While the link is up, another address (another host, or another port of the same host)
    // is not answered and moves nothing.
    let (d, t) = at(1);
    let before = core.status().counters;
    assert_eq!(
        core.on_datagram_from(&d, impostor, t).err(),
        Some(SourceRefusal::Foreign)
    );
    let other_port = std::net::SocketAddr::new(controller.ip(), 5000);
    assert_eq!(
        core.on_datagram_from(&d, other_port, t).err(),
        Some(SourceRefusal::Foreign)
    );
    let after = core.status().counters;
    assert_eq!(
        (after.measurements, after.answers),
        (before.measurements, before.answers)
    );
    assert_eq!((after.foreign_datagrams, after.total_dropped()), (2, 2));
    core.on_datagram_from(&d, controller, t).unwrap();
    // After the link timeout the next valid source is the controller (a restarted KRC).
    let (d, _) = at(2);
    core.on_datagram_from(&d, impostor, 10.0).unwrap();
    // A configured controller host is the only one, ever.
    let config = BridgeConfig {
        controller: Some(controller.ip()),
        ..BridgeConfig::default()
    };
    let mut core = BridgeCore::new(config).unwrap();
    let (d, t) = at(3);
    assert_eq!(
        core.on_datagram_from(&d, impostor, t).err(),
        Some(SourceRefusal::Foreign)
    );
    core.on_datagram_from(&d, controller, t).unwrap();
    let (d, _) = at(4);
    assert_eq!(
        core.on_datagram_from(&d, impostor, 10.0).err(),
        Some(SourceRefusal::Foreign)
    );
}

#[test]
fn bad_configurations_are_refused() {
    let bad = [
        BridgeConfig {
            lead_cycles: f64::NAN,
            ..BridgeConfig::default()
        },
        BridgeConfig {
            link_timeout_s: 0.0,
            ..BridgeConfig::default()
        },
        BridgeConfig {
            safety: SafetyConfig {
                cycle_time: 1.0,
                ..SafetyConfig::default()
            },
            ..BridgeConfig::default()
        },
    ];
    for c in bad {
        assert!(BridgeCore::new(c).is_err());
    }
}

mod adversarial_plans {
    use super::*;
    use proptest::prelude::*;

    /// One plan a hostile or broken service might send.
    #[derive(Clone, Debug)]
    struct Offer {
        /// Cycles to run before offering it.
        wait: usize,
        seq_step: i8,
        start_shift_s: f64,
        dt: f64,
        n: usize,
        /// Centre of the plan per joint, as a fraction of the position limit (beyond ±1 is out of
        /// the limits), and the amplitude (rad) of a fast wobble about it.
        centre: [f64; N_JOINTS],
        wobble: f64,
        qd: f64,
        poison: u8,
        offset_s: f64,
        garbage: bool,
    }

    fn offers() -> impl Strategy<Value = Vec<Offer>> {
        let shift = prop_oneof![
            4 => Just(0.0),
            4 => -0.1..0.1f64,
            1 => Just(-10.0),
            1 => Just(3.0),
            1 => Just(100.0),
            1 => Just(-0.99)
        ];
        let dt = prop_oneof![
            4 => Just(0.04),
            1 => Just(0.0),
            1 => Just(1e-4),
            4 => 0.001..0.5f64,
            1 => Just(-0.01)
        ];
        let offset = prop_oneof![
            8 => Just(0.0),
            2 => -1.0..1.0f64,
            1 => Just(f64::NAN),
            1 => Just(1e300),
        ];
        let one = (
            (
                1usize..60,
                prop_oneof![1 => -1i8..=0, 5 => 1i8..4],
                shift,
                dt,
                0usize..40,
            ),
            prop::array::uniform7(prop_oneof![8 => -1.0..1.0f64, 1 => -1.05..1.05f64]),
            (
                0.0..0.3f64,
                -30.0..30.0f64,
                any::<u8>(),
                offset,
                prop::bool::weighted(0.05),
            ),
        )
            .prop_map(
                |(
                    (wait, seq_step, start_shift_s, dt, n),
                    centre,
                    (wobble, qd, poison, offset_s, garbage),
                )| {
                    Offer {
                        wait,
                        seq_step,
                        start_shift_s,
                        dt,
                        n,
                        centre,
                        wobble,
                        qd,
                        poison,
                        offset_s,
                        garbage,
                    }
                },
            );
        prop::collection::vec(one, 5..40)
    }

    fn build(o: &Offer, seq: u64, now: f64) -> Vec<u8> {
        if o.garbage {
            return vec![o.poison; usize::from(o.poison)];
        }
        let t0 = now + o.start_shift_s;
        let limits = control_core::lwr::JointLimits::conservative();
        let mut p = plan(seq, t0, o.n, o.dt, |t| {
            let s = (t - t0) * 7.0;
            let q = std::array::from_fn(|j| o.centre[j] * limits.pos[j] + o.wobble * s.sin());
            (q, [o.qd; N_JOINTS])
        });
        p.robot_clock_offset_s = o.offset_s;
        let j = usize::from(o.poison % 7);
        match (o.poison / 7) % 24 {
            0 if o.n > 0 => p.points[0].q[j] = f64::NAN,
            1 if o.n > 1 => p.points[o.n - 1].qd[j] = f64::INFINITY,
            2 if o.n > 0 => {
                p.points[0].q.pop();
            }
            3 if o.n > 0 => p.points[0].qd.push(0.0),
            _ => {}
        }
        p.encode_to_vec()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(cases(48)))]

        /// Whatever the plans, every command is inside the position bound, its per-cycle
        /// velocity, acceleration and jerk inside the limits, and the controller never faults.
        #[test]
        fn no_plan_sequence_breaks_the_limits(offers in offers()) {
            let mut l = Loop::new(BridgeConfig::default());
            l.cycles(100);
            let mut seq: i64 = 10;
            for o in &offers {
                seq = (seq + i64::from(o.seq_step)).max(0);
                let now = l.now();
                let _ = l.core.offer_plan_bytes(&build(o, seq as u64, now), now);
                l.cycles(o.wait * 5);
            }
            l.cycles(600);
            let c = l.core.config().safety;
            let checked = check_limits(&l.in_command, 0, &c);
            prop_assert!(checked.is_ok(), "{:?}", checked);
            prop_assert_eq!(l.sim.counters().faults, 0);
            prop_assert!(!l.commanded.is_empty());
        }

        /// The same with the FRI link misbehaving between the plans: lost answers (forced
        /// fallbacks), lost measurements, link cuts, drive power off, the KRL program leaving
        /// command mode and moving the arm in monitor mode. Every target the bridge sends is
        /// inside the limits (over each run of consecutive cycles; a run starts at rest where
        /// the controller holds the arm), and the controller never refuses one.
        #[test]
        fn no_plan_or_fri_sequence_breaks_the_limits(
            offers in offers(),
            events in prop::collection::vec(fri_event(), 40),
        ) {
            let mut l = Loop::new(BridgeConfig::default());
            l.cycles(100);
            let mut seq: i64 = 10;
            for (o, e) in offers.iter().zip(&events) {
                seq = (seq + i64::from(o.seq_step)).max(0);
                let now = l.now();
                let _ = l.core.offer_plan_bytes(&build(o, seq as u64, now), now);
                e.apply(&mut l);
                l.cycles(o.wait * 3);
            }
            l.cycles(600);
            let c = l.core.config().safety;
            let checked = check_limits(&l.commanded, 0, &c);
            prop_assert!(checked.is_ok(), "{:?}", checked);
            // The controller faults only for timing (the lost answers), or refuses to be
            // commanded where its arm already stands beyond a limit: braking hard at the bound,
            // the controller's servo (saturated at the same acceleration) runs ahead of the
            // commands, and stopped by the controller from there (a fallback) the arm can end
            // past the limit; the bridge then mirrors without commanding
            // (`starts_outside_limits`). Found by the 10 000-case run with the 10 ms jerk ramp.
            let limits = l.sim.config().limits;
            for f in &l.faults {
                match *f {
                    Fault::Timing { .. } => {}
                    Fault::PositionLimit { joint, target } => {
                        let mirrored = l.records.iter().any(|r| {
                            !r.commanding
                                && r.in_command
                                && r.measured[joint].abs() > limits.pos[joint]
                                && (r.sent[joint] - target).abs() < 1e-6
                        });
                        prop_assert!(mirrored, "{:?}", l.faults);
                        prop_assert!(l.core.status().counters.starts_outside_limits > 0);
                    }
                    _ => prop_assert!(false, "{:?}", l.faults),
                }
            }
            prop_assert!(!l.commanded.is_empty());
        }
    }

    /// Something the FRI link or the controller does between two plans.
    #[derive(Clone, Debug)]
    enum FriEvent {
        Nothing,
        /// This many answers lost in a row (more than 3 force a fallback).
        LoseAnswers(usize),
        /// This many measurements lost on their way to the bridge.
        LoseMeasurements(usize),
        /// The link is silent this many cycles (the bridge counts it lost).
        Cut(usize),
        /// Drive power off for this many cycles.
        PowerOff(usize),
        /// The KRL program leaves command mode.
        KrlStop,
        /// The KRL program moves the arm by this much (in monitor mode only).
        KrlMove(f64),
    }

    fn fri_event() -> impl Strategy<Value = FriEvent> {
        prop_oneof![
            6 => Just(FriEvent::Nothing),
            2 => (1usize..8).prop_map(FriEvent::LoseAnswers),
            1 => (1usize..15).prop_map(FriEvent::LoseMeasurements),
            1 => (20usize..120).prop_map(FriEvent::Cut),
            1 => (1usize..100).prop_map(FriEvent::PowerOff),
            1 => Just(FriEvent::KrlStop),
            1 => (-0.3..0.3f64).prop_map(FriEvent::KrlMove),
        ]
    }

    impl FriEvent {
        fn apply(&self, l: &mut Loop) {
            match *self {
                FriEvent::Nothing => {}
                FriEvent::LoseAnswers(n) => (0..n).for_each(|_| l.cycle(false)),
                FriEvent::LoseMeasurements(n) => (0..n).for_each(|_| l.cycle_with(false, false)),
                FriEvent::Cut(n) => {
                    (0..n).for_each(|_| l.cycle_with(false, false));
                    l.core.link_lost();
                }
                FriEvent::PowerOff(n) => {
                    l.sim.set_power(false);
                    l.cycles(n);
                    l.sim.set_power(true);
                }
                FriEvent::KrlStop => l.sim.krl_stop(),
                FriEvent::KrlMove(d) => {
                    let limits = l.sim.config().limits;
                    let q = l.sim.q();
                    let target = std::array::from_fn(|j| {
                        (q[j] + d).clamp(-0.9 * limits.pos[j], 0.9 * limits.pos[j])
                    });
                    let _ = l.sim.krl_move(target);
                }
            }
        }
    }
}

mod raw_demands {
    use super::*;
    use proptest::prelude::*;
    use robot_bridge::safety::{Demand, SafetyFilter};

    fn value() -> impl Strategy<Value = f64> {
        prop_oneof![
            8 => -3.5..3.5f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(-1e300),
            1 => any::<f64>(),
        ]
    }

    fn demand() -> impl Strategy<Value = Demand> {
        prop_oneof![
            8 => (prop::array::uniform7(value()), prop::array::uniform7(value()))
                .prop_map(|(q, qd)| Demand::Track { q, qd }),
            1 => Just(Demand::Stop),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(cases(64)))]

        /// The safety layer alone, on raw demands held for random durations (jumps, NaN,
        /// infinities, out-of-limit targets): every output is finite and inside the limits.
        #[test]
        fn any_demand_sequence_stays_inside_the_limits(
            start in prop::array::uniform7(-2.0..2.0f64),
            demands in prop::collection::vec((demand(), 1usize..200), 1..30),
        ) {
            let c = SafetyConfig::default();
            let mut f = SafetyFilter::new(c, c.limits.clamp_position(&start, c.position_margin)).unwrap();
            let mut answers = vec![(0usize, f.q())];
            for (d, hold) in &demands {
                for _ in 0..*hold {
                    let s = f.step(d);
                    prop_assert!(s.q.iter().chain(&s.v).all(|x| x.is_finite()));
                    answers.push((answers.len(), s.q));
                }
            }
            let checked = check_limits(&answers, 0, &c);
            prop_assert!(checked.is_ok(), "{:?}", checked);
        }
    }
}

#[test]
fn commanding_never_starts_from_beyond_a_position_limit() {
    // A command-mode measurement whose controller position lies beyond A1's limit (found by
    // fuzzing: the filter would have started there).
    let mut l = Loop::new(BridgeConfig::default());
    assert!(l.until_command(500));
    let mut sim = l.sim.clone();
    let mut m = sim.cycle(10.0, &[]).unwrap().measurement;
    assert_eq!(m.intf.state, State::Command);
    m.data.cmd_jnt_pos[0] = 3.2;
    m.data.cmd_jnt_pos_fri_offset[0] = 0.0;
    let mut core = BridgeCore::new(BridgeConfig::default()).unwrap();
    let reply = core.on_measurement(&m, 1.0);
    assert!(!reply.commanding);
    assert_eq!(reply.command.cmd.jnt_pos[0], 3.2, "mirrors");
    assert_eq!(core.status().reason, IdleReason::SafetyStop);
    assert_eq!(core.status().counters.starts_outside_limits, 1);
}
