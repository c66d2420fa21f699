//! The simulated controller on its own thread over UDP ([`SimLink`]): one thread that sleeps to
//! each cycle's slot (the last [`SPIN_BEFORE_SLOT`] busy-waited), takes the answers queued on
//! its socket without waiting, stamped with the kernel's arrival time, runs
//! [`SimController::cycle`] and sends. Its clock is the wall clock ([`now_s`]) from its start;
//! slot `k` is at `phase + k·T`, and the phase moves only after a stall of this thread.
//!
//! Contract: the thread never blocks on a reader of its state ([`SimLink::snapshot`] is
//! refreshed when the lock is free), keeps bounded event lists ([`SimReport`]) and ends when
//! asked.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use proto::net::now_s;

use super::{apply_realtime, stamp, Realtime, RX_BUFFER};
use crate::fri::{Quality, State, LBR_MNJ};
use crate::sim::{
    Answer, CycleOutput, SimConfig, SimController, SimCounters, TimingStatistics, Transition,
};

/// The simulated controller busy-waits this long before each cycle's slot instead of sleeping
/// (a timer wakes a thread tens of µs late; the spin costs ~5 % of one core at 2 ms).
pub const SPIN_BEFORE_SLOT: Duration = Duration::from_micros(100);
/// Answers the simulated controller takes per cycle (more stay queued for the next).
const MAX_ANSWERS_PER_CYCLE: usize = 8;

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
    sim: SimController,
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
    let mut run = SimLoop {
        sim,
        socket,
        remote,
        log,
        faults,
        period,
        epoch,
        k: 0,
        bufs: [[0u8; RX_BUFFER]; MAX_ANSWERS_PER_CYCLE],
        got: [(0usize, 0.0f64); MAX_ANSWERS_PER_CYCLE],
        samples: Vec::new(),
        missed_at: Vec::with_capacity(EVENTS_KEPT),
        stalled_at: Vec::with_capacity(EVENTS_KEPT),
        snap: SimSnapshot::default(),
        last_now: -1.0,
        phase: 0.0,
        blackout_until: f64::NEG_INFINITY,
    };
    while !stop.load(Ordering::Relaxed) && nonblocking.is_ok() {
        run.cycle();
        if run.k.is_multiple_of(16) {
            // Never wait for a reader (which may be a normal-priority thread).
            if let Ok(mut s) = shared.try_lock() {
                s.clone_from(&run.snap);
            }
        }
        run.k += 1;
        sleep_until(run.phase + f64::from(run.k) * period, &clock);
    }
    if let Ok(mut s) = shared.lock() {
        s.clone_from(&run.snap);
    }
    SimReport {
        snapshot: run.snap,
        log: run.samples,
        missed_at: run.missed_at,
        stalled_at: run.stalled_at,
    }
}

/// The state of the simulated controller's thread between cycles (see [`sim_loop`]).
struct SimLoop<'a> {
    sim: SimController,
    socket: UdpSocket,
    remote: SocketAddr,
    log: bool,
    faults: &'a SimFaults,
    period: f64,
    /// Wall clock ([`now_s`]) at the start: the controller's clock is the wall clock from it.
    epoch: f64,
    /// The cycle's slot number.
    k: u32,
    bufs: [[u8; RX_BUFFER]; MAX_ANSWERS_PER_CYCLE],
    got: [(usize, f64); MAX_ANSWERS_PER_CYCLE],
    samples: Vec<SimSample>,
    missed_at: Vec<f64>,
    stalled_at: Vec<f64>,
    snap: SimSnapshot,
    last_now: f64,
    /// Slot k is at phase + k·T (the phase moves only after a stall of this thread).
    phase: f64,
    blackout_until: f64,
}

impl SimLoop<'_> {
    /// One cycle of the controller at its clock's time: the lateness, the answers, the cycle,
    /// the send and the snapshot.
    fn cycle(&mut self) {
        let period = self.period;
        let mut now = now_s() - self.epoch;
        if now <= self.last_now {
            now = self.last_now + 1e-9; // the controller's cycle times must increase
        }
        let late = now - (self.phase + f64::from(self.k) * period);
        self.snap.max_late_s = self.snap.max_late_s.max(late);
        // Half a cycle late already halves the bridge's time to answer before the next cycle.
        if late > 0.5 * period && self.stalled_at.len() < EVENTS_KEPT {
            self.stalled_at.push(now + self.epoch);
        }
        if late > period {
            self.snap.overruns += 1;
            self.k = ((now - self.phase) / period) as u32; // skip the missed slots
        }
        let n = self.take_answers(now);
        let answers: [Answer; MAX_ANSWERS_PER_CYCLE] = std::array::from_fn(|i| Answer {
            bytes: &self.bufs[i][..self.got[i].0.min(RX_BUFFER)],
            arrival: self.got[i].1.min(now),
        });
        let in_time = self.sim.counters().in_time;
        let missed = self.sim.statistics().miss_counter;
        if let Ok(out) = self.sim.cycle(now, &answers[..n]) {
            self.send(&out, now, late, in_time);
        }
        if self.sim.statistics().miss_counter > missed && self.missed_at.len() < EVENTS_KEPT {
            self.missed_at.push(now + self.epoch);
        }
        self.last_now = now;
        self.update_snapshot();
    }

    /// The answers the cycle at `now` takes, drained from the socket (all lost during a
    /// blackout); returns how many. An answer stamped before the previous cycle took its
    /// answers is a stall of the kernel's delivery.
    fn take_answers(&mut self, now: f64) -> usize {
        let mut n = drain_answers(&self.socket, self.epoch, &mut self.bufs, &mut self.got);
        if let Some(d) = self.faults.take_blackout_s() {
            self.blackout_until = now + d;
        }
        if now < self.blackout_until {
            n = 0; // drained and lost
        }
        let last_now = self.last_now;
        if self.got[..n].iter().any(|&(_, arrival)| arrival < last_now)
            && self.stalled_at.len() < EVENTS_KEPT
        {
            self.stalled_at.push(last_now + self.epoch);
        }
        n
    }

    /// Sends the cycle's measurement and keeps what the cycle did; `late` is how late the
    /// cycle started, `in_time` the controller's in-time count before it.
    fn send(&mut self, out: &CycleOutput, now: f64, late: f64, in_time: u64) {
        let (period, epoch) = (self.period, self.epoch);
        // Before the send: no answer can arrive before it.
        let sending = now_s() - epoch;
        let _ = self.socket.send_to(&out.datagram, self.remote);
        let wall = now_s();
        let slow_send = wall - epoch - now > 0.5 * period;
        if slow_send && late <= 0.5 * period && self.stalled_at.len() < EVENTS_KEPT {
            self.stalled_at.push(wall);
        }
        // Held up past half a cycle (this thread's stall, not the bridge's): latency counts
        // from the actual send, and the schedule shifts so that the bridge still has a
        // full cycle to answer, as a controller that is never late would give it.
        let slot = self.phase + f64::from(self.k) * period;
        if sending - slot > 0.5 * period {
            self.sim.mark_sent(sending);
            self.phase += sending - slot;
        }
        if let Some(t) = out.transition {
            self.snap.transitions.push((wall, t));
        }
        if self.log {
            let sim = &self.sim;
            self.samples.push(SimSample {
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

    /// The snapshot after a cycle.
    fn update_snapshot(&mut self) {
        let (snap, sim) = (&mut self.snap, &self.sim);
        snap.cycles += 1;
        snap.state = sim.state();
        snap.quality = sim.quality();
        snap.counters = sim.counters();
        snap.stats = sim.statistics();
        snap.q = sim.q();
        snap.reference = sim.reference();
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
