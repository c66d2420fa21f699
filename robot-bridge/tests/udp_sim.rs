//! The bridge against the simulated controller over loopback UDP, each on its own thread with its
//! own clock (no zenoh: plans go straight into the FRI thread's inbox). Figures are printed;
//! timing is never asserted beyond the controller's own verdict (missed answers).

// Joint-wise checks index several arrays by the same joint.
#![allow(clippy::needless_range_loop)]

mod common;

use std::net::UdpSocket;
use std::sync::mpsc::{sync_channel, SyncSender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use control_core::lwr::N_JOINTS;
use proto::net::now_s;
use proto::v1::{Header, JointPlan};
use proto::Message;
use robot_bridge::bridge::{BridgeConfig, BridgeCore, BridgeStatus};
use robot_bridge::fri::State;
use robot_bridge::link::{
    last_allowed_cpu, lock_memory, set_realtime_priority, FriLink, InboxPlan, LinkReport, Realtime,
    SimFaults, SimLink, SimReport, SimSample, SimSnapshot,
};
use robot_bridge::plan::PlanRejection;
use robot_bridge::safety::SafetyConfig;
use robot_bridge::sim::{SimConfig, Transition};

const T: f64 = 0.002;
/// Real-time priority of the bridge's FRI thread (the controller gets 10 more), as on a real
/// setup; without the right to it (no CAP_SYS_NICE) the threads run normally and log a warning.
/// The two share one CPU, as in the node.
const RT_PRIORITY: i32 = 40;
const HOME: [f64; N_JOINTS] = [0.0, 0.5, 0.0, -1.0, 0.0, 0.5, 0.0];

/// One rig at a time: each pins its two real-time threads to the same (last) CPU, as the node
/// does, so rigs of tests running in parallel would share that CPU six threads to one, which no
/// deployment does (measured: 21 simulator overruns, up to 20 ms late, in a 5 s test).
static ONE_RIG: Mutex<()> = Mutex::new(());

struct Rig {
    /// Held for the rig's life ([`ONE_RIG`]).
    _alone: MutexGuard<'static, ()>,
    link: FriLink,
    sim: SimLink,
    plans: SyncSender<InboxPlan>,
    status: Arc<Mutex<BridgeStatus>>,
    /// Refused plans handed on by the FRI thread.
    refused: Arc<Mutex<Vec<PlanRejection>>>,
    seq: u64,
    /// First knot time of the last streamed plan.
    last_t0: f64,
}

impl Rig {
    fn start(sim: SimConfig, log: bool) -> Self {
        // A test that failed while holding it says nothing about the next one.
        let alone = ONE_RIG.lock().unwrap_or_else(|e| e.into_inner());
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let core = BridgeCore::new(BridgeConfig::default()).unwrap();
        let (plans, inbox) = sync_channel(64);
        let status = Arc::new(Mutex::new(BridgeStatus::default()));
        let refused = Arc::new(Mutex::new(Vec::new()));
        let (out, refused_out) = (status.clone(), refused.clone());
        // As the node does with a real-time priority (refused without the right: figures only).
        let _ = lock_memory();
        // Both on one CPU, as the node runs them (see `link::pin_to_cpu`).
        let cpu = last_allowed_cpu();
        let link = FriLink::spawn(
            socket,
            core,
            inbox,
            1,
            Realtime {
                priority: Some(RT_PRIORITY),
                cpu,
            },
            Box::new(move |s, _| {
                if let Ok(mut o) = out.try_lock() {
                    o.clone_from(s);
                }
            }),
            Box::new(move |why, _, _| {
                if let Ok(mut r) = refused_out.try_lock() {
                    r.push(why);
                }
            }),
        )
        .unwrap();
        let sim_rt = Realtime {
            priority: Some(RT_PRIORITY + 10),
            cpu,
        };
        let sim = SimLink::spawn(sim, link.local_addr(), log, sim_rt, SimFaults::new()).unwrap();
        Self {
            _alone: alone,
            link,
            sim,
            plans,
            status,
            refused,
            seq: 0,
            last_t0: f64::NAN,
        }
    }

    fn wait_for_command_mode(&self) {
        let until = Instant::now() + Duration::from_secs(10);
        while self.sim.snapshot().state != State::Command {
            assert!(
                Instant::now() < until,
                "no command mode: {:?}",
                self.sim.snapshot()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn send(&mut self, mut plan: JointPlan) {
        self.seq += 1;
        plan.header = Some(Header {
            stamp_s: now_s(),
            seq: self.seq,
            sender: "test".into(),
        });
        self.plans
            .send((plan.encode_to_vec().into(), now_s()))
            .unwrap();
    }

    /// Streams `f` as 1 s plans every 20 ms for `seconds`.
    fn stream(&mut self, seconds: f64, f: &dyn Fn(f64) -> ([f64; 7], [f64; 7])) {
        let until = Instant::now() + Duration::from_secs_f64(seconds);
        while Instant::now() < until {
            let t0 = now_s();
            self.send(plan_of(t0, 26, 0.04, f));
            self.last_t0 = t0;
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn stop(self) -> (LinkReport, SimReport, BridgeStatus) {
        let status = self.status.lock().unwrap().clone();
        let link = self.link.stop();
        let sim = self.sim.stop();
        (link, sim, status)
    }
}

/// The controller for the short tests: its timing verdict made tolerant (ten missed answers in a
/// row, quality "bad" kept), so that a scheduling stall of this shared machine does not end
/// command mode in a test about tracking or limits; limit faults are as strict as ever. The
/// 60 s test uses the strict default.
fn tolerant() -> SimConfig {
    let mut c = SimConfig::default();
    c.quality.max_consecutive_misses = 10;
    c.keep_command_quality = robot_bridge::fri::Quality::Bad;
    c
}

fn plan_of(t0: f64, n: usize, dt: f64, f: &dyn Fn(f64) -> ([f64; 7], [f64; 7])) -> JointPlan {
    JointPlan {
        points: common::points(t0, n, dt, f),
        ..JointPlan::default()
    }
}

/// A smooth motion about the start posture, phase-locked to `epoch`, at full speed 4 s after
/// it (where the stream-cut test's last plan ends); peak joint speed 0.92 rad/s.
fn wave(epoch: f64) -> impl Fn(f64) -> ([f64; 7], [f64; 7]) {
    move |t| {
        let w = 2.0;
        let phase = w * (t - epoch) + 4.0 * std::f64::consts::PI - 8.0;
        let amp = |j: usize| 0.2 * (j as f64 * 0.3 + 0.5);
        (
            std::array::from_fn(|j| {
                HOME[j] + amp(j) * (phase.sin() - (4.0 * std::f64::consts::PI - 8.0).sin())
            }),
            std::array::from_fn(|j| amp(j) * w * phase.cos()),
        )
    }
}

fn max_joint_error(a: &[f64; N_JOINTS], b: &[f64; N_JOINTS]) -> f64 {
    (0..N_JOINTS)
        .map(|j| (a[j] - b[j]).abs())
        .fold(0.0, f64::max)
}

/// Largest per-cycle acceleration of the controller's reference relative to the limits (1 = at
/// the limit), over consecutive command-mode cycles that took the bridge's answer (a missed
/// answer is bridged by the controller's own extrapolation, which is not the bridge's command).
fn reference_acceleration_ratio(log: &[SimSample], c: &SafetyConfig) -> f64 {
    let mut worst: f64 = 0.0;
    for w in log.windows(3) {
        if w.iter().all(|s| s.state == State::Command && s.answered) {
            for j in 0..N_JOINTS {
                let a = (w[2].reference[j] - 2.0 * w[1].reference[j] + w[0].reference[j]) / (T * T);
                // f32 rounding of the commands: up to 4 half-ulps (~5e-7 rad near 2 rad).
                let r = (a.abs() - 6e-7 / (T * T)).max(0.0) / c.limits.acc[j];
                worst = worst.max(r);
            }
        }
    }
    worst
}

fn check_reference_in_bounds(log: &[SimSample], c: &SafetyConfig) {
    for s in log.iter().filter(|s| s.state == State::Command) {
        for j in 0..N_JOINTS {
            assert!(s.reference[j].is_finite());
            assert!(
                s.reference[j].abs() <= c.bound(j) + 1e-6,
                "joint {j} reference {} beyond the bound",
                s.reference[j]
            );
        }
    }
}

/// The arm's joint error against the plan `f` at the same clock over `(from, to)`: on every
/// cycle, and on the "clean" ones, with no disturbance in the 200 ms before (a simulator
/// overrun, a cycle gap > 1.5 T from the machine's scheduling, delays the simulated arm; a
/// missed answer makes the controller extrapolate; so do the machine's `stalls` of the
/// real-time threads, as the 60 s test counts them). The bridge commands `lead` cycles ahead to
/// make up for the controller's delay.
fn tracking_errors(
    log: &[SimSample],
    f: &dyn Fn(f64) -> ([f64; 7], [f64; 7]),
    (from, to): (f64, f64),
    stalls: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    let gaps: Vec<f64> = log
        .windows(2)
        .filter(|w| {
            w[1].t_s - w[0].t_s > 1.5 * T || (w[1].state == State::Command && !w[1].answered)
        })
        .map(|w| w[1].t_s)
        .chain(stalls.iter().copied())
        .collect();
    let clean = |t: f64| !gaps.iter().any(|&g| g <= t && t - g < 0.2);
    let window: Vec<&SimSample> = log.iter().filter(|s| s.t_s > from && s.t_s < to).collect();
    let error = |s: &SimSample| max_joint_error(&s.q, &f(s.t_s).0);
    let all = window.iter().map(|s| error(s)).collect();
    let clean_errors = window
        .iter()
        .filter(|s| clean(s.t_s))
        .map(|s| error(s))
        .collect();
    (all, clean_errors)
}

/// After the stream is cut the last plan ends at `last_end` and the bridge brakes its command
/// (the controller's reference) to rest and holds: the reference's speed just before the end
/// (rad/s), the time to rest (s) and the distance braked (rad).
fn braking_after(log: &[SimSample], last_end: f64) -> (f64, f64, f64) {
    let v_ref = |k: usize| -> f64 {
        (0..N_JOINTS)
            .map(|j| (log[k].reference[j] - log[k - 1].reference[j]).abs() / T)
            .fold(0.0, f64::max)
    };
    let k_end = log.iter().position(|s| s.t_s >= last_end).unwrap();
    let k_rest = (k_end..log.len())
        .rev()
        .find(|&k| v_ref(k) > 0.0)
        .unwrap_or(k_end)
        + 1;
    let speed_at_end = (k_end - 10..k_end).map(v_ref).fold(0.0, f64::max);
    let stop_time = log[k_rest].t_s - log[k_end].t_s;
    let stop_distance = max_joint_error(&log[k_end].reference, &log[k_rest].reference);
    (speed_at_end, stop_time, stop_distance)
}

#[test]
fn handshake_tracking_and_a_stream_cut_over_udp() {
    let mut rig = Rig::start(tolerant(), true);
    rig.wait_for_command_mode();
    let epoch = now_s();
    let f = wave(epoch);
    rig.stream(3.0, &f);
    let cut = now_s();
    let last_end = rig.last_t0 + 1.0;
    std::thread::sleep(Duration::from_millis(1800));
    let (link, sim, status) = rig.stop();
    let c = SafetyConfig::default();

    // Tracking, from 0.5 s after the first plan until the cut.
    let log = &sim.log;
    let stalls: Vec<f64> = sim
        .stalled_at
        .iter()
        .chain(&link.latency.slow_at)
        .copied()
        .collect();
    let (all, clean_errors) = tracking_errors(log, &f, (epoch + 0.5, cut), &stalls);
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len().max(1) as f64).sqrt();
    let (speed_at_end, stop_time, stop_distance) = braking_after(log, last_end);
    let end = log
        .iter()
        .rev()
        .find(|s| s.state == State::Command)
        .unwrap();
    let acc_ratio = reference_acceleration_ratio(log, &c);
    println!(
        "tracking: max {:.2e} rad, rms {:.2e} rad over {} cycles; on the {} clean cycles max \
         {:.2e} rms {:.2e}; simulator overruns {} (max late {:.0} µs); stop: from {:.2} rad/s \
         at the plan end to rest in {:.1} ms and {:.2e} rad; reference acceleration ≤ {:.2} of \
         the limit; answer latency mean {:.0} µs max {:.0} µs; controller latency {:.0} µs \
         jitter {:.0} µs, misses {}",
        max(&all),
        rms(&all),
        all.len(),
        clean_errors.len(),
        max(&clean_errors),
        rms(&clean_errors),
        sim.snapshot.overruns,
        sim.snapshot.max_late_s * 1e6,
        speed_at_end,
        stop_time * 1e3,
        stop_distance,
        acc_ratio,
        link.latency.mean_s * 1e6,
        link.latency.max_s * 1e6,
        sim.snapshot.stats.latency * 1e6,
        sim.snapshot.stats.jitter * 1e6,
        sim.snapshot.stats.miss_counter,
    );
    assert!(all.len() > 1000);
    assert!(max(&all) < 0.05, "tracking error {} rad", max(&all));
    if clean_errors.len() > 200 {
        assert!(
            max(&clean_errors) < 2e-3,
            "tracking error {} rad",
            max(&clean_errors)
        );
    }
    assert!(speed_at_end > 0.1, "the plan ended while moving");
    assert!(stop_time < 0.1, "braked within 100 ms");
    assert!(end.qd.iter().all(|v| v.abs() < 1e-3), "at rest");
    assert!(
        acc_ratio <= 1.0 + 1e-6,
        "reference acceleration {acc_ratio}"
    );
    check_reference_in_bounds(&sim.log, &c);
    assert_eq!(sim.snapshot.counters.faults, 0, "{:?}", sim.snapshot);
    assert!(status.link_up && status.plan_counters.accepted > 100);
    // The graceful shutdown left command mode.
    assert_eq!(sim.snapshot.state, State::Monitor);
}

#[test]
fn out_of_limit_and_nan_targets_never_reach_the_controller() {
    let mut rig = Rig::start(tolerant(), true);
    rig.wait_for_command_mode();
    let c = SafetyConfig::default();
    let bound = c.bound(1);
    let t0 = now_s();
    // A NaN in a plan, a knot beyond the hard limit, a wrong joint count: all refused.
    let mut nan = plan_of(t0, 10, 0.05, &|_| (HOME, [0.0; 7]));
    nan.points[3].q[2] = f64::NAN;
    rig.send(nan);
    let mut beyond = plan_of(t0, 10, 0.05, &|_| (HOME, [0.0; 7]));
    beyond.points[5].q[1] = c.limits.pos[1] + 0.01;
    rig.send(beyond);
    let mut short = plan_of(t0, 10, 0.05, &|_| (HOME, [0.0; 7]));
    short.points[0].q.truncate(6);
    rig.send(short);
    std::thread::sleep(Duration::from_millis(100));
    // A valid plan that jumps joint 2 towards the margin band at full speed: clamped and braked.
    let t1 = now_s();
    rig.send(plan_of(t1, 20, 0.05, &|_| {
        let mut q = HOME;
        q[1] = c.limits.pos[1] - 0.2 * c.position_margin; // inside the limit, beyond the bound
        (q, [0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    }));
    std::thread::sleep(Duration::from_millis(1500));
    let refused = rig.refused.clone();
    let (_, sim, status) = rig.stop();
    let pc = status.plan_counters;
    assert_eq!(pc.accepted, 1);
    assert_eq!(pc.total_rejected(), 3);
    // Each refusal was handed on for publication, with its reason.
    assert_eq!(
        *refused.lock().unwrap(),
        [
            PlanRejection::NonFinite,
            PlanRejection::OutOfLimits,
            PlanRejection::WrongJointCount
        ]
    );
    check_reference_in_bounds(&sim.log, &c);
    let reached = sim
        .log
        .iter()
        .map(|s| s.reference[1])
        .fold(f64::MIN, f64::max);
    println!(
        "joint 2 reference peaked at {reached:.6} rad, bound {bound:.6}, limit {:.6}",
        c.limits.pos[1]
    );
    // It stops at the bound, or short of it by less than the smallest move the jerk limit
    // allows in a few cycles (j dt³ ≈ 2094 rad/s³ · (2 ms)³ per cycle, ~1e-4 rad over the
    // approach's last cycles): measured from 8.3e-5 rad short to 1e-6 over (f32 datagram
    // rounding included) with the 10 ms jerk ramp, depending on the cycles' timing.
    assert!(
        reached <= bound + 1e-5 && bound - reached < 2e-4,
        "it went to the bound"
    );
    assert!(reference_acceleration_ratio(&sim.log, &c) <= 1.0 + 1e-6);
    assert_eq!(sim.snapshot.counters.faults, 0, "{:?}", sim.snapshot);
    assert!(status.counters.clamped_targets > 0);
    assert!(
        status.counters.braking_limited_cycles > 0,
        "braked into the bound"
    );
}

/// Whether this process may run threads under `SCHED_FIFO` (tried on a throw-away thread).
fn realtime_permitted() -> bool {
    std::thread::spawn(|| set_realtime_priority(RT_PRIORITY).is_ok())
        .join()
        .unwrap_or(false)
}

/// Stolen CPU time (s) of the whole machine so far: what the hypervisor ran elsewhere while our
/// virtual CPUs wanted to run (`/proc/stat`, Linux; 0 elsewhere). A figure only.
fn steal_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let ticks: f64 = stat
        .lines()
        .next()
        .and_then(|cpu| cpu.split_whitespace().nth(8))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    ticks / 100.0 // USER_HZ
}

/// The long run's figures.
fn print_long_run(
    verdict: &str,
    entered: &SimSnapshot,
    sim: &SimReport,
    link: &LinkReport,
    status: &BridgeStatus,
    unexplained: usize,
    steal: f64,
) {
    let (s, l, c) = (&sim.snapshot, &link.latency, &status.counters);
    println!(
        "60 s run ({verdict}): controller cycles {}, missed answers {} (before command mode {}; \
         not explained by a stall {}), late {}, stray {}, rejected {}, forced fallbacks {} \
         (bridge re-armed {}); machine stalls: controller thread {}, bridge answers > 1 ms from \
         arrival {}, CPU time stolen by the hypervisor {:.0} ms; simulator overruns {} (max late \
         {:.0} µs); controller latency {:.0} µs jitter {:.0} µs; bridge: measurements {} answers \
         {} dropped {}, answer latency from receipt mean {:.1} µs max {:.0} µs, >100 µs {}, \
         >500 µs {}, >1 ms {}; from the kernel's arrival stamp mean {:.1} µs max {:.0} µs; plans \
         accepted {} rejected {}",
        s.cycles,
        s.stats.miss_counter,
        entered.stats.miss_counter,
        unexplained,
        s.counters.late,
        s.counters.stray,
        s.counters.rejected,
        s.counters.faults,
        c.fallbacks,
        sim.stalled_at.len(),
        l.slow_at.len(),
        steal * 1e3,
        s.overruns,
        s.max_late_s * 1e6,
        s.stats.latency * 1e6,
        s.stats.jitter * 1e6,
        c.measurements,
        c.answers,
        c.total_dropped(),
        l.mean_s * 1e6,
        l.max_s * 1e6,
        l.over_100us,
        l.over_500us,
        l.over_1ms,
        l.mean_from_arrival_s * 1e6,
        l.max_from_arrival_s * 1e6,
        status.plan_counters.accepted,
        status.plan_counters.total_rejected(),
    );
}

/// Every forced fallback (well before the end) was re-armed: command mode was entered again;
/// and the bridge saw every fallback.
fn every_fallback_rearmed(s: &SimSnapshot, bridge_fallbacks: u64) {
    let end = s.transitions.last().map_or(0.0, |t| t.0);
    for (tf, _) in s
        .transitions
        .iter()
        .filter(|(t, tr)| matches!(tr, Transition::Fallback(_)) && *t < end - 3.0)
    {
        assert!(
            s.transitions
                .iter()
                .any(|(t, tr)| t > tf && matches!(tr, Transition::EnteredCommand)),
            "not re-armed after the fallback at {tf}: {:?}",
            s.transitions
        );
    }
    assert_eq!(
        bridge_fallbacks, s.counters.faults,
        "the bridge saw every fallback"
    );
}

/// The long run the issue asks for: 60 s at 2 ms, plans streamed at 50 Hz all along, the strict
/// default controller (three missed answers in a row, or quality below "ok", end command mode).
///
/// A missed answer is the controller's: no answer reflecting the measurement arrived before its
/// next cycle (arrival by the kernel's stamp, so the controller thread's own lateness does not
/// count against the bridge, as on a real controller that is never late).
///
/// With real-time priority (root or CAP_SYS_NICE, as in CI), the test asserts zero missed
/// answers and no forced fallback, unless the machine itself stalled the real-time threads
/// during the run: a controller cycle started or sent more than half a cycle late, an answer
/// the kernel delivered late, or a bridge answer left more than 1 ms after its measurement
/// arrived (the answer path takes tens of µs and neither allocates nor locks: such an answer is
/// a thread the kernel did not run, on a VM typically a virtual CPU the hypervisor
/// descheduled; the controller and the bridge share one CPU, so one such stall holds both).
/// Then it asserts that every
/// missed answer coincides (within 25 ms) with such a stall: the bridge misses nothing while it
/// is run. Without real-time priority the test says so and asserts the lenient bound: misses
/// below 2 % of the cycles and every forced fallback re-armed. The figures are printed always.
#[test]
fn sixty_seconds_at_2ms_without_missed_answers() {
    let realtime = realtime_permitted();
    let mut rig = Rig::start(SimConfig::default(), false);
    rig.wait_for_command_mode();
    let entered = rig.sim.snapshot();
    let steal_before = steal_s();
    let epoch = now_s();
    let f = wave(epoch);
    rig.stream(60.0, &f);
    let steal = steal_s() - steal_before;
    let (link, sim, status) = rig.stop();
    let s = &sim.snapshot;
    let l = &link.latency;
    let c = &status.counters;
    let stalls: Vec<f64> = sim.stalled_at.iter().chain(&l.slow_at).copied().collect();
    let unexplained: Vec<f64> = sim
        .missed_at
        .iter()
        .copied()
        .filter(|&m| !stalls.iter().any(|&st| (st - m).abs() < 0.025))
        .collect();
    let verdict = match (realtime, stalls.is_empty()) {
        (true, true) => "SCHED_FIFO, no stall: asserting zero missed answers",
        (true, false) => {
            "SCHED_FIFO, but the machine stalled the real-time threads: asserting that every \
             miss coincides with a stall"
        }
        (false, _) => "no real-time priority permitted: asserting only the lenient bound",
    };
    print_long_run(
        verdict,
        &entered,
        &sim,
        &link,
        &status,
        unexplained.len(),
        steal,
    );
    assert!(s.cycles > 29_000);
    assert_eq!(c.answers, c.measurements, "every measurement answered");
    assert_eq!(c.total_dropped(), 0);
    assert_eq!(s.counters.rejected + s.counters.stray, 0);
    if realtime && stalls.is_empty() {
        assert_eq!(s.stats.miss_counter, 0, "missed answers");
        assert_eq!(s.counters.faults, 0, "forced fallbacks");
    } else if realtime {
        assert!(
            unexplained.is_empty(),
            "misses without a stall at {unexplained:?}"
        );
    } else {
        assert!(
            (s.stats.miss_counter as f64) < 0.02 * s.cycles as f64,
            "{} missed answers",
            s.stats.miss_counter
        );
    }
    every_fallback_rearmed(s, c.fallbacks);
}
