//! The simulator: advances the operator tick by tick and answers samples between ticks.
//!
//! State at tick `k` (time `t_k = t_0 + k Δt`): the intention (segment, `θ` with `s` zeroed at
//! `t_k`, intended position), the tremor at ticks `k` and `k + 1`, the drift walks, the command
//! `h_k`, the direct-control position `x_DC(t_k)` and the operator's recent centre estimates
//! (for the lagged steering). Two clocks drive the intention: the schedule runs on `t − lag`
//! (segment `i` is meant from `t_i + lag` on), and the motion along the model advances by
//! `dτ = g(t) dt`, so a pause stops the pattern where it is and it resumes from there (the
//! direct-control position then stays with the intended one). A tick commit:
//!
//! 1. advances the intention by `∫ g dt` over the tick (trapezoid), crossing scheduled
//!    switches at their exact times (by `model::propagate` and `model::evaluate_path`);
//! 2. steps the drift walks and rescales the amplitude and frequency parameters;
//! 3. lets the operator steer, seeing the centre estimate of `lag` ago (at least one tick ago);
//! 4. steps the tremor, forms `h_{k+1}`, and integrates `x_DC` by the trapezoid rule.
//!
//! A sample at `t ∈ [t_k, t_{k+1})` is a pure function of the state at tick `k` and `t`, which
//! makes samples independent of the call pattern.

use std::collections::VecDeque;
use std::f64::consts::{PI, SQRT_2, TAU};

use rand::Rng;

use super::noise::{
    stream_rng, BoundedWalk, Ou2, PauseSchedule, STREAM_AMPLITUDE_DRIFT, STREAM_BIAS,
    STREAM_FREQUENCY_DRIFT, STREAM_PAUSES, STREAM_TREMOR,
};
use super::steering::steer;
use super::{OperatorScript, PathStart, MAX_SESSION_S, PAUSE_RAMP_S, TICK_S};
use control_core::error::{finite, in_range, CoreError, CoreResult};
use control_core::model::{self, PathEval, ALPHA, PHI0, PHI1, RHO, V0};
use control_core::skill::{Skill, SkillPattern};

/// What the simulated operator does at one time, with the ground truth behind it.
#[derive(Clone, Debug)]
pub struct OperatorSample {
    /// The time asked for (s).
    pub t: f64,
    /// The joystick command (m/s): noisy, lagged, paused, saturated.
    pub h: [f64; 2],
    /// The noiseless command the operator means now (m/s): `model::command(skill, theta, 0)`.
    /// Lag and drift are part of the intention; tremor, bias, pauses and saturation are not
    /// (while pausing, it is the command the operator will resume with).
    pub intended: [f64; 2],
    /// The skill meant now (the scheduled one at `t − lag`).
    pub skill: Skill,
    /// Index of the script segment meant now.
    pub segment: usize,
    /// `θ` meant now, canonical, with `s` zeroed at `t` (the estimator's convention at `t_c`).
    pub theta: Vec<f64>,
    /// Whether the stick is (partly) released.
    pub pausing: bool,
    /// Where the commanded point is if the robot follows `h` directly from the script's start
    /// (m): `∫ h dt` by the trapezoid rule on the internal grid.
    pub dc_position: [f64; 2],
    /// The noiseless direct-control position, `∫ g · intended dt` from the start (m): where the
    /// robot would be without tremor, bias and saturation.
    pub intended_position: [f64; 2],
    /// The underlying path's point `U = intended_position − σ e(ψ)` (m). It jumps at a
    /// switch by the change of the pattern offset; the commanded positions never jump.
    pub path_position: [f64; 2],
}

