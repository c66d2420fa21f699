//! Simulated novice operators: an intended skill plus tremor, drift, lag, bias and pauses.
//!
//! The simulated operator produces joystick board velocities `h(t) ∈ ℝ²` (m/s) at whatever
//! increasing times the caller asks for:
//!
//! ```text
//! h(t) = sat_V( g(t) · [ u(t) + b + n(t) ] )
//! u(t) = model::command(S_k, θ(t), 0)          the intended command; segment k is meant from
//!                                              t_k + ℓ on (reaction lag ℓ)
//! θ(t): the segment's θ_k carried along its path by model::propagate at the motion rate
//!       dτ/dt = g(t) (a pause stops the pattern where it is), and every tick
//!       A ← A (1 + d_A) / (1 + d_A⁻),  f ← f (1 + d_f) / (1 + d_f⁻)   d_A, d_f reflected
//!                                              random walks in [−D_A, D_A], [−D_f, D_f]
//!       φ0 ← (1 − w) κ_script + w κ_turn,  φ1 ← (1 − w) φ1_k          steering, see `steering`
//! n(t): 2-D Ornstein–Uhlenbeck "tremor", E‖n‖² = σ_n², E[n(t)·n(t+Δ)] = σ_n² exp(−|Δ|/τ_n)
//! b:    a constant bias of magnitude |b|, direction drawn from the seed
//! g(t) ∈ [0, 1]: 0 while the stick is released (pauses at rate λ, ramps of PAUSE_RAMP_S)
//! sat_V: each axis clamped to ±V, as a two-axis joystick at full deflection (no dead band)
//! ```
//!
//! The first segment extends back over the lag, so that at `t_0 + ℓ` the operator is at its
//! `s = 0`. Because the motion stops with the stick, the noiseless direct-control position
//! `∫ g u dt` stays on the intended path through pauses, and the operator resumes the pattern
//! where they left it.
//!
//! The intended motion is a schedule of [`Segment`]s `{t_k, S_k, θ_k}` in the model's layout
//! `θ = (v0, α_c, φ0, φ1, ρ)` with `s` zeroed at `t_k`; the command is the model's, never
//! re-derived here. At a scheduled switch the underlying path continues
//! ([`PathStart::Continue`]): the new segment takes heading, curvature and curvature rate from
//! the old path at the switch time, and its phase is chosen so that the path's point moves as
//! little as the new pattern allows (the commanded position never jumps, since `h` is a
//! velocity). With a [`SteeringRegion`] the operator keeps to the board: near its edge the
//! underlying heading is turned back towards the centre (the rule is in `steering`). Without
//! one the path runs wherever the script sends it, e.g. straight into a boundary.
//!
//! Noise choice: the tremor is one Ornstein–Uhlenbeck process (an AR(1) on the tick grid),
//! with an RMS and a correlation time. What separates a novice's joystick commands from the
//! model is low-frequency wander of the hand (a few Hz and below); physiological 8–12 Hz
//! tremor is small at the hand, low-passed by the stick's spring and mass, and near the
//! Nyquist rate of 50 Hz sampling, so it is not modelled separately.
//!
//! Contract: pure and deterministic. All randomness comes from `ChaCha8Rng` seeded with the
//! script's seed, one independent stream per process (tremor, drift, pauses, bias), so
//! switching one behaviour off leaves the others' realisations unchanged. Random processes
//! live on a fixed internal grid of [`TICK_S`] from the session start and are interpolated
//! between ticks, so a sample at time `t` depends only on the script and `t`, not on which
//! other times were asked: two operators with the same script give bit-identical samples at
//! the same times, whatever else they were asked in between. Times must not decrease
//! (repeats are fine); bad scripts and times are typed [`CoreError`]s.

mod noise;
mod sim;
mod steering;
#[cfg(test)]
mod tests;

pub use sim::{OperatorSample, SimOperator};

use std::f64::consts::PI;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use control_core::error::{finite, in_range, CoreError, CoreResult};
use control_core::model::{validate_theta, V0};
use control_core::skill::{builtin_skill, Cycloid, Line, Skill, SkillPattern, Wave};

