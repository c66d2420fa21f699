use super::*;

const GOOD: &str = r#"
name = "figure8"
amplitude_m = 0.04
frequency_per_m = 5.0
[bounds]
amplitude_m = [0.0, 0.3]
frequency_per_m = [1.0, 25.0]
[shape]
winding = 0
sigma = { mean = 0.0, cos = [0.0], sin = [1.0] }
omega = { mean = 1.5708, cos = [0.8], sin = [0.0] }
"#;

fn refusal(text: &str) -> String {
    SkillFile::parse(text).unwrap_err().to_string()
}

#[test]
fn a_good_file_is_a_skill_and_round_trips() {
    let file = SkillFile::parse(GOOD).unwrap();
    let skill = file.skill().unwrap();
    assert_eq!(skill.name(), "figure8");
    assert_eq!(skill.param_names(), &["A", "f", "beta"]);
    assert_eq!(SkillFile::parse(&file.to_toml()).unwrap(), file);
}

#[test]
fn bad_files_are_refused_naming_the_field() {
    let missing = GOOD.replace("frequency_per_m = 5.0\n", "");
    assert!(
        refusal(&missing).contains("frequency_per_m"),
        "{}",
        refusal(&missing)
    );
    let no_shape = GOOD.split("[shape]").next().unwrap().to_owned();
    assert!(refusal(&no_shape).contains("shape"));
    let nan = GOOD.replace("cos = [0.8]", "cos = [nan]");
    assert!(
        refusal(&nan).contains("shape.omega.cos[0]"),
        "{}",
        refusal(&nan)
    );
    let unbounded = GOOD.replace("[1.0, 25.0]", "[1.0, inf]");
    assert!(refusal(&unbounded).contains("bounds.frequency_per_m"));
    let zero = GOOD.replace("sin = [1.0]", "sin = [0.0]");
    assert!(refusal(&zero).contains("zero amplitude"));
    let outside = GOOD.replace("amplitude_m = 0.04", "amplitude_m = 0.5");
    assert!(refusal(&outside).contains("amplitude_m"));
    let builtin = GOOD.replace("\"figure8\"", "\"wave\"");
    assert!(refusal(&builtin).contains("built-in"));
    let unknown = GOOD.replace("[bounds]", "colour = 3\n[bounds]");
    assert!(
        refusal(&unknown).contains("colour"),
        "{}",
        refusal(&unknown)
    );
    let ragged = GOOD.replace("cos = [0.8]", "cos = [0.8, 0.1]");
    assert!(refusal(&ragged).contains("shape.omega"));
    // Including the one winding whose magnitude an i32 cannot hold.
    for w in ["3", "-3", "-2147483648"] {
        let winding = GOOD.replace("winding = 0", &format!("winding = {w}"));
        assert!(
            refusal(&winding).contains("shape.winding"),
            "{w}: {}",
            refusal(&winding)
        );
    }
}
