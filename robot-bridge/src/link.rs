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

/// Longest graceful shutdown of the FRI link.
const SHUTDOWN_TIMEOUT: Duration = Duration::from_secs(2);
/// Receive buffer: larger than any FRI datagram, so that oversized ones are seen (and dropped).
const RX_BUFFER: usize = 2048;

/// Answer latency (measurement received → answer sent) seen by the FRI thread.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LatencyStats {
    pub count: u64,
    pub mean_s: f64,
    pub max_s: f64,
    /// Answers slower than 100 µs, 500 µs, 1 ms.
    pub over_100us: u64,
    pub over_500us: u64,
    pub over_1ms: u64,
}

impl LatencyStats {
    fn record(&mut self, s: f64) {
        self.count += 1;
        self.mean_s += (s - self.mean_s) / self.count as f64;
        self.max_s = self.max_s.max(s);
        self.over_100us += u64::from(s > 1e-4);
        self.over_500us += u64::from(s > 5e-4);
        self.over_1ms += u64::from(s > 1e-3);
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
    /// receive timeout), from the FRI thread: it must not block.
    pub fn spawn(
        socket: UdpSocket,
        core: BridgeCore,
        plans: Receiver<PlanBytes>,
        status_every: u32,
        on_status: Box<dyn FnMut(&BridgeStatus, &LatencyStats) + Send>,
    ) -> std::io::Result<Self> {
        let timeout = Duration::from_secs_f64(core.config().link_timeout_s);
        socket.set_read_timeout(Some(timeout.min(Duration::from_millis(10))))?;
        let local_addr = socket.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name("fri-link".into())
            .spawn(move || {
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
    mut on_status: Box<dyn FnMut(&BridgeStatus, &LatencyStats) + Send>,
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
    /// cycle is kept for [`SimLink::stop`].
    pub fn spawn(config: SimConfig, remote: SocketAddr, log: bool) -> std::io::Result<Self> {
        let sim = SimController::new(config)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string()))?;
        let socket = UdpSocket::bind(("127.0.0.1", 0))?;
        let local_addr = socket.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let shared = Arc::new(Mutex::new(SimSnapshot::default()));
        let (flag, out) = (stop.clone(), shared.clone());
        let handle = std::thread::Builder::new()
            .name("fri-sim".into())
            .spawn(move || sim_loop(sim, socket, remote, log, &flag, &out))?;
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

fn sim_loop(
    mut sim: SimController,
    socket: UdpSocket,
    remote: SocketAddr,
    log: bool,
    stop: &AtomicBool,
    shared: &Mutex<SimSnapshot>,
) -> SimReport {
    let period = Duration::from_secs_f64(sim.config().cycle_time);
    let start = Instant::now();
    let mut k: u32 = 0;
    let mut inbox: Vec<([u8; RX_BUFFER], usize, f64)> = Vec::new();
    let mut samples = Vec::new();
    let mut snap = SimSnapshot::default();
    let mut last_now = -1.0;
    while !stop.load(Ordering::Relaxed) {
        let now_i = Instant::now();
        let mut now = now_i.duration_since(start).as_secs_f64();
        if now <= last_now {
            now = last_now + 1e-9; // the controller's cycle times must increase
        }
        let late = now - (period * k).as_secs_f64();
        snap.max_late_s = snap.max_late_s.max(late);
        if late > period.as_secs_f64() {
            snap.overruns += 1;
            k = (now / period.as_secs_f64()) as u32; // skip the missed slots
        }
        let answers: Vec<Answer> = inbox
            .iter()
            .map(|(b, len, arrival)| Answer {
                bytes: &b[..*len],
                arrival: arrival.min(now),
            })
            .collect();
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
                    q: sim.q(),
                    qd: sim.qd(),
                    reference: sim.reference(),
                });
            }
        }
        drop(answers);
        inbox.clear();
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
        let deadline = start + period * k;
        // Collect answers until the next cycle.
        loop {
            let now = Instant::now();
            let Some(left) = deadline.checked_duration_since(now).filter(|d| !d.is_zero()) else {
                break;
            };
            if socket.set_read_timeout(Some(left)).is_err() {
                break;
            }
            let mut b = [0u8; RX_BUFFER];
            if let Ok((len, _)) = socket.recv_from(&mut b) {
                let arrival = Instant::now().duration_since(start).as_secs_f64();
                if inbox.len() < 64 {
                    inbox.push((b, len, arrival));
                }
            }
        }
    }
    if let Ok(mut s) = shared.lock() {
        s.clone_from(&snap);
    }
    SimReport {
        snapshot: snap,
        log: samples,
    }
}
