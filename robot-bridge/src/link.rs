//! The threads that put the pure parts on the wire: the bridge's FRI link (the remote side, one
//! thread blocking on its UDP socket) and the simulated controller (its own thread, socket and
//! cycle clock). They talk to each other only through UDP.
//!
//! The FRI thread answers each measurement before anything else: receive → [`BridgeCore`] →
//! send, with no allocation, lock or logging on that path; only then does it take the plans
//! that arrived (a channel filled by the network side, never waited on), hand refused plans and
//! the status to the network side (callbacks that must not block). So the answer never waits
//! on zenoh. Robot time is [`proto::net::now_s`] at receipt.
//!
//! The simulated controller is one thread: it sleeps to each cycle's slot (the last
//! [`SPIN_BEFORE_SLOT`] busy-waited, so cycles start on time), takes the answers queued on its
//! socket without waiting, stamped with the kernel's arrival time (so that when the controller
//! thread itself runs late, an answer that came in time still counts as in time, as on a real
//! controller that never runs late), runs [`SimController::cycle`] and sends. Its clock is the
//! wall clock ([`now_s`], the clock of the kernel's stamps) from its start. It keeps the times
//! of missed cycles and of its own stalls ([`SimReport`]), and the FRI thread the times of
//! answers that left more than 1 ms after their measurement arrived ([`LatencyStats`]), so that
//! a miss can be told from a machine that did not run the threads.
//!
//! Real time: with a priority both threads run under `SCHED_FIFO` ([`set_realtime_priority`]),
//! optionally on one CPU ([`pin_to_cpu`]), and the process's memory is locked
//! ([`lock_memory`], by the caller) so that no page fault stalls them.
//!
//! Contract: no panics on any datagram; the threads end when asked (the FRI thread after a
//! graceful shutdown of command mode, bounded in time).

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use proto::net::now_s;

use crate::bridge::{BridgeCore, BridgeStatus};
use crate::fri::{Quality, State, LBR_MNJ};
use crate::plan::PlanRejection;
use crate::sim::{Answer, SimConfig, SimController, SimCounters, TimingStatistics, Transition};

/// A plan as received: payload and robot time of receipt.
pub type PlanBytes = (Vec<u8>, f64);

/// Where the FRI thread hands its status (called on the FRI thread: must not block).
pub type StatusSink = Box<dyn FnMut(&BridgeStatus, &LatencyStats) + Send>;

/// Where the FRI thread hands each refused plan: why, the payload, robot time of receipt
/// (called on the FRI thread: must not block).
pub type RejectSink = Box<dyn FnMut(PlanRejection, Vec<u8>, f64) + Send>;

/// The simulated controller busy-waits this long before each cycle's slot instead of sleeping
/// (a timer wakes a thread tens of µs late; the spin costs ~5 % of one core at 2 ms).
pub const SPIN_BEFORE_SLOT: Duration = Duration::from_micros(100);
/// Answers the simulated controller takes per cycle (more stay queued for the next).
const MAX_ANSWERS_PER_CYCLE: usize = 8;

/// Longest graceful shutdown of the FRI link.
const SHUTDOWN_TIMEOUT: Duration = Duration::from_secs(2);
/// Receive buffer: larger than any FRI datagram, so that oversized ones are seen (and dropped).
const RX_BUFFER: usize = 2048;

/// Slow answers whose time is kept in [`LatencyStats::slow_at`].
const SLOW_KEPT: usize = 10_000;

/// How a link thread is scheduled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Realtime {
    /// `SCHED_FIFO` priority (1–99), see [`set_realtime_priority`].
    pub priority: Option<i32>,
    /// Run only on this CPU, see [`pin_to_cpu`].
    pub cpu: Option<usize>,
}

impl Realtime {
    /// Real-time scheduling at `priority` on any CPU.
    pub fn priority(priority: i32) -> Self {
        Self {
            priority: Some(priority),
            cpu: None,
        }
    }
}

