//! The clothoid-plus-skill model of state and command (paper eqs. 2–6, method §1).
//!
//! Parameters `θ = (v0, α_c, φ0, φ1, ρ)`, laid out as [`V0`], [`ALPHA`], [`PHI0`], [`PHI1`], then
//! the skill's `ρ` from [`RHO`]. Time enters only through `s = v0 τ`, `τ = t − t_c`, so the past
//! window has `s <= 0` and the horizon `s >= 0`.
//!
//! ```text
//! α(s) = α_c + φ0 s + ½ φ1 s²        κ(s) = φ0 + φ1 s        ψ = α + ω
//! e(a) = (cos a, sin a)              p(a) = (−sin a, cos a)
//! x(s) = U(s) + σ e(ψ)               U(s) = U_c + ∫₀ˢ e(α(r)) dr,  U_c = x_c − σ(0) e(ψ(0))
//! x'(s) = e(α) + σ' e(ψ) + σ (κ + ω') p(ψ)
//! u(τ)  = v0 x'(v0 τ)                (the joystick's board velocity, m/s)
//! ```
//!
//! Exact Jacobians with respect to `θ` are given for `u` (estimation) and for `x` on a horizon
//! grid (optimisation). The integrals `∫ rᵏ/k! e(α(r)) dr`, `k = 0, 1, 2`, that `x` and its
//! Jacobian need are computed by composite Simpson on the grid, which is exact to ~1e-12 for
//! horizon lengths of this problem. Everything here is pure arithmetic on its arguments.

use crate::error::{all_finite, CoreError, CoreResult};
use crate::skill::{wrap_angle, SkillPattern, MAX_RHO};

/// Index of `v0`, the speed along the underlying path (m/s).
pub const V0: usize = 0;
/// Index of `α_c`, the heading of the underlying path at `s = 0` (rad).
pub const ALPHA: usize = 1;
/// Index of `φ0`, the curvature at `s = 0` (1/m).
pub const PHI0: usize = 2;
/// Index of `φ1`, the curvature rate (1/m²).
pub const PHI1: usize = 3;
/// Index of the first skill parameter.
pub const RHO: usize = 4;
/// Largest length of `θ`.
pub const MAX_THETA: usize = RHO + MAX_RHO;

/// Bound on `ℓ (|κ|max + √|φ1|)` for a Simpson panel of length `ℓ`. Simpson's error per panel is
/// `ℓ⁵/2880 · |f|` with `|f| ≲ κ⁴ + 6κ²|φ1| + 3φ1²`, so this keeps it near 1e-12 per panel.
const MAX_PANEL_TURN: f64 = 0.03;
/// Cap on panels per grid interval, so that absurd curvature cannot stall a cycle.
const MAX_PANELS: usize = 256;

/// Number of parameters of `θ` for a skill.
pub fn n_theta(skill: &dyn SkillPattern) -> usize {
    RHO + skill.n_params()
}

/// Bounds on the underlying-trajectory part of `θ` (the skill's own are in the skill).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PathBounds {
    /// `v0` range (m/s); its lower end keeps `s = v0 τ` informative.
    pub v0: (f64, f64),
    /// `φ0` range (1/m).
    pub phi0: (f64, f64),
    /// `φ1` range (1/m²).
    pub phi1: (f64, f64),
}

impl Default for PathBounds {
    fn default() -> Self {
        Self {
            v0: (0.01, 1.0),
            phi0: (-25.0, 25.0),
            phi1: (-250.0, 250.0),
        }
    }
}

/// Lower and upper bounds of the whole `θ` for a skill (`α_c` is unbounded).
pub fn theta_bounds(skill: &dyn SkillPattern, path: &PathBounds) -> (Vec<f64>, Vec<f64>) {
    let mut lo = vec![path.v0.0, f64::NEG_INFINITY, path.phi0.0, path.phi1.0];
    let mut hi = vec![path.v0.1, f64::INFINITY, path.phi0.1, path.phi1.1];
    for &(l, h) in skill.bounds() {
        lo.push(l);
        hi.push(h);
    }
    (lo, hi)
}

/// Checks that `theta` has the skill's length and is finite.
pub fn validate_theta(skill: &dyn SkillPattern, theta: &[f64]) -> CoreResult<()> {
    let expected = n_theta(skill);
    if theta.len() != expected {
        return Err(CoreError::WrongLength {
            what: "theta",
            got: theta.len(),
            expected,
        });
    }
    all_finite("theta", theta)
}

