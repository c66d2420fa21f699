//! Clock offset and one-way delay to a peer, from echoes (method §6).
//!
//! One echo gives four stamps: `t1` (our send, our clock), `t2` (peer receive, peer clock),
//! `t3` (peer send, peer clock), `t4` (our receive, our clock). Then
//!
//! ```text
//! offset = ((t2 − t1) + (t3 − t4)) / 2        (peer clock − our clock)
//! rtt    = (t4 − t1) − (t3 − t2)              (time on the wire, both ways)
//! ```
//!
//! and with symmetric paths the one-way delay is `rtt / 2`. Queueing only ever adds delay, so the
//! echo with the smallest round trip in a recent window gives the best offset (NTP's clock
//! filter); the delay reported is the window's median, which follows real changes within half a
//! window and ignores single spikes.
//!
//! Plans must reach the peer before they are due, and the median delay is not enough for that:
//! half the plans would be late. [`ArrivalWindow`] keeps, per plan, its send time `t1` (ours) and
//! its receipt `t2` (peer clock), and answers the delay that covers every arrival of the last
//! `span`, as the peer reckons it with the offset estimate `δ̂` the plans carry:
//!
//! ```text
//! due_delay = max_k (t2_k − t1_k) − δ̂          (over plans sent in the last span)
//! ```
//!
//! A plan sent at `t1` and starting at `t1 + due_delay` is then due, by the peer's rule
//! (`t_r − δ̂ ≥ t_start`), no earlier than it arrives — whatever the asymmetry of the paths that
//! biases `δ̂`, because the same `δ̂` is in both.
//!
//! Contract: pure; stamps are passed in; non-finite or causally impossible echoes are refused
//! and counted, never stored.

use std::collections::VecDeque;

/// How many recent echoes the estimate is based on.
pub const DEFAULT_WINDOW: usize = 64;

/// One complete echo.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Echo {
    /// Our send time (our clock).
    pub t1: f64,
    /// Peer's receive time (peer clock).
    pub t2: f64,
    /// Peer's send time (peer clock).
    pub t3: f64,
    /// Our receive time (our clock).
    pub t4: f64,
}

impl Echo {
    /// Peer clock minus ours.
    pub fn offset(&self) -> f64 {
        ((self.t2 - self.t1) + (self.t3 - self.t4)) / 2.0
    }
    /// Round-trip time on the wire (s).
    pub fn rtt(&self) -> f64 {
        (self.t4 - self.t1) - (self.t3 - self.t2)
    }
}

/// Why an echo was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EchoRejection {
    /// A stamp is NaN or infinite.
    NonFinite,
    /// The peer held the message for a negative time, or it came back before it left.
    Acausal,
    /// Round trip longer than the configured maximum (a stale echo).
    TooOld,
}

/// The estimate for one peer.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PeerEstimate {
    /// Peer clock minus ours (s).
    pub clock_offset_s: f64,
    /// One-way delay (s), assuming symmetric paths.
    pub delay_s: f64,
    /// Echoes currently in the window.
    pub samples: usize,
}

/// Sliding-window estimator of one peer's clock offset and delay.
#[derive(Clone, Debug)]
pub struct PeerClock {
    window: usize,
    max_rtt_s: f64,
    echoes: VecDeque<Echo>,
    rejected: u64,
}

impl PeerClock {
    /// An estimator over `window` echoes that refuses round trips above `max_rtt_s`.
    pub fn new(window: usize, max_rtt_s: f64) -> Self {
        Self {
            window: window.max(1),
            max_rtt_s,
            echoes: VecDeque::with_capacity(window.max(1)),
            rejected: 0,
        }
    }

