//! The outlet's queue: records in, in order, with the bytes not yet written counted.
//!
//! Contract: [`RecordSender::send`] always queues (what a replay needs: accepted inputs, plans,
//! statuses, the journal, refusals that may have changed the controller's state).
//! [`RecordSender::offer_with`] queues only while the backlog (bytes queued and not yet handled by
//! the outlet's thread) is under [`BACKLOG_BYTES`] and the offered bytes stay within
//! [`OFFERED_BYTES_PER_S`] (a bucket of [`OFFERED_BURST_BYTES`]), and says whether it did: what
//! a sender offers is what a replay can do without (payloads refused before the controller,
//! payloads the controller refused undecoded), and a sender that is told no counts it instead.
//! So a flood of junk costs the node at most the budget in memory, however fast it arrives and
//! however slow the disk, and the recording a megabyte a second, and the recording stays
//! replayable.

use crate::recorder::Record;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Instant;

/// The most bytes of records that wait for the outlet before offered records are refused.
/// A recording's steady stream is a few hundred kB/s; this is seconds of a stall of the disk.
pub const BACKLOG_BYTES: usize = 64 << 20;
/// The rate of offered bytes taken in the long run: refusals are rare in a session that is not
/// under attack, and a flood's junk must not fill the disk.
pub const OFFERED_BYTES_PER_S: f64 = 1_048_576.0;
/// The offered bytes taken at once after a quiet spell.
pub const OFFERED_BURST_BYTES: f64 = 8.0 * 1_048_576.0;

/// A token bucket of bytes: `rate` a second, at most `burst`.
#[derive(Debug)]
struct Bucket {
    tokens: f64,
    at: Option<Instant>,
    rate: f64,
    burst: f64,
}

impl Bucket {
    fn new(rate: f64, burst: f64) -> Self {
        Self {
            tokens: burst,
            at: None,
            rate,
            burst,
        }
    }

    /// Takes `bytes` at `now` if the bucket holds them.
    fn take(&mut self, bytes: usize, now: Instant) -> bool {
        if let Some(at) = self.at {
            let dt = now.saturating_duration_since(at).as_secs_f64();
            self.tokens = (self.tokens + dt * self.rate).min(self.burst);
        }
        // Times read on several threads may come out of order: the bucket's only moves on.
        self.at = Some(self.at.map_or(now, |at| at.max(now)));
        let wanted = bytes as f64;
        let taken = self.tokens >= wanted;
        if taken {
            self.tokens -= wanted;
        }
        taken
    }

    fn empty(&self) -> bool {
        self.tokens < 1.0
    }
}

/// The bytes a queued record holds: its payload, its topic, and the record itself.
pub(crate) fn footprint(rec: &Record) -> usize {
    rec.data.len() + rec.topic.len() + std::mem::size_of::<Record>()
}

/// A cheap handle to queue records for the outlet.
#[derive(Clone, Debug)]
pub struct RecordSender {
    tx: mpsc::Sender<Record>,
    backlog: Arc<AtomicUsize>,
    budget: usize,
    offered: Arc<Mutex<Bucket>>,
}

impl RecordSender {
    /// Queues `rec` whatever the backlog (the outlet has ended: dropped).
    pub fn send(&self, rec: Record) {
        self.queue(rec);
    }

    /// Queues the record `make` builds if the backlog is under the budget and the offered bytes
    /// within their rate; whether it did. It builds none while the recording is
    /// [`behind`](Self::behind): under a flood, junk is not copied and encoded only to be
    /// refused.
    pub fn offer_with(&self, make: impl FnOnce() -> Record) -> bool {
        if self.behind() {
            return false;
        }
        let rec = make();
        let taken = match self.offered.lock() {
            Ok(mut bucket) => bucket.take(footprint(&rec), Instant::now()),
            Err(_) => false,
        };
        if taken {
            self.queue(rec);
        }
        taken
    }

    /// Whether the recording cannot keep up with what it is offered: its backlog has reached
    /// the budget, or the offered bytes their rate.
    pub fn behind(&self) -> bool {
        self.backlog.load(Ordering::Relaxed) >= self.budget
            || self.offered.lock().map_or(true, |b| b.empty())
    }