#[inline]
fn e(a: f64) -> [f64; 2] {
    let (s, c) = a.sin_cos();
    [c, s]
}

#[inline]
fn rot90(v: [f64; 2]) -> [f64; 2] {
    [-v[1], v[0]]
}

/// `e(α + ω)` given `ea = e(α)`: the line's `ω = 0` is `ea` itself, bit for bit, which spares
/// the estimation's hottest loop a `sin_cos` per sample. (The wave's `ω = π/2` would be
/// `rot90(ea)`, but not bit for bit: the population's outcomes move with the last bit, so its
/// figures would no longer compare run against run.)
#[inline]
fn e_turned(ea: [f64; 2], alpha: f64, omega: f64) -> [f64; 2] {
    if omega == 0.0 {
        ea
    } else {
        e(alpha + omega)
    }
}

#[inline]
fn axpy(acc: &mut [f64; 2], a: f64, v: [f64; 2]) {
    acc[0] += a * v[0];
    acc[1] += a * v[1];
}

/// Heading `α(s)` and curvature `κ(s)` of the underlying path.
#[inline]
pub fn heading(theta: &[f64], s: f64) -> (f64, f64) {
    let (a, p0, p1) = (theta[ALPHA], theta[PHI0], theta[PHI1]);
    (a + p0 * s + 0.5 * p1 * s * s, p0 + p1 * s)
}

/// `x'(s)`, and optionally `x''(s)` and `∂x'(s)/∂θ` (excluding `v0`, on which `x'` at fixed `s`
/// does not depend; entry `V0` is left zero).
struct TangentJet {
    g: [f64; 2],
    g_s: [f64; 2],
    dg: [[f64; 2]; MAX_THETA],
}

fn tangent_jet(skill: &dyn SkillPattern, theta: &[f64], s: f64, with_jac: bool) -> TangentJet {
    let rho = &theta[RHO..];
    let jet = skill.eval(s, rho);
    let (alpha, kappa) = heading(theta, s);
    let [sig, sig_s, sig_ss] = jet.sigma;
    let [om, om_s, om_ss] = jet.omega;
    let psi_s = kappa + om_s;
    let psi_ss = theta[PHI1] + om_ss;
    let ea = e(alpha);
    let ep = e_turned(ea, alpha, om);
    let (pa, pp) = (rot90(ea), rot90(ep));

    let mut g = ea;
    axpy(&mut g, sig_s, ep);
    axpy(&mut g, sig * psi_s, pp);

    let mut out = TangentJet {
        g,
        g_s: [0.0; 2],
        dg: [[0.0; 2]; MAX_THETA],
    };
    if !with_jac {
        return out;
    }
    let mut g_s = [0.0; 2];
    axpy(&mut g_s, kappa, pa);
    axpy(&mut g_s, sig_ss - sig * psi_s * psi_s, ep);
    axpy(&mut g_s, 2.0 * sig_s * psi_s + sig * psi_ss, pp);
    out.g_s = g_s;

    // ∂g/∂α_c: every angle turns with α_c.
    let mut g_alpha = pa;
    axpy(&mut g_alpha, sig_s, pp);
    axpy(&mut g_alpha, -sig * psi_s, ep);
    out.dg[ALPHA] = g_alpha;
    // α depends on φ0 through s and κ through 1; on φ1 through s²/2 and s.
    let mut g_phi0 = [s * g_alpha[0], s * g_alpha[1]];
    axpy(&mut g_phi0, sig, pp);
    out.dg[PHI0] = g_phi0;
    let mut g_phi1 = [0.5 * s * s * g_alpha[0], 0.5 * s * s * g_alpha[1]];
    axpy(&mut g_phi1, s * sig, pp);
    out.dg[PHI1] = g_phi1;
    for j in 0..skill.n_params() {
        let [ds, ds_s] = jet.dsigma[j];
        let [dw, dw_s] = jet.domega[j];
        let mut d = [0.0; 2];
        axpy(&mut d, ds_s - sig * psi_s * dw, ep);
        axpy(&mut d, sig_s * dw + ds * psi_s + sig * dw_s, pp);
        out.dg[RHO + j] = d;
    }
    out
}

/// `x'(s)`: the path derivative of the state (unit-free).
pub fn state_derivative(skill: &dyn SkillPattern, theta: &[f64], s: f64) -> [f64; 2] {
    tangent_jet(skill, theta, s, false).g
}

