//! Clarabel for the QPs the dense solver does not take: the ℓ1-elastic QP (one slack per row)
//! and the fallback when the dense solver fails numerically.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use super::{QpData, QpSolution};

/// Clarabel settings for the fallback QPs.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ClarabelOptions {
    pub max_iter: u32,
    pub tol: f64,
    pub equilibrate: bool,
}

/// Solves the rows `selected` of `qp` (and its box) with Clarabel; with `elastic = Some(ρ)`,
/// every selected row gets a slack `t_i ≥ 0` (`a_iᵀx − t_i ≤ b_i`) priced `ρ t_i`, so the QP is
/// always feasible. `None` when Clarabel fails (or the plain QP is infeasible).
pub(crate) fn solve_clarabel(
    qp: &QpData,
    selected: &[usize],
    elastic: Option<f64>,
    opts: ClarabelOptions,
    sol: &mut QpSolution,
) -> Option<()> {
    let n = qp.n;
    let ms = selected.len();
    let n_slack = if elastic.is_some() { ms } else { 0 };
    let nv = n + n_slack;
    let box_rows: Vec<(usize, f64, f64)> = (0..n)
        .flat_map(|k| [(k, 1.0, qp.hi[k]), (k, -1.0, -qp.lo[k])])
        .filter(|r| r.2.is_finite())
        .collect();
    let m = ms + n_slack + box_rows.len();
    let mut colptr = Vec::with_capacity(nv + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for k in 0..n {
        for (r, &i) in selected.iter().enumerate() {
            rowval.push(r);
            nzval.push(qp.a[i * n + k]);
        }
        for (bi, &(bk, sign, _)) in box_rows.iter().enumerate() {
            if bk == k {
                rowval.push(ms + n_slack + bi);
                nzval.push(sign);
            }
        }
        colptr.push(rowval.len());
    }
    for s in 0..n_slack {
        rowval.extend([s, ms + s]);
        nzval.extend([-1.0, -1.0]);
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(m, nv, colptr, rowval, nzval);
    let mut b: Vec<f64> = selected.iter().map(|&i| qp.b[i]).collect();
    b.extend(std::iter::repeat_n(0.0, n_slack));
    b.extend(box_rows.iter().map(|r| r.2));
    let mut pcol = vec![0];
    let mut prow = Vec::new();
    let mut pval = Vec::new();
    for c in 0..n {
        for r in 0..=c {
            prow.push(r);
            pval.push(qp.h[r * n + c]);
        }
        pcol.push(prow.len());
    }
    pcol.extend(std::iter::repeat_n(prow.len(), n_slack));
    let p = CscMatrix::new(nv, nv, pcol, prow, pval);
    let mut q = qp.c.clone();
    q.extend(std::iter::repeat_n(elastic.unwrap_or(0.0), n_slack));
    let settings = DefaultSettings {
        verbose: false,
        max_iter: opts.max_iter,
        tol_gap_abs: opts.tol,
        tol_gap_rel: opts.tol,
        tol_feas: opts.tol,
        equilibrate_enable: opts.equilibrate,
        presolve_enable: false,
        direct_solve_method: "qdldl".to_string(),
        ..DefaultSettings::default()
    };
    let cones = [SupportedConeT::NonnegativeConeT(m)];
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).ok()?;
    solver.solve();
    let s = &solver.solution;
    let usable = matches!(s.status, SolverStatus::Solved | SolverStatus::AlmostSolved)
        || (elastic.is_some()
            && matches!(
                s.status,
                SolverStatus::MaxIterations | SolverStatus::InsufficientProgress
            ));
    if !usable || s.x.iter().any(|v| !v.is_finite()) {
        return None;
    }
    sol.x.clear();
    sol.x.extend_from_slice(&s.x[..n]);
    sol.duals.clear();
    sol.duals.resize(qp.m(), 0.0);
    for (r, &i) in selected.iter().enumerate() {
        sol.duals[i] = s.z[r].max(0.0);
    }
    Some(())
}