/// Per-segment constants.
#[derive(Clone, Debug)]
struct SegmentPlan {
    start: f64,
    skill: Skill,
    /// The script's `θ`, canonical.
    base: Vec<f64>,
    path: PathStart,
    /// Index in `θ` of the amplitude parameter (named `A` or `r`), if any.
    amplitude: Option<usize>,
    /// Index in `θ` of the frequency parameter (named `f`), if any.
    frequency: Option<usize>,
    /// Index in `θ` of the phase parameter (named `beta`), if any.
    phase: Option<usize>,
}

impl SegmentPlan {
    fn new(seg: &super::Segment) -> Self {
        let mut base = seg.theta.clone();
        model::canonicalize(seg.skill.as_ref(), &mut base);
        let names = seg.skill.param_names();
        let find = |wanted: &[&str]| {
            names
                .iter()
                .position(|n| wanted.contains(n))
                .map(|j| RHO + j)
        };
        Self {
            start: seg.start_s,
            skill: seg.skill.clone(),
            base,
            path: seg.path,
            amplitude: find(&["A", "r"]),
            frequency: find(&["f"]),
            phase: find(&["beta"]),
        }
    }

    /// Rescales amplitude and frequency from drift `from` to drift `to` (relative factors
    /// `1 + d`). A ratio rather than a reset keeps any sign the skill's canonical form chose.
    fn redrift(&self, theta: &mut [f64], from: [f64; 2], to: [f64; 2]) {
        if let Some(i) = self.amplitude {
            theta[i] *= (1.0 + to[0]) / (1.0 + from[0]);
        }
        if let Some(i) = self.frequency {
            theta[i] *= (1.0 + to[1]) / (1.0 + from[1]);
        }
    }

    fn pattern_amplitude(&self, theta: &[f64]) -> f64 {
        self.amplitude.map_or(0.0, |i| theta[i].abs())
    }
}

/// The pattern's offset from the underlying path at `s = 0`, `σ(0) e(α_c + ω(0))`.
fn pattern_offset(skill: &dyn SkillPattern, theta: &[f64]) -> [f64; 2] {
    let jet = skill.eval(0.0, &theta[RHO..]);
    let (sin_psi, cos_psi) = (theta[ALPHA] + jet.omega[0]).sin_cos();
    [jet.sigma[0] * cos_psi, jet.sigma[0] * sin_psi]
}

/// Candidate phases tried when a switch keeps the underlying path's point (1° apart).
const PHASE_CANDIDATES: usize = 360;

/// The phase `theta[phase]` in `[−π, π)` whose pattern offset is closest to `target` (the
/// first of equals, so the choice is deterministic).
fn closest_phase(
    skill: &dyn SkillPattern,
    theta: &mut [f64],
    phase: usize,
    target: [f64; 2],
) -> f64 {
    let mut best = (f64::INFINITY, theta[phase]);
    for i in 0..PHASE_CANDIDATES {
        let beta = -PI + TAU * i as f64 / PHASE_CANDIDATES as f64;
        theta[phase] = beta;
        let o = pattern_offset(skill, theta);
        let miss = (o[0] - target[0]).powi(2) + (o[1] - target[1]).powi(2);
        if miss < best.0 {
            best = (miss, beta);
        }
    }
    best.1
}

/// The intention at one time `t`, with `s` zeroed there.
#[derive(Clone, Debug)]
struct Intent {
    seg: usize,
    t: f64,
    theta: Vec<f64>,
    position: [f64; 2],
    /// The script's own curvature `κ_script = kappa + phi1 · script_s`, `script_s` the path
    /// length since it was anchored.
    kappa: f64,
    phi1: f64,
    script_s: f64,
    /// Drift factors (minus one) applied to `theta`.
    drift: [f64; 2],
    /// Last steering turn direction.
    turn_sign: f64,
}

impl Intent {
    fn script_curvature(&self) -> (f64, f64) {
        (self.kappa + self.phi1 * self.script_s, self.phi1)
    }
}

