//! The operator client builds with the Rust toolchain alone (README, "Running the pieces by
//! hand"): its default features leave the joystick stack out, since gilrs links the system's
//! libudev, which a bare machine lacks. A real joystick is the opt-in feature `joystick`.

/// What the default build must not contain, with why.
const FORBIDDEN: &[(&str, &str)] = &[
    ("gilrs", "the joystick stack, the opt-in feature `joystick`"),
    ("libudev-sys", "needs libudev-dev and pkg-config to build"),
];

#[test]
fn the_default_build_needs_no_system_library() {
    let dir = env!("CARGO_MANIFEST_DIR");
    // `cargo run -p operator-client`, and `cargo build --bins` at the workspace's root.
    for args in [&["-p", "operator-client"][..], &["--workspace"][..]] {
        let tree = test_support::cargo::tree(dir, args);
        assert!(tree.contains("operator-client"), "{args:?}: {tree:?}");
        let found = test_support::cargo::present(&tree, FORBIDDEN);
        assert!(found.is_empty(), "{args:?} links {}", found.join(", "));
    }
}

#[test]
fn the_joystick_feature_brings_gilrs() {
    let dir = env!("CARGO_MANIFEST_DIR");
    let tree = test_support::cargo::tree(dir, &["-p", "operator-client", "--features", "joystick"]);
    assert!(tree.contains("gilrs"), "{tree:?}");
}
