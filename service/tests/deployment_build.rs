//! The deployment build links the core, proto and zenoh only.
//!
//! `cargo build --release -p service --no-default-features --features node` (service/README.md,
//! "Building for deployment") must not pull in the robot bridge, the operator client, its
//! terminal UI or joystick stack, CSV, or the simulations: a deployed service carries none of
//! them. And without any feature (how the fuzz targets link it) there is no zenoh at all, so
//! their instrumented build stays short. This asks cargo for the normal dependency tree of
//! exactly those builds and checks the packages in it.

use std::collections::BTreeSet;

/// Packages the deployed service must not contain, with why each would be there.
const FORBIDDEN: &[(&str, &str)] = &[
    (
        "robot-bridge",
        "the bridge runs at the robot, not in the service",
    ),
    (
        "operator-client",
        "the operator client runs at the operator's site",
    ),
    (
        "simulation",
        "simulated operators and experiments are tools",
    ),
    ("ratatui", "the operator client's terminal UI"),
    ("gilrs", "the joystick stack (links libudev)"),
    ("csv", "the operator client's replay of CSV recordings"),
];

fn tree(features: &[&str]) -> BTreeSet<String> {
    let features = features.join(",");
    test_support::cargo::tree(
        env!("CARGO_MANIFEST_DIR"),
        &[
            "-p",
            "service",
            "--no-default-features",
            "--features",
            &features,
        ],
    )
}

#[test]
fn the_deployment_build_links_no_tools() {
    let tree = tree(&["node"]);
    for needed in ["service", "control-core", "proto", "zenoh"] {
        assert!(tree.contains(needed), "{needed} missing from {tree:?}");
    }
    let found = test_support::cargo::present(&tree, FORBIDDEN);
    assert!(
        found.is_empty(),
        "the deployment build links {}",
        found.join(", ")
    );
}

#[test]
fn without_features_the_service_library_links_no_zenoh() {
    let tree = tree(&[]);
    assert!(tree.contains("control-core") && tree.contains("proto"));
    for absent in ["zenoh", "tokio", "robot-bridge", "simulation"] {
        assert!(!tree.contains(absent), "{absent} in {tree:?}");
    }
}