/// A seeded, deterministic simulated operator. See the module docs of `operator_model`.
#[derive(Clone, Debug)]
pub struct SimOperator {
    script: OperatorScript,
    plans: Vec<SegmentPlan>,
    t0: f64,
    lag: f64,
    bias: [f64; 2],
    /// How many ticks ago the steering looks (at least one).
    sight_ticks: usize,
    k: u64,
    intent: Intent,
    tremor: Ou2,
    amplitude_drift: BoundedWalk,
    frequency_drift: BoundedWalk,
    pauses: PauseSchedule,
    h: [f64; 2],
    dc: [f64; 2],
    /// Centre estimates `c_j = x_DC(t_j) − σ e(ψ)` (the intention's pattern offset at `t_j`)
    /// of the last `sight_ticks` ticks.
    seen: VecDeque<[f64; 2]>,
    scratch: PathEval,
    last_t: f64,
    calls: usize,
}

impl SimOperator {
    /// Validates the script and sets the operator up at its session start.
    pub fn new(script: OperatorScript) -> CoreResult<Self> {
        script.validate()?;
        let profile = script.profile;
        let seed = script.seed;
        let plans: Vec<SegmentPlan> = script.segments.iter().map(SegmentPlan::new).collect();
        let t0 = script.session_start();
        let lag = profile.lag_s;

        let mut bias_rng = stream_rng(seed, STREAM_BIAS);
        let bias_angle = TAU * bias_rng.random::<f64>();
        let bias = [
            profile.bias_mps * bias_angle.cos(),
            profile.bias_mps * bias_angle.sin(),
        ];
        let tremor = Ou2::new(
            profile.tremor_rms_mps / SQRT_2,
            profile.tremor_corr_s,
            TICK_S,
            stream_rng(seed, STREAM_TREMOR),
        );
        let walk = |bound, stream| {
            BoundedWalk::new(
                bound,
                profile.drift_time_s,
                TICK_S,
                stream_rng(seed, stream),
            )
        };
        let amplitude_drift = walk(profile.amplitude_drift, STREAM_AMPLITUDE_DRIFT);
        let frequency_drift = walk(profile.frequency_drift, STREAM_FREQUENCY_DRIFT);
        let pauses = PauseSchedule::new(
            profile.pause_rate_hz,
            profile.pause_mean_s,
            PAUSE_RAMP_S,
            t0,
            stream_rng(seed, STREAM_PAUSES),
        );

        // The first segment extends back over the lag: at t_0 the operator is `lag` before the
        // segment's `s = 0`, and the intended point is at the start.
        let first = &plans[0];
        let intent = Intent {
            seg: 0,
            t: t0,
            theta: model::propagate(first.skill.as_ref(), &first.base, -lag),
            position: script.start,
            kappa: first.base[PHI0],
            phi1: first.base[PHI1],
            script_s: -lag * first.base[V0],
            drift: [0.0; 2],
            turn_sign: 0.0,
        };
        let sight_ticks = ((lag / TICK_S).round() as usize).max(1);
        let mut op = Self {
            plans,
            t0,
            lag,
            bias,
            sight_ticks,
            k: 0,
            intent,
            tremor,
            amplitude_drift,
            frequency_drift,
            pauses,
            h: [0.0; 2],
            dc: script.start,
            seen: VecDeque::with_capacity(sight_ticks + 1),
            scratch: PathEval::default(),
            last_t: t0,
            calls: 0,
            script,
        };
        let start_position = op.script.start;
        let mut intent = op.intent.clone();
        let seen_centre = op.centre_estimate(&intent, start_position);
        op.steer(&mut intent, seen_centre);
        op.pauses.extend_to(t0);
        let gain = op.pauses.gain(t0);
        let (_, h) = op.command(&intent, op.tremor.at(0.0), gain);
        op.h = h;
        op.seen
            .push_back(op.centre_estimate(&intent, start_position));
        op.intent = intent;
        Ok(op)
    }

    /// The script this operator follows.
    pub fn script(&self) -> &OperatorScript {
        &self.script
    }

