//! The operator's random processes, each on its own ChaCha8 stream.
//!
//! - [`Ou2`]: a 2-D Ornstein–Uhlenbeck process sampled exactly on the tick grid,
//!   `n_{k+1} = a n_k + √(1 − a²) s ξ_k`, `a = exp(−Δt/τ)`, started stationary so that
//!   `E n_k² = s²` per axis from the first tick; linear interpolation between ticks.
//! - [`BoundedWalk`]: a random walk reflected into `[−D, D]`, step std `D √(Δt/T)`, from 0.
//! - [`PauseSchedule`]: a renewal process of stick releases in continuous time: the next pause
//!   starts `Exp(λ)` after the previous one ended, lasts `U(0.5, 1.5) × mean`.
//!
//! A disabled process draws nothing and stays at its neutral value.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp, StandardNormal};

/// Stream numbers, one per process, so that each realisation is independent of the others.
pub(super) const STREAM_TREMOR: u64 = 1;
pub(super) const STREAM_AMPLITUDE_DRIFT: u64 = 2;
pub(super) const STREAM_FREQUENCY_DRIFT: u64 = 3;
pub(super) const STREAM_PAUSES: u64 = 4;
pub(super) const STREAM_BIAS: u64 = 5;

/// The generator of stream `stream` for `seed`.
pub(super) fn stream_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// 2-D Ornstein–Uhlenbeck noise holding its values at the current and the next tick.
#[derive(Clone, Debug)]
pub(super) struct Ou2 {
    a: f64,
    innovation: f64,
    now: [f64; 2],
    next: [f64; 2],
    rng: Option<ChaCha8Rng>,
}

impl Ou2 {
    /// Per-axis std `axis_std`, correlation time `corr_s`, grid spacing `dt`; `axis_std == 0`
    /// disables it.
    pub(super) fn new(axis_std: f64, corr_s: f64, dt: f64, mut rng: ChaCha8Rng) -> Self {
        if axis_std <= 0.0 {
            return Self {
                a: 0.0,
                innovation: 0.0,
                now: [0.0; 2],
                next: [0.0; 2],
                rng: None,
            };
        }
        let a = (-dt / corr_s).exp();
        let innovation = axis_std * (1.0 - a * a).sqrt();
        let now = [axis_std * normal(&mut rng), axis_std * normal(&mut rng)];
        let mut ou = Self {
            a,
            innovation,
            now,
            next: now,
            rng: Some(rng),
        };
        ou.next = ou.draw_after(now);
        ou
    }

    fn draw_after(&mut self, x: [f64; 2]) -> [f64; 2] {
        let Some(rng) = self.rng.as_mut() else {
            return [0.0; 2];
        };
        let (a, q) = (self.a, self.innovation);
        let x0 = a * x[0] + q * normal(rng);
        let x1 = a * x[1] + q * normal(rng);
        [x0, x1]
    }

    /// Moves one tick on.
    pub(super) fn step(&mut self) {
        if self.rng.is_none() {
            return;
        }
        self.now = self.next;
        self.next = self.draw_after(self.now);
    }

    /// The value a fraction `frac ∈ [0, 1]` of the way to the next tick.
    pub(super) fn at(&self, frac: f64) -> [f64; 2] {
        [
            self.now[0] + frac * (self.next[0] - self.now[0]),
            self.now[1] + frac * (self.next[1] - self.now[1]),
        ]
    }
}

/// A random walk reflected at `±bound`.
#[derive(Clone, Debug)]
pub(super) struct BoundedWalk {
    bound: f64,
    step_std: f64,
    value: f64,
    rng: ChaCha8Rng,
}

impl BoundedWalk {
    /// `bound == 0` disables it (the value stays 0).
    pub(super) fn new(bound: f64, diffusion_time_s: f64, dt: f64, rng: ChaCha8Rng) -> Self {
        let step_std = if bound > 0.0 {
            bound * (dt / diffusion_time_s).sqrt()
        } else {
            0.0
        };
        Self {
            bound,
            step_std,
            value: 0.0,
            rng,
        }
    }

    pub(super) fn value(&self) -> f64 {
        self.value
    }

    /// One step (nothing is drawn when disabled).
    pub(super) fn step(&mut self) {
        if self.bound <= 0.0 {
            return;
        }
        let raw = self.value + self.step_std * normal(&mut self.rng);
        // Fold onto [−D, D] like a triangle wave: reflection at both walls, any step size.
        let period = 4.0 * self.bound;
        let y = (raw + self.bound).rem_euclid(period);
        let folded = if y > 2.0 * self.bound { period - y } else { y };
        self.value = folded - self.bound;
    }
}

/// Stick releases `[start, end)` in continuous time, generated lazily in order.
#[derive(Clone, Debug)]
pub(super) struct PauseSchedule {
    inter_arrival: Option<Exp<f64>>,
    mean_s: f64,
    ramp_s: f64,
    rng: ChaCha8Rng,
    /// Generated pauses that may still affect the gain, by start time.
    pending: VecDeque<(f64, f64)>,
    /// Start of the next pause not yet in `pending`.
    next_start: f64,
}

impl PauseSchedule {
    /// Pauses at `rate_hz` (0 disables them) from `t0`, mean duration `mean_s`.
    pub(super) fn new(
        rate_hz: f64,
        mean_s: f64,
        ramp_s: f64,
        t0: f64,
        mut rng: ChaCha8Rng,
    ) -> Self {
        let inter_arrival = if rate_hz > 0.0 {
            Exp::new(rate_hz).ok()
        } else {
            None
        };
        let next_start = match &inter_arrival {
            Some(exp) => t0 + exp.sample(&mut rng),
            None => f64::INFINITY,
        };
        Self {
            inter_arrival,
            mean_s,
            ramp_s,
            rng,
            pending: VecDeque::new(),
            next_start,
        }
    }

    /// Generates every pause starting at or before `t`.
    pub(super) fn extend_to(&mut self, t: f64) {
        let Some(exp) = self.inter_arrival else {
            return;
        };
        while self.next_start <= t {
            let u: f64 = self.rng.random();
            let end = self.next_start + self.mean_s * (0.5 + u);
            self.pending.push_back((self.next_start, end));
            self.next_start = end + exp.sample(&mut self.rng);
        }
    }

    /// Forgets pauses whose re-grab ramp ended before `t` (no later query can see them).
    pub(super) fn forget_before(&mut self, t: f64) {
        while let Some(&(_, end)) = self.pending.front() {
            if end + self.ramp_s < t {
                self.pending.pop_front();
            } else {
                break;
            }
        }
    }

    /// Stick gain at `t` (call [`Self::extend_to`] first): it ramps linearly to 0 over
    /// `ramp_s` after a release and back to 1 over `ramp_s` after the re-grab; the lower of
    /// overlapping ramps wins.
    pub(super) fn gain(&self, t: f64) -> f64 {
        let mut g: f64 = 1.0;
        for &(start, end) in &self.pending {
            if t < start {
                break;
            }
            let release = (1.0 - (t - start) / self.ramp_s).clamp(0.0, 1.0);
            let regrab = ((t - end) / self.ramp_s).clamp(0.0, 1.0);
            g = g.min(release.max(regrab));
        }
        g
    }
}
