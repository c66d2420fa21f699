//! The QP subproblem of the SQP, in scaled variables `x = S⁻¹ d`:
//!
//! ```text
//! min_x ½ xᵀ H x + cᵀ x   s.t.  a_iᵀ x ≤ b_i  (i < m, linearised rows),   lo ≤ x ≤ hi  (box)
//! ```
//!
//! `H` is positive definite (the SQP's curvature model), so the QP is strictly convex. It is
//! solved by the dual active-set method of Goldfarb and Idnani (Math. Prog. 27, 1983), dense:
//! start at the unconstrained minimum `−H⁻¹c` and add the most violated constraint, dropping
//! constraints whose multipliers would turn negative, until every row holds. With the few
//! variables of this problem (`≤ 9` for θ), an iteration is a handful of Givens rotations, so
//! the whole QP costs microseconds, and every row of the grid can be imposed, with no working
//! set. It reports an infeasible QP as such; the SQP then solves the elastic QP (one slack per
//! row, ℓ1 penalty) with Clarabel, which is also the fallback if the dense solver hits a
//! numerical failure (linearly dependent active rows at rounding level).

mod clarabel;

pub(crate) use clarabel::{solve_clarabel, ClarabelOptions};

/// A QP in scaled variables; see the module docs. Matrices are dense, row-major.
#[derive(Clone, Debug, Default)]
pub(crate) struct QpData {
    /// Number of variables.
    pub n: usize,
    /// `H`, `n × n`, symmetric positive definite.
    pub h: Vec<f64>,
    /// `c`.
    pub c: Vec<f64>,
    /// Row normals `a_i`, `m × n`.
    pub a: Vec<f64>,
    /// Right-hand sides `b_i`.
    pub b: Vec<f64>,
    /// Box (may be infinite).
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

impl QpData {
    pub fn m(&self) -> usize {
        self.b.len()
    }

    /// Resizes for `n` variables and `m` rows (contents unspecified).
    pub fn reset(&mut self, n: usize, m: usize) {
        self.n = n;
        self.h.resize(n * n, 0.0);
        self.c.resize(n, 0.0);
        self.a.resize(m * n, 0.0);
        self.b.resize(m, 0.0);
        self.lo.resize(n, 0.0);
        self.hi.resize(n, 0.0);
    }
}

/// A QP solution: `x` and the multiplier `λ_i ≥ 0` of every row (box multipliers dropped).
#[derive(Clone, Debug, Default)]
pub(crate) struct QpSolution {
    pub x: Vec<f64>,
    pub duals: Vec<f64>,
}

/// How the dense solver ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum DenseStatus {
    Solved,
    /// No `x` satisfies every row and bound.
    Infeasible,
    /// `H` not positive definite, or a degenerate active set at rounding level.
    Numerical,
}

/// A constraint `s(x) = nᵀx + e ≥ 0` of the Goldfarb–Idnani form, indexed over rows then
/// box sides: `i < m` is row `i` (`n = −a_i, e = b_i`); `m + 2k` is `x_k ≤ hi_k`;
/// `m + 2k + 1` is `x_k ≥ lo_k`.
#[inline]
fn slack(qp: &QpData, i: usize, x: &[f64]) -> f64 {
    let (n, m) = (qp.n, qp.m());
    if i < m {
        let a = &qp.a[i * n..(i + 1) * n];
        qp.b[i] - a.iter().zip(x).map(|(a, x)| a * x).sum::<f64>()
    } else {
        let k = (i - m) / 2;
        if (i - m).is_multiple_of(2) {
            qp.hi[k] - x[k]
        } else {
            x[k] - qp.lo[k]
        }
    }
}

#[inline]
fn normal(qp: &QpData, i: usize, out: &mut [f64]) {
    let (n, m) = (qp.n, qp.m());
    if i < m {
        for (o, a) in out.iter_mut().zip(&qp.a[i * n..(i + 1) * n]) {
            *o = -a;
        }
    } else {
        out.fill(0.0);
        let k = (i - m) / 2;
        out[k] = if (i - m).is_multiple_of(2) { -1.0 } else { 1.0 };
    }
}

/// Work buffers of the dense solver, reused across QPs.
#[derive(Clone, Debug, Default)]
pub(crate) struct DenseQp {
    /// Cholesky factor of `H` (lower), then `J` with `Jᵀ H J = I` (`J = L⁻ᵀ` rotated).
    l: Vec<f64>,
    j: Vec<f64>,
    /// Upper-triangular `R` of the active normals in `J`'s basis (`n × n`, row-major).
    r: Vec<f64>,
    active: Vec<usize>,
    u: Vec<f64>,
    np: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    rd: Vec<f64>,
    inactive_box: Vec<bool>,
    row_l1: Vec<f64>,
}

