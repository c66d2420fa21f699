//! `service skill learn`: a periodic skill learned from a recorded demonstration, written as a
//! skill file (`control_core::skill::file`) that `skills = ["file:…"]` loads.
//!
//! The recording is a CSV of joystick samples (`t_s, vx, vy[, deadman]`, as
//! `operator-client --record-csv` writes) or an MCAP session recording of the service (its
//! operator's samples, by their own stamps). Samples with the deadman released count as a
//! released stick (zero velocity; the learner cuts pauses out). Files are read here; the
//! learning is `control_core::skill::learn`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;
use control_core::skill::learn::{learn, LearnOptions};
use operator_client::replay::{load_file, McapSelection};

/// Arguments of `service skill learn`.
#[derive(Args, Debug)]
pub struct LearnArgs {
    /// The demonstration: a .csv of joystick samples or a service .mcap recording.
    #[arg(long)]
    pub from: PathBuf,
    /// The skill's name (letters, digits, `-`, `_`; not a built-in skill's).
    #[arg(long)]
    pub name: String,
    /// Where to write the skill file (default: NAME.toml in the current directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// MCAP: robot id of the recorded joystick channel (if the file has several).
    #[arg(long)]
    pub from_robot: Option<String>,
    /// MCAP: the recorded operator (if the file has several).
    #[arg(long)]
    pub sender: Option<String>,
}

/// Times and commands of a demonstration file; repeated times keep their first sample.
pub fn load_demonstration(
    path: &Path,
    selection: &McapSelection,
) -> Result<(Vec<f64>, Vec<[f64; 2]>), String> {
    let samples = load_file(path, selection).map_err(|e| e.to_string())?;
    let (mut t, mut h) = (Vec::with_capacity(samples.len()), Vec::new());
    for s in samples {
        if t.last().is_some_and(|&last| s.t <= last) {
            continue;
        }
        t.push(s.t);
        h.push(if s.command.deadman {
            s.command.velocity
        } else {
            [0.0, 0.0]
        });
    }
    Ok((t, h))
}

/// Runs `service skill learn`: exit 0 with the file written, 2 on a refusal or an error.
pub fn main(args: LearnArgs) -> ExitCode {
    let selection = McapSelection {
        robot: args.from_robot.clone(),
        sender: args.sender.clone(),
    };
    let (t, h) = match load_demonstration(&args.from, &selection) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let file = match learn(&args.name, &t, &h, &LearnOptions::default()) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("error: {}: {e}", args.from.display());
            return ExitCode::from(2);
        }
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("{}.toml", args.name)));
    if let Err(e) = std::fs::write(&out, file.to_toml()) {
        eprintln!("error: cannot write {}: {e}", out.display());
        return ExitCode::from(2);
    }
    let fit = file.fit.clone().unwrap_or_default();
    println!(
        "learned `{}` from {} samples ({:.1} s of motion, {:.1} periods) -> {}",
        file.name,
        t.len(),
        fit.duration_s,
        fit.periods,
        out.display()
    );
    println!(
        "  amplitude {:.1} mm, rate {:.2} /m ({:.2} Hz at {:.3} m/s), {} harmonics, winding {}",
        1e3 * file.amplitude_m,
        file.frequency_per_m,
        file.frequency_per_m * fit.v0_mps,
        fit.v0_mps,
        file.shape.sigma.order(),
        file.shape.winding
    );
    println!(
        "  explains {:.2} % of the pattern; path RMS {:.2} mm (amplitude and phase re-fitted \
         per period), {:.2} mm with one amplitude and phase",
        100.0 * fit.explained,
        1e3 * fit.path_rms_m,
        1e3 * fit.path_rms_fixed_m
    );
    println!(
        "  use it with: skills = [\"line\", \"wave\", \"cycloid\", \"file:{}\"]",
        out.display()
    );
    ExitCode::SUCCESS
}
