//! `service skill learn` and `skills = ["file:…"]` as a user runs them (issue 16): the
//! binary learns a demonstration CSV, the skill file loads, and bad files and recordings are
//! refused with the field or the reason named.

use std::path::{Path, PathBuf};
use std::process::Command;

use simulation::demonstrations::{demonstrate, demonstration_skill, expert_script};

fn service(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_service"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code() == Some(0),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("skill-learn-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `service skill learn --from CSV --name NAME --out OUT`.
fn learn(csv: &Path, name: &str, out: &Path) -> (bool, String, String) {
    let (csv, out) = (csv.to_str().unwrap(), out.to_str().unwrap());
    service(&[
        "skill", "learn", "--from", csv, "--name", name, "--out", out,
    ])
}

/// A demonstration CSV as `operator-client --record-csv` writes it.
fn write_csv(path: &Path, skill: &str, steered: bool) {
    let sk = demonstration_skill(skill)
        .or_else(|| control_core::skill::builtin_skill(skill))
        .unwrap();
    let mut script = expert_script(sk.clone(), 3, 0.0, steered);
    // The line has no pattern parameters.
    script.segments[0].theta.truncate(4 + sk.n_params());
    let (t, h, _) = demonstrate(script, 20.0, 50.0).unwrap();
    let mut text = String::from("t_s,vx,vy,deadman,buttons\n");
    for (t, v) in t.iter().zip(&h) {
        text += &format!("{:.6},{},{},1,1\n", 1.7e9 + t, v[0], v[1]);
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn a_demonstration_is_learned_and_the_skill_file_loads() {
    let dir = scratch("good");
    for skill in ["figure8", "zigzag"] {
        let csv = dir.join(format!("{skill}.csv"));
        write_csv(&csv, skill, false);
        let out = dir.join(format!("{skill}.toml"));
        let (ok, stdout, stderr) = learn(&csv, skill, &out);
        assert!(ok, "{stderr}");
        assert!(stdout.contains("path RMS"), "{stdout}");
        let file =
            control_core::skill::file::SkillFile::parse(&std::fs::read_to_string(&out).unwrap())
                .unwrap();
        let fit = file.fit.unwrap();
        assert!(fit.path_rms_m <= 2e-3, "{skill}: {fit:?}");
    }
    // The service starts with both next to the built-ins.
    let cfg = dir.join("service.toml");
    std::fs::write(
        &cfg,
        format!(
            "skills = [\"line\", \"wave\", \"cycloid\", \"file:{}\", \"file:{}\"]\n",
            dir.join("figure8.toml").display(),
            dir.join("zigzag.toml").display()
        ),
    )
    .unwrap();
    let (ok, stdout, stderr) = service(&["print-config", "--config", cfg.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("figure8.toml"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_skill_files_and_recordings_are_refused_naming_why() {
    let dir = scratch("bad");
    let csv = dir.join("figure8.csv");
    write_csv(&csv, "figure8", false);
    let good = dir.join("figure8.toml");
    let (ok, _, stderr) = learn(&csv, "figure8", &good);
    assert!(ok, "{stderr}");
    let text = std::fs::read_to_string(&good).unwrap();
    let first_cos = text.find("cos = [").unwrap() + "cos = [".len();
    let nan = format!("{}nan, {}", &text[..first_cos], &text[first_cos..]).replacen(
        "sin = [",
        "sin = [0.0, ",
        1,
    );
    for (name, body, want) in [
        (
            "missing",
            text.replace("frequency_per_m = ", "rate = "),
            "frequency_per_m",
        ),
        ("nan", nan, "not finite"),
        (
            "unbounded",
            text.replacen("amplitude_m = [", "amplitude_m = [-inf, ", 1),
            "bounds.amplitude_m",
        ),
        (
            "builtin",
            text.replace("name = \"figure8\"", "name = \"wave\""),
            "built-in",
        ),
    ] {
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, body).unwrap();
        let cfg = dir.join(format!("{name}-service.toml"));
        std::fs::write(
            &cfg,
            format!("skills = [\"line\", \"file:{}\"]\n", file.display()),
        )
        .unwrap();
        let (ok, _, stderr) = service(&["print-config", "--config", cfg.to_str().unwrap()]);
        assert!(!ok, "{name}");
        assert!(
            stderr.contains("skills") && stderr.contains(want),
            "{name}: {stderr}"
        );
    }
    // No pattern (a straight line), a path that only turns, a file that is not a recording.
    for (name, skill, steered, want) in [
        ("line", "line", false, "no periodic pattern"),
        ("board", "figure8", true, "steady stretch"),
    ] {
        let csv = dir.join(format!("{name}.csv"));
        write_csv(&csv, skill, steered);
        let (ok, _, stderr) = service(&[
            "skill",
            "learn",
            "--from",
            csv.to_str().unwrap(),
            "--name",
            "x",
        ]);
        assert!(!ok && stderr.contains(want), "{name}: {stderr}");
    }
    let (ok, _, stderr) = service(&["skill", "learn", "--from", "/etc/hostname", "--name", "x"]);
    assert!(!ok && stderr.contains(".csv or .mcap"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