/// Answer latency seen by the FRI thread: from the thread's receipt of the measurement to the
/// answer's send, and from the kernel's arrival stamp (so including the thread's wake-up).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LatencyStats {
    pub count: u64,
    pub mean_s: f64,
    pub max_s: f64,
    /// Answers slower than 100 µs, 500 µs, 1 ms (from receipt).
    pub over_100us: u64,
    pub over_500us: u64,
    pub over_1ms: u64,
    /// From the kernel's arrival stamp (0 without stamps).
    pub mean_from_arrival_s: f64,
    pub max_from_arrival_s: f64,
    /// Wall clock ([`now_s`]) of the answers slower than 1 ms from arrival (the first 10 000;
    /// room reserved up front, so recording never allocates). The answer path itself takes tens
    /// of µs: these are times the thread was not run (woken late, or preempted).
    pub slow_at: Vec<f64>,
}

impl LatencyStats {
    fn new() -> Self {
        Self {
            slow_at: Vec::with_capacity(SLOW_KEPT),
            ..Self::default()
        }
    }

    /// One answer: `s` from receipt, `from_arrival` from the kernel's stamp (if any), sent at
    /// wall clock `sent_at`.
    fn record(&mut self, s: f64, from_arrival: Option<f64>, sent_at: f64) {
        self.count += 1;
        let n = self.count as f64;
        self.mean_s += (s - self.mean_s) / n;
        self.max_s = self.max_s.max(s);
        self.over_100us += u64::from(s > 1e-4);
        self.over_500us += u64::from(s > 5e-4);
        self.over_1ms += u64::from(s > 1e-3);
        let a = from_arrival.map_or(s, |a| a.max(s));
        if from_arrival.is_some() {
            self.mean_from_arrival_s += (a - self.mean_from_arrival_s) / n;
            self.max_from_arrival_s = self.max_from_arrival_s.max(a);
        }
        if a > 1e-3 && self.slow_at.len() < SLOW_KEPT {
            self.slow_at.push(sent_at);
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
    /// receive timeout), `on_rejected` every refused plan, both from the FRI thread: they must
    /// not block. With `realtime` the thread asks for real-time scheduling and a CPU (see
    /// [`set_realtime_priority`], [`pin_to_cpu`]; a refusal is logged).
    pub fn spawn(
        socket: UdpSocket,
        core: BridgeCore,
        plans: Receiver<PlanBytes>,
        status_every: u32,
        realtime: Realtime,
        on_status: StatusSink,
        on_rejected: RejectSink,
    ) -> std::io::Result<Self> {
        let timeout = Duration::from_secs_f64(core.config().link_timeout_s);
        socket.set_read_timeout(Some(timeout.min(Duration::from_millis(10))))?;
        stamp::enable(&socket);
        let local_addr = socket.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name("fri-link".into())
            .spawn(move || {
                apply_realtime("fri-link", realtime);
                fri_loop(
                    socket,
                    core,
                    plans,
                    status_every.max(1),
                    (on_status, on_rejected),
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
    (mut on_status, mut on_rejected): (StatusSink, RejectSink),
    stop: &AtomicBool,
    link_timeout: Duration,
) -> LinkReport {
    let mut buf = [0u8; RX_BUFFER];
    let mut latency = LatencyStats::new();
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
                let rx_s = now_s();
                let arrived = stamp::last_arrival(&socket);
                if let Ok(reply) = core.on_datagram_from(&buf[..len], from, rx_s) {
                    // A failed send is a missed answer, which the controller counts.
                    let _ = socket.send_to(&reply.datagram, from);
                    let took = rx.elapsed().as_secs_f64();
                    let woke = arrived.map(|a| (rx_s - a).max(0.0));
                    latency.record(took, woke.map(|w| w + took), rx_s + took);
                    last_rx = Some(rx);
                    n = n.wrapping_add(1);
                }
                take_plans(&mut core, &plans, &mut on_rejected);
                if n.is_multiple_of(status_every) {
                    on_status(core.status(), &latency);
                }
            }
            Err(_) => {
                // Timeout (or a transient error): the link may be gone.
                if last_rx.is_some_and(|t| t.elapsed() > link_timeout) && core.status().link_up {
                    core.link_lost();
                }
                take_plans(&mut core, &plans, &mut on_rejected);
                on_status(core.status(), &latency);
            }
        }
    }
    LinkReport {
        status: core.status().clone(),
        latency,
    }
}

fn take_plans(core: &mut BridgeCore, plans: &Receiver<PlanBytes>, on_rejected: &mut RejectSink) {
    while let Ok((bytes, received_s)) = plans.try_recv() {
        // Refusals are counted by the core, and handed on for publication.
        if let Err(why) = core.offer_plan_bytes(&bytes, received_s) {
            on_rejected(why, bytes, received_s);
        }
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

/// Events kept by the simulated controller's thread (room reserved up front).
const EVENTS_KEPT: usize = 10_000;

/// What the simulated controller leaves behind.
#[derive(Clone, Debug)]
pub struct SimReport {
    pub snapshot: SimSnapshot,
    /// Every cycle, if logging was asked for.
    pub log: Vec<SimSample>,
    /// Wall clock ([`now_s`]) of the cycles that found no answer in time (the first 10 000).
    pub missed_at: Vec<f64>,
    /// Wall clock of the cycles where the machine stalled the controller's side: the cycle
    /// started more than half a cycle late, its measurement left more than half a cycle after the
    /// cycle's time, or an answer stamped before the previous cycle took its answers reached
    /// the socket only after it (the kernel delivered it late) (the first 10 000).
    pub stalled_at: Vec<f64>,
}

/// Faults injected into a running simulated controller from outside its thread (the
/// `robot-bridge --sim` command asks for one on `SIGUSR1`).
///
/// A *blackout* makes the controller ignore every answer for a while, as if the link between
/// the remote and the controller lost them: its timing quality falls and, past a few cycles, it
/// forces monitor mode and stops the robot (a real fallback, handled as any other).
#[derive(Clone, Debug, Default)]
pub struct SimFaults {
    /// Requested blackout (µs); 0: none pending.
    blackout_us: Arc<AtomicU64>,
}

impl SimFaults {
    pub fn new() -> Self {
        Self::default()
    }
    /// From the controller's next cycle, ignore the remote's answers for `d`.
    pub fn blackout(&self, d: Duration) {
        let us = u64::try_from(d.as_micros()).unwrap_or(u64::MAX).max(1);
        self.blackout_us.store(us, Ordering::Relaxed);
    }
    /// A pending blackout (s), taken once.
    fn take_blackout_s(&self) -> Option<f64> {
        let us = self.blackout_us.swap(0, Ordering::Relaxed);
        (us > 0).then_some(us as f64 * 1e-6)
    }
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
    /// cycle is kept for [`SimLink::stop`]; with `realtime` its thread asks for real-time
    /// scheduling (as a real controller has) and a CPU; `faults` injects faults into it.
    pub fn spawn(
        config: SimConfig,
        remote: SocketAddr,
        log: bool,
        realtime: Realtime,
        faults: SimFaults,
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
                apply_realtime("fri-sim", realtime);
                sim_loop(sim, socket, remote, log, &flag, &out, &faults)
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
            missed_at: Vec::new(),
            stalled_at: Vec::new(),
        })
    }
}

/// The answers queued on the controller's socket, taken without waiting: up to
/// [`MAX_ANSWERS_PER_CYCLE`] datagrams into `bufs`, their lengths and arrival times (s on the
/// controller's clock, wall clock − `epoch`: the kernel's arrival stamp where there is one,
/// else the time they were read) into `got`; returns how many.
fn drain_answers(
    socket: &UdpSocket,
    epoch: f64,
    bufs: &mut [[u8; RX_BUFFER]; MAX_ANSWERS_PER_CYCLE],
    got: &mut [(usize, f64); MAX_ANSWERS_PER_CYCLE],
) -> usize {
    let mut n = 0;
    while n < MAX_ANSWERS_PER_CYCLE {
        let Ok((len, _)) = socket.recv_from(&mut bufs[n]) else {
            break; // WouldBlock: nothing more queued (or a transient error)
        };
        let wall = stamp::last_arrival(socket).unwrap_or_else(now_s);
        got[n] = (len, wall - epoch);
        n += 1;
    }
    n
}

fn sim_loop(
    mut sim: SimController,
    socket: UdpSocket,
    remote: SocketAddr,
    log: bool,
    stop: &AtomicBool,
    shared: &Mutex<SimSnapshot>,
    faults: &SimFaults,
) -> SimReport {
    // The controller's clock is the wall clock from `epoch` (the clock of the kernel's arrival
    // stamps): one clock for send times, arrivals and cycle slots.
    let period = sim.config().cycle_time;
    let nonblocking = socket.set_nonblocking(true);
    stamp::enable(&socket);
    let epoch = now_s();
    let clock = || now_s() - epoch;
    let mut k: u32 = 0;
    let mut bufs = [[0u8; RX_BUFFER]; MAX_ANSWERS_PER_CYCLE];
    let mut got = [(0usize, 0.0f64); MAX_ANSWERS_PER_CYCLE];
    let mut samples = Vec::new();
    let mut missed_at = Vec::with_capacity(EVENTS_KEPT);
    let mut stalled_at = Vec::with_capacity(EVENTS_KEPT);
    let mut snap = SimSnapshot::default();
    let mut last_now = -1.0;
    // Slot k is at phase + k·T (the phase moves only after a stall of this thread).
    let mut phase = 0.0;
    let mut blackout_until = f64::NEG_INFINITY;
    while !stop.load(Ordering::Relaxed) && nonblocking.is_ok() {
        let mut now = clock();
        if now <= last_now {
            now = last_now + 1e-9; // the controller's cycle times must increase
        }
        let late = now - (phase + f64::from(k) * period);
        snap.max_late_s = snap.max_late_s.max(late);
        // Half a cycle late already halves the bridge's time to answer before the next cycle.
        if late > 0.5 * period && stalled_at.len() < EVENTS_KEPT {
            stalled_at.push(now + epoch);
        }
        if late > period {
            snap.overruns += 1;
            k = ((now - phase) / period) as u32; // skip the missed slots
        }
        let mut n = drain_answers(&socket, epoch, &mut bufs, &mut got);
        if let Some(d) = faults.take_blackout_s() {
            blackout_until = now + d;
        }
        if now < blackout_until {
            n = 0; // drained and lost
        }
        if got[..n].iter().any(|&(_, arrival)| arrival < last_now) && stalled_at.len() < EVENTS_KEPT
        {
            stalled_at.push(last_now + epoch);
        }
        let answers: [Answer; MAX_ANSWERS_PER_CYCLE] = std::array::from_fn(|i| Answer {
            bytes: &bufs[i][..got[i].0.min(RX_BUFFER)],
            arrival: got[i].1.min(now),
        });
        let in_time = sim.counters().in_time;
        let missed = sim.statistics().miss_counter;
        if let Ok(out) = sim.cycle(now, &answers[..n]) {
            // Before the send: no answer can arrive before it.
            let sending = now_s() - epoch;
            let _ = socket.send_to(&out.datagram, remote);
            let wall = now_s();
            let slow_send = wall - epoch - now > 0.5 * period;
            if slow_send && late <= 0.5 * period && stalled_at.len() < EVENTS_KEPT {
                stalled_at.push(wall);
            }
            // Held up past half a cycle (this thread's stall, not the bridge's): latency counts
            // from the actual send, and the schedule shifts so that the bridge still has a
            // full cycle to answer, as a controller that is never late would give it.
            let slot = phase + f64::from(k) * period;
            if sending - slot > 0.5 * period {
                sim.mark_sent(sending);
                phase += sending - slot;
            }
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
        if sim.statistics().miss_counter > missed && missed_at.len() < EVENTS_KEPT {
            missed_at.push(now + epoch);
        }
        last_now = now;
        snap.cycles += 1;
        snap.state = sim.state();
        snap.quality = sim.quality();
        snap.counters = sim.counters();
        snap.stats = sim.statistics();
        snap.q = sim.q();
        snap.reference = sim.reference();
        if k.is_multiple_of(16) {
            // Never wait for a reader (which may be a normal-priority thread).
            if let Ok(mut s) = shared.try_lock() {
                s.clone_from(&snap);
            }
        }
        k += 1;
        sleep_until(phase + f64::from(k) * period, &clock);
    }
    if let Ok(mut s) = shared.lock() {
        s.clone_from(&snap);
    }
    SimReport {
        snapshot: snap,
        log: samples,
        missed_at,
        stalled_at,
    }
}

/// Sleeps until `clock()` reaches `slot` (s), busy-waiting the last [`SPIN_BEFORE_SLOT`].
fn sleep_until(slot: f64, clock: &dyn Fn() -> f64) {
    let left = slot - clock() - SPIN_BEFORE_SLOT.as_secs_f64();
    if left > 0.0 {
        std::thread::sleep(Duration::from_secs_f64(left.min(1.0)));
    }
    // Bounded: a wall clock stepped back does not spin for long.
    let until = Instant::now() + Duration::from_secs_f64((slot - clock()).clamp(0.0, 0.01));
    while clock() < slot && Instant::now() < until {
        std::hint::spin_loop();
    }
}

fn apply_realtime(thread: &str, realtime: Realtime) {
    if let Some(cpu) = realtime.cpu {
        match pin_to_cpu(cpu) {
            Ok(()) => tracing::debug!(thread, cpu, "pinned"),
            Err(e) => tracing::warn!(thread, cpu, "not pinned: {e}"),
        }
    }
    if let Some(p) = realtime.priority {
        match set_realtime_priority(p) {
            Ok(()) => tracing::debug!(thread, priority = p, "real-time scheduling"),
            Err(e) => tracing::warn!(thread, priority = p, "no real-time scheduling: {e}"),
        }
    }
}

/// Restricts the calling thread to CPU `cpu` (`sched_setaffinity`). The simulated controller
/// and the bridge's FRI thread are put on one CPU when they run together: the bridge then
/// answers as soon as the controller's cycle is done, and the pair depends on one CPU being run
/// on time, not two (on a virtual machine each virtual CPU is descheduled on its own). Linux
/// only.
pub fn pin_to_cpu(cpu: usize) -> std::io::Result<()> {
    rt::pin(cpu)
}

/// The highest-numbered CPU the calling thread may run on (Linux; `None` elsewhere or on error).
pub fn last_allowed_cpu() -> Option<usize> {
    rt::last_allowed_cpu()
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

/// Locks the process's memory, present and future (`mlockall(MCL_CURRENT | MCL_FUTURE)`), so
/// that no page fault (a first touch, reclaim) stalls a real-time thread. Needs `CAP_IPC_LOCK`
/// (or root) or a large enough `RLIMIT_MEMLOCK`; an error otherwise. Linux only.
pub fn lock_memory() -> std::io::Result<()> {
    rt::lock_memory()
}

/// Kernel receive stamps of UDP sockets (`SIOCGSTAMPNS`): the wall clock when the last datagram
/// read arrived at the socket, independent of when the reading thread ran.
#[cfg(all(target_os = "linux", target_pointer_width = "64"))]
mod stamp {
    use std::net::UdpSocket;
    use std::os::fd::AsRawFd;
    use std::os::raw::{c_int, c_long, c_ulong};

    #[repr(C)]
    struct Timespec {
        tv_sec: i64,
        tv_nsec: c_long,
    }

    const SIOCGSTAMPNS: c_ulong = 0x8907;

    extern "C" {
        fn ioctl(fd: c_int, request: c_ulong, ...) -> c_int;
    }

    fn read(socket: &UdpSocket) -> Option<f64> {
        let mut ts = Timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: SIOCGSTAMPNS writes one struct timespec (64-bit time_t on this target) through
        // the pointer, which points to a live, properly laid out value; the fd is open (borrowed
        // from the socket).
        let rc = unsafe { ioctl(socket.as_raw_fd(), SIOCGSTAMPNS, &mut ts as *mut Timespec) };
        (rc == 0).then_some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
    }

    /// Turns stamping on for the socket (the first query does).
    pub(super) fn enable(socket: &UdpSocket) {
        let _ = read(socket);
    }

    /// Arrival (UNIX seconds) of the last datagram read.
    pub(super) fn last_arrival(socket: &UdpSocket) -> Option<f64> {
        read(socket).filter(|t| *t > 0.0)
    }
}

#[cfg(not(all(target_os = "linux", target_pointer_width = "64")))]
mod stamp {
    use std::net::UdpSocket;
    pub(super) fn enable(_socket: &UdpSocket) {}
    pub(super) fn last_arrival(_socket: &UdpSocket) -> Option<f64> {
        None
    }
}

#[cfg(target_os = "linux")]
mod rt {
    use std::os::raw::{c_int, c_ulong};

    #[repr(C)]
    struct SchedParam {
        sched_priority: c_int,
    }

    const SCHED_FIFO: c_int = 1;

    const MCL_CURRENT: c_int = 1;
    const MCL_FUTURE: c_int = 2;

    extern "C" {
        fn pthread_self() -> c_ulong;
        fn pthread_setschedparam(thread: c_ulong, policy: c_int, param: *const SchedParam)
            -> c_int;
        fn mlockall(flags: c_int) -> c_int;
        fn sched_setaffinity(pid: c_int, size: usize, mask: *const u64) -> c_int;
        fn sched_getaffinity(pid: c_int, size: usize, mask: *mut u64) -> c_int;
    }

    /// `cpu_set_t`: 1024 bits.
    const MASK_WORDS: usize = 16;

    pub(super) fn pin(cpu: usize) -> std::io::Result<()> {
        if cpu >= MASK_WORDS * 64 {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("CPU {cpu} is beyond the affinity mask"),
            ));
        }
        let mut mask = [0u64; MASK_WORDS];
        mask[cpu / 64] = 1 << (cpu % 64);
        // SAFETY: the mask is a live array of the size passed; pid 0 is the calling thread.
        let rc = unsafe { sched_setaffinity(0, std::mem::size_of_val(&mask), mask.as_ptr()) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }

    pub(super) fn last_allowed_cpu() -> Option<usize> {
        let mut mask = [0u64; MASK_WORDS];
        // SAFETY: the kernel writes at most the size passed into the live array.
        let rc = unsafe { sched_getaffinity(0, std::mem::size_of_val(&mask), mask.as_mut_ptr()) };
        if rc < 0 {
            return None;
        }
        (0..MASK_WORDS * 64)
            .rev()
            .find(|&c| mask[c / 64] & (1 << (c % 64)) != 0)
    }

    pub(super) fn lock_memory() -> std::io::Result<()> {
        // SAFETY: mlockall takes flags only and touches no memory of ours.
        if unsafe { mlockall(MCL_CURRENT | MCL_FUTURE) } == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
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
    pub(super) fn lock_memory() -> std::io::Result<()> {
        Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "memory locking is only implemented for Linux",
        ))
    }
    pub(super) fn pin(_cpu: usize) -> std::io::Result<()> {
        Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "CPU affinity is only implemented for Linux",
        ))
    }
    pub(super) fn last_allowed_cpu() -> Option<usize> {
        None
    }
}