/// The model's command (board velocity, m/s) at `τ = t − t_c`: `u = v0 x'(v0 τ)`.
pub fn command(skill: &dyn SkillPattern, theta: &[f64], tau: f64) -> [f64; 2] {
    let v0 = theta[V0];
    let g = state_derivative(skill, theta, v0 * tau);
    [v0 * g[0], v0 * g[1]]
}

/// The command at `τ` and its Jacobian: `jac[k] = ∂u/∂θ_k` for `k < n_theta(skill)`.
pub fn command_jacobian(
    skill: &dyn SkillPattern,
    theta: &[f64],
    tau: f64,
    jac: &mut [[f64; 2]],
) -> [f64; 2] {
    let v0 = theta[V0];
    let s = v0 * tau;
    let t = tangent_jet(skill, theta, s, true);
    let n = n_theta(skill);
    jac[V0] = [t.g[0] + s * t.g_s[0], t.g[1] + s * t.g_s[1]];
    for (out, dg) in jac[ALPHA..n].iter_mut().zip(&t.dg[ALPHA..n]) {
        *out = [v0 * dg[0], v0 * dg[1]];
    }
    [v0 * t.g[0], v0 * t.g[1]]
}

/// Advances `θ` from `t_c` to `t_c + dt`, so that the same motion is described with `s`
/// re-zeroed at the new current time (method §2). The result is canonical.
pub fn propagate(skill: &dyn SkillPattern, theta: &[f64], dt: f64) -> Vec<f64> {
    let mut out = theta.to_vec();
    let ds = theta[V0] * dt;
    let (alpha, kappa) = heading(theta, ds);
    out[ALPHA] = alpha;
    out[PHI0] = kappa;
    skill.shift(&mut out[RHO..], ds);
    canonicalize(skill, &mut out);
    out
}

/// Wraps `α_c` and removes the skill's symmetries.
pub fn canonicalize(skill: &dyn SkillPattern, theta: &mut [f64]) {
    theta[ALPHA] = wrap_angle(theta[ALPHA]);
    skill.canonicalize(&mut theta[RHO..]);
}

/// Positions (and optionally velocities and Jacobians) of the model on a grid of times.
///
/// Filled by [`evaluate_path`]. Jacobians are stored row-major: `dx[j * n + k] = ∂x_j/∂θ_k`.
#[derive(Clone, Debug, Default)]
pub struct PathEval {
    /// Number of parameters the Jacobians are taken over.
    pub n: usize,
    /// `x(t_j)` (m), in the same frame as the given start point.
    pub x: Vec<[f64; 2]>,
    /// `u(t_j)` (m/s).
    pub u: Vec<[f64; 2]>,
    /// `∂x_j/∂θ`, `n` per point (empty unless asked for).
    pub dx: Vec<[f64; 2]>,
    /// `∂u_j/∂θ`, `n` per point (empty unless asked for).
    pub du: Vec<[f64; 2]>,
}

impl PathEval {
    /// `∂x_j/∂θ` as a slice of length `n`.
    pub fn dx_row(&self, j: usize) -> &[[f64; 2]] {
        &self.dx[j * self.n..(j + 1) * self.n]
    }
    /// `∂u_j/∂θ` as a slice of length `n`.
    pub fn du_row(&self, j: usize) -> &[[f64; 2]] {
        &self.du[j * self.n..(j + 1) * self.n]
    }
}

/// Moments `∫₀ˢ rᵏ/k! e(α(r)) dr` for `k = 0, 1, 2`.
#[derive(Clone, Copy, Default)]
struct Moments([[f64; 2]; 3]);

impl Moments {
    fn add_integrand(&mut self, theta: &[f64], r: f64, w: f64) {
        let (a, _) = heading(theta, r);
        let ea = e(a);
        axpy(&mut self.0[0], w, ea);
        axpy(&mut self.0[1], w * r, ea);
        axpy(&mut self.0[2], w * 0.5 * r * r, ea);
    }

    /// Adds `∫_{s0}^{s1}` by composite Simpson.
    fn integrate(&mut self, theta: &[f64], s0: f64, s1: f64) {
        if s1 == s0 {
            return;
        }
        // Curvature is linear in s, so its largest magnitude on the interval is at an end.
        let (_, k0) = heading(theta, s0);
        let (_, k1) = heading(theta, s1);
        let turn = (k0.abs().max(k1.abs()) + theta[PHI1].abs().sqrt()) * (s1 - s0).abs();
        let panels = ((turn / MAX_PANEL_TURN).ceil() as usize).clamp(1, MAX_PANELS);
        let h = (s1 - s0) / (2 * panels) as f64;
        let w = h / 3.0;
        self.add_integrand(theta, s0, w);
        for i in 1..2 * panels {
            let weight = if i % 2 == 1 { 4.0 } else { 2.0 };
            self.add_integrand(theta, s0 + i as f64 * h, weight * w);
        }
        self.add_integrand(theta, s1, w);
    }
}