/// Dense Cholesky `H = L Lᵀ`; false unless every pivot is positive and well above rounding.
pub(crate) fn cholesky(h: &[f64], n: usize, l: &mut Vec<f64>) -> bool {
    cholesky_with_floor(h, n, l, 1e-13)
}

/// Dense Cholesky `H = L Lᵀ`; false unless every squared pivot exceeds `floor · max_i H_ii`.
pub(crate) fn cholesky_with_floor(h: &[f64], n: usize, l: &mut Vec<f64>, floor: f64) -> bool {
    l.clear();
    l.resize(n * n, 0.0);
    let max_diag = (0..n).fold(0.0f64, |m, i| m.max(h[i * n + i].abs()));
    for i in 0..n {
        for k in 0..=i {
            let mut s = h[i * n + k];
            for p in 0..k {
                s -= l[i * n + p] * l[k * n + p];
            }
            if i == k {
                // Also rejects NaN.
                if s.is_nan() || s <= floor * max_diag {
                    return false;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + k] = s / l[k * n + k];
            }
        }
    }
    true
}

impl DenseQp {
    /// Solves `qp` into `sol`. `sol` is meaningful only when the status is `Solved`.
    pub fn solve(&mut self, qp: &QpData, sol: &mut QpSolution) -> DenseStatus {
        let (n, m) = (qp.n, qp.m());
        let total = m + 2 * n;
        if !self.start(qp, sol) {
            return DenseStatus::Numerical;
        }
        let mut r_norm = 1.0f64;
        let max_steps = 5 * (total + n) + 20;
        let mut steps = 0;
        // Step 1 picks the most violated constraint not in the active set, step 2 adds it.
        while let Some(p) = self.most_violated(qp, &sol.x) {
            let added = self.add_constraint(qp, p, &mut sol.x, &mut r_norm, &mut steps, max_steps);
            if let Err(status) = added {
                return status;
            }
        }
        sol.duals.clear();
        sol.duals.resize(m, 0.0);
        for (&i, &u) in self.active.iter().zip(&self.u) {
            if i < m {
                sol.duals[i] = u.max(0.0);
            }
        }
        if sol.x.iter().any(|v| !v.is_finite()) {
            return DenseStatus::Numerical;
        }
        DenseStatus::Solved
    }

    /// Factorises `H`, forms `J = L⁻ᵀ` and the unconstrained minimum `x = −H⁻¹c` in `sol.x`, and
    /// empties the active set. False when `H` is not (numerically) positive definite.
    fn start(&mut self, qp: &QpData, sol: &mut QpSolution) -> bool {
        let (n, m) = (qp.n, qp.m());
        if !cholesky(&qp.h, n, &mut self.l) {
            return false;
        }
        // J = L⁻ᵀ (upper triangular): solve Lᵀ J = I column by column.
        let (l, j) = (&self.l, &mut self.j);
        j.clear();
        j.resize(n * n, 0.0);
        for col in 0..n {
            for row in (0..n).rev() {
                let mut s = if row == col { 1.0 } else { 0.0 };
                for p in row + 1..n {
                    s -= l[p * n + row] * j[p * n + col];
                }
                j[row * n + col] = s / l[row * n + row];
            }
        }
        // x = −H⁻¹ c = −J Jᵀ c.
        let x = &mut sol.x;
        x.clear();
        x.resize(n, 0.0);
        let jtc: Vec<f64> = (0..n)
            .map(|k| (0..n).map(|i| j[i * n + k] * qp.c[i]).sum())
            .collect();
        for (i, xi) in x.iter_mut().enumerate() {
            *xi = -(0..n).map(|k| j[i * n + k] * jtc[k]).sum::<f64>();
        }
        self.r.clear();
        self.r.resize(n * n, 0.0);
        self.active.clear();
        self.u.clear();
        self.np.resize(n, 0.0);
        self.d.resize(n, 0.0);
        self.z.resize(n, 0.0);
        self.rd.resize(n, 0.0);
        self.inactive_box.clear();
        self.inactive_box.extend((0..2 * n).map(|s| {
            if s % 2 == 0 {
                qp.hi[s / 2].is_infinite()
            } else {
                qp.lo[s / 2].is_infinite()
            }
        }));
        // ‖a_i‖₁ of every row: a row with b_i > ‖a_i‖₁ ‖x‖∞ cannot be violated at x, so most
        // rows are skipped without a dot product.
        self.row_l1.clear();
        self.row_l1.extend((0..m).map(|i| {
            qp.a[i * n..(i + 1) * n]
                .iter()
                .map(|v| v.abs())
                .sum::<f64>()
        }));
        true
    }

