//! The threads that put the pure parts on the wire: the bridge's FRI link (the remote side, one
//! thread blocking on its UDP socket) and the simulated controller (its own thread, socket and
//! cycle clock). They talk to each other only through UDP.
//!
//! The FRI thread answers each measurement before anything else: receive → [`BridgeCore`] →
//! send; only then does it take the plans that arrived (a channel filled by the network side,
//! never waited on) and hand the status to the network side (a callback that must not block).
//! So the answer never waits on zenoh. Robot time is [`proto::net::now_s`] at receipt.
//!
//! Contract: no panics on any datagram; the threads end when asked (the FRI thread after a
//! graceful shutdown of command mode, bounded in time).

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use proto::net::now_s;

use crate::bridge::{BridgeCore, BridgeStatus};
use crate::fri::{Quality, State, LBR_MNJ};
use crate::sim::{Answer, SimConfig, SimController, SimCounters, TimingStatistics, Transition};

/// A plan as received: payload and robot time of receipt.
pub type PlanBytes = (Vec<u8>, f64);

/// Where the FRI thread hands its status (called on the FRI thread: must not block).
pub type StatusSink = Box<dyn FnMut(&BridgeStatus, &LatencyStats) + Send>;

/// Longest graceful shutdown of the FRI link.
const SHUTDOWN_TIMEOUT: Duration = Duration::from_secs(2);
/// Receive buffer: larger than any FRI datagram, so that oversized ones are seen (and dropped).
const RX_BUFFER: usize = 2048;

/// Answer latency (measurement received → answer sent) seen by the FRI thread.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LatencyStats {
    pub count: u64,
    pub mean_s: f64,
    pub max_s: f64,
    /// Answers slower than 100 µs, 500 µs, 1 ms.
    pub over_100us: u64,
    pub over_500us: u64,
    pub over_1ms: u64,
    /// Wall clock ([`now_s`]) of the answers slower than 500 µs (the first 10 000).
    pub slow_at: Vec<f64>,
}

impl LatencyStats {
    fn record(&mut self, s: f64) {
        self.count += 1;
        self.mean_s += (s - self.mean_s) / self.count as f64;
        self.max_s = self.max_s.max(s);
        self.over_100us += u64::from(s > 1e-4);
        self.over_500us += u64::from(s > 5e-4);
        self.over_1ms += u64::from(s > 1e-3);
        if s > 5e-4 && self.slow_at.len() < 10_000 {
            self.slow_at.push(now_s());
        }
    }
}

/// What the FRI thread leaves behind.
#[derive(Clone, Debug)]
pub struct LinkReport {
    pub status: BridgeStatus,
    pub latency: LatencyStats,
}

/// The running FRI thread.
pub struct FriLink {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<LinkReport>,
    local_addr: SocketAddr,
}

impl FriLink {
    /// Runs `core` on `socket` (bound to the remote's FRI address). Plans are taken from `plans`;
    /// `on_status` gets the core's status every `status_every` measurements (and every idle
    /// receive timeout), from the FRI thread: it must not block. With `rt_priority` the thread
    /// asks for real-time scheduling (see [`set_realtime_priority`]; a refusal is logged).
    pub fn spawn(
        socket: UdpSocket,
        core: BridgeCore,
        plans: Receiver<PlanBytes>,
        status_every: u32,
        rt_priority: Option<i32>,
        on_status: StatusSink,
    ) -> std::io::Result<Self> {
        let timeout = Duration::from_secs_f64(core.config().link_timeout_s);
        socket.set_read_timeout(Some(timeout.min(Duration::from_millis(10))))?;
        let local_addr = socket.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name("fri-link".into())
            .spawn(move || {
                apply_priority("fri-link", rt_priority);
                fri_loop(
                    socket,
                    core,
                    plans,
                    status_every.max(1),
                    on_status,
                    &flag,
                    timeout,
                )
            })?;
        Ok(Self {
            stop,
            handle,
            local_addr,
        })
    }