    /// Adds an echo, or says why it was refused.
    pub fn add(&mut self, echo: Echo) -> Result<(), EchoRejection> {
        let verdict = if ![echo.t1, echo.t2, echo.t3, echo.t4]
            .iter()
            .all(|t| t.is_finite())
        {
            Err(EchoRejection::NonFinite)
        } else if echo.t3 < echo.t2 || echo.t4 < echo.t1 || echo.rtt() < 0.0 {
            Err(EchoRejection::Acausal)
        } else if echo.rtt() > self.max_rtt_s {
            Err(EchoRejection::TooOld)
        } else {
            Ok(())
        };
        match verdict {
            Ok(()) => {
                if self.echoes.len() == self.window {
                    self.echoes.pop_front();
                }
                self.echoes.push_back(echo);
            }
            Err(_) => self.rejected += 1,
        }
        verdict
    }

    /// Echoes refused so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// The current estimate, or `None` before the first echo.
    pub fn estimate(&self) -> Option<PeerEstimate> {
        let best = self
            .echoes
            .iter()
            .min_by(|a, b| a.rtt().total_cmp(&b.rtt()))?;
        let mut rtts: Vec<f64> = self.echoes.iter().map(Echo::rtt).collect();
        rtts.sort_by(f64::total_cmp);
        let mid = rtts.len() / 2;
        let median = if rtts.len() % 2 == 1 {
            rtts[mid]
        } else {
            0.5 * (rtts[mid - 1] + rtts[mid])
        };
        Some(PeerEstimate {
            clock_offset_s: best.offset(),
            delay_s: median / 2.0,
            samples: self.echoes.len(),
        })
    }

    /// Forgets every echo (e.g. when the peer restarts).
    pub fn reset(&mut self) {
        self.echoes.clear();
    }
}

/// Per-plan arrivals at a peer over a recent span (see the module docs).
#[derive(Clone, Debug)]
pub struct ArrivalWindow {
    span_s: f64,
    capacity: usize,
    /// `(t1, t2 − t1)`, in send order.
    arrivals: VecDeque<(f64, f64)>,
}

impl ArrivalWindow {
    /// A window over plans sent in the last `span_s`, at most `capacity` of them.
    pub fn new(span_s: f64, capacity: usize) -> Self {
        Self {
            span_s,
            capacity: capacity.max(1),
            arrivals: VecDeque::with_capacity(capacity.max(1)),
        }
    }

    /// A plan sent at `sent` (our clock) was received by `received` (peer clock). Non-finite
    /// stamps are ignored; so is a plan sent before the newest one in the window (arrivals are
    /// recorded in send order).
    pub fn add(&mut self, sent: f64, received: f64) {
        if !(sent.is_finite() && received.is_finite())
            || self.arrivals.back().is_some_and(|&(t1, _)| sent < t1)
        {
            return;
        }
        if self.arrivals.len() == self.capacity {
            self.arrivals.pop_front();
        }
        self.arrivals.push_back((sent, received - sent));
        while self
            .arrivals
            .front()
            .is_some_and(|&(t1, _)| t1 < sent - self.span_s)
        {
            self.arrivals.pop_front();
        }
    }

    /// The delay after sending (s, ≥ 0) by which every plan in the window had arrived, as the
    /// peer reckons with `offset` (peer clock − ours); `None` with no arrival.
    pub fn due_delay(&self, offset: f64) -> Option<f64> {
        let worst = self
            .arrivals
            .iter()
            .map(|&(_, r)| r)
            .max_by(f64::total_cmp)?;
        Some((worst - offset).max(0.0))
    }

    /// Plans in the window.
    pub fn len(&self) -> usize {
        self.arrivals.len()
    }

    /// Whether no arrival is in the window.
    pub fn is_empty(&self) -> bool {
        self.arrivals.is_empty()
    }

