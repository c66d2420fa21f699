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

#[test]
fn no_joystick_is_a_clear_error_and_a_failure() {
    // CI machines have no input devices.
    let (ok, err) = client(&["joystick", "--headless", "--device-wait-s", "0.2"]);
    assert!(!ok);
    assert!(
        err.contains("no joystick or gamepad found") || err.contains("cannot read input devices"),
        "{err}"
    );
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
            "dead band 1.5",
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
