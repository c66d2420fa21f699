//! A TCP relay that plays a bad long-distance link (there is no netem here): every chunk of
//! bytes is delayed, with jitter; a share of chunks is "lost" and arrives only after a
//! retransmission timeout, as TCP would deliver it; and the link can be cut and restored.
//! Zenoh sessions connect to the relay's address; the relay connects on to the upstream node.
//!
//! The schedule (pure, [`LinkSchedule`]): a chunk arriving at `a` is due at
//!
//! ```text
//! due = max(previous due, a + delay + U(0, jitter) + (lost ? rto : 0)),   lost ~ Bernoulli(loss)
//! ```
//!
//! so the byte order is kept (TCP's in-order delivery: a lost segment holds back everything behind
//! it, head-of-line blocking) and every chunk is delivered once. Each direction is a reader
//! thread stamping chunks on arrival and a writer thread sending each chunk when due.
//!
//! [`LinkRelay::cut`] closes every connection and refuses new ones until [`LinkRelay::restore`]:
//! to the nodes on both sides the link is down, as when a cable or a site's uplink fails.
//! `service relay` ([`main`]) runs one as a command (SIGUSR1 cuts, SIGUSR2 restores).

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod cli;
pub use cli::{main, RelayArgs};

/// What the link does to the bytes, each direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkProfile {
    /// Fixed one-way delay added to every chunk.
    pub delay: Duration,
    /// Extra delay, uniform in `[0, jitter]`, per chunk.
    pub jitter: Duration,
    /// Probability that a chunk is lost once and retransmitted.
    pub loss: f64,
    /// Extra delay of a lost chunk (TCP's retransmission timeout; 200 ms is Linux's minimum).
    pub rto: Duration,
    /// Seed of the jitter and loss draws (deterministic schedules for a given arrival sequence).
    pub seed: u64,
}

impl LinkProfile {
    /// A fixed delay, nothing else.
    pub fn delay(delay: Duration) -> Self {
        Self {
            delay,
            jitter: Duration::ZERO,
            loss: 0.0,
            rto: Duration::from_millis(200),
            seed: 0,
        }
    }

    /// Checks the numbers.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..1.0).contains(&self.loss) {
            return Err(format!("loss must be in [0, 1), got {}", self.loss));
        }
        Ok(())
    }
}

/// When each chunk of one direction is due (the pure part of the relay).
#[derive(Debug)]
pub struct LinkSchedule {
    profile: LinkProfile,
    rng: ChaCha8Rng,
    last_due: Option<Instant>,
    /// Chunks scheduled and chunks lost (retransmitted) so far.
    pub chunks: u64,
    pub lost: u64,
}

impl LinkSchedule {
    pub fn new(profile: LinkProfile) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(profile.seed),
            profile,
            last_due: None,
            chunks: 0,
            lost: 0,
        }
    }

    /// The due time of a chunk that arrived at `arrived`.
    pub fn due(&mut self, arrived: Instant) -> Instant {
        let p = &self.profile;
        let jitter = p.jitter.mul_f64(self.rng.random::<f64>());
        let lost = p.loss > 0.0 && self.rng.random::<f64>() < p.loss;
        let mut due = arrived + p.delay + jitter;
        if lost {
            due += p.rto;
            self.lost += 1;
        }
        self.chunks += 1;
        let due = self.last_due.map_or(due, |last| due.max(last));
        self.last_due = Some(due);
        due
    }
}

/// A running relay; dropping it closes every connection.
pub struct LinkRelay {
    stop: Arc<AtomicBool>,
    cut: Arc<AtomicBool>,
    streams: Arc<Mutex<Vec<TcpStream>>>,
    accept: Option<JoinHandle<()>>,
    endpoint: String,
}

/// The relay of a fixed delay (the name the latency tests use).
pub type DelayRelay = LinkRelay;

/// `tcp/127.0.0.1:PORT` → socket address.
fn socket_address(endpoint: &str) -> std::io::Result<SocketAddr> {
    endpoint
        .strip_prefix("tcp/")
        .unwrap_or(endpoint)
        .parse()
        .map_err(|e| {
            std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("{endpoint}: {e}"))
        })
}

impl LinkRelay {
    /// Listens on `listen` (a zenoh `tcp/…` endpoint) and relays each connection to `upstream`
    /// with `delay` added in both directions.
    pub fn start(listen: &str, upstream: &str, delay: Duration) -> std::io::Result<Self> {
        Self::start_with(listen, upstream, LinkProfile::delay(delay))
    }

    /// As [`Self::start`], with a whole link profile.
    pub fn start_with(listen: &str, upstream: &str, profile: LinkProfile) -> std::io::Result<Self> {
        profile
            .validate()
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        let listener = TcpListener::bind(socket_address(listen)?)?;
        listener.set_nonblocking(true)?;
        let upstream = socket_address(upstream)?;
        let stop = Arc::new(AtomicBool::new(false));
        let cut = Arc::new(AtomicBool::new(false));
        let streams: Arc<Mutex<Vec<TcpStream>>> = Arc::default();
        let (stop_a, cut_a, streams_a) = (stop.clone(), cut.clone(), streams.clone());
        let accept = std::thread::Builder::new()
            .name("relay-accept".into())
            .spawn(move || {
                let mut connection = 0u64;
                while !stop_a.load(Ordering::SeqCst) {
                    match listener.accept() {
                        Ok((inbound, _)) if cut_a.load(Ordering::SeqCst) => {
                            let _ = inbound.shutdown(Shutdown::Both);
                        }
                        Ok((inbound, _)) => {
                            connection += 1;
                            // Each connection and direction draws its own jitter and losses.
                            let seeded = |k: u64| LinkProfile {
                                seed: profile.seed ^ (connection << 1 | k),
                                ..profile
                            };
                            let profiles = (seeded(0), seeded(1));
                            if let Err(e) = connect(inbound, upstream, profiles, &streams_a) {
                                tracing::debug!("relay: {e}");
                            }
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(5));
                        }
                        Err(_) => break,
                    }
                }
            })?;
        Ok(Self {
            stop,
            cut,
            streams,
            accept: Some(accept),
            endpoint: listen.to_owned(),
        })
    }

    /// The endpoint to connect to.
    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }

    /// Cuts the link: closes every connection, refuses new ones until [`Self::restore`].
    pub fn cut(&self) {
        self.cut.store(true, Ordering::SeqCst);
        self.close_all();
    }

    /// Lets connections through again.
    pub fn restore(&self) {
        self.cut.store(false, Ordering::SeqCst);
    }

    fn close_all(&self) {
        if let Ok(mut list) = self.streams.lock() {
            for s in list.drain(..) {
                let _ = s.shutdown(Shutdown::Both);
            }
        }
    }
}

