use super::*;

/// A short run is closed loop and safe; timing is reported, not asserted.
#[test]
fn a_short_benchmark_run_is_safe_and_reports_every_stage() {
    let r = run(&BenchSettings {
        cycles: 400,
        paced: false,
        ..BenchSettings::default()
    })
    .unwrap();
    assert_eq!(r.cycles, 400);
    assert!(r.shared_cycles > 250, "{r:?}");
    assert_eq!(r.violations, 0, "{r:?}");
    assert_eq!(r.ik_failures, 0, "{r:?}");
    // The first seconds after the warm-up are the identifier's settling time.
    assert!(r.ident_accuracy > 0.75, "{r:?}");
    assert!(r.estimate_us_p50 > 0.0 && r.optimize_us_p50 > 0.0 && r.ik_us_p50 > 0.0);
}

/// With the demo's keep-out zone in the operator's way the plans bend round it: more
/// constrained cycles, still no violation.
#[test]
fn a_keep_out_zone_is_planned_around() {
    let zone = control_core::constraints::Polygon {
        margin: crate::demo::KEEP_OUT_MARGIN_M,
        ..control_core::constraints::Polygon::fixed(vec![
            [0.05, -0.05],
            [0.15, -0.05],
            [0.15, 0.05],
            [0.10, 0.0],
            [0.05, 0.05],
        ])
    };
    let settings = BenchSettings {
        cycles: 600,
        paced: false,
        ..BenchSettings::default()
    };
    let free = run(&settings).unwrap();
    let r = run(&BenchSettings {
        keep_out: vec![zone],
        ..settings
    })
    .unwrap();
    assert_eq!(r.keep_out_zones, 1);
    assert!(
        r.constrained_cycles > free.constrained_cycles + 100,
        "{r:?} {free:?}"
    );
    assert_eq!((r.violations, r.ik_failures), (0, 0), "{r:?}");
}

#[test]
fn slanted_waves_scale_the_skill_set_and_pacing_changes_no_outcome() {
    let names = |learned| -> Vec<String> {
        let set = skill_set(6, learned).unwrap();
        set.iter().map(|s| s.name().to_owned()).collect()
    };
    let twins = ["line", "wave", "cycloid", "wave+45", "wave-45", "wave+60"];
    assert_eq!(names(false), twins);
    assert_eq!(
        names(true),
        ["line", "wave", "cycloid", "figure8", "zigzag", "wave+45"]
    );
    assert!(skill_set(0, false).is_err() && skill_set(MAX_SKILLS + 1, false).is_err());
    let settings = BenchSettings {
        cycles: 150,
        skills: 6,
        ..BenchSettings::default()
    };
    let paced = run(&settings).unwrap();
    let unpaced = run(&BenchSettings {
        paced: false,
        ..settings
    })
    .unwrap();
    assert_eq!(
        (paced.skills, paced.violations, paced.ik_failures),
        (6, 0, 0)
    );
    // Background searches are waited for: the outcome does not depend on the timing.
    let outcome = |r: &BenchReport| {
        (
            r.shared_cycles,
            r.constrained_cycles,
            r.qp_solves_mean,
            r.ident_accuracy,
        )
    };
    assert_eq!(outcome(&paced), outcome(&unpaced), "{paced:?} {unpaced:?}");
}

#[test]
fn percentiles_use_nearest_rank() {
    let mut v: Vec<f64> = (1..=100).map(f64::from).collect();
    let p = Percentiles::of(&mut v);
    assert_eq!((p.p50, p.p99, p.max, p.n), (50.0, 99.0, 100.0, 100));
    assert_eq!(Percentiles::of(&mut []).n, 0);
}
