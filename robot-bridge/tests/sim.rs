//! The simulated LWR controller against a simulated remote that answers through the real codec
//! and reply helper: handshake, timing degradation and fallback, limit faults, tracking.

use control_core::lwr::JointLimits;
use robot_bridge::fri::*;
use robot_bridge::sim::*;

const T: f64 = 0.002;

/// What the remote does in cycle `k` (given the decoded measurement).
struct Plan<'a> {
    /// Answer latency (s) for the measurement of cycle `k`, `None` = no answer.
    latency: &'a dyn Fn(usize) -> Option<f64>,
    /// Whether to ask for command mode.
    request: &'a dyn Fn(usize) -> bool,
    /// Joint target for the answer to the measurement of cycle `k`.
    target: &'a dyn Fn(usize, &Measurement) -> Option<[f32; LBR_MNJ]>,
}

const PROMPT: &dyn Fn(usize) -> Option<f64> = &|_| Some(0.0003);
const ALWAYS: &dyn Fn(usize) -> bool = &|_| true;
const MIRROR: &dyn Fn(usize, &Measurement) -> Option<[f32; LBR_MNJ]> = &|_, _| None;

struct Run {
    sim: SimController,
    remote: RemoteState,
    /// Answers in flight: (arrival time, bytes).
    in_flight: Vec<(f64, [u8; COMMAND_SIZE])>,
    k: usize,
    log: Vec<CycleOutput>,
}

impl Run {
    fn new(config: SimConfig) -> Self {
        Self {
            sim: SimController::new(config).unwrap(),
            remote: RemoteState::default(),
            in_flight: Vec::new(),
            k: 0,
            log: Vec::new(),
        }
    }

    /// `n` cycles with the remote always asking for command mode and mirroring the measured
    /// joints, each answer taking `latency(k)` (`None`: lost).
    fn answered_after(&mut self, n: usize, latency: &dyn Fn(usize) -> Option<f64>) {
        self.cycles(
            n,
            &Plan {
                latency,
                request: ALWAYS,
                target: MIRROR,
            },
        );
    }

    fn cycles(&mut self, n: usize, plan: &Plan) {
        for _ in 0..n {
            let now = self.k as f64 * T;
            let (due, later): (Vec<_>, Vec<_>) =
                self.in_flight.drain(..).partition(|(at, _)| *at <= now);
            self.in_flight = later;
            let answers: Vec<Answer> = due
                .iter()
                .map(|(arrival, bytes)| Answer {
                    bytes,
                    arrival: *arrival,
                })
                .collect();
            let out = self.sim.cycle(now, &answers).unwrap();
            let m = decode_measurement(&out.datagram).unwrap();
            assert_eq!(m, out.measurement);
            let intent = ReplyIntent {
                request_command_mode: (plan.request)(self.k),
                jnt_pos: (plan.target)(self.k, &m),
                ..ReplyIntent::default()
            };
            let (command, next) = build_reply(&m, &self.remote, &intent);
            self.remote = next;
            if let Some(latency) = (plan.latency)(self.k) {
                self.in_flight
                    .push((now + latency, encode_command(&command)));
            }
            self.log.push(out);
            self.k += 1;
        }
    }

    fn transitions(&self) -> Vec<(usize, Transition)> {
        self.log
            .iter()
            .enumerate()
            .filter_map(|(k, o)| o.transition.map(|t| (k, t)))
            .collect()
    }

    fn last(&self) -> &Measurement {
        &self.log.last().unwrap().measurement
    }

    /// Runs prompt mirroring answers until command mode is reached.
    fn into_command_mode(config: SimConfig) -> Self {
        let mut run = Self::new(config);
        run.cycles(
            100,
            &Plan {
                latency: PROMPT,
                request: ALWAYS,
                target: MIRROR,
            },
        );
        assert_eq!(run.sim.state(), State::Command);
        run
    }
}

