//! Tests of the session settings: the precedence rules of the module docs, one by one.

use super::session::endpoints_for;
use super::*;

fn write(name: &str, text: &str) -> String {
    let dir = std::env::temp_dir().join(format!("proto-net-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.to_string_lossy().into_owned()
}

fn with_file(path: &str) -> NetConfig {
    NetConfig {
        zenoh_config_file: Some(path.to_owned()),
        ..NetConfig::default()
    }
}

#[test]
fn builds_a_config_and_refuses_bad_settings() {
    let cfg = NetConfig::listening(&["tcp/127.0.0.1:0"]);
    assert!(cfg.resolve(&SERVICE_DEFAULTS).is_ok());
    let bad_mode = NetConfig {
        mode: Some("satellite".into()),
        ..NetConfig::default()
    };
    assert!(bad_mode.resolve(&SERVICE_DEFAULTS).is_err());
    let bad_endpoint = NetConfig::connecting(&["not an endpoint"]);
    assert!(bad_endpoint.resolve(&ATTACHED_DEFAULTS).is_err());
    let missing = with_file("/nonexistent/zenoh.json5");
    let err = missing.resolve(&ATTACHED_DEFAULTS).unwrap_err().0;
    assert!(err.contains("cannot read"), "{err}");
}

#[test]
fn defaults_fill_what_nobody_said_without_a_file() {
    let (_, r) = NetConfig::default().resolve(&SERVICE_DEFAULTS).unwrap();
    assert_eq!((r.mode.as_str(), r.mode_from), ("peer", Source::Default));
    assert_eq!(r.listen, vec![LOCAL_ENDPOINT.to_string()]);
    assert!(r.connect.is_empty() && r.loopback_only && !r.multicast_scouting);
    let (_, r) = NetConfig::default().resolve(&ATTACHED_DEFAULTS).unwrap();
    assert_eq!(r.connect, vec![LOCAL_ENDPOINT.to_string()]);
    assert!(r.listen.is_empty(), "an attached node listens nowhere");
    // A client never takes the default listeners.
    let client = NetConfig {
        mode: Some("client".into()),
        ..NetConfig::default()
    };
    let (_, r) = client.resolve(&SERVICE_DEFAULTS).unwrap();
    assert!(r.listen.is_empty());
    let remote = NetConfig::connecting(&["tcp/10.1.2.3:7447"]);
    assert!(!remote.resolve(&ATTACHED_DEFAULTS).unwrap().1.loopback_only);
}

#[test]
fn a_file_beats_every_default_and_a_node_with_a_file_listens_only_where_it_says() {
    // The deployed bridge's case: mode and endpoints only in the file.
    let path = write(
        "client.json5",
        r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7611"] } }"#,
    );
    let (config, r) = with_file(&path).resolve(&ATTACHED_DEFAULTS).unwrap();
    assert_eq!((r.mode.as_str(), r.mode_from), ("client", Source::File));
    assert_eq!(
        (r.connect.clone(), r.connect_from),
        (vec!["tcp/127.0.0.1:7611".to_string()], Source::File)
    );
    assert!(r.listen.is_empty() && r.overrides.is_empty() && !r.loopback_only);
    assert_eq!(config.get_json("mode").unwrap(), "\"client\"");
    // A peer file with no listen endpoints: no listener at all (zenoh's own default would
    // open tcp/[::]:<random>).
    let path = write("peer.json5", r#"{ mode: "peer" }"#);
    let (config, r) = with_file(&path).resolve(&SERVICE_DEFAULTS).unwrap();
    assert!(r.listen.is_empty() && r.connect.is_empty());
    let listen: serde_json::Value =
        serde_json::from_str(&config.get_json("listen/endpoints").unwrap()).unwrap();
    assert_eq!(endpoints_for(&listen, "peer"), Vec::<String>::new());
    // Per-mode endpoint lists are read for the effective mode.
    let path = write(
        "router.json5",
        r#"{ mode: "router", listen: { endpoints: { router: ["tcp/127.0.0.1:7612"], peer: [] } } }"#,
    );
    let (_, r) = with_file(&path).resolve(&ROUTER_DEFAULTS).unwrap();
    assert_eq!(r.listen, vec!["tcp/127.0.0.1:7612".to_string()]);
}

#[test]
fn an_explicit_setting_beats_the_file_and_says_so() {
    let path = write(
        "explicit.json5",
        r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7613"] },
             scouting: { multicast: { enabled: true } } }"#,
    );
    let cfg = NetConfig {
        mode: Some("peer".into()),
        connect: Some(vec!["tcp/127.0.0.1:7614".into()]),
        ..with_file(&path)
    };
    let (_, r) = cfg.resolve(&ATTACHED_DEFAULTS).unwrap();
    assert_eq!((r.mode.as_str(), r.mode_from), ("peer", Source::Explicit));
    assert_eq!(r.connect, vec!["tcp/127.0.0.1:7614".to_string()]);
    assert_eq!(r.overrides.len(), 2, "{:?}", r.overrides);
    assert!(r.overrides[0].contains("mode `peer`") && r.overrides[0].contains("`client`"));
    assert!(r.multicast_scouting, "the file's scouting stands");
    // Saying what the file says is no override.
    let same = NetConfig {
        mode: Some("client".into()),
        ..with_file(&path)
    };
    assert!(same
        .resolve(&ATTACHED_DEFAULTS)
        .unwrap()
        .1
        .overrides
        .is_empty());
}

#[test]
fn flags_are_explicit_only_when_typed() {
    let args = NetArgs::default();
    assert_eq!(args.net_config(), NetConfig::default());
    let args = NetArgs {
        connect: vec!["tcp/127.0.0.1:1".into()],
        ..NetArgs::default()
    };
    assert_eq!(
        args.net_config().connect,
        Some(vec!["tcp/127.0.0.1:1".into()])
    );
    assert_eq!(args.net_config().listen, None);
}

#[test]
fn tls_and_access_control_are_seen_in_the_file() {
    let path = write(
        "tls.json5",
        r#"{ mode: "router", listen: { endpoints: ["tls/127.0.0.1:7615"] },
             transport: { link: { tls: { root_ca_certificate: "/x/ca.pem", enable_mtls: true } } },
             access_control: { enabled: true, default_permission: "deny" } }"#,
    );
    let (_, r) = with_file(&path).resolve(&ROUTER_DEFAULTS).unwrap();
    assert!(r.tls_endpoints && r.tls_configured && r.mtls && r.access_control);
    assert!(r.summary().contains("tls true"), "{}", r.summary());
}

#[test]
fn loopback_endpoints_are_recognised() {
    for e in [
        "tcp/127.0.0.1:7447",
        "tcp/[::1]:7447",
        "tls/localhost:7448",
        "tcp/127.0.0.5:1#iface=lo",
    ] {
        assert!(is_loopback_endpoint(e), "{e}");
    }
    for e in [
        "tcp/0.0.0.0:7447",
        "tcp/[::]:0",
        "tcp/10.0.0.1:7447",
        "garbage",
    ] {
        assert!(!is_loopback_endpoint(e), "{e}");
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn two_peers_exchange_a_control_sample_on_loopback() {
    let endpoint = free_tcp_endpoint().unwrap();
    let (listener, _) = NetConfig::listening(&[&endpoint])
        .resolve(&SERVICE_DEFAULTS)
        .unwrap();
    let a = zenoh::open(listener).await.unwrap();
    let (connector, _) = NetConfig::connecting(&[&endpoint])
        .resolve(&ATTACHED_DEFAULTS)
        .unwrap();
    let b = zenoh::open(connector).await.unwrap();
    let sub = a
        .declare_subscriber("skillctl/test/joystick")
        .await
        .unwrap();
    let publisher = control_publisher(&b, "skillctl/test/joystick".into())
        .await
        .unwrap();
    let mut got = None;
    for _ in 0..200 {
        publisher.put(vec![1u8, 2, 3]).await.unwrap();
        if let Ok(Some(s)) =
            tokio::time::timeout(std::time::Duration::from_millis(20), sub.recv_async())
                .await
                .map(|r| r.ok())
        {
            got = Some(s.payload().to_bytes().to_vec());
            break;
        }
    }
    assert_eq!(got, Some(vec![1, 2, 3]));
}

#[test]
fn open_sessions_are_warned_about() {
    let wide = NetConfig::listening(&["tcp/0.0.0.0:7447"]);
    let (_, r) = wide.resolve(&SERVICE_DEFAULTS).unwrap();
    assert!(
        r.warnings().iter().any(|w| w.contains("plain text")),
        "{:?}",
        r.warnings()
    );
    assert!(r.report().iter().any(|l| l.starts_with("warning")));
    let (_, local) = NetConfig::default().resolve(&SERVICE_DEFAULTS).unwrap();
    assert!(local.warnings().is_empty(), "{:?}", local.warnings());
    let path = write(
        "tls-no-mtls.json5",
        r#"{ mode: "router", listen: { endpoints: ["tls/0.0.0.0:7448"] },
             transport: { link: { tls: { listen_certificate: "/x/c.pem" } } } }"#,
    );
    let (_, r) = with_file(&path).resolve(&ROUTER_DEFAULTS).unwrap();
    let w = r.warnings();
    assert!(w.iter().any(|w| w.contains("client certificates")), "{w:?}");
    assert!(w.iter().any(|w| w.contains("access control")), "{w:?}");
}

#[test]
fn the_control_queue_is_set_unless_the_file_sets_it() {
    let queue = |c: &zenoh::Config| {
        c.get_json("transport/link/tx/queue/size/real_time")
            .unwrap()
    };
    let wait = |c: &zenoh::Config| {
        c.get_json("transport/link/tx/queue/congestion_control/drop/wait_before_drop")
            .unwrap()
    };
    let (c, _) = NetConfig::default().resolve(&ATTACHED_DEFAULTS).unwrap();
    assert_eq!((queue(&c), wait(&c)), ("16".into(), "10000".into()));
    let path = write(
        "queue.json5",
        r#"{ mode: "client", transport: { link: { tx: { queue: { size: { real_time: 4 } } } } } }"#,
    );
    let (c, _) = with_file(&path).resolve(&ATTACHED_DEFAULTS).unwrap();
    assert_eq!((queue(&c), wait(&c)), ("4".into(), "10000".into()));
}

#[test]
fn the_largest_message_reassembled_is_bounded_unless_the_file_says_otherwise() {
    let limit = |c: &zenoh::Config| c.get_json("transport/link/rx/max_message_size").unwrap();
    for defaults in [&SERVICE_DEFAULTS, &ATTACHED_DEFAULTS, &ROUTER_DEFAULTS] {
        let (c, _) = NetConfig::default().resolve(defaults).unwrap();
        assert_eq!(limit(&c), (8 << 20).to_string());
    }
    let path = write(
        "rx.json5",
        r#"{ mode: "client", transport: { link: { rx: { max_message_size: 65536 } } } }"#,
    );
    let (c, _) = with_file(&path).resolve(&ATTACHED_DEFAULTS).unwrap();
    assert_eq!(limit(&c), "65536");
}