/// Offset of the skill from the underlying path, `σ e(ψ)`, and its derivatives in `θ`
/// (entries `ALPHA` and `RHO..`; `PHI0`/`PHI1` via `s`, filled by the caller).
fn skill_offset(
    skill: &dyn SkillPattern,
    theta: &[f64],
    s: f64,
    jac: Option<&mut [[f64; 2]]>,
) -> [f64; 2] {
    let jet = skill.eval(s, &theta[RHO..]);
    let (alpha, _) = heading(theta, s);
    let ep = e(alpha + jet.omega[0]);
    let sig = jet.sigma[0];
    let off = [sig * ep[0], sig * ep[1]];
    if let Some(jac) = jac {
        let pp = rot90(ep);
        let d_angle = [sig * pp[0], sig * pp[1]];
        jac[ALPHA] = d_angle;
        jac[PHI0] = [s * d_angle[0], s * d_angle[1]];
        jac[PHI1] = [0.5 * s * s * d_angle[0], 0.5 * s * s * d_angle[1]];
        for j in 0..skill.n_params() {
            let mut d = [0.0; 2];
            axpy(&mut d, jet.dsigma[j][0], ep);
            axpy(&mut d, jet.domega[j][0], d_angle);
            jac[RHO + j] = d;
        }
    }
    off
}

/// Evaluates the model at times `times` (seconds after `t_c`, non-decreasing, any sign) with the
/// state passing through `x_c` at `τ = 0`:
/// `x(τ) = x_c + ∫₀^{v0 τ} e(α) dr + σ(v0 τ) e(ψ(v0 τ)) − σ(0) e(ψ(0))`.
///
/// With `with_jacobian`, also fills `∂x/∂θ` and `∂u/∂θ` for every point.
pub fn evaluate_path(
    skill: &dyn SkillPattern,
    theta: &[f64],
    x_c: [f64; 2],
    times: &[f64],
    with_jacobian: bool,
    out: &mut PathEval,
) {
    let n = n_theta(skill);
    let v0 = theta[V0];
    out.n = n;
    out.x.clear();
    out.u.clear();
    out.dx.clear();
    out.du.clear();

    let mut off0_jac = [[0.0; 2]; MAX_THETA];
    let off0 = skill_offset(
        skill,
        theta,
        0.0,
        with_jacobian.then_some(&mut off0_jac[..]),
    );
    let mut moments = Moments::default();
    let mut s_prev = 0.0;
    let mut jac_off = [[0.0; 2]; MAX_THETA];
    let mut jac_u = [[0.0; 2]; MAX_THETA];
    for &t in times {
        let s = v0 * t;
        moments.integrate(theta, s_prev, s);
        s_prev = s;
        let off = skill_offset(skill, theta, s, with_jacobian.then_some(&mut jac_off[..]));
        let i0 = moments.0[0];
        out.x.push([
            x_c[0] + i0[0] + off[0] - off0[0],
            x_c[1] + i0[1] + off[1] - off0[1],
        ]);
        if with_jacobian {
            let u = command_jacobian(skill, theta, t, &mut jac_u);
            out.u.push(u);
            out.du.extend_from_slice(&jac_u[..n]);
            // ∂x/∂v0 = x'(s) · t = u / v0 · t.
            out.dx.push([u[0] / v0 * t, u[1] / v0 * t]);
            for k in ALPHA..n {
                let mut d = [
                    jac_off[k][0] - off0_jac[k][0],
                    jac_off[k][1] - off0_jac[k][1],
                ];
                let moment = match k {
                    ALPHA => Some(moments.0[0]),
                    PHI0 => Some(moments.0[1]),
                    PHI1 => Some(moments.0[2]),
                    _ => None,
                };
                if let Some(m) = moment {
                    let r = rot90(m);
                    d[0] += r[0];
                    d[1] += r[1];
                }
                out.dx.push(d);
            }
        } else {
            out.u.push(command(skill, theta, t));
        }
    }
}

#[cfg(test)]
mod tests;