/// Spacing of the internal grid on which the random processes and the steering run (s).
/// Fine against the fastest modelled dynamics (tremor correlation times ≥ 0.05 s, patterns
/// ≤ 2 Hz), coarse enough that an hour of simulated operator costs about half a second
/// (≈ 0.3 µs per tick in release).
pub const TICK_S: f64 = 0.002;
/// Largest admissible reaction lag (s).
pub const MAX_LAG_S: f64 = 2.0;
/// Longest session the simulator will advance to (s after the first segment's start).
pub const MAX_SESSION_S: f64 = 6.0 * 3600.0;
/// Time the stick takes to spring back when released, and to be taken up again (s).
pub const PAUSE_RAMP_S: f64 = 0.1;
/// Default switch time of the paper's IV-B experiment (s).
pub const DEFAULT_SWITCH_S: f64 = 20.0;
/// Speed along the underlying path of the standard scripts (m/s). With the spatial
/// frequencies 5 /m (wave) and 10 /m (cycloid) this gives 0.6 Hz and 1.2 Hz patterns.
pub const STANDARD_V0: f64 = 0.12;
/// Start of the standard scripts on the board (m): right of centre, moving right to left as
/// in the paper's user study.
pub const STANDARD_START: [f64; 2] = [0.2, 0.0];
/// Heading of the standard scripts at their start (rad): towards −x.
pub const STANDARD_HEADING: f64 = PI;

/// How an operator departs from the intended command. Zero disables each behaviour.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoviceProfile {
    /// RMS of the norm of the 2-D tremor vector (m/s); each axis has `1/√2` of it.
    pub tremor_rms_mps: f64,
    /// Correlation time of the tremor (s); must be positive when the tremor is on.
    pub tremor_corr_s: f64,
    /// Bound of the relative amplitude drift (0.15 = ±15 %), applied to a skill parameter
    /// named `A` or `r`.
    pub amplitude_drift: f64,
    /// Bound of the relative frequency drift, applied to a skill parameter named `f`.
    pub frequency_drift: f64,
    /// Time for a drift walk to diffuse across its bound (s): step std `D √(Δt / T)`.
    pub drift_time_s: f64,
    /// Reaction lag (s): the operator acts at `t` on the script's intention at `t − lag`.
    pub lag_s: f64,
    /// Magnitude of the constant bias (m/s); its direction is drawn from the seed.
    pub bias_mps: f64,
    /// Rate of pauses (stick released), per second of commanding.
    pub pause_rate_hz: f64,
    /// Mean pause duration (s); durations are uniform in `[0.5, 1.5] ×` this.
    pub pause_mean_s: f64,
    /// Per-axis joystick saturation (m/s); zero disables it.
    pub max_speed_mps: f64,
}

impl NoviceProfile {
    /// No departure at all: `h` is the intended command (no saturation either).
    pub fn clean() -> Self {
        Self {
            tremor_rms_mps: 0.0,
            tremor_corr_s: 0.0,
            amplitude_drift: 0.0,
            frequency_drift: 0.0,
            drift_time_s: 0.0,
            lag_s: 0.0,
            bias_mps: 0.0,
            pause_rate_hz: 0.0,
            pause_mean_s: 0.0,
            max_speed_mps: 0.0,
        }
    }

    /// A practised operator: about 2 mm/s of fast jitter, ±2 % drift, 0.15 s lag, 1 mm/s bias,
    /// no pauses.
    pub fn expert() -> Self {
        Self {
            tremor_rms_mps: 0.002,
            tremor_corr_s: 0.05,
            amplitude_drift: 0.02,
            frequency_drift: 0.02,
            drift_time_s: 20.0,
            lag_s: 0.15,
            bias_mps: 0.001,
            pause_rate_hz: 0.0,
            pause_mean_s: 0.0,
            max_speed_mps: 0.6,
        }
    }

