//! The QP subproblem at an iterate `z`, in the scaled free variables `x = d / s`,
//!
//! ```text
//! min_x ½ xᵀ (S B S) x + (2 S W (z − ẑ))ᵀ x   s.t.  (∇g_i S) x ≤ −g_i(z) − b,
//!       max(min((lo − z) / s, 0), −Δ) ≤ x ≤ min(max((hi − z) / s, 0), Δ)
//! ```
//!
//! (no cost gradient while restoring), solved by the dense solver with its fallbacks, and the
//! damped-BFGS update of `B` after an accepted step.
//!
//! Contract: [`step`] returns the full step `d` (zero on fixed variables), or `None` when no QP
//! solver produced one.

use super::{Objective, Rows, SqpSettings, Workspace};
use crate::optimize::qp::{
    cholesky, elastic_linf, solve_clarabel, DenseStatus, QpData, QpSolution,
};

/// Builds the QP at `z` in scaled free variables and solves it; returns the full step `d`.
/// The dense solver first; Clarabel's elastic QP when the QP is infeasible, its plain QP when
/// the dense solver fails numerically. `rhs_override[i]` replaces `g_i(z)` (second-order
/// correction).
#[allow(clippy::too_many_arguments)]
pub(super) fn step(
    ws: &mut Workspace,
    obj: &Objective<'_>,
    free: &[usize],
    z: &[f64],
    rows: &Rows,
    trust: f64,
    rhs_override: Option<&[f64]>,
    restoring: bool,
    settings: &SqpSettings,
) -> Option<Vec<f64>> {
    let n = z.len();
    let nf = free.len();
    let m = rows.g.len();
    let qp = &mut ws.qp;
    qp.reset(nf, m);
    let b = &ws.curvature.b;
    for (p, &kp) in free.iter().enumerate() {
        for (q, &kq) in free.iter().enumerate() {
            qp.h[p * nf + q] = obj.scales[kp] * b[q * nf + p] * obj.scales[kq];
        }
        qp.c[p] = if restoring {
            0.0
        } else {
            obj.scales[kp] * 2.0 * obj.weights[kp] * (z[kp] - obj.target[kp])
        };
        let s = obj.scales[kp];
        qp.hi[p] = ((obj.hi[kp] - z[kp]) / s).max(0.0).min(trust);
        qp.lo[p] = ((obj.lo[kp] - z[kp]) / s).min(0.0).max(-trust);
    }
    for i in 0..m {
        let grad = &rows.grad[i * n..(i + 1) * n];
        for (p, &kp) in free.iter().enumerate() {
            qp.a[i * nf + p] = grad[kp] * obj.scales[kp];
        }
        let g = rhs_override.map_or(rows.g[i], |r| r[i]);
        qp.b[i] = -g - settings.backoff;
    }
    let mut status = ws.dense.solve(qp, &mut ws.sol);
    if status == DenseStatus::Numerical && !cholesky(&qp.h, nf, &mut ws.selected_f) {
        // The curvature model lost definiteness in the scaled space: restart it from 2W.
        ws.curvature.reset(free, obj.weights, obj.scales);
        for (p, &kp) in free.iter().enumerate() {
            qp.h[p * nf..(p + 1) * nf].fill(0.0);
            qp.h[p * nf + p] = obj.scales[kp] * obj.scales[kp] * 2.0 * obj.weights[kp];
        }
        status = ws.dense.solve(qp, &mut ws.sol);
    }
    let solved = match status {
        DenseStatus::Solved => Some(()),
        DenseStatus::Infeasible => {
            elastic_linf(qp, settings.elastic_penalty, &mut ws.elastic);
            let st = ws.dense.solve(&ws.elastic, &mut ws.sol);
            if st == DenseStatus::Solved {
                ws.sol.x.truncate(nf);
                Some(())
            } else {
                clarabel_fallback(qp, m, &mut ws.selected, settings, false, &mut ws.sol)
            }
        }
        DenseStatus::Numerical => {
            clarabel_fallback(qp, m, &mut ws.selected, settings, true, &mut ws.sol)
        }
    };
    solved?;
    let mut d = vec![0.0; n];
    for (p, &k) in free.iter().enumerate() {
        d[k] = ws.sol.x[p] * obj.scales[k];
    }
    Some(d)
}

/// Clarabel on the rows that may be active (`b_i ≤ activation_margin`, listed in `selected`):
/// the plain QP first when `plain_first`, then the ℓ1-elastic QP.
fn clarabel_fallback(
    qp: &QpData,
    m: usize,
    selected: &mut Vec<usize>,
    settings: &SqpSettings,
    plain_first: bool,
    sol: &mut QpSolution,
) -> Option<()> {
    selected.clear();
    selected.extend((0..m).filter(|&i| qp.b[i] <= settings.activation_margin));
    let elastic = |sol: &mut QpSolution| {
        solve_clarabel(
            qp,
            selected,
            Some(settings.elastic_penalty),
            settings.clarabel(),
            sol,
        )
    };
    if plain_first {
        solve_clarabel(qp, selected, None, settings.clarabel(), sol).or_else(|| elastic(sol))
    } else {
        elastic(sol)
    }
}

/// BFGS update from `z` to `z_new` with the QP's multipliers.
#[allow(clippy::too_many_arguments)]
pub(super) fn update_curvature(
    ws: &mut Workspace,
    obj: &Objective<'_>,
    free: &[usize],
    z: &[f64],
    z_new: &[f64],
    rows: &Rows,
    new_rows: &Rows,
    duals: &[f64],
) {
    let n = z.len();
    let s: Vec<f64> = free.iter().map(|&k| z_new[k] - z[k]).collect();
    let y: Vec<f64> = free
        .iter()
        .map(|&k| {
            let mut y = 2.0 * obj.weights[k] * (z_new[k] - z[k]);
            for (i, &l) in duals.iter().enumerate() {
                if l != 0.0 {
                    y += l * (new_rows.grad[i * n + k] - rows.grad[i * n + k]);
                }
            }
            y
        })
        .collect();
    ws.curvature.update(&s, &y);
}

pub(super) fn dot_row(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

pub(super) fn scaled_norm(d: &[f64], scales: &[f64], free: &[usize]) -> f64 {
    free.iter()
        .fold(0.0, |m: f64, &k| m.max((d[k] / scales[k]).abs()))
}
