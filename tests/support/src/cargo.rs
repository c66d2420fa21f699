//! What cargo resolves for a build: the packages `cargo tree` lists for it.
//!
//! For tests that a build command in the docs links what it should and nothing more (the
//! service's deployment build, the operator client's default build).

use std::collections::BTreeSet;
use std::process::Command;

/// The package names in the normal (not build, not dev) dependency tree that `cargo tree
/// ARGS -e normal` resolves from `dir`, e.g. `["-p", "service", "--no-default-features"]`.
pub fn tree(dir: &str, args: &[&str]) -> BTreeSet<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(dir)
        .arg("tree")
        .args(args)
        .args(["-e", "normal", "--prefix", "none", "--format", "{p}"])
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo tree {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_owned)
        .collect()
}

/// Of `forbidden` (a package, and why it must not be there), those in `tree`, described.
pub fn present(tree: &BTreeSet<String>, forbidden: &[(&str, &str)]) -> Vec<String> {
    forbidden
        .iter()
        .filter(|(name, _)| tree.contains(*name))
        .map(|(name, why)| format!("{name} ({why})"))
        .collect()
}