    /// Forgets every arrival (e.g. when the peer restarts).
    pub fn reset(&mut self) {
        self.arrivals.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Builds the echo a peer with `offset` and one-way delays `up`/`down` would produce.
    fn echo(t1: f64, offset: f64, up: f64, hold: f64, down: f64) -> Echo {
        let t2 = t1 + up + offset;
        let t3 = t2 + hold;
        let t4 = t3 - offset + down;
        Echo { t1, t2, t3, t4 }
    }

    #[test]
    fn recovers_offset_and_delay_of_a_symmetric_link() {
        let mut clock = PeerClock::new(DEFAULT_WINDOW, 5.0);
        for k in 0..100 {
            let jitter = 0.002 * ((k * 7 % 5) as f64);
            clock
                .add(echo(k as f64 * 0.02, 1234.5, 0.1 + jitter, 0.003, 0.1))
                .unwrap();
        }
        let est = clock.estimate().unwrap();
        assert!((est.clock_offset_s - 1234.5).abs() < 1e-3, "{est:?}");
        assert!((est.delay_s - 0.1).abs() < 0.005, "{est:?}");
        assert_eq!(est.samples, DEFAULT_WINDOW);
    }

    #[test]
    fn refuses_bad_echoes_and_counts_them() {
        let mut clock = PeerClock::new(8, 1.0);
        let bad = [
            Echo {
                t1: f64::NAN,
                t2: 0.0,
                t3: 0.0,
                t4: 0.0,
            },
            Echo {
                t1: 1.0,
                t2: 5.0,
                t3: 4.0,
                t4: 2.0,
            },
            Echo {
                t1: 1.0,
                t2: 1.0,
                t3: 1.0,
                t4: 0.5,
            },
            echo(0.0, 0.0, 2.0, 0.0, 2.0),
        ];
        let verdicts: Vec<_> = bad.iter().map(|e| clock.add(*e)).collect();
        assert_eq!(
            verdicts,
            vec![
                Err(EchoRejection::NonFinite),
                Err(EchoRejection::Acausal),
                Err(EchoRejection::Acausal),
                Err(EchoRejection::TooOld)
            ]
        );
        assert_eq!(clock.rejected(), 4);
        assert!(clock.estimate().is_none());
    }

    #[test]
    fn due_delay_covers_the_slowest_arrival_of_the_span_under_a_biased_offset() {
        // Down 0.05 s, but one plan in a stall at 0.4 s; the offset estimate is 0.03 s off.
        let (offset, bias) = (100.0, -0.03);
        let mut w = ArrivalWindow::new(2.0, 1024);
        for k in 0..100 {
            let t1 = k as f64 * 0.02;
            let down = if k == 60 { 0.4 } else { 0.05 };
            w.add(t1, t1 + offset + down);
        }
        let d = w.due_delay(offset + bias).unwrap();
        assert!((d - (0.4 - bias)).abs() < 1e-9, "{d}");
        // Two seconds later the stall has left the window.
        for k in 100..200 {
            let t1 = k as f64 * 0.02;
            w.add(t1, t1 + offset + 0.05);
        }
        let d = w.due_delay(offset + bias).unwrap();
        assert!((d - (0.05 - bias)).abs() < 1e-9, "{d}");
        assert!(w.len() <= 101, "{}", w.len());
    }

    #[test]
    fn arrivals_ignore_non_finite_and_out_of_order_stamps_and_never_go_negative() {
        let mut w = ArrivalWindow::new(5.0, 4);
        assert_eq!(w.due_delay(0.0), None);
        w.add(1.0, 1.1);
        w.add(f64::NAN, 9.0);
        w.add(2.0, f64::INFINITY);
        w.add(0.5, 9.0); // sent before the newest: ignored
        assert_eq!(w.len(), 1);
        assert!((w.due_delay(0.0).unwrap() - 0.1).abs() < 1e-12);
        assert_eq!(w.due_delay(1.0), Some(0.0));
        for k in 0..10 {
            w.add(2.0 + k as f64, 2.0 + k as f64 + 0.01);
        }
        assert_eq!(w.len(), 4);
        assert!((w.due_delay(0.0).unwrap() - 0.01).abs() < 1e-9);
        w.reset();
        assert!(w.is_empty());
    }
}
