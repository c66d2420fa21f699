use super::*;

#[test]
fn the_defaults_are_the_cores_and_print_to_a_file_that_parses_back() {
    let d = BridgeSettings::default();
    assert_eq!(d.bridge_config().unwrap(), BridgeConfig::default());
    let sim = d.sim_config().unwrap();
    assert_eq!(sim, SimConfig::default());
    let text = d.to_toml();
    assert_eq!(BridgeSettings::from_toml(&text).unwrap(), d, "{text}");
    assert_eq!(BridgeSettings::from_toml("").unwrap(), d);
}

#[test]
fn a_tolerant_simulated_controller_is_configured_as_data() {
    let s = BridgeSettings::from_toml(
        "[sim]\nmax_consecutive_misses = 10\nkeep_command_quality = \"bad\"\n",
    )
    .unwrap();
    let sim = s.sim_config().unwrap();
    assert_eq!(sim.quality.max_consecutive_misses, 10);
    assert_eq!(sim.keep_command_quality, Quality::Bad);
    assert_eq!(sim.quality.perfect, SimConfig::default().quality.perfect);
}

#[test]
fn a_partial_file_changes_only_what_it_says() {
    let s = BridgeSettings::from_toml(
        "[fri]\ncycle_ms = 4.0\nkrl = \"bool:3\"\n[safety]\nlimits.vel = [1,1,1,1,1,1,1]\n",
    )
    .unwrap();
    let core = s.bridge_config().unwrap();
    assert_eq!(core.safety.cycle_time, 0.004);
    assert_eq!(core.safety.limits.vel, [1.0; N_JOINTS]);
    assert_eq!(core.krl, KrlRequest::bool(3).unwrap());
    assert_eq!(s.sim_config().unwrap().cycle_time, 0.004);
    assert_eq!(s.safety.limits.acc, JointLimits::conservative().acc);
    // A table of its own, partial too.
    let t = BridgeSettings::from_toml("[sim.limits]\nvel = [2,2,2,2,2,2,2]\n").unwrap();
    assert_eq!(t.sim.limits.vel, [2.0; N_JOINTS]);
    assert_eq!(t.sim.limits.pos, JointLimits::controller().pos);
}

#[test]
fn bad_files_name_the_field() {
    for (text, what) in [
        ("[fri]\ncycle_ms = 0.5\n", "fri.cycle_ms"),
        ("[fri]\nkrl = \"int:20:1:0\"\n", "fri.krl"),
        ("[fri]\ncontrol = \"torque\"\n", "torque"),
        (
            "[safety]\nlimits.vel = [9,1,1,1,1,1,1]\n",
            "safety.limits.vel[0]",
        ),
        ("[safety]\nstop_fraction = 2.0\n", "stop_fraction"),
        ("[node]\nrt_priority = 120\n", "node.rt_priority"),
        ("[fri]\ncycle = 2\n", "unknown field `cycle`"),
        ("robot_id = \"a/b\"\n", "robot_id"),
        ("[sim]\nblackout_ms = 0\n", "sim.blackout_ms"),
        (
            "[sim]\nmax_consecutive_misses = 5000\n",
            "sim.max_consecutive_misses",
        ),
        (
            "[sim]\nkeep_command_quality = \"great\"\n",
            "sim.keep_command_quality",
        ),
    ] {
        let e = BridgeSettings::from_toml(text).unwrap_err().to_string();
        assert!(e.contains(what), "{text}: {e}");
    }
}
