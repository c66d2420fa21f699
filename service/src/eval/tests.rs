use super::*;

/// The quick configuration writes every figure as an SVG document and a parseable
/// `metrics.json` carrying the summary's keys.
#[test]
fn a_quick_run_writes_valid_svg_files_and_metrics() {
    let out = std::env::temp_dir().join(format!("service-eval-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let settings = EvalSettings {
        out: out.clone(),
        quick: true,
        threads: 2,
        population: None,
        learned_population: None,
    };
    let report = run(&settings, &|line| println!("{line}")).unwrap();
    println!("{}", describe(&report.summary));
    let svgs: Vec<&PathBuf> = report
        .files
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "svg"))
        .collect();
    assert_eq!(svgs.len(), 8);
    for p in svgs {
        let text = std::fs::read_to_string(p).unwrap();
        assert!(text.starts_with("<?xml"), "{}", p.display());
        assert!(text.contains("<svg") && text.trim_end().ends_with("</svg>"));
        assert_eq!(text.matches("<svg").count(), text.matches("</svg>").count());
        assert!(!text.contains("NaN"), "{}", p.display());
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let summary = &json["summary"];
    // Issue 16: both learned skills explain their demonstrations within 2 mm, and the
    // five-skill population reports every skill.
    let learned = &summary["learned"];
    assert_eq!(learned["by_skill"].as_array().unwrap().len(), 5);
    for k in learned["skills"].as_array().unwrap() {
        assert!(k["path_rms_mm"].as_f64().unwrap() <= 2.0, "{k}");
        assert!(out
            .join(format!("{}.toml", k["name"].as_str().unwrap()))
            .exists());
    }
    for key in [
        "ident_accuracy",
        "ident_accuracy_turns",
        "ident_accuracy_straights",
        "switch_delay_p50_s",
        "switch_delay_p95_s",
        "false_switches_per_min",
        "fx_dc_wave",
        "fx_sc_wave",
        "fx_dc_cycloid",
        "fx_sc_cycloid",
        "fx_floor_wave",
        "fx_floor_cycloid",
        "fidelity_ratio_p50_wave",
        "fidelity_ratio_p90_wave",
        "fidelity_ratio_p50_cycloid",
        "fidelity_ratio_p90_cycloid",
        "sc_better_share_wave",
        "sc_better_share_cycloid",
        "fidelity_floor_p50_wave",
        "fidelity_floor_p50_cycloid",
        "floor_better_share_cycloid",
        "plan_speed_max_ratio",
        "violations_sc",
        "operators",
        "iv_b_switch_delay_s",
        "iv_cd_violations_dc",
        "iv_cd_violations_sc",
        "cycle_us_p50",
        "cycle_us_p99",
    ] {
        assert!(summary.get(key).is_some(), "{key} missing");
    }
    assert!(json["experiments"]["user_study"]["trials"].is_array());
    // Issue 16's velocity profile: both laws, the same constraints kept; where a skill has
    // settled periods under both, the path law's speed varies less.
    let profile = report.summary.velocity_profile.as_ref().unwrap();
    assert_eq!(profile.laws.len(), 2);
    assert!(
        profile.laws.iter().all(|l| l.violations_sc == 0),
        "{profile:?}"
    );
    for k in &profile.laws[1].skills {
        if let Some(u) = profile.laws[0].skills.iter().find(|u| u.skill == k.skill) {
            assert!(k.speed_cv_p50 < u.speed_cv_p50, "{profile:?}");
        }
    }
    assert!(out.join("profile.md").exists());
    let s = &report.summary;
    assert!(
        s.iv_cd_violations_dc > 0 && s.iv_cd_violations_sc == 0,
        "{s:?}"
    );
    assert_eq!(s.population.violations_sc, 0);
    assert!(s.population.plan_speed_max_ratio <= 1.0 + 1e-6, "{s:?}");
    assert!(!s.population.operators.is_empty());
    assert!(s.cycle_us_p50 > 0.0 && s.cycle_us_p99 >= s.cycle_us_p50);
    let _ = std::fs::remove_dir_all(&out);
}