fn connect(
    inbound: TcpStream,
    upstream: SocketAddr,
    (up, down): (LinkProfile, LinkProfile),
    streams: &Mutex<Vec<TcpStream>>,
) -> std::io::Result<()> {
    inbound.set_nonblocking(false)?;
    let outbound = TcpStream::connect(upstream)?;
    for s in [&inbound, &outbound] {
        s.set_nodelay(true)?;
    }
    if let Ok(mut list) = streams.lock() {
        list.push(inbound.try_clone()?);
        list.push(outbound.try_clone()?);
    }
    pump(inbound.try_clone()?, outbound.try_clone()?, up)?;
    pump(outbound, inbound, down)?;
    Ok(())
}

/// Bytes from `from` reach `to` when the schedule says.
fn pump(mut from: TcpStream, mut to: TcpStream, profile: LinkProfile) -> std::io::Result<()> {
    let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
    std::thread::Builder::new()
        .name("relay-read".into())
        .spawn(move || {
            let mut buf = vec![0u8; 64 * 1024];
            while let Ok(n) = from.read(&mut buf) {
                if n == 0 || tx.send((Instant::now(), buf[..n].to_vec())).is_err() {
                    break;
                }
            }
        })?;
    std::thread::Builder::new()
        .name("relay-write".into())
        .spawn(move || {
            let mut schedule = LinkSchedule::new(profile);
            for (arrived, chunk) in rx {
                let due = schedule.due(arrived);
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
                if to.write_all(&chunk).is_err() {
                    break;
                }
            }
            let _ = to.shutdown(Shutdown::Write);
        })?;
    Ok(())
}

impl Drop for LinkRelay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.close_all();
        if let Some(h) = self.accept.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn profile() -> LinkProfile {
        LinkProfile {
            delay: Duration::from_millis(20),
            jitter: Duration::from_millis(200),
            loss: 0.1,
            rto: Duration::from_millis(200),
            seed: 7,
        }
    }

    #[test]
    fn chunks_keep_their_order_and_each_delay_is_within_the_profile() {
        let p = profile();
        let mut s = LinkSchedule::new(p);
        let t0 = Instant::now();
        let mut last = t0;
        let mut worst = Duration::ZERO;
        for k in 0..10_000u64 {
            let arrived = t0 + Duration::from_millis(2 * k);
            let due = s.due(arrived);
            assert!(due >= last, "order kept");
            assert!(due >= arrived + p.delay);
            worst = worst.max(due - arrived);
            last = due;
        }
        // Head-of-line blocking adds to a chunk's own draw, but never beyond what the chunks
        // before it could add: delay + jitter + rto.
        assert!(worst <= p.delay + p.jitter + p.rto);
        let share = s.lost as f64 / s.chunks as f64;
        assert!((0.09..0.11).contains(&share), "lost share {share}");
    }

    #[test]
    fn a_plain_delay_is_exact_and_the_same_seed_gives_the_same_schedule() {
        let t0 = Instant::now();
        let mut plain = LinkSchedule::new(LinkProfile::delay(Duration::from_millis(100)));
        assert_eq!(plain.due(t0), t0 + Duration::from_millis(100));
        let (mut a, mut b) = (LinkSchedule::new(profile()), LinkSchedule::new(profile()));
        for k in 0..100 {
            let t = t0 + Duration::from_millis(k);
            assert_eq!(a.due(t), b.due(t));
        }
        assert!(LinkProfile {
            loss: 1.0,
            ..profile()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn a_cut_link_refuses_connections_until_restored() {
        let upstream = TcpListener::bind("127.0.0.1:0").unwrap();
        let up = format!("tcp/{}", upstream.local_addr().unwrap());
        let port = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let listen = format!("tcp/127.0.0.1:{port}");
        let relay = LinkRelay::start(&listen, &up, Duration::ZERO).unwrap();
        let addr = socket_address(&listen).unwrap();
        let echo_one = |expect: bool| {
            let mut c = TcpStream::connect(addr).unwrap();
            c.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
            if expect {
                let (mut s, _) = upstream.accept().unwrap();
                c.write_all(b"ping").unwrap();
                let mut buf = [0u8; 4];
                s.read_exact(&mut buf).unwrap();
                assert_eq!(&buf, b"ping");
            } else {
                let mut buf = [0u8; 4];
                // Closed by the relay: end of stream (or a reset), never data.
                assert!(matches!(c.read(&mut buf), Ok(0) | Err(_)));
            }
        };
        echo_one(true);
        relay.cut();
        echo_one(false);
        relay.restore();
        echo_one(true);
    }
}
