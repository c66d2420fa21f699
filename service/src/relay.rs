//! A TCP relay that delays every byte by a fixed time in each direction: a stand-in for a long
//! link (there is no netem here). Zenoh sessions connect to the relay's address; the relay
//! connects on to the upstream node. Each direction is a reader thread stamping chunks on arrival
//! and a writer thread sending each chunk at `arrival + delay`, so the delay adds to the link's
//! own and the byte order is kept.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A running relay; dropping it closes every connection.
pub struct DelayRelay {
    stop: Arc<AtomicBool>,
    streams: Arc<Mutex<Vec<TcpStream>>>,
    accept: Option<JoinHandle<()>>,
    endpoint: String,
}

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

impl DelayRelay {
    /// Listens on `listen` (a zenoh `tcp/…` endpoint) and relays each connection to `upstream`
    /// with `delay` added in both directions.
    pub fn start(listen: &str, upstream: &str, delay: Duration) -> std::io::Result<Self> {
        let listener = TcpListener::bind(socket_address(listen)?)?;
        listener.set_nonblocking(true)?;
        let upstream = socket_address(upstream)?;
        let stop = Arc::new(AtomicBool::new(false));
        let streams: Arc<Mutex<Vec<TcpStream>>> = Arc::default();
        let (stop_a, streams_a) = (stop.clone(), streams.clone());
        let accept = std::thread::Builder::new()
            .name("relay-accept".into())
            .spawn(move || {
                while !stop_a.load(Ordering::SeqCst) {
                    match listener.accept() {
                        Ok((inbound, _)) => {
                            if let Err(e) = connect(inbound, upstream, delay, &streams_a) {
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
            streams,
            accept: Some(accept),
            endpoint: listen.to_owned(),
        })
    }

    /// The endpoint to connect to.
    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }
}

fn connect(
    inbound: TcpStream,
    upstream: SocketAddr,
    delay: Duration,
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
    pump(inbound.try_clone()?, outbound.try_clone()?, delay)?;
    pump(outbound, inbound, delay)?;
    Ok(())
}

/// Bytes from `from` reach `to` `delay` after they arrived.
fn pump(mut from: TcpStream, mut to: TcpStream, delay: Duration) -> std::io::Result<()> {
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
            for (arrived, chunk) in rx {
                let due = arrived + delay;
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

impl Drop for DelayRelay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Ok(list) = self.streams.lock() {
            for s in list.iter() {
                let _ = s.shutdown(Shutdown::Both);
            }
        }
        if let Some(h) = self.accept.take() {
            let _ = h.join();
        }
    }
}
