//! The binary's clear errors: no joystick, no service, bad settings.

use std::process::Command;

fn client(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_operator-client"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// What `joystick` says on a machine without one: with the opt-in feature, that none was found
/// (CI machines have no input devices); without it, what to install and build.
const NO_JOYSTICK: &[&str] = if cfg!(feature = "joystick") {
    &["no joystick or gamepad found", "cannot read input devices"]
} else {
    &["built without joystick support", "libudev-dev"]
};

#[test]
fn no_joystick_is_a_clear_error_and_a_failure() {
    let (ok, err) = client(&["joystick", "--headless", "--device-wait-s", "0.2"]);
    assert!(!ok);
    let clear = if cfg!(feature = "joystick") {
        NO_JOYSTICK.iter().any(|n| err.contains(n))
    } else {
        NO_JOYSTICK.iter().all(|n| err.contains(n))
    };
    assert!(clear, "{err}");
}

#[test]
fn no_service_is_a_clear_error_after_the_wait() {
    let endpoint = proto::net::free_tcp_endpoint().unwrap();
    let (ok, err) = client(&[
        "script",
        "--headless",
        "--connect",
        &endpoint,
        "--wait-s",
        "0.3",
        "--duration-s",
        "1",
    ]);
    assert!(!ok);
    assert!(
        err.contains("nobody subscribes to skillctl/lwr/joystick"),
        "{err}"
    );
}

#[test]
fn bad_settings_are_named() {
    for (args, needle) in [
        (
            vec!["script", "--headless", "--robot", "a/b"],
            "robot id `a/b`",
        ),
        (
            vec!["script", "--headless", "--profile", "wizard"],
            "profile `wizard`",
        ),
        (
            vec!["script", "--headless", "--mode", "satellite"],
            "mode `satellite`",
        ),
        (
            vec!["joystick", "--headless", "--dead-band", "1.5"],
            if cfg!(feature = "joystick") {
                "dead band 1.5"
            } else {
                NO_JOYSTICK[0]
            },
        ),
        (
            vec!["obstacle", "--edge", "diagonal"],
            "edge report `diagonal`",
        ),
        (
            vec!["replay", "--headless", "missing.csv"],
            "cannot read missing.csv",
        ),
        (vec!["keyboard", "--headless"], "needs the live view"),
    ] {
        let (ok, err) = client(&args);
        assert!(!ok, "{args:?}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// `--record-csv` writes every published sample, and `replay` reads the file back: a
/// demonstration for `service skill learn` (issue 16).
#[test]
fn record_csv_writes_what_was_published() {
    let dir = std::env::temp_dir().join(format!("oc-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("demo.csv");
    let listen = proto::net::free_tcp_endpoint().unwrap();
    let (ok, err) = client(&[
        "--headless",
        "--wait-s",
        "0",
        "--listen",
        &listen,
        "--record-csv",
        csv.to_str().unwrap(),
        "script",
        "--skills",
        "zigzag",
        "--profile",
        "expert",
        "--straight",
        "--duration-s",
        "2",
    ]);
    assert!(ok, "{err}");
    let samples = operator_client::replay::load_csv(std::fs::File::open(&csv).unwrap()).unwrap();
    // 50 Hz for 2 s, a grid point or two either way.
    assert!((95..=102).contains(&samples.len()), "{}", samples.len());
    assert!(samples.iter().all(|s| s.command.deadman));
    assert!(samples.windows(2).all(|w| w[1].t > w[0].t));
    let (ok, err) = client(&[
        "--record-csv",
        "/nonexistent-dir/x.csv",
        "script",
        "--headless",
    ]);
    assert!(
        !ok && err.contains("cannot create /nonexistent-dir/x.csv"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
