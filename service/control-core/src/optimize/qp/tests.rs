use super::*;
use proptest::prelude::*;

fn random_qp(n: usize, m: usize, seed: &[f64]) -> QpData {
    let mut it = seed.iter().copied().cycle();
    let mut next = move || it.next().unwrap();
    let mut qp = QpData::default();
    qp.reset(n, m);
    // H = MᵀM + I.
    let mm: Vec<f64> = (0..n * n).map(|_| next()).collect();
    for i in 0..n {
        for k in 0..n {
            qp.h[i * n + k] = (0..n).map(|p| mm[p * n + i] * mm[p * n + k]).sum::<f64>()
                + if i == k { 1.0 } else { 0.0 };
        }
    }
    for v in qp.c.iter_mut() {
        *v = 3.0 * next();
    }
    for v in qp.a.iter_mut() {
        *v = next();
    }
    for v in qp.b.iter_mut() {
        *v = next() + 0.3;
    }
    for k in 0..n {
        qp.lo[k] = if k % 3 == 0 { f64::NEG_INFINITY } else { -2.0 };
        qp.hi[k] = if k % 3 == 1 { f64::INFINITY } else { 2.0 };
    }
    qp
}

fn objective(qp: &QpData, x: &[f64]) -> f64 {
    let n = qp.n;
    let mut f = 0.0;
    for i in 0..n {
        f += qp.c[i] * x[i];
        for k in 0..n {
            f += 0.5 * x[i] * qp.h[i * n + k] * x[k];
        }
    }
    f
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    /// The dense solver agrees with Clarabel on random strictly convex QPs, and its
    /// multipliers satisfy the KKT conditions.
    #[test]
    fn dense_qp_matches_clarabel(
        n in 1usize..9, m in 0usize..30,
        seed in proptest::collection::vec(-1.0f64..1.0, 64),
    ) {
        let qp = random_qp(n, m, &seed);
        let mut dense = DenseQp::default();
        let mut sol = QpSolution::default();
        let status = dense.solve(&qp, &mut sol);
        let rows: Vec<usize> = (0..m).collect();
        let mut reference = QpSolution::default();
        let opts = ClarabelOptions { max_iter: 100, tol: 1e-10, equilibrate: true };
        let ok = solve_clarabel(&qp, &rows, None, opts, &mut reference).is_some();
        match status {
            DenseStatus::Solved => {
                prop_assert!(ok, "Clarabel says infeasible, dense solved");
                for i in 0..m + 2 * n {
                    prop_assert!(slack(&qp, i, &sol.x) >= -1e-9);
                }
                let (fd, fc) = (objective(&qp, &sol.x), objective(&qp, &reference.x));
                prop_assert!((fd - fc).abs() <= 1e-6 * (1.0 + fc.abs()), "{fd} vs {fc}");
                // Stationarity over the rows (box multipliers are implicit: check only
                // the coordinates strictly inside their box).
                for k in 0..n {
                    if sol.x[k] > qp.lo[k] + 1e-7 && sol.x[k] < qp.hi[k] - 1e-7 {
                        let mut g = qp.c[k];
                        for p in 0..n {
                            g += qp.h[k * n + p] * sol.x[p];
                        }
                        for i in 0..m {
                            g += sol.duals[i] * qp.a[i * n + k];
                        }
                        prop_assert!(g.abs() < 1e-6, "stationarity {k}: {g}");
                    }
                }
            }
            DenseStatus::Infeasible => prop_assert!(!ok, "dense says infeasible"),
            DenseStatus::Numerical => prop_assert!(false, "numerical failure"),
        }
    }
}
