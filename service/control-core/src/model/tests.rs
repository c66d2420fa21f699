use super::*;
use crate::skill::builtin_skills;
use proptest::prelude::*;

fn theta_for(m: usize, base: [f64; 4], rho: [f64; 3]) -> Vec<f64> {
    let mut th = base.to_vec();
    th.extend_from_slice(&rho[..m]);
    th
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// `∂u/∂θ` matches central finite differences for every skill and random θ.
    #[test]
    fn command_jacobian_matches_finite_differences(
        v0 in 0.03f64..0.4, a in -3.0f64..3.0, p0 in -8.0f64..8.0, p1 in -40.0f64..40.0,
        amp in -0.1f64..0.1, f in 1.0f64..15.0, beta in -3.0f64..3.0, tau in -2.0f64..1.5,
    ) {
        for skill in builtin_skills() {
            let th = theta_for(skill.n_params(), [v0, a, p0, p1], [amp, f, beta]);
            let n = th.len();
            let mut jac = [[0.0; 2]; MAX_THETA];
            command_jacobian(skill.as_ref(), &th, tau, &mut jac);
            for k in 0..n {
                let h = 1e-6 * (1.0 + th[k].abs());
                let (mut p, mut m) = (th.clone(), th.clone());
                p[k] += h;
                m[k] -= h;
                let (up, um) = (command(skill.as_ref(), &p, tau), command(skill.as_ref(), &m, tau));
                for d in 0..2 {
                    let fd = (up[d] - um[d]) / (2.0 * h);
                    prop_assert!((fd - jac[k][d]).abs() < 1e-6 * (1.0 + fd.abs()),
                        "{} k={} d={} fd={} jac={}", skill.name(), k, d, fd, jac[k][d]);
                }
            }
        }
    }

    /// `∂x/∂θ` on a horizon grid matches central finite differences.
    #[test]
    fn path_jacobian_matches_finite_differences(
        v0 in 0.03f64..0.4, a in -3.0f64..3.0, p0 in -8.0f64..8.0, p1 in -40.0f64..40.0,
        amp in -0.1f64..0.1, f in 1.0f64..15.0, beta in -3.0f64..3.0,
    ) {
        let times: Vec<f64> = (0..=10).map(|j| j as f64 * 0.1).collect();
        for skill in builtin_skills() {
            let th = theta_for(skill.n_params(), [v0, a, p0, p1], [amp, f, beta]);
            let mut ev = PathEval::default();
            evaluate_path(skill.as_ref(), &th, [0.1, -0.2], &times, true, &mut ev);
            for k in 0..th.len() {
                let h = 1e-6 * (1.0 + th[k].abs());
                let (mut p, mut m) = (th.clone(), th.clone());
                p[k] += h;
                m[k] -= h;
                let (mut ep, mut em) = (PathEval::default(), PathEval::default());
                evaluate_path(skill.as_ref(), &p, [0.1, -0.2], &times, false, &mut ep);
                evaluate_path(skill.as_ref(), &m, [0.1, -0.2], &times, false, &mut em);
                for j in 0..times.len() {
                    for d in 0..2 {
                        let fd = (ep.x[j][d] - em.x[j][d]) / (2.0 * h);
                        let an = ev.dx_row(j)[k][d];
                        prop_assert!((fd - an).abs() < 1e-6 * (1.0 + fd.abs()),
                            "{} j={} k={} fd={} an={}", skill.name(), j, k, fd, an);
                    }
                }
            }
        }
    }
}

/// The integrated position's time derivative is the model command (x and u agree).
#[test]
fn position_derivative_is_command() {
    for skill in builtin_skills() {
        let th = theta_for(skill.n_params(), [0.15, 0.4, 3.0, -10.0], [0.05, 6.0, 1.0]);
        let h = 1e-5;
        let times = [0.3 - h, 0.3, 0.3 + h];
        let mut ev = PathEval::default();
        evaluate_path(skill.as_ref(), &th, [0.0, 0.0], &times, false, &mut ev);
        for d in 0..2 {
            let fd = (ev.x[2][d] - ev.x[0][d]) / (2.0 * h);
            assert!((fd - ev.u[1][d]).abs() < 1e-7, "{}", skill.name());
        }
    }
}

/// Simpson on the grid agrees with a much finer integration.
#[test]
fn integration_is_accurate() {
    let skill = crate::skill::Wave;
    let th = vec![0.3, 0.2, 10.0, -60.0, 0.05, 5.0, 0.3];
    let coarse: Vec<f64> = (0..=25).map(|j| j as f64 * 0.04).collect();
    let fine: Vec<f64> = (0..=2500).map(|j| j as f64 * 0.0004).collect();
    let (mut a, mut b) = (PathEval::default(), PathEval::default());
    evaluate_path(&skill, &th, [0.0, 0.0], &coarse, false, &mut a);
    evaluate_path(&skill, &th, [0.0, 0.0], &fine, false, &mut b);
    let (xa, xb) = (a.x[25], b.x[2500]);
    assert!(
        (xa[0] - xb[0]).abs() < 1e-9 && (xa[1] - xb[1]).abs() < 1e-9,
        "{xa:?} {xb:?}"
    );
}

/// Propagating θ by dt describes the same motion with time re-zeroed.
#[test]
fn propagation_preserves_the_motion() {
    for skill in builtin_skills() {
        let th = theta_for(skill.n_params(), [0.12, 3.0, 2.0, 8.0], [0.04, 9.0, 2.5]);
        let dt = 0.02;
        let next = propagate(skill.as_ref(), &th, dt);
        for &tau in &[-1.0, -0.3, 0.0, 0.5] {
            let a = command(skill.as_ref(), &th, tau + dt);
            let b = command(skill.as_ref(), &next, tau);
            assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
        }
    }
}