    /// A typical novice: tremor about 10 % of the RMS command of the standard wave (15 mm/s,
    /// 0.15 s), ±15 % amplitude and ±10 % frequency drift over ~10 s, a 0.25 s visuomotor
    /// reaction time, 5 mm/s bias, a pause of ~0.8 s every ~30 s.
    pub fn novice() -> Self {
        Self {
            tremor_rms_mps: 0.015,
            tremor_corr_s: 0.15,
            amplitude_drift: 0.15,
            frequency_drift: 0.10,
            drift_time_s: 10.0,
            lag_s: 0.25,
            bias_mps: 0.005,
            pause_rate_hz: 1.0 / 30.0,
            pause_mean_s: 0.8,
            max_speed_mps: 0.6,
        }
    }

    /// A struggling operator: tremor about 25 % of the command (35 mm/s, 0.25 s), ±30 % / ±20 %
    /// drift over ~6 s, 0.4 s lag, 12 mm/s bias, a pause of ~1.5 s every ~10 s.
    pub fn poor() -> Self {
        Self {
            tremor_rms_mps: 0.035,
            tremor_corr_s: 0.25,
            amplitude_drift: 0.30,
            frequency_drift: 0.20,
            drift_time_s: 6.0,
            lag_s: 0.4,
            bias_mps: 0.012,
            pause_rate_hz: 0.1,
            pause_mean_s: 1.5,
            max_speed_mps: 0.6,
        }
    }

    /// Checks every field's range (and the ones that must be positive when their behaviour
    /// is on).
    pub fn validate(&self) -> CoreResult<()> {
        in_range("tremor_rms_mps", self.tremor_rms_mps, 0.0, 1.0)?;
        in_range("tremor_corr_s", self.tremor_corr_s, 0.0, 10.0)?;
        if self.tremor_rms_mps > 0.0 {
            in_range("tremor_corr_s", self.tremor_corr_s, 1e-4, 10.0)?;
        }
        in_range("amplitude_drift", self.amplitude_drift, 0.0, 0.9)?;
        in_range("frequency_drift", self.frequency_drift, 0.0, 0.9)?;
        in_range("drift_time_s", self.drift_time_s, 0.0, 1e4)?;
        if self.amplitude_drift > 0.0 || self.frequency_drift > 0.0 {
            in_range("drift_time_s", self.drift_time_s, 0.1, 1e4)?;
        }
        in_range("lag_s", self.lag_s, 0.0, MAX_LAG_S)?;
        in_range("bias_mps", self.bias_mps, 0.0, 1.0)?;
        in_range("pause_rate_hz", self.pause_rate_hz, 0.0, 10.0)?;
        in_range("pause_mean_s", self.pause_mean_s, 0.0, 600.0)?;
        if self.pause_rate_hz > 0.0 {
            in_range("pause_mean_s", self.pause_mean_s, 0.01, 600.0)?;
        }
        in_range("max_speed_mps", self.max_speed_mps, 0.0, 10.0)?;
        Ok(())
    }
}

/// The board region the operator keeps to, and how hard they steer (see `steering`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SteeringRegion {
    /// Lower corner (m).
    pub min: [f64; 2],
    /// Upper corner (m).
    pub max: [f64; 2],
    /// Depth of the band inside the edge (less the pattern's amplitude) over which steering
    /// fades in (m).
    pub band_m: f64,
    /// Curvature of the underlying path when steering fully (1/m).
    pub max_curvature: f64,
    /// How far ahead along the underlying heading the operator looks for the edge (m).
    pub look_ahead_m: f64,
}

impl SteeringRegion {
    /// A region with the default steering: a 0.1 m band, turns of radius 1/15 m, a 0.25 m look
    /// ahead (about two seconds at the standard speed).
    ///
    /// Why these: on the standard board the path centre has 0.3 m of height left once a
    /// 0.05 m pattern is kept on the board, and a reversal must fit in it with room for the
    /// operator's wander, so the turn radius is 6.7 cm (`σκ ≤ 0.75` for the standard wave, so
    /// the weave never cusps) and the turn starts early (look-ahead). Tuned on the presets and
    /// the standard scripts over 12 seeds × 120 s: the direct-control point stays at least
    /// 6 cm (expert) and 1 cm (novice) inside the board; `poor` overshoots by up to ~4 cm.
    pub fn new(min: [f64; 2], max: [f64; 2]) -> Self {
        Self {
            min,
            max,
            band_m: 0.1,
            max_curvature: 15.0,
            look_ahead_m: 0.25,
        }
    }