    fn queue(&self, rec: Record) {
        let bytes = footprint(&rec);
        self.backlog.fetch_add(bytes, Ordering::Relaxed);
        if self.tx.send(rec).is_err() {
            self.backlog.fetch_sub(bytes, Ordering::Relaxed);
        }
    }
}

/// The outlet thread's end: records in order, each counted off the backlog once handled.
pub(crate) struct RecordReceiver {
    rx: mpsc::Receiver<Record>,
    backlog: Arc<AtomicUsize>,
}

impl RecordReceiver {
    /// Runs `handle` on every record until every sender is gone.
    pub(crate) fn for_each(self, mut handle: impl FnMut(&Record)) {
        for rec in self.rx {
            handle(&rec);
            self.backlog.fetch_sub(footprint(&rec), Ordering::Relaxed);
        }
    }
}

/// A queue whose offers are refused once `budget` bytes wait, or beyond `rate` offered bytes
/// a second (a bucket of `burst`).
pub(crate) fn record_queue(budget: usize, rate: f64, burst: f64) -> (RecordSender, RecordReceiver) {
    let (tx, rx) = mpsc::channel();
    let backlog = Arc::new(AtomicUsize::new(0));
    let sender = RecordSender {
        tx,
        backlog: backlog.clone(),
        budget,
        offered: Arc::new(Mutex::new(Bucket::new(rate, burst))),
    };
    (sender, RecordReceiver { rx, backlog })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(bytes: usize) -> Record {
        Record {
            topic: "skillctl/lwr/rejected".into(),
            message_name: "skillctl.v1.RejectedInput",
            log_time_ns: 1,
            publish_time_ns: 1,
            data: vec![0; bytes],
        }
    }

    #[test]
    fn offers_are_refused_once_the_budget_waits_and_taken_again_once_written() {
        let budget = 4 * footprint(&record(1000));
        let (tx, rx) = record_queue(budget, 1e12, 1e12);
        let offered = (0..10).filter(|_| tx.offer_with(|| record(1000))).count();
        assert_eq!(offered, 4);
        assert!(tx.behind());
        // What a replay needs goes in regardless.
        tx.send(record(1000));
        drop(tx.clone());
        let again = tx.clone();
        let handled = std::thread::spawn(move || {
            let mut n = 0;
            rx.for_each(|_| n += 1);
            n
        });
        // Once the outlet has caught up, offers are taken again.
        while again.behind() {
            std::thread::yield_now();
        }
        assert!(again.offer_with(|| record(1000)));
        drop((tx, again));
        assert_eq!(handled.join().unwrap(), 6);
    }

    #[test]
    fn a_record_sent_after_the_outlet_ended_leaves_no_backlog() {
        let (tx, rx) = record_queue(1 << 20, 1e12, 1e12);
        drop(rx);
        tx.send(record(10_000));
        tx.offer_with(|| record(10_000));
        assert_eq!(tx.backlog.load(Ordering::Relaxed), 0);
    }

    #[test]
    fn offered_bytes_are_taken_at_their_rate_after_the_burst() {
        let t0 = Instant::now();
        let secs = |s: f64| t0 + std::time::Duration::from_secs_f64(s);
        let mut b = Bucket::new(1000.0, 3000.0);
        assert!(b.take(2000, t0));
        assert!(!b.take(2000, t0), "the burst is spent");
        assert!(b.take(1000, t0));
        assert!(b.empty());
        assert!(!b.take(600, secs(0.5)), "half a second refills 500 bytes");
        assert!(b.take(600, secs(0.6)));
        assert!(b.take(3000, secs(100.0)), "a long quiet refills the burst");
        assert!(!b.take(1, secs(100.0)));
        // A clock read out of order refills nothing and takes nothing away.
        assert!(!b.take(1, secs(99.0)));
    }

    #[test]
    fn a_flood_of_offers_is_taken_up_to_the_burst() {
        let (tx, _rx) = record_queue(usize::MAX, 1.0, 10.0 * footprint(&record(1000)) as f64);
        let offered = (0..1000).filter(|_| tx.offer_with(|| record(1000))).count();
        assert_eq!(offered, 10);
        assert!(tx.behind(), "the rate is spent: the loop takes in less");
    }
}