    /// Step 1: the most violated constraint at `x` that is not in the active set, if any.
    fn most_violated(&self, qp: &QpData, x: &[f64]) -> Option<usize> {
        let (n, m) = (qp.n, qp.m());
        let total = m + 2 * n;
        let mut p = usize::MAX;
        let mut worst = 0.0;
        let x_max = x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for i in 0..total {
            if i < m && qp.b[i] > self.row_l1[i] * x_max {
                continue;
            }
            if i >= m && self.inactive_box[i - m] {
                continue;
            }
            let s = slack(qp, i, x);
            let tol = 1e-12 * (1.0 + if i < m { qp.b[i].abs() } else { 1.0 });
            if s < -tol && s < worst && !self.active.contains(&i) {
                worst = s;
                p = i;
            }
        }
        (p != usize::MAX).then_some(p)
    }

    /// Step 2: moves `x` towards satisfying constraint `p`, dropping blocking constraints, until
    /// `p` joins the active set. `Err` ends the solve: an infeasible QP, or a numerical failure
    /// (more than `max_steps` steps in all, a linearly dependent normal).
    fn add_constraint(
        &mut self,
        qp: &QpData,
        p: usize,
        x: &mut [f64],
        r_norm: &mut f64,
        steps: &mut usize,
        max_steps: usize,
    ) -> Result<(), DenseStatus> {
        let n = qp.n;
        normal(qp, p, &mut self.np);
        let mut u_p = 0.0;
        loop {
            *steps += 1;
            if *steps > max_steps {
                return Err(DenseStatus::Numerical);
            }
            let iq = self.active.len();
            self.directions(n, iq);
            let (mut t1, mut drop) = (f64::INFINITY, usize::MAX);
            for k in 0..iq {
                if self.rd[k] > 0.0 && self.u[k] / self.rd[k] < t1 {
                    t1 = self.u[k] / self.rd[k];
                    drop = k;
                }
            }
            // p's normal is in the span of the active normals when its component outside
            // it, ‖J₂ᵀn‖, vanishes relative to ‖Jᵀn‖ (zᵀn = ‖J₂ᵀn‖²).
            let d_all: f64 = self.d.iter().map(|v| v * v).sum();
            let d_free: f64 = self.d[iq..].iter().map(|v| v * v).sum();
            let t2 = if d_free > 1e-22 * d_all {
                let znp: f64 = self.z.iter().zip(&self.np).map(|(a, b)| a * b).sum();
                let s_p = slack(qp, p, x);
                if znp > 0.0 {
                    (-s_p / znp).max(0.0)
                } else {
                    f64::INFINITY
                }
            } else {
                f64::INFINITY
            };
            if t1.is_infinite() && t2.is_infinite() {
                return Err(DenseStatus::Infeasible);
            }
            if t2.is_infinite() {
                // Dual step only: p's normal lies in the span of the active normals.
                for k in 0..iq {
                    self.u[k] -= t1 * self.rd[k];
                }
                u_p += t1;
                self.delete(drop, n);
                continue;
            }
            let t = t1.min(t2);
            for (xi, zi) in x[..n].iter_mut().zip(&self.z[..n]) {
                *xi += t * zi;
            }
            for k in 0..iq {
                self.u[k] -= t * self.rd[k];
            }
            u_p += t;
            if t2 <= t1 {
                if !self.add(n, r_norm) {
                    return Err(DenseStatus::Numerical);
                }
                self.active.push(p);
                self.u.push(u_p);
                return Ok(());
            }
            self.delete(drop, n);
        }
    }

    /// For the normal `n_p` in `np` and `iq` active constraints: `d = Jᵀ n_p`, the primal
    /// direction `z = J₂ d₂` (the columns of `J` past the active ones) and the dual direction
    /// `R⁻¹ d₁` (in `rd`).
    fn directions(&mut self, n: usize, iq: usize) {
        let j = &self.j;
        for k in 0..n {
            self.d[k] = (0..n).map(|i| j[i * n + k] * self.np[i]).sum();
        }
        for i in 0..n {
            self.z[i] = (iq..n).map(|k| j[i * n + k] * self.d[k]).sum();
        }
        for i in (0..iq).rev() {
            let mut s = self.d[i];
            for k in i + 1..iq {
                s -= self.r[i * n + k] * self.rd[k];
            }
            self.rd[i] = s / self.r[i * n + i];
        }
    }

