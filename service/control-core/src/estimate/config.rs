//! Settings of skill estimation, with validation.

use crate::error::{CoreError, CoreResult};
use crate::lsq::LsqSettings;
use crate::model::PathBounds;

/// Regulariser weights: cost (m²/s, like the data term) of a change by one typical scale.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegularizationWeights {
    /// On `v0` (scale 0.05 m/s).
    pub v0: f64,
    /// On `α_c` (scale 0.5 rad); irrelevant while the heading is tied.
    pub alpha: f64,
    /// On `φ0` (scale 5 1/m).
    pub phi0: f64,
    /// On `φ1` (scale 50 1/m²).
    pub phi1: f64,
    /// On every skill parameter (scales from [`SkillPattern::scales`]).
    pub rho: f64,
}

impl Default for RegularizationWeights {
    fn default() -> Self {
        Self {
            v0: 1e-4,
            alpha: 1e-4,
            phi0: 1e-4,
            phi1: 1e-4,
            rho: 1e-4,
        }
    }
}

/// When a warm start also runs the cold search (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RestartPolicy {
    /// Search when the mean squared residual exceeds this multiple of the previous cycle's.
    pub worsening_ratio: f64,
    /// Search when the fit leaves more than this fraction of the window's energy unexplained…
    pub poor_fit: f64,
    /// … but at most once every this many cycles.
    pub interval: usize,
    /// A searched fit replaces the warm one when it lowers the data cost by this fraction.
    pub improvement: f64,
    /// Residual RMS (m/s) below which a fit counts as perfect (floors the worsening test).
    pub noise_floor: f64,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self {
            worsening_ratio: 4.0,
            poor_fit: 0.05,
            interval: 10,
            improvement: 0.1,
            noise_floor: 0.005,
        }
    }
}

/// Settings of a [`SkillEstimator`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EstimatorConfig {
    /// Window length `t_w` (s): older samples are ignored.
    pub window: f64,
    /// Rate (Hz) of the grid the window is averaged onto before fitting ([`super::grid`]): a
    /// faster stream costs no more than one at this rate. Default 50 Hz, the operators' usual
    /// rate, which leaves such a stream as it is and passes the fastest patterns (3 Hz).
    pub grid_hz: f64,
    /// Fewest samples a window must hold (on the grid).
    pub min_samples: usize,
    /// Shortest time span a window must cover (s).
    pub min_span: f64,
    /// Largest plausible joystick speed (m/s); faster samples are rejected as garbage.
    pub max_speed: f64,
    /// `W_R`.
    pub regularization: RegularizationWeights,
    /// Recency time constant `τ_r` (s) of the data weights, or `None` for the paper's uniform
    /// weighting. Default 0.4 s: with uniform weights a 1.5 s window needs ~0.7 s of a new
    /// skill before its fit wins, and the switch is recognised ~1.5 s late; with 0.4 s it is
    /// recognised in 0.4–1.1 s, with no more wrong choices on steady noisy streams.
    pub recency: Option<f64>,
    /// Solver settings (cold searches run to `lsq.max_iterations`).
    pub lsq: LsqSettings,
    /// Iteration budget of a warm start. Consecutive windows differ by a sample, so a few steps
    /// from `θ̄` suffice; a fit that needs more (a skill that does not match the data) keeps
    /// improving over the following cycles instead of stalling this one.
    pub warm_iterations: usize,
    /// Iteration budget of each start of a cold search before only the best one is finished.
    pub screen_iterations: usize,
    /// Bounds of `v0, φ0, φ1`. Default `|φ0| ≤ 20` 1/m, `|φ1| ≤ 200` 1/m² (tighter than
    /// [`PathBounds::default`]). The curvature must cover the operators' turns: on a board of
    /// a few decimetres a U-turn with a 1.5–6 cm pattern needs 4–20 1/m (radius 5–25 cm; at
    /// 20 1/m a 4.5 cm pattern has `σκ = 0.9`, where a wave starts to cusp), and a turn builds
    /// up its curvature within about 10 cm of path (`φ1 = 10 φ0` per metre). With the earlier
    /// 5 / 50 the line could not follow a turn and the patterns absorbed it: on the population
    /// benchmark (72 operators) identification was 88.9 % (85.4 % in turns) with 8.5 false
    /// switches per minute, against 91.2 % (89.1 %) and 4.0 with 20 / 200. A path allowed to curl
    /// as tightly as the pattern itself (the default 25 / 250 of the model) lets a wave mimic a
    /// loop over one window.
    pub path_bounds: PathBounds,
    /// Temporal frequency range (Hz) searched for cold-start seeds.
    pub frequency_range: (f64, f64),
    /// Periodogram peaks used as seeds.
    pub n_frequencies: usize,
    /// Seeds polished by LM in a cold search (the best by initial cost).
    pub max_starts: usize,
    /// Cold searches a cycle may run over all skills ([`super::estimate_all`]): the others wait
    /// their turn on their warm fits, so that no cycle carries several; 0 (the default): every
    /// skill that wants one. A budget below the number of skills biases identification towards
    /// the skills searched first while the others wait on stale warm fits (measured on the demo:
    /// a budget of 1 chose `line` for 11 cycles after a pause, where no budget chose none), so
    /// it suits inline searching on a slow machine, not the background default.
    pub searches_per_cycle: usize,
    /// Whether cold searches run on their own thread, answered the next cycle (deterministic:
    /// that cycle waits for the answer), rather than inside the cycle. Default true.
    pub background_search: bool,
    /// Warm-start guard.
    pub restart: RestartPolicy,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            window: 1.5,
            grid_hz: 50.0,
            min_samples: 10,
            min_span: 0.3,
            max_speed: 5.0,
            regularization: RegularizationWeights::default(),
            recency: Some(0.4),
            // Loose on purpose: consecutive windows move the optimum by more than these, and the
            // fits feed a comparison of costs, not a parameter readout.
            lsq: LsqSettings {
                gtol: 1e-5,
                xtol: 1e-6,
                ftol: 1e-4,
                ..LsqSettings::default()
            },
            warm_iterations: 3,
            screen_iterations: 8,
            path_bounds: PathBounds {
                phi0: (-20.0, 20.0),
                phi1: (-200.0, 200.0),
                ..PathBounds::default()
            },
            frequency_range: (0.2, 4.0),
            n_frequencies: 3,
            max_starts: 4,
            searches_per_cycle: 0,
            background_search: true,
            restart: RestartPolicy::default(),
        }
    }
}

