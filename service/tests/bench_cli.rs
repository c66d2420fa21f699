//! `service bench --config`: the cycles run with the file's `[mpc]` settings, and a bad file is
//! refused before any cycle, naming the field.

use std::process::Command;

fn bench(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_service"))
        .args(["bench", "--json", "--unpaced", "--cycles", "150"])
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn shared_cycles(stdout: &str) -> u64 {
    let last = stdout.lines().last().expect("a JSON line");
    let json: serde_json::Value = serde_json::from_str(last).expect("JSON");
    json["shared_cycles"].as_u64().expect("shared_cycles")
}

#[test]
fn the_config_file_sets_the_controller_and_a_bad_one_is_refused() {
    let dir = std::env::temp_dir().join(format!("bench-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (code, stdout, stderr) = bench(&[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(shared_cycles(&stdout) > 0, "{stdout}");

    let direct = dir.join("direct.toml");
    std::fs::write(&direct, "assist = \"direct\"\n[mpc]\njunction_s = 0.1\n").unwrap();
    let (code, stdout, stderr) = bench(&["--config", direct.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(shared_cycles(&stdout), 0, "{stdout}");

    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[mpc]\njunction_s = -1.0\n").unwrap();
    let (code, _, stderr) = bench(&["--config", bad.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("junction_s"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