    /// The project's standard board: 0.6 m × 0.4 m centred on the board origin.
    pub fn standard_board() -> Self {
        Self::new([-0.3, -0.2], [0.3, 0.2])
    }

    /// Checks that the region is finite with positive size and the steering gains are sane.
    pub fn validate(&self) -> CoreResult<()> {
        for d in 0..2 {
            finite("steering region corner", self.min[d])?;
            finite("steering region corner", self.max[d])?;
            if self.max[d] <= self.min[d] {
                return Err(CoreError::InvalidConfig(format!(
                    "steering region has non-positive size {} m along axis {d}",
                    self.max[d] - self.min[d]
                )));
            }
        }
        in_range("steering band_m", self.band_m, 1e-3, 10.0)?;
        in_range("steering max_curvature", self.max_curvature, 1e-3, 100.0)?;
        in_range("steering look_ahead_m", self.look_ahead_m, 0.0, 10.0)?;
        Ok(())
    }
}

/// Where a segment's underlying path starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PathStart {
    /// Continue the previous segment's underlying path: `α_c`, `φ0`, `φ1` of the segment's `θ`
    /// are ignored and taken from the old path at the switch time, and the phase parameter
    /// (named `beta`, if the skill has one) is chosen so that the underlying path's point
    /// moves as little as the new pattern allows (the scripted phase is ignored). This is an
    /// operator who keeps their line and starts the new pattern from where the hand is.
    Continue,
    /// Like [`PathStart::Continue`] for `α_c`, `φ0`, `φ1`, but with the scripted phase: the
    /// underlying path's point jumps by the change of the pattern offset.
    ContinueHeading,
    /// Use `α_c`, `φ0`, `φ1` and the phase as scripted (the heading may jump).
    Given,
}

/// One piece of the intended motion: from `start_s` on, the operator means skill `skill` with
/// parameters `theta` (model layout, `s` zeroed at `start_s`).
#[derive(Clone, Debug)]
pub struct Segment {
    /// Script time at which this segment begins (s).
    pub start_s: f64,
    /// The skill meant.
    pub skill: Skill,
    /// `θ = (v0, α_c, φ0, φ1, ρ)` at `start_s`.
    pub theta: Vec<f64>,
    /// Whether the underlying path continues from the previous segment.
    pub path: PathStart,
}

impl Segment {
    /// A segment that continues the previous path.
    pub fn new(start_s: f64, skill: Skill, theta: Vec<f64>) -> Self {
        Self {
            start_s,
            skill,
            theta,
            path: PathStart::Continue,
        }
    }

    /// A segment whose heading and curvature are as scripted.
    pub fn given(start_s: f64, skill: Skill, theta: Vec<f64>) -> Self {
        Self {
            path: PathStart::Given,
            ..Self::new(start_s, skill, theta)
        }
    }

    /// A segment of the built-in or demonstration skill named `name` (`Unknown` if there is
    /// none).
    pub fn named(start_s: f64, name: &str, theta: Vec<f64>, path: PathStart) -> CoreResult<Self> {
        Ok(Self {
            start_s,
            skill: named_skill(name)?,
            theta,
            path,
        })
    }
}

/// The built-in or demonstration skill named `name` (`Unknown` if there is none).
pub fn named_skill(name: &str) -> CoreResult<Skill> {
    builtin_skill(name)
        .or_else(|| crate::demonstrations::demonstration_skill(name))
        .ok_or_else(|| CoreError::Unknown {
            kind: "skill",
            name: name.to_string(),
        })
}

/// Everything that determines a simulated operator.
#[derive(Clone, Debug)]
pub struct OperatorScript {
    /// The intended motion, by increasing start time; the first start is the session start.
    pub segments: Vec<Segment>,
    /// How the operator departs from it.
    pub profile: NoviceProfile,
    /// Seed of all randomness.
    pub seed: u64,
    /// Board position of the commanded point at the session start (m).
    pub start: [f64; 2],
    /// The region the operator keeps to, if any.
    pub steering: Option<SteeringRegion>,
}

