use super::*;

/// Rosenbrock as least squares: r = (10 (y − x²), 1 − x).
struct Rosenbrock;
impl LeastSquares for Rosenbrock {
    fn n_residuals(&self) -> usize {
        2
    }
    fn evaluate(&self, th: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) {
        r[0] = 10.0 * (th[1] - th[0] * th[0]);
        r[1] = 1.0 - th[0];
        if let Some(j) = jac {
            j.copy_from_slice(&[-20.0 * th[0], 10.0, -1.0, 0.0]);
        }
    }
}

/// Exponential decay fit y = a e^{−b t} to exact data.
struct Decay {
    t: Vec<f64>,
    y: Vec<f64>,
}
impl LeastSquares for Decay {
    fn n_residuals(&self) -> usize {
        self.t.len()
    }
    fn evaluate(&self, th: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) {
        for (i, (&t, &y)) in self.t.iter().zip(&self.y).enumerate() {
            r[i] = th[0] * (-th[1] * t).exp() - y;
        }
        if let Some(j) = jac {
            for (i, &t) in self.t.iter().enumerate() {
                let e = (-th[1] * t).exp();
                j[2 * i] = e;
                j[2 * i + 1] = -th[0] * t * e;
            }
        }
    }
}

/// Rosenbrock from the classic start `(−1.2, 1)` in the box `[lo, hi]`, 200 trial points at most.
fn rosenbrock_in(lo: [f64; 2], hi: [f64; 2]) -> ([f64; 2], LsqReport) {
    let mut th = [-1.2, 1.0];
    let settings = LsqSettings {
        max_iterations: 200,
        ..Default::default()
    };
    let rep = solve_bounded(
        &Rosenbrock,
        &mut th,
        &lo,
        &hi,
        &settings,
        &mut LsqWorkspace::default(),
    )
    .unwrap();
    (th, rep)
}

#[test]
fn solves_rosenbrock_unbounded() {
    let inf = f64::INFINITY;
    let (th, rep) = rosenbrock_in([-inf; 2], [inf; 2]);
    assert!(rep.converged(), "{rep:?}");
    assert!(
        (th[0] - 1.0).abs() < 1e-6 && (th[1] - 1.0).abs() < 1e-6,
        "{th:?}"
    );
}

/// With x ≤ 0.5 the constrained minimum of Rosenbrock is at (0.5, 0.25), on the bound.
#[test]
fn respects_an_active_bound() {
    let inf = f64::INFINITY;
    let (th, rep) = rosenbrock_in([-inf, -inf], [0.5, inf]);
    assert!(rep.converged(), "{rep:?}");
    assert_eq!(th[0], 0.5);
    assert!((th[1] - 0.25).abs() < 1e-6, "{th:?}");
}

#[test]
fn fixed_variables_stay_fixed_and_others_fit() {
    let t: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
    let y = t.iter().map(|&t| 2.0 * (-0.7 * t).exp()).collect();
    let p = Decay { t, y };
    // a fixed at the truth, b free: recovers b.
    let mut th = [2.0, 3.0];
    let rep = solve_bounded(
        &p,
        &mut th,
        &[2.0, 0.0],
        &[2.0, 10.0],
        &LsqSettings::default(),
        &mut LsqWorkspace::default(),
    )
    .unwrap();
    assert_eq!(th[0], 2.0);
    assert!((th[1] - 0.7).abs() < 1e-7, "{th:?} {rep:?}");
    // Both free from far away.
    let mut th = [0.1, 5.0];
    let inf = f64::INFINITY;
    solve_bounded(
        &p,
        &mut th,
        &[-inf; 2],
        &[inf; 2],
        &LsqSettings::default(),
        &mut LsqWorkspace::default(),
    )
    .unwrap();
    assert!(
        (th[0] - 2.0).abs() < 1e-7 && (th[1] - 0.7).abs() < 1e-7,
        "{th:?}"
    );
}

#[test]
fn bad_input_is_an_error() {
    let inf = f64::INFINITY;
    let ws = &mut LsqWorkspace::default();
    let s = LsqSettings::default();
    let mut th = [f64::NAN, 1.0];
    assert!(solve_bounded(&Rosenbrock, &mut th, &[-inf; 2], &[inf; 2], &s, ws).is_err());
    let mut th = [0.0, 1.0];
    assert!(solve_bounded(&Rosenbrock, &mut th, &[-inf; 3], &[inf; 2], &s, ws).is_err());
    assert!(solve_bounded(&Rosenbrock, &mut th, &[1.0, 0.0], &[0.0, 1.0], &s, ws).is_err());
    assert!(solve_bounded(&Rosenbrock, &mut [], &[], &[], &s, ws).is_err());
    let bad = LsqSettings {
        max_iterations: 0,
        ..Default::default()
    };
    assert!(bad.validate().is_err());
    let bad = LsqSettings {
        gtol: f64::NAN,
        ..Default::default()
    };
    assert!(bad.validate().is_err());
    assert!(LsqSettings::default().validate().is_ok());
}

#[test]
fn normal_equations_are_the_textbook_sums_for_every_size() {
    // Sizes with a fixed-size kernel (1..=16) and one past them (the general loop).
    for n in 1..=17usize {
        let m = 2 * n + 3;
        let jac: Vec<f64> = (0..m * n)
            .map(|i| ((i * 37 % 101) as f64 - 50.0) / 7.0)
            .collect();
        let r: Vec<f64> = (0..m).map(|i| (i as f64 * 0.7).sin()).collect();
        let (mut a, mut g) = (vec![f64::NAN; n * n], vec![f64::NAN; n]);
        normal_equations(&jac, &r, n, &mut a, &mut g);
        for j in 0..n {
            let gj: f64 = (0..m).map(|i| jac[i * n + j] * r[i]).sum();
            assert!(
                (g[j] - gj).abs() <= 1e-12 * (1.0 + gj.abs()),
                "n {n} g[{j}]"
            );
            for k in 0..n {
                let ajk: f64 = (0..m).map(|i| jac[i * n + j] * jac[i * n + k]).sum();
                assert!(
                    (a[j * n + k] - ajk).abs() <= 1e-12 * (1.0 + ajk.abs()),
                    "n {n}"
                );
                assert_eq!(a[j * n + k], a[k * n + j], "symmetric, n {n}");
            }
        }
    }
}