    /// The local address the bridge listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Whether the thread has ended.
    pub fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// Stops gracefully (the robot is braked and command mode released) and joins.
    pub fn stop(self) -> LinkReport {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_else(|_| LinkReport {
            status: BridgeStatus::default(),
            latency: LatencyStats::default(),
        })
    }
}

fn fri_loop(
    socket: UdpSocket,
    mut core: BridgeCore,
    plans: Receiver<PlanBytes>,
    status_every: u32,
    mut on_status: StatusSink,
    stop: &AtomicBool,
    link_timeout: Duration,
) -> LinkReport {
    let mut buf = [0u8; RX_BUFFER];
    let mut latency = LatencyStats::default();
    let mut last_rx: Option<Instant> = None;
    let mut shutdown_deadline: Option<Instant> = None;
    let mut n: u32 = 0;
    loop {
        if stop.load(Ordering::Relaxed) && shutdown_deadline.is_none() {
            core.begin_shutdown();
            shutdown_deadline = Some(Instant::now() + SHUTDOWN_TIMEOUT);
        }
        if let Some(deadline) = shutdown_deadline {
            if core.shutdown_complete() || Instant::now() > deadline {
                break;
            }
        }
        match socket.recv_from(&mut buf) {
            Ok((len, from)) => {
                let rx = Instant::now();
                if let Ok(reply) = core.on_datagram(&buf[..len], now_s()) {
                    // A failed send is a missed answer, which the controller counts.
                    let _ = socket.send_to(&reply.datagram, from);
                    latency.record(rx.elapsed().as_secs_f64());
                    last_rx = Some(rx);
                    n = n.wrapping_add(1);
                }
                take_plans(&mut core, &plans);
                if n % status_every == 0 {
                    on_status(core.status(), &latency);
                }
            }
            Err(_) => {
                // Timeout (or a transient error): the link may be gone.
                if last_rx.is_some_and(|t| t.elapsed() > link_timeout) && core.status().link_up {
                    core.link_lost();
                }
                take_plans(&mut core, &plans);
                on_status(core.status(), &latency);
            }
        }
    }
    LinkReport {
        status: core.status().clone(),
        latency,
    }
}

fn take_plans(core: &mut BridgeCore, plans: &Receiver<PlanBytes>) {
    while let Ok((bytes, received_s)) = plans.try_recv() {
        // Refusals are counted by the core.
        let _ = core.offer_plan_bytes(&bytes, received_s);
    }
}

/// One cycle of the simulated controller, as logged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimSample {
    /// Wall clock at the cycle ([`now_s`], the bridge's robot clock on this machine).
    pub t_s: f64,
    pub state: State,
    pub quality: Quality,
    /// This cycle took an answer in time (otherwise the controller extrapolated or held).
    pub answered: bool,
    /// How late this cycle started after its slot (s): the simulator's own scheduling.
    pub late_s: f64,
    /// Joint positions and velocities of the simulated arm.
    pub q: [f64; LBR_MNJ],
    pub qd: [f64; LBR_MNJ],
    /// The reference the controller follows (what the remote commanded).
    pub reference: [f64; LBR_MNJ],
}

/// The simulated controller's state, readable while it runs.
#[derive(Clone, Debug, Default)]
pub struct SimSnapshot {
    pub cycles: u64,
    pub state: State,
    pub quality: Quality,
    pub counters: SimCounters,
    pub stats: TimingStatistics,
    pub q: [f64; LBR_MNJ],
    pub reference: [f64; LBR_MNJ],
    /// Transitions with the wall-clock time they happened.
    pub transitions: Vec<(f64, Transition)>,
    /// Cycles the simulator itself started more than one cycle late (its own scheduling).
    pub overruns: u64,
    /// Largest lateness of a cycle start (s).
    pub max_late_s: f64,
}

/// What the simulated controller leaves behind.
#[derive(Clone, Debug)]
pub struct SimReport {
    pub snapshot: SimSnapshot,
    /// Every cycle, if logging was asked for.
    pub log: Vec<SimSample>,
}

/// The simulated controller running on its own thread over UDP.
pub struct SimLink {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<SimReport>,
    shared: Arc<Mutex<SimSnapshot>>,
    local_addr: SocketAddr,
}