impl OperatorScript {
    /// Checks the script: at least one segment, strictly increasing finite start times, each
    /// `θ` of its skill's length, finite, with `0 <= v0 <= 1` m/s; a valid profile, start
    /// and steering region.
    pub fn validate(&self) -> CoreResult<()> {
        if self.segments.is_empty() {
            return Err(CoreError::TooFewSamples {
                what: "operator script segments",
                got: 0,
                need: 1,
            });
        }
        for (i, seg) in self.segments.iter().enumerate() {
            finite("segment start time", seg.start_s)?;
            if i > 0 && seg.start_s <= self.segments[i - 1].start_s {
                return Err(CoreError::NotIncreasing {
                    what: "segment start times",
                    index: i,
                });
            }
            validate_theta(seg.skill.as_ref(), &seg.theta)?;
            in_range("segment v0", seg.theta[V0], 0.0, 1.0)?;
        }
        let last = self.segments.last().map_or(0.0, |s| s.start_s);
        if last - self.segments[0].start_s > MAX_SESSION_S {
            return Err(CoreError::OutOfRange {
                what: "segment start time",
                value: last,
                min: self.segments[0].start_s,
                max: self.segments[0].start_s + MAX_SESSION_S,
            });
        }
        self.profile.validate()?;
        finite("operator start position", self.start[0])?;
        finite("operator start position", self.start[1])?;
        if let Some(region) = &self.steering {
            region.validate()?;
        }
        Ok(())
    }

    /// Time of the session start: the first segment's start (s).
    pub fn session_start(&self) -> f64 {
        self.segments.first().map_or(0.0, |s| s.start_s)
    }

    /// The standard `θ` of a skill at heading `heading`, straight underlying path at
    /// [`STANDARD_V0`]: wave `(A, f, β) = (0.05 m, 5 /m, 2)` and cycloid `(0.05 m, 10 /m, 2)`
    /// as in the authors' example code; other skills get their `scales()` as `ρ`.
    pub fn standard_theta(skill: &dyn SkillPattern, heading: f64) -> Vec<f64> {
        let mut theta = vec![STANDARD_V0, heading, 0.0, 0.0];
        match skill.name() {
            "line" => {}
            "wave" => theta.extend_from_slice(&[0.05, 5.0, 2.0]),
            "cycloid" => theta.extend_from_slice(&[0.05, 10.0, 2.0]),
            _ => theta.extend_from_slice(skill.scales()),
        }
        theta
    }

    /// One skill for the whole session, from [`STANDARD_START`] heading [`STANDARD_HEADING`],
    /// kept to [`SteeringRegion::standard_board`].
    pub fn single(skill: Skill, seed: u64, profile: NoviceProfile) -> Self {
        let theta = Self::standard_theta(skill.as_ref(), STANDARD_HEADING);
        Self {
            segments: vec![Segment::given(0.0, skill, theta)],
            profile,
            seed,
            start: STANDARD_START,
            steering: Some(SteeringRegion::standard_board()),
        }
    }

    /// The paper's IV-B: the standard wave from 0 s, then the standard cycloid from
    /// `switch_at_s` (default [`DEFAULT_SWITCH_S`]) continuing the same underlying path, kept to
    /// the standard board.
    pub fn wave_then_cycloid(switch_at_s: f64, seed: u64, profile: NoviceProfile) -> Self {
        let wave: Skill = Arc::new(Wave);
        let cycloid: Skill = Arc::new(Cycloid);
        let mut script = Self::single(wave, seed, profile);
        let theta = Self::standard_theta(&Cycloid, STANDARD_HEADING);
        script
            .segments
            .push(Segment::new(switch_at_s, cycloid, theta));
        script
    }

    /// The standard line skill heading straight at the board's left edge with no steering:
    /// the path of a constraint experiment (IV-C). Any other skill works the same way with
    /// `single(..).with_steering(None)`.
    pub fn straight_line(seed: u64, profile: NoviceProfile) -> Self {
        Self::single(Arc::new(Line), seed, profile).with_steering(None)
    }

    /// The same script with another steering region (or none).
    pub fn with_steering(mut self, steering: Option<SteeringRegion>) -> Self {
        self.steering = steering;
        self
    }
}