    /// The constant bias drawn for this seed (m/s).
    pub fn bias(&self) -> [f64; 2] {
        self.bias
    }

    /// Real times at which the commands switch skill: each later segment's start plus the lag.
    pub fn command_switch_times(&self) -> Vec<f64> {
        self.plans[1..].iter().map(|p| p.start + self.lag).collect()
    }

    /// The operator at time `t` (s): `t` finite, in `[t_0, t_0 + MAX_SESSION_S]`, and not before
    /// the previous call's time (repeating it is fine and returns the same sample).
    pub fn sample(&mut self, t: f64) -> CoreResult<OperatorSample> {
        finite("operator sample time", t)?;
        in_range("operator sample time", t, self.t0, self.t0 + MAX_SESSION_S)?;
        if t < self.last_t {
            return Err(CoreError::NotIncreasing {
                what: "operator sample times",
                index: self.calls,
            });
        }
        self.last_t = t;
        self.calls += 1;
        while self.tick_time(self.k + 1) <= t {
            self.commit_next_tick();
        }
        let since_tick = t - self.tick_time(self.k);
        let frac = (since_tick / TICK_S).clamp(0.0, 1.0);
        self.pauses.extend_to(t);
        let intent = self.advance(self.intent.clone(), t);
        let gain = self.pauses.gain(t);
        let (intended, h) = self.command(&intent, self.tremor.at(frac), gain);
        let dc_position = [
            self.dc[0] + 0.5 * since_tick * (self.h[0] + h[0]),
            self.dc[1] + 0.5 * since_tick * (self.h[1] + h[1]),
        ];
        let plan = &self.plans[intent.seg];
        let offset = pattern_offset(plan.skill.as_ref(), &intent.theta);
        Ok(OperatorSample {
            t,
            h,
            intended,
            skill: plan.skill.clone(),
            segment: intent.seg,
            pausing: gain < 1.0,
            dc_position,
            intended_position: intent.position,
            path_position: [
                intent.position[0] - offset[0],
                intent.position[1] - offset[1],
            ],
            theta: intent.theta,
        })
    }

    fn tick_time(&self, k: u64) -> f64 {
        self.t0 + k as f64 * TICK_S
    }

    /// Motion along the model between times `a <= b`: `∫ g dt` by the trapezoid rule.
    fn motion(&self, a: f64, b: f64) -> f64 {
        0.5 * (self.pauses.gain(a) + self.pauses.gain(b)) * (b - a)
    }

    /// The intention moved to time `t` within its segment (pauses already generated to `t`).
    fn moved(&mut self, mut it: Intent, t: f64) -> Intent {
        let dtau = self.motion(it.t, t);
        it.t = t;
        if dtau == 0.0 {
            return it;
        }
        let skill = self.plans[it.seg].skill.clone();
        model::evaluate_path(
            skill.as_ref(),
            &it.theta,
            it.position,
            &[dtau],
            false,
            &mut self.scratch,
        );
        it.position = self.scratch.x[0];
        it.script_s += it.theta[V0] * dtau;
        it.theta = model::propagate(skill.as_ref(), &it.theta, dtau);
        it
    }

    /// The intention switched to segment `seg` at its own time.
    fn switched(&self, old: Intent, seg: usize) -> Intent {
        let plan = &self.plans[seg];
        let mut theta = plan.base.clone();
        let (kappa, phi1) = match plan.path {
            PathStart::Continue | PathStart::ContinueHeading => {
                theta[ALPHA] = old.theta[ALPHA];
                theta[PHI0] = old.theta[PHI0];
                theta[PHI1] = old.theta[PHI1];
                old.script_curvature()
            }
            PathStart::Given => (plan.base[PHI0], plan.base[PHI1]),
        };
        plan.redrift(&mut theta, [0.0; 2], old.drift);
        if let (PathStart::Continue, Some(phase)) = (plan.path, plan.phase) {
            let old_offset = pattern_offset(self.plans[old.seg].skill.as_ref(), &old.theta);
            theta[phase] = closest_phase(plan.skill.as_ref(), &mut theta, phase, old_offset);
        }
        model::canonicalize(plan.skill.as_ref(), &mut theta);
        Intent {
            seg,
            t: old.t,
            theta,
            position: old.position,
            kappa,
            phi1,
            script_s: 0.0,
            drift: old.drift,
            turn_sign: old.turn_sign,
        }
    }

