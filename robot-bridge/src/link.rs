//! The threads that put the pure parts on the wire: the bridge's FRI link (the remote side, one
//! thread blocking on its UDP socket) and the simulated controller (its own thread, socket and
//! cycle clock). They talk to each other only through UDP.
//!
//! The FRI thread answers each measurement before anything else: receive → [`BridgeCore`] →
//! send, with no allocation, lock or logging on that path; only then does it take the plans
//! that arrived (a channel filled by the network side, never waited on; at most
//! [`MAX_PLANS_PER_CYCLE`] per answer, so a backlog never delays the next), hand refused plans and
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
//!
//! [`SimController::cycle`]: crate::sim::SimController::cycle

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use proto::net::now_s;

use crate::bridge::{BridgeCore, BridgeStatus};
use crate::plan::{Inbound, PlanRejection};

mod realtime;
mod sim_link;

pub use realtime::{
    last_allowed_cpu, lock_memory, pin_to_cpu, prefault_stack, set_realtime_priority, Realtime,
};
pub use sim_link::{SimFaults, SimLink, SimReport, SimSample, SimSnapshot, SPIN_BEFORE_SLOT};

/// A plan in the FRI thread's inbox: the payload (verified by the node's [`PlanGate`]) and
/// robot time of receipt.
///
/// [`PlanGate`]: crate::plan::PlanGate
pub type InboxPlan = (Inbound, f64);

/// Where the FRI thread hands its status (called on the FRI thread: must not block).
pub type StatusSink = Box<dyn FnMut(&BridgeStatus, &LatencyStats) + Send>;

/// Where the FRI thread hands each refused plan: why, the payload, robot time of receipt
/// (called on the FRI thread: must not block).
pub type RejectSink = Box<dyn FnMut(PlanRejection, Vec<u8>, f64) + Send>;

/// Longest graceful shutdown of the FRI link.
const SHUTDOWN_TIMEOUT: Duration = Duration::from_secs(2);
/// Receive buffer: larger than any FRI datagram, so that oversized ones are seen (and dropped).
const RX_BUFFER: usize = 2048;

/// Slow answers whose time is kept in [`LatencyStats::slow_at`].
const SLOW_KEPT: usize = 10_000;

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
        plans: Receiver<InboxPlan>,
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
    plans: Receiver<InboxPlan>,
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

/// Plans taken from the channel after one answer, at the most.
///
/// Each costs a decode and a validation before the next measurement is read, and a signature
/// check unless the node's plan gate verified it already (as it does every plan from the
/// network): on the 2-core development machine 7.6 µs a plan the gate verified (82 µs at
/// worst), 78 µs a signed plan verified here (183 µs at worst; `tests/figures.rs`,
/// `plan_offer_figures`). The inbox holds up to 64 plans, and a stalled network link delivers
/// its backlog at once: taken whole and verified here, a full inbox would cost about 5 ms, two
/// FRI cycles without an answer. Two per cycle bound the work even then, still drain plans
/// sent at 500 Hz, and clear a backlog within a few cycles while the plan in force plays on:
/// every plan is still offered, in order, stamped with its arrival time.
pub const MAX_PLANS_PER_CYCLE: usize = 2;

fn take_plans(core: &mut BridgeCore, plans: &Receiver<InboxPlan>, on_rejected: &mut RejectSink) {
    for (plan, received_s) in plans.try_iter().take(MAX_PLANS_PER_CYCLE) {
        // Refusals are counted by the core, and handed on for publication.
        if let Err(why) = core.offer_inbound(&plan, received_s) {
            on_rejected(why, plan.into_bytes(), received_s);
        }
    }
}

/// Asks for `realtime` scheduling on the calling thread (named `thread` in the log); a refusal
/// is logged, and the thread runs on without it.
fn apply_realtime(thread: &str, realtime: Realtime) {
    if realtime.priority.is_some() {
        prefault_stack();
    }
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

/// Kernel receive stamps of UDP sockets (`SIOCGSTAMPNS`): the wall clock when the last datagram
/// read arrived at the socket, independent of when the reading thread ran.
#[cfg(all(target_os = "linux", target_pointer_width = "64"))]
mod stamp {
    use std::net::UdpSocket;
    use std::os::fd::AsRawFd;

    /// `SIOCGSTAMPNS` (linux/sockios.h), which the libc crate does not export; on 64-bit
    /// targets it reads a `timespec` of 64-bit fields (32-bit ones have a time64 variant).
    const SIOCGSTAMPNS: libc::c_ulong = 0x8907;

    fn read(socket: &UdpSocket) -> Option<f64> {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: SIOCGSTAMPNS writes one struct timespec through the pointer, which points to
        // a live value of that type; the fd is open (borrowed from the socket).
        let rc = unsafe { libc::ioctl(socket.as_raw_fd(), SIOCGSTAMPNS as _, &mut ts) };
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
