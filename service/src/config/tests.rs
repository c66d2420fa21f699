use super::*;

#[test]
fn the_shipped_file_is_the_default_and_works_out_of_the_box() {
    let cfg = ServiceConfig::from_toml(DEFAULT_TOML).unwrap();
    assert_eq!(cfg, ServiceConfig::default());
    let (_, net) = cfg.net.resolve(&SERVICE_DEFAULTS).unwrap();
    assert_eq!(net.listen, vec!["tcp/127.0.0.1:7447".to_string()]);
    assert_eq!(cfg.rate_hz, 50.0);
    assert_eq!(cfg.skills, vec!["line", "wave", "cycloid"]);
    assert_eq!(ServiceConfig::from_toml("").unwrap(), cfg);
    // The full written-out configuration loads back to itself.
    assert_eq!(ServiceConfig::from_toml(&cfg.to_toml()).unwrap(), cfg);
}

#[test]
fn a_partial_file_overrides_only_its_fields_even_deep_in_the_core() {
    let cfg = ServiceConfig::from_toml(
        "rate_hz = 500\nassist = \"minimal_intervention\"\n\
         [mpc.optimization]\nhorizon = 1.5\n[ik]\ndamping = 0.02\n\
         [net]\nmode = \"client\"\nconnect = [\"tcp/10.0.0.1:7447\"]\n\
         [security]\nplan_signing_key = \"/etc/skillctl/certs/plan-signing-key.pem\"\n",
    )
    .unwrap();
    // Beyond loopback, no plan signing key is refused, naming the setting.
    let unsigned =
        ServiceConfig::from_toml("[net]\nmode = \"client\"\nconnect = [\"tcp/10.0.0.1:7447\"]\n");
    let err = unsigned.unwrap_err().to_string();
    assert!(err.contains("security.plan_signing_key"), "{err}");
    let d = ServiceConfig::default();
    assert_eq!(cfg.rate_hz, 500.0);
    assert_eq!(cfg.assist, Assist::MinimalIntervention);
    assert_eq!(cfg.mpc.assist, Assist::MinimalIntervention);
    assert_eq!(cfg.mpc.optimization.horizon, 1.5);
    assert_eq!(cfg.mpc.optimization.steps, d.mpc.optimization.steps);
    assert_eq!(cfg.ik.damping, 0.02);
    assert_eq!(cfg.ik.max_iterations, d.ik.max_iterations);
    assert_eq!(cfg.net.mode.as_deref(), Some("client"));
    assert_eq!(cfg.board, d.board);
    let path = ServiceConfig::from_toml("[mpc]\nvelocity_profile = \"path\"\n").unwrap();
    assert_eq!(
        path.mpc.velocity_profile,
        control_core::profile::VelocityProfile::Path
    );
}

#[test]
fn plan_limits_follow_the_input_speed_limit_unless_set() {
    let d = ServiceConfig::default();
    assert_eq!(d.mpc.plan_limits.max_speed, d.limits.max_speed);
    let cfg = ServiceConfig::from_toml("[limits]\nmax_speed = 0.4\n").unwrap();
    assert_eq!(cfg.mpc.plan_limits.max_speed, 0.4);
    assert!((cfg.mpc.plan_limits.max_acceleration - 0.4 / ACCELERATION_TIME_S).abs() < 1e-12);
    let cfg = ServiceConfig::from_toml(
        "[limits]\nmax_speed = 0.4\n[mpc.plan_limits]\nmax_speed = 0.3\nmax_acceleration = 2.0\n",
    )
    .unwrap();
    assert_eq!(cfg.mpc.plan_limits.max_speed, 0.3);
    assert_eq!(cfg.mpc.plan_limits.max_acceleration, 2.0);
}

fn field_of(text: &str) -> String {
    match ServiceConfig::from_toml(text) {
        Err(ConfigError::Field { field, .. }) => field,
        other => panic!("expected a field error for {text:?}, got {other:?}"),
    }
}

