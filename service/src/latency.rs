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
}