fn positive(what: &str, v: f64) -> CoreResult<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(CoreError::InvalidConfig(format!(
            "{what} must be positive and finite, got {v}"
        )))
    }
}

fn non_negative(what: &str, v: f64) -> CoreResult<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(CoreError::InvalidConfig(format!(
            "{what} must be non-negative and finite, got {v}"
        )))
    }
}

impl EstimatorConfig {
    /// Checks that the configuration can work.
    pub fn validate(&self) -> CoreResult<()> {
        positive("window", self.window)?;
        positive("min_span", self.min_span)?;
        positive("max_speed", self.max_speed)?;
        if self.min_span > self.window {
            return Err(CoreError::InvalidConfig(
                "min_span exceeds the window length".into(),
            ));
        }
        if self.min_samples < 3 {
            return Err(CoreError::InvalidConfig(
                "min_samples must be at least 3".into(),
            ));
        }
        let r = &self.regularization;
        for (what, v) in [
            ("regularization.v0", r.v0),
            ("regularization.alpha", r.alpha),
            ("regularization.phi0", r.phi0),
            ("regularization.phi1", r.phi1),
            ("regularization.rho", r.rho),
        ] {
            non_negative(what, v)?;
        }
        if let Some(tr) = self.recency {
            positive("recency", tr)?;
        }
        positive("grid_hz", self.grid_hz)?;
        if self.grid_hz * self.min_span < 2.0 {
            return Err(CoreError::InvalidConfig(
                "grid_hz: the grid must put at least two samples into min_span".into(),
            ));
        }
        if self.grid_hz * self.window + 1.0 < self.min_samples as f64 {
            return Err(CoreError::InvalidConfig(
                "grid_hz: the window on the grid holds fewer than min_samples samples".into(),
            ));
        }
        self.lsq.validate()?;
        let pb = &self.path_bounds;
        let v0_ok =
            pb.v0.0.is_finite() && pb.v0.1.is_finite() && 0.0 < pb.v0.0 && pb.v0.0 < pb.v0.1;
        if !v0_ok || pb.phi0.0.is_nan() || pb.phi0.1.is_nan() || pb.phi0.0 > pb.phi0.1 {
            return Err(CoreError::InvalidConfig(
                "path_bounds: need 0 < v0_min < v0_max and phi0_min <= phi0_max".into(),
            ));
        }
        if pb.phi1.0.is_nan() || pb.phi1.1.is_nan() || pb.phi1.0 > pb.phi1.1 {
            return Err(CoreError::InvalidConfig(
                "path_bounds: need phi1_min <= phi1_max".into(),
            ));
        }
        let (flo, fhi) = self.frequency_range;
        positive("frequency_range.0", flo)?;
        if !(fhi.is_finite() && fhi > flo) {
            return Err(CoreError::InvalidConfig(
                "frequency_range must be an increasing pair of positive frequencies".into(),
            ));
        }
        if self.n_frequencies == 0
            || self.max_starts == 0
            || self.warm_iterations == 0
            || self.screen_iterations == 0
        {
            return Err(CoreError::InvalidConfig(
                "n_frequencies, max_starts, warm_iterations and screen_iterations must be at least 1"
                    .into(),
            ));
        }
        let rp = &self.restart;
        positive("restart.worsening_ratio", rp.worsening_ratio)?;
        positive("restart.poor_fit", rp.poor_fit)?;
        non_negative("restart.noise_floor", rp.noise_floor)?;
        if !(rp.improvement.is_finite() && (0.0..1.0).contains(&rp.improvement)) {
            return Err(CoreError::InvalidConfig(
                "restart.improvement must lie in [0, 1)".into(),
            ));
        }
        Ok(())
    }
}