impl SimLink {
    /// Starts a controller with `config` on a loopback socket of its own, sending its
    /// measurements to `remote` every `config.cycle_time` by its own clock. With `log`, every
    /// cycle is kept for [`SimLink::stop`]; with `rt_priority` its threads ask for real-time
    /// scheduling (as a real controller has).
    pub fn spawn(
        config: SimConfig,
        remote: SocketAddr,
        log: bool,
        rt_priority: Option<i32>,
    ) -> std::io::Result<Self> {
        let sim = SimController::new(config)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string()))?;
        let socket = UdpSocket::bind(("127.0.0.1", 0))?;
        let local_addr = socket.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let shared = Arc::new(Mutex::new(SimSnapshot::default()));
        let (flag, out) = (stop.clone(), shared.clone());
        let handle = std::thread::Builder::new()
            .name("fri-sim".into())
            .spawn(move || {
                apply_priority("fri-sim", rt_priority);
                sim_loop(sim, socket, remote, log, rt_priority, &flag, &out)
            })?;
        Ok(Self {
            stop,
            handle,
            shared,
            local_addr,
        })
    }

    /// The controller's address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The controller's state now.
    pub fn snapshot(&self) -> SimSnapshot {
        self.shared.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Stops the controller and returns its report.
    pub fn stop(self) -> SimReport {
        self.stop.store(true, Ordering::Relaxed);
        let snapshot = self.snapshot();
        self.handle.join().unwrap_or(SimReport {
            snapshot,
            log: Vec::new(),
        })
    }
}

/// An answer as received by the simulated controller: bytes, length, arrival (s since start).
type Received = ([u8; RX_BUFFER], usize, f64);

/// Receives answers on its own thread, so that arrival times are taken when the datagram comes
/// (a cycle thread waiting with a socket timeout would see jiffy-sized timeouts).
fn spawn_receiver(
    socket: UdpSocket,
    start: Instant,
    inbox: Arc<Mutex<Vec<Received>>>,
    stop: Arc<AtomicBool>,
    rt_priority: Option<i32>,
) -> std::io::Result<JoinHandle<()>> {
    socket.set_read_timeout(Some(Duration::from_millis(20)))?;
    std::thread::Builder::new()
        .name("fri-sim-rx".into())
        .spawn(move || {
            apply_priority("fri-sim-rx", rt_priority);
            let mut b = [0u8; RX_BUFFER];
            while !stop.load(Ordering::Relaxed) {
                if let Ok((len, _)) = socket.recv_from(&mut b) {
                    let arrival = start.elapsed().as_secs_f64();
                    if let Ok(mut q) = inbox.lock() {
                        if q.len() < 64 {
                            q.push((b, len, arrival));
                        }
                    }
                }
            }
        })
}