    /// Adds the normal whose `Jᵀ n` is in `d`: rotates `J` so that `d[iq+1..]` vanishes and
    /// appends `d[..=iq]` as the new column of `R`. False when it is linearly dependent.
    fn add(&mut self, n: usize, r_norm: &mut f64) -> bool {
        let iq = self.active.len();
        let (j, d) = (&mut self.j, &mut self.d);
        for c in (iq + 1..n).rev() {
            let (mut cc, mut ss) = (d[c - 1], d[c]);
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            d[c] = 0.0;
            cc /= h;
            ss /= h;
            if cc < 0.0 {
                cc = -cc;
                ss = -ss;
                d[c - 1] = -h;
            } else {
                d[c - 1] = h;
            }
            let xny = ss / (1.0 + cc);
            for k in 0..n {
                let (t1, t2) = (j[k * n + c - 1], j[k * n + c]);
                let a = t1 * cc + t2 * ss;
                j[k * n + c - 1] = a;
                j[k * n + c] = xny * (t1 + a) - t2;
            }
        }
        for (i, &di) in d[..=iq].iter().enumerate() {
            self.r[i * n + iq] = di;
        }
        if d[iq].abs() <= f64::EPSILON * *r_norm {
            return false;
        }
        *r_norm = r_norm.max(d[iq].abs());
        true
    }

    /// Drops active constraint `l` and restores `R` to upper-triangular form.
    fn delete(&mut self, l: usize, n: usize) {
        let iq = self.active.len();
        self.active.remove(l);
        self.u.remove(l);
        let r = &mut self.r;
        for c in l..iq - 1 {
            for i in 0..n {
                r[i * n + c] = r[i * n + c + 1];
            }
        }
        for i in 0..n {
            r[i * n + iq - 1] = 0.0;
        }
        let iq = iq - 1;
        let j = &mut self.j;
        for c in l..iq {
            let (mut cc, mut ss) = (r[c * n + c], r[(c + 1) * n + c]);
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            cc /= h;
            ss /= h;
            r[(c + 1) * n + c] = 0.0;
            if cc < 0.0 {
                r[c * n + c] = -h;
                cc = -cc;
                ss = -ss;
            } else {
                r[c * n + c] = h;
            }
            let xny = ss / (1.0 + cc);
            for k in c + 1..iq {
                let (t1, t2) = (r[c * n + k], r[(c + 1) * n + k]);
                let a = t1 * cc + t2 * ss;
                r[c * n + k] = a;
                r[(c + 1) * n + k] = xny * (t1 + a) - t2;
            }
            for k in 0..n {
                let (t1, t2) = (j[k * n + c], j[k * n + c + 1]);
                let a = t1 * cc + t2 * ss;
                j[k * n + c] = a;
                j[k * n + c + 1] = xny * (a + t1) - t2;
            }
        }
    }
}

/// Unit of the elastic slack (m): `t = ELASTIC_UNIT · t̃`, so `t̃` is of order one.
const ELASTIC_UNIT: f64 = 1e-3;

/// The ℓ∞-elastic version of `qp`: one more variable `t̃ ≥ 0`, every row relaxed to
/// `a_iᵀx − u t̃ ≤ b_i`, priced `penalty · u t̃ + ½ t̃²` (`u` = [`ELASTIC_UNIT`]; the small
/// quadratic keeps the QP strictly convex). It is always feasible (if the box is), and its
/// solution minimises the largest linearised violation first.
pub(crate) fn elastic_linf(qp: &QpData, penalty: f64, out: &mut QpData) {
    let (n, m) = (qp.n, qp.m());
    let ne = n + 1;
    out.reset(ne, m);
    for i in 0..n {
        out.h[i * ne..i * ne + n].copy_from_slice(&qp.h[i * n..(i + 1) * n]);
        out.h[i * ne + n] = 0.0;
        out.h[n * ne + i] = 0.0;
    }
    out.h[n * ne + n] = 1.0;
    out.c[..n].copy_from_slice(&qp.c);
    out.c[n] = penalty * ELASTIC_UNIT;
    for i in 0..m {
        out.a[i * ne..i * ne + n].copy_from_slice(&qp.a[i * n..(i + 1) * n]);
        out.a[i * ne + n] = -ELASTIC_UNIT;
    }
    out.b.copy_from_slice(&qp.b);
    out.lo[..n].copy_from_slice(&qp.lo);
    out.hi[..n].copy_from_slice(&qp.hi);
    out.lo[n] = 0.0;
    out.hi[n] = f64::INFINITY;
}

#[cfg(test)]
mod tests;