fn max_abs_diff(a: &[f64; LBR_MNJ], b: &[f64; LBR_MNJ]) -> f64 {
    (0..LBR_MNJ)
        .map(|j| (a[j] - b[j]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn handshake_reaches_command_mode_when_answered_promptly() {
    let config = SimConfig::default();
    let mut run = Run::new(config);
    run.cycles(
        1000,
        &Plan {
            latency: PROMPT,
            request: ALWAYS,
            target: MIRROR,
        },
    );
    let transitions = run.transitions();
    assert_eq!(transitions.len(), 1, "{transitions:?}");
    let (k, t) = transitions[0];
    assert_eq!(t, Transition::EnteredCommand);
    // Graded from cycle 10 (min_samples = 10 answered cycles), PERFECT from then on, and the
    // switch after handshake_cycles = 50 consecutive PERFECT cycles: cycle 10 + 50 − 1.
    assert_eq!(k, 59);
    for o in &run.log[..k] {
        assert_eq!(o.measurement.intf.state, State::Monitor);
        assert!(!config.krl_request.is_acknowledged(&o.measurement.krl));
    }
    let m = run.last();
    assert_eq!(m.intf.state, State::Command);
    assert_eq!(m.intf.quality, Quality::Perfect);
    assert!(config.krl_request.is_acknowledged(&m.krl));
    assert_eq!(m.intf.stat.answer_rate, 1.0);
    assert_eq!(m.intf.stat.miss_counter, 0);
    assert!((m.intf.stat.latency - 0.0003).abs() < 1e-9);
    assert!(m.intf.stat.jitter < 1e-9);
    // Mirroring made the switch smooth: the arm never moved.
    assert!(max_abs_diff(&run.sim.q(), &config.initial_q) < 1e-12);
    let c = run.sim.counters();
    assert_eq!(
        (c.cycles, c.in_time, c.late, c.rejected, c.faults),
        (1000, 999, 0, 0, 0)
    );
}

#[test]
fn no_request_or_jittery_timing_never_reaches_command_mode() {
    let mut quiet = Run::new(SimConfig::default());
    quiet.cycles(
        500,
        &Plan {
            latency: PROMPT,
            request: &|_| false,
            target: MIRROR,
        },
    );
    assert_eq!(quiet.sim.state(), State::Monitor);
    assert_eq!(quiet.sim.quality(), Quality::Perfect);

    // The classic failure: latency alternating 0.1 / 0.9 ms, jitter 0.4 ms = 0.2 T.
    let mut jittery = Run::new(SimConfig::default());
    let latency = |k: usize| Some(if k.is_multiple_of(2) { 0.0001 } else { 0.0009 });
    jittery.cycles(
        500,
        &Plan {
            latency: &latency,
            request: ALWAYS,
            target: MIRROR,
        },
    );
    assert!(jittery.transitions().is_empty());
    assert_eq!(jittery.sim.quality(), Quality::Bad);
    assert!((jittery.sim.statistics().jitter - 0.0004).abs() < 1e-6);
}

#[test]
fn single_lost_answers_are_bridged() {
    let mut run = Run::into_command_mode(SimConfig::default());
    let k0 = run.k;
    // Lose one answer in every 150 cycles: under 1 % missing, never two in a row.
    let latency = move |k: usize| {
        if (k - k0) % 150 == 75 {
            None
        } else {
            Some(0.0003)
        }
    };
    run.answered_after(1500, &latency);
    assert_eq!(run.sim.state(), State::Command);
    assert_eq!(run.transitions().len(), 1);
    assert_eq!(run.last().intf.stat.miss_counter, 10);
}

#[test]
fn a_run_of_missing_answers_degrades_quality_and_falls_back() {
    let mut run = Run::into_command_mode(SimConfig::default());
    let k0 = run.k;
    // Answers stop for three cycles (more than the two bridged by extrapolation).
    let latency = move |k: usize| {
        if (k0 + 10..k0 + 13).contains(&k) {
            None
        } else {
            Some(0.0003)
        }
    };
    run.answered_after(200, &latency);
    // The answers to measurements k0+10..k0+12 are missed in cycles k0+11..k0+13.
    let falls: Vec<_> = run.transitions().into_iter().skip(1).collect();
    assert_eq!(
        falls,
        vec![(
            k0 + 13,
            Transition::Fallback(Fault::Timing {
                quality: Quality::Unacceptable,
                consecutive_misses: 3
            })
        )]
    );
    let qualities: Vec<_> = run.log[k0 + 10..k0 + 15]
        .iter()
        .map(|o| o.measurement.intf.quality)
        .collect();
    // One miss in the window of 100 is still 99 % (PERFECT), two are 98 % (OK), the third in a
    // row is beyond extrapolation (UNACCEPTABLE), and once answers resume 97 % is OK again.
    use Quality::*;
    assert_eq!(qualities, [Perfect, Perfect, Ok, Unacceptable, Ok]);
    // Latched: the remote still asks, but the controller stays in monitor mode.
    assert_eq!(run.sim.state(), State::Monitor);
    assert!(run.sim.fault().is_some());
    assert_eq!(run.sim.counters().faults, 1);
}

#[test]
fn late_answers_count_as_misses_and_fall_back() {
    let mut run = Run::into_command_mode(SimConfig::default());
    let k0 = run.k;
    // From k0 on every answer takes 2.5 ms, longer than the 2 ms cycle.
    let latency = move |k: usize| Some(if k >= k0 { 0.0025 } else { 0.0003 });
    run.answered_after(20, &latency);
    assert_eq!(run.sim.state(), State::Monitor);
    assert!(matches!(run.sim.fault(), Some(Fault::Timing { .. })));
    assert!(run.sim.counters().late >= 15);
}

#[test]
fn frequent_losses_fall_back_through_the_answer_rate() {
    let mut run = Run::into_command_mode(SimConfig::default());
    let k0 = run.k;
    // Every 10th answer lost: 90 % answered, below OK's 95 %, never a run.
    let latency = move |k: usize| {
        if k > k0 && k.is_multiple_of(10) {
            None
        } else {
            Some(0.0003)
        }
    };
    run.answered_after(200, &latency);
    match run.sim.fault() {
        Some(Fault::Timing {
            quality,
            consecutive_misses,
        }) => {
            assert_eq!(quality, Quality::Bad);
            assert!(consecutive_misses <= 1);
        }
        other => panic!("expected a timing fault, got {other:?}"),
    }
}

#[test]
fn fault_clears_only_after_the_remote_withdraws_and_reasks() {
    let mut run = Run::into_command_mode(SimConfig::default());
    let k0 = run.k;
    let latency = move |k: usize| {
        if (k0..k0 + 3).contains(&k) {
            None
        } else {
            Some(0.0003)
        }
    };
    run.answered_after(200, &latency);
    assert_eq!(run.sim.state(), State::Monitor);
    assert!(run.sim.fault().is_some());
    run.cycles(
        5,
        &Plan {
            latency: PROMPT,
            request: &|_| false,
            target: MIRROR,
        },
    );
    assert_eq!(run.sim.fault(), None);
    run.cycles(
        60,
        &Plan {
            latency: PROMPT,
            request: ALWAYS,
            target: MIRROR,
        },
    );
    assert_eq!(run.sim.state(), State::Command);
    // And withdrawing in command mode leaves gracefully, without a fault.
    run.cycles(
        5,
        &Plan {
            latency: PROMPT,
            request: &|_| false,
            target: MIRROR,
        },
    );
    assert_eq!(run.sim.state(), State::Monitor);
    assert_eq!(run.transitions().last().unwrap().1, Transition::LeftCommand);
    assert_eq!(run.sim.counters().faults, 1);
}

/// A target that moves joint `j` to `goal` at constant speed `speed` (rad/s) from cycle `k0`.
fn ramp(
    k0: usize,
    j: usize,
    goal: f64,
    speed: f64,
) -> impl Fn(usize, &Measurement) -> Option<[f32; LBR_MNJ]> {
    move |k, m| {
        let mut q = m.data.mirrored_jnt_pos();
        if k >= k0 {
            let start = SimConfig::default().initial_q[j];
            let dir = (goal - start).signum();
            let travelled = (k - k0 + 1) as f64 * T * speed;
            q[j] = if travelled >= (goal - start).abs() {
                goal
            } else {
                start + dir * travelled
            } as f32;
        }
        Some(q)
    }
}

#[test]
fn a_target_beyond_the_position_limit_falls_back_and_stops() {
    let config = SimConfig::default();
    let mut run = Run::into_command_mode(config);
    let limit = config.limits.pos[1]; // 120°
    let target = ramp(run.k, 1, limit + 0.05, 1.0);
    run.cycles(
        1500,
        &Plan {
            latency: PROMPT,
            request: ALWAYS,
            target: &target,
        },
    );
    match run.sim.fault() {
        Some(Fault::PositionLimit { joint, target }) => {
            assert_eq!(joint, 1);
            assert!(target > limit);
        }
        other => panic!("expected a position-limit fault, got {other:?}"),
    }
    assert_eq!(run.sim.state(), State::Monitor);
    // Stopped: at rest, inside the limit, and the measurement mirrors where it stopped.
    assert!(run.sim.qd().iter().all(|v| v.abs() < 1e-9));
    assert!(run.sim.q()[1] <= limit);
    assert_eq!(run.last().data.cmd_jnt_pos_fri_offset, [0.0; LBR_MNJ]);
}

#[test]
fn a_step_beyond_the_velocity_limit_falls_back() {
    let config = SimConfig::default();
    let mut run = Run::into_command_mode(config);
    let k0 = run.k;
    // 0.01 rad in one 2 ms cycle is 5 rad/s on A1, whose limit is 120°/s = 2.09 rad/s.
    let target = move |k: usize, m: &Measurement| {
        let mut q = m.data.mirrored_jnt_pos();
        if k == k0 + 5 {
            q[0] += 0.01;
        }
        Some(q)
    };
    run.cycles(
        50,
        &Plan {
            latency: PROMPT,
            request: ALWAYS,
            target: &target,
        },
    );
    match run.sim.fault() {
        Some(Fault::VelocityLimit { joint, velocity }) => {
            assert_eq!(joint, 0);
            assert!((velocity - 5.0).abs() < 1e-3, "{velocity}");
        }
        other => panic!("expected a velocity-limit fault, got {other:?}"),
    }
    assert!(
        max_abs_diff(&run.sim.q(), &config.initial_q) < 1e-12,
        "never moved"
    );
}

#[test]
fn tracks_a_smooth_joint_trajectory() {
    let config = SimConfig::default();
    let mut run = Run::into_command_mode(config);
    let k0 = run.k;
    let q0 = config.initial_q;
    // Every joint: q0 + A (1 − cos 2πft), A = 0.4 rad, f = 0.5 Hz: up to 1.26 rad/s, 3.9 rad/s².
    let desired = move |k: usize| -> [f64; LBR_MNJ] {
        let t = k.saturating_sub(k0) as f64 * T;
        let s = 0.4 * (1.0 - (std::f64::consts::PI * t).cos());
        std::array::from_fn(|j| q0[j] + if j % 2 == 0 { s } else { -s })
    };
    let target = move |k: usize, _: &Measurement| Some(desired(k).map(|x| x as f32));
    let n = 2000; // 4 s, two periods
    run.cycles(
        n,
        &Plan {
            latency: PROMPT,
            request: ALWAYS,
            target: &target,
        },
    );
    assert_eq!(run.transitions().len(), 1, "stayed in command mode");
    // The answer to measurement k is applied in cycle k+1 and reached in cycle k+2.
    let mut worst: f64 = 0.0;
    for k in k0 + 2..k0 + n {
        let q = run.log[k].measurement.data.msr_jnt_pos.map(f64::from);
        worst = worst.max(max_abs_diff(&q, &desired(k - 2)));
    }
    // Velocity feed-forward leaves the critically damped servo's lag e = q̈/ω² (1.08e-3 rad at
    // this trajectory's peak acceleration Aπ² = 3.95 rad/s² and ω = 60 rad/s).
    let lag = 0.4 * std::f64::consts::PI.powi(2) / config.servo_bandwidth.powi(2);
    println!("worst tracking error against the two-cycle-delayed target: {worst:.3e} rad (q̈/ω² = {lag:.3e})");
    assert!(worst < 1.05 * lag, "{worst}");
}

#[test]
fn power_off_holds_the_arm_and_the_remote_mirrors() {
    let mut run = Run::into_command_mode(SimConfig::default());
    run.sim.set_power(false);
    let q = run.sim.q();
    let target = ramp(run.k, 0, 1.0, 1.0);
    run.cycles(
        200,
        &Plan {
            latency: PROMPT,
            request: ALWAYS,
            target: &target,
        },
    );
    let m = run.last();
    assert_eq!(m.robot.power, 0);
    assert_eq!(m.intf.state, State::Command);
    assert_eq!(run.sim.q(), q);
    assert_eq!(run.sim.fault(), None);
}

#[test]
fn malformed_answers_are_counted_and_treated_as_missing() {
    let mut run = Run::into_command_mode(SimConfig::default());
    let now = run.k as f64 * T;
    let junk = [0u8; 100];
    let mut wrong_id = encode_command(&Command::default());
    wrong_id[6] = 0x06;
    let answers = [
        Answer {
            bytes: &junk,
            arrival: now - 0.001,
        },
        Answer {
            bytes: &wrong_id,
            arrival: now - 0.001,
        },
    ];
    run.in_flight.clear();
    let out = run.sim.cycle(now, &answers).unwrap();
    assert_eq!(run.sim.counters().rejected, 2);
    assert_eq!(out.measurement.intf.stat.miss_counter, 1);
    assert_eq!(run.sim.statistics().consecutive_misses, 1);
}

#[test]
fn the_simulation_is_deterministic() {
    let run = || {
        let mut r = Run::into_command_mode(SimConfig::default());
        let target = ramp(r.k, 3, -1.5, 0.8);
        let latency = |k: usize| Some(0.0002 + 0.00001 * (k % 7) as f64);
        r.cycles(
            500,
            &Plan {
                latency: &latency,
                request: ALWAYS,
                target: &target,
            },
        );
        r.log
            .iter()
            .map(|o| o.datagram.to_vec())
            .collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}

#[test]
fn bad_arguments_are_errors_not_panics() {
    let mut sim = SimController::new(SimConfig::default()).unwrap();
    assert!(sim.cycle(f64::NAN, &[]).is_err());
    sim.cycle(1.0, &[]).unwrap();
    assert!(sim.cycle(1.0, &[]).is_err());
    assert!(sim.cycle(0.5, &[]).is_err());
    let bytes = [0u8; 376];
    let future = [Answer {
        bytes: &bytes,
        arrival: 1.5,
    }];
    assert!(sim.cycle(1.002, &future).is_err());
    assert_eq!(sim.counters().cycles, 1);

    let bad = [
        SimConfig {
            cycle_time: 0.0,
            ..SimConfig::default()
        },
        SimConfig {
            answer_deadline: 0.003,
            ..SimConfig::default()
        },
        SimConfig {
            servo_bandwidth: f64::INFINITY,
            ..SimConfig::default()
        },
        SimConfig {
            stats_window: 0,
            ..SimConfig::default()
        },
        SimConfig {
            initial_q: [3.0; LBR_MNJ],
            ..SimConfig::default()
        },
        SimConfig {
            limits: JointLimits {
                vel: [0.0; LBR_MNJ],
                ..JointLimits::controller()
            },
            ..SimConfig::default()
        },
    ];
    for config in bad {
        assert!(SimController::new(config).is_err(), "{config:?}");
    }
}

#[test]
fn sequence_counters_wrap_without_losing_command_mode() {
    let mut run = Run::into_command_mode(SimConfig {
        stats_window: 20,
        ..SimConfig::default()
    });
    run.cycles(
        66_000,
        &Plan {
            latency: PROMPT,
            request: ALWAYS,
            target: MIRROR,
        },
    );
    assert_eq!(run.sim.state(), State::Command);
    assert_eq!(run.transitions().len(), 1);
    assert_eq!(run.last().intf.stat.miss_counter, 0);
    assert_eq!(run.last().header.send_seq_count, (run.k - 1) as u16);
}

mod random_answers {
    use super::*;
    use proptest::prelude::*;

    /// One cycle of a hostile remote: maybe an answer, maybe garbage, any target, any request.
    #[derive(Clone, Debug)]
    struct Move {
        answer: u8,
        latency: f64,
        request: bool,
        joint: usize,
        step: f32,
        flags: u32,
    }

    fn moves() -> impl Strategy<Value = Vec<Move>> {
        let step = prop_oneof![
            -0.003f32..0.003,
            any::<u32>().prop_map(f32::from_bits),
            Just(f32::NAN),
        ];
        let one = (
            any::<u8>(),
            0.0..0.003f64,
            prop::bool::weighted(0.95),
            0..LBR_MNJ,
            step,
            any::<u32>(),
        )
            .prop_map(|(answer, latency, request, joint, step, flags)| Move {
                answer,
                latency,
                request,
                joint,
                step,
                flags,
            });
        prop::collection::vec(one, 100..400)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Whatever arrives, the controller never panics, never exceeds the velocity limits, and
        /// in command mode its reference stays inside the position limits.
        #[test]
        fn hostile_remote_cannot_break_the_controller(moves in moves()) {
            let config = SimConfig::default();
            let limits = config.limits;
            let start = Run::into_command_mode(config);
            let (mut sim, mut remote, k0) = (start.sim, start.remote, start.k);
            let mut pending: Vec<(f64, Vec<u8>)> = start
                .in_flight
                .iter()
                .map(|(at, b)| (*at, b.to_vec()))
                .collect();
            let mut commanded = 0;
            for (i, mv) in moves.iter().enumerate() {
                let now = (k0 + i) as f64 * T;
                let answers: Vec<Answer> = pending
                    .iter()
                    .filter(|(at, _)| *at <= now)
                    .map(|(at, b)| Answer { bytes: b, arrival: *at })
                    .collect();
                let out = sim.cycle(now, &answers).unwrap();
                pending.retain(|(at, _)| *at > now);
                let m = out.measurement;
                let mut target = m.data.mirrored_jnt_pos();
                target[mv.joint] += mv.step;
                let intent = ReplyIntent {
                    request_command_mode: mv.request,
                    jnt_pos: Some(target),
                    ..ReplyIntent::default()
                };
                let (mut c, next) = build_reply(&m, &remote, &intent);
                remote = next;
                if mv.answer % 16 == 0 {
                    c.cmd.cmd_flags = CmdFlags(mv.flags);
                }
                let mut bytes = encode_command(&c).to_vec();
                match mv.answer % 32 {
                    0 => continue,                                    // lost
                    1 => bytes.truncate(usize::from(mv.answer)),      // garbage
                    2 => bytes[usize::from(mv.answer) % 376] ^= 0xFF, // corrupted
                    _ => {}
                }
                let latency = if mv.answer >= 248 { mv.latency } else { 0.0003 };
                pending.push((now + latency, bytes));
                commanded += usize::from(sim.state() == State::Command);
                for j in 0..LBR_MNJ {
                    prop_assert!(sim.qd()[j].abs() <= limits.vel[j] + 1e-12);
                    if sim.state() == State::Command {
                        prop_assert!(within(&limits, j, sim.reference()[j]));
                    }
                }
            }
            prop_assert!(commanded > 0);
        }
    }
}

#[test]
fn latency_counts_from_the_actual_send_when_the_controller_was_held_up() {
    let answer_to = |out: &CycleOutput| {
        let remote = RemoteState {
            send_seq_count: 0,
            cmd_flags: CmdFlags::JOINT_POSITION,
        };
        encode_command(&build_reply(&out.measurement, &remote, &ReplyIntent::default()).0)
    };
    let t = SimConfig::default().cycle_time;
    for held_up in [false, true] {
        let mut sim = SimController::new(SimConfig::default()).unwrap();
        let out = sim.cycle(0.0, &[]).unwrap();
        if held_up {
            sim.mark_sent(0.6 * t); // the measurement left late
        }
        // The answer comes 1.25 cycles after the cycle's time (0.65 after the late send).
        let bytes = answer_to(&out);
        let answer = Answer {
            bytes: &bytes,
            arrival: 1.25 * t,
        };
        sim.cycle(1.6 * t, &[answer]).unwrap();
        let c = sim.counters();
        assert_eq!((c.in_time, c.late), if held_up { (1, 0) } else { (0, 1) });
    }
}