    /// The intention advanced to time `t`, switching segments at their scheduled times plus the
    /// lag.
    fn advance(&mut self, mut it: Intent, t: f64) -> Intent {
        while let Some(switch_t) = self.plans.get(it.seg + 1).map(|p| p.start + self.lag) {
            if switch_t > t {
                break;
            }
            let next = it.seg + 1;
            it = self.moved(it, switch_t);
            it = self.switched(it, next);
        }
        self.moved(it, t)
    }

    /// The operator's estimate of the path centre from the commanded point `x_dc`.
    fn centre_estimate(&self, it: &Intent, x_dc: [f64; 2]) -> [f64; 2] {
        let offset = pattern_offset(self.plans[it.seg].skill.as_ref(), &it.theta);
        [x_dc[0] - offset[0], x_dc[1] - offset[1]]
    }

    /// Applies the steering rule (if the script has a region) to the intention at a tick.
    fn steer(&self, it: &mut Intent, seen_centre: [f64; 2]) {
        let Some(region) = &self.script.steering else {
            return;
        };
        let plan = &self.plans[it.seg];
        let s = steer(
            region,
            seen_centre,
            it.theta[ALPHA],
            plan.pattern_amplitude(&it.theta),
            it.script_curvature(),
            it.turn_sign,
        );
        it.theta[PHI0] = s.phi0;
        it.theta[PHI1] = s.phi1;
        it.turn_sign = s.turn_sign;
    }

    /// The intended command and the joystick's output for an intention, tremor and gain.
    fn command(&self, it: &Intent, tremor: [f64; 2], gain: f64) -> ([f64; 2], [f64; 2]) {
        let skill = self.plans[it.seg].skill.as_ref();
        let intended = model::command(skill, &it.theta, 0.0);
        let v_max = self.script.profile.max_speed_mps;
        let mut h = [0.0; 2];
        for d in 0..2 {
            h[d] = gain * (intended[d] + self.bias[d] + tremor[d]);
            if v_max > 0.0 {
                h[d] = h[d].clamp(-v_max, v_max);
            }
        }
        (intended, h)
    }

    fn commit_next_tick(&mut self) {
        let k1 = self.k + 1;
        let t1 = self.tick_time(k1);
        self.pauses.extend_to(t1);
        let mut it = self.advance(self.intent.clone(), t1);

        self.amplitude_drift.step();
        self.frequency_drift.step();
        let drift = [self.amplitude_drift.value(), self.frequency_drift.value()];
        self.plans[it.seg].redrift(&mut it.theta, it.drift, drift);
        it.drift = drift;

        let seen_centre = *self.seen.front().unwrap_or(&self.script.start);
        self.steer(&mut it, seen_centre);

        self.tremor.step();
        let gain = self.pauses.gain(t1);
        let (_, h1) = self.command(&it, self.tremor.at(0.0), gain);
        self.dc = [
            self.dc[0] + 0.5 * TICK_S * (self.h[0] + h1[0]),
            self.dc[1] + 0.5 * TICK_S * (self.h[1] + h1[1]),
        ];
        self.h = h1;
        self.k = k1;
        let centre = self.centre_estimate(&it, self.dc);
        self.seen.push_back(centre);
        while self.seen.len() > self.sight_ticks {
            self.seen.pop_front();
        }
        self.pauses.forget_before(t1);
        self.intent = it;
    }
}