#[test]
fn bad_files_are_refused_with_the_field_named() {
    assert!(matches!(
        ServiceConfig::from_toml("rate_hz = "),
        Err(ConfigError::Syntax(_))
    ));
    assert_eq!(field_of("rate_hz = \"fast\""), "rate_hz");
    assert_eq!(field_of("rate_hz = 0"), "rate_hz");
    assert_eq!(field_of("rate_hz = 1e6"), "rate_hz");
    assert_eq!(field_of("rte_hz = 50"), "rte_hz");
    assert_eq!(
        field_of("[mpc.optimization]\nhorizn = 1.0"),
        "mpc.optimization.horizn"
    );
    assert_eq!(
        field_of("[mpc.optimization]\nhorizon = \"x\""),
        "mpc.optimization.horizon"
    );
    assert_eq!(field_of("[ik]\ndampng = 0.1"), "ik.dampng");
    assert_eq!(field_of("[mpc]\nstale_after = -1.0"), "mpc.stale_after");
    assert_eq!(
        field_of("[limits]\nlease_timeout_s = 0.1"),
        "limits.lease_timeout_s"
    );
    assert_eq!(field_of("[mpc]\nassist = \"direct\""), "mpc.assist");
    assert_eq!(
        field_of("[mpc]\nvelocity_profile = \"fast\""),
        "mpc.velocity_profile"
    );
    assert_eq!(field_of("skills = [\"wave\", \"spiral\"]"), "skills");
    assert_eq!(field_of("skills = []"), "skills");
    assert_eq!(field_of("robot_id = \"a/b\""), "robot_id");
    assert_eq!(field_of("[net]\nmode = \"satellite\""), "net");
    assert_eq!(
        field_of("[board]\norientation = [1.0, 1.0, 0.0, 0.0]"),
        "board.orientation"
    );
    assert_eq!(field_of("[board]\nmin = [0.5, 0.5]"), "board.max");
    assert_eq!(field_of("[limits]\nmax_speed = nan"), "limits.max_speed");
    assert_eq!(
        field_of("[limits]\nqueue_capacity = 0"),
        "limits.queue_capacity"
    );
    assert_eq!(field_of("[ik]\ndamping = 5.0"), "ik.damping");
    assert_eq!(
        field_of("[mpc.optimization]\nsteps = 0"),
        "mpc.optimization.steps"
    );
}

#[test]
fn skill_files_that_cannot_be_skills_are_refused_without_reading_them_whole() {
    let refusal = |path: &str| {
        let cfg = ServiceConfig {
            skills: vec!["line".into(), format!("file:{path}")],
            ..ServiceConfig::default()
        };
        cfg.skill_set().unwrap_err().to_string()
    };
    // An endless file is read up to the bound, then refused.
    let endless = refusal("/dev/zero");
    assert!(
        endless.contains("skills") && endless.contains("longer than"),
        "{endless}"
    );
    let missing = refusal("/nonexistent/skill.toml");
    assert!(
        missing.contains("cannot read skill file /nonexistent/skill.toml"),
        "{missing}"
    );
}

#[test]
fn the_largest_valid_inputs_fit_their_length_bound() {
    use proto::keys::Stream;
    use proto::v1;
    use proto::Message;
    let limits = InputLimits::default();
    let header = Some(v1::Header {
        stamp_s: 1.7e9,
        seq: u64::MAX,
        sender: "t".repeat(256),
    });
    let vec2 = Some(v1::Vec2 {
        x: -0.123,
        y: 0.456,
    });
    let polygon = v1::Polygon {
        vertices: vec![
            v1::Vec2 {
                x: -0.123,
                y: 0.456
            };
            control_core::constraints::MAX_POLYGON_VERTICES
        ],
        velocity: vec2,
        margin: 0.01,
    };
    let update = v1::ObstacleUpdate {
        header: header.clone(),
        obstacles: (0..limits.max_obstacles as u32)
            .map(|id| v1::Obstacle {
                id: u32::MAX - id,
                shape: Some(v1::obstacle::Shape::Polygon(polygon.clone())),
            })
            .collect(),
    };
    let bound = limits.max_message_bytes(Stream::Obstacles);
    assert!(
        update.encoded_len() <= bound,
        "{} > {bound}",
        update.encoded_len()
    );
    let state = v1::JointState {
        header,
        q_measured: vec![1.0; 7],
        q_commanded: vec![1.0; 7],
        ..v1::JointState::default()
    };
    let bound = limits.max_message_bytes(Stream::JointState);
    assert!(
        state.encoded_len() <= bound / 4,
        "{} vs {bound}",
        state.encoded_len()
    );
}