fn sim_loop(
    mut sim: SimController,
    socket: UdpSocket,
    remote: SocketAddr,
    log: bool,
    rt_priority: Option<i32>,
    stop: &AtomicBool,
    shared: &Mutex<SimSnapshot>,
) -> SimReport {
    let period = Duration::from_secs_f64(sim.config().cycle_time);
    let start = Instant::now();
    let inbox: Arc<Mutex<Vec<Received>>> = Arc::default();
    let rx_stop = Arc::new(AtomicBool::new(false));
    let receiver = socket
        .try_clone()
        .and_then(|s| spawn_receiver(s, start, inbox.clone(), rx_stop.clone(), rt_priority));
    let mut k: u32 = 0;
    let mut taken: Vec<Received> = Vec::new();
    let mut samples = Vec::new();
    let mut snap = SimSnapshot::default();
    let mut last_now = -1.0;
    while !stop.load(Ordering::Relaxed) {
        let mut now = start.elapsed().as_secs_f64();
        if now <= last_now {
            now = last_now + 1e-9; // the controller's cycle times must increase
        }
        let late = now - (period * k).as_secs_f64();
        snap.max_late_s = snap.max_late_s.max(late);
        if late > period.as_secs_f64() {
            snap.overruns += 1;
            k = (now / period.as_secs_f64()) as u32; // skip the missed slots
        }
        taken.clear();
        if let Ok(mut q) = inbox.lock() {
            std::mem::swap(&mut *q, &mut taken);
        }
        let answers: Vec<Answer> = taken
            .iter()
            .map(|(b, len, arrival)| Answer {
                bytes: &b[..*len],
                arrival: arrival.min(now),
            })
            .collect();
        let in_time = sim.counters().in_time;
        if let Ok(out) = sim.cycle(now, &answers) {
            let _ = socket.send_to(&out.datagram, remote);
            let wall = now_s();
            if let Some(t) = out.transition {
                snap.transitions.push((wall, t));
            }
            if log {
                samples.push(SimSample {
                    t_s: wall,
                    state: sim.state(),
                    quality: sim.quality(),
                    answered: sim.counters().in_time > in_time,
                    late_s: late,
                    q: sim.q(),
                    qd: sim.qd(),
                    reference: sim.reference(),
                });
            }
        }
        drop(answers);
        last_now = now;
        snap.cycles += 1;
        snap.state = sim.state();
        snap.quality = sim.quality();
        snap.counters = sim.counters();
        snap.stats = sim.statistics();
        snap.q = sim.q();
        snap.reference = sim.reference();
        if k % 16 == 0 {
            if let Ok(mut s) = shared.lock() {
                s.clone_from(&snap);
            }
        }
        k += 1;
        // Sleep to the next cycle (high-resolution timer; answers are collected meanwhile).
        if let Some(left) = (start + period * k).checked_duration_since(Instant::now()) {
            std::thread::sleep(left);
        }
    }
    rx_stop.store(true, Ordering::Relaxed);
    if let Ok(r) = receiver {
        let _ = r.join();
    }
    if let Ok(mut s) = shared.lock() {
        s.clone_from(&snap);
    }
    SimReport {
        snapshot: snap,
        log: samples,
    }
}

fn apply_priority(thread: &str, priority: Option<i32>) {
    if let Some(p) = priority {
        match set_realtime_priority(p) {
            Ok(()) => tracing::debug!(thread, priority = p, "real-time scheduling"),
            Err(e) => tracing::warn!(thread, priority = p, "no real-time scheduling: {e}"),
        }
    }
}

/// Puts the calling thread under `SCHED_FIFO` with `priority` (1–99), as FRI remotes are usually
/// run: a 2 ms cycle on a loaded machine otherwise loses answers to the scheduler. Needs
/// `CAP_SYS_NICE` (or root); an error otherwise. Linux only (elsewhere `Unsupported`).
pub fn set_realtime_priority(priority: i32) -> std::io::Result<()> {
    if !(1..=99).contains(&priority) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("real-time priority {priority} is outside 1-99"),
        ));
    }
    rt::set_fifo(priority)
}

#[cfg(target_os = "linux")]
mod rt {
    use std::os::raw::{c_int, c_ulong};

    #[repr(C)]
    struct SchedParam {
        sched_priority: c_int,
    }

    const SCHED_FIFO: c_int = 1;

    extern "C" {
        fn pthread_self() -> c_ulong;
        fn pthread_setschedparam(thread: c_ulong, policy: c_int, param: *const SchedParam)
            -> c_int;
    }

    pub(super) fn set_fifo(priority: i32) -> std::io::Result<()> {
        let param = SchedParam {
            sched_priority: priority,
        };
        // SAFETY: glibc's pthread_self has no preconditions; pthread_setschedparam reads one
        // sched_param through a pointer to a live, properly laid out value (pthread_t is an
        // unsigned long on Linux).
        let rc = unsafe { pthread_setschedparam(pthread_self(), SCHED_FIFO, &param) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::from_raw_os_error(rc))
        }
    }
}

#[cfg(not(target_os = "linux"))]
mod rt {
    pub(super) fn set_fifo(_priority: i32) -> std::io::Result<()> {
        Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "real-time scheduling is only implemented for Linux",
        ))
    }
}
