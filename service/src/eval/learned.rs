//! Learned skills in `service eval` (issue 16): a figure-eight and a zig-zag learned from a
//! simulated expert's 20 s demonstration, then a population of novices performing all five
//! skills against a controller that knows them (`config/population-learned.toml`).
//!
//! Writes each learned skill file (`<name>.toml`), `learned.md` (per-skill table) and
//! `learned-skills.svg` (each learned shape over one period against the expert's true
//! pattern, phase-aligned); the figures go into `metrics.json` under `learned`.

use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

use control_core::mpc::MpcConfig;
use control_core::skill::file::SkillFile;
use control_core::skill::periodic::PhaseShape;
use serde::Serialize;
use simulation::demonstrations::{self, EXPERT_AMPLITUDE_M, EXPERT_FREQUENCY_PER_M};
use simulation::experiments::population::{
    Population, PopulationMetrics, PopulationOperator, SkillFigures,
};
use simulation::experiments::{Part, SessionSpec, SessionTrace};

use super::population;

use crate::plot::{figure, line, Panel, BLUE, ORANGE};

/// One learned skill and how well it explained its demonstration.
#[derive(Clone, Debug, Serialize)]
pub struct LearnedSkill {
    pub name: String,
    pub amplitude_mm: f64,
    pub frequency_per_m: f64,
    pub harmonics: usize,
    /// RMS distance of the model's path from the demonstration, with amplitude and phase
    /// re-fitted per period, and with one of each (mm).
    pub path_rms_mm: f64,
    pub path_rms_fixed_mm: f64,
    pub explained: f64,
    /// RMS distance of the learned shape from the true pattern over a period (mm), both at the
    /// expert's amplitude, best phase.
    pub shape_rms_mm: f64,
}

/// The `learned` object of `metrics.json`.
#[derive(Clone, Debug, Serialize)]
pub struct LearnedSummary {
    pub skills: Vec<LearnedSkill>,
    pub operators_n: usize,
    pub ident_accuracy: f64,
    pub switch_delay_p50_s: f64,
    pub switch_delay_p95_s: f64,
    pub false_switches_per_min: f64,
    pub violations_sc: usize,
    pub by_skill: Vec<SkillFigures>,
}

/// The learned-skills part of an evaluation: its population, the skills learned for it, and
/// its operators.
pub struct LearnedPart {
    pub population: Population,
    pub files: Vec<SkillFile>,
    pub operators: Vec<PopulationOperator>,
}

/// Loads the learned-skills population (`file`, or the shipped one), learns its skills from the
/// simulated expert and queues its sessions against a controller `mpc` that knows them.
pub fn sessions(
    file: Option<&Path>,
    quick: bool,
    mpc: &MpcConfig,
    progress: &(dyn Fn(String) + Sync),
) -> Result<(LearnedPart, Vec<(Part, SessionSpec)>), String> {
    let population = population::load_or(file, population::LEARNED_POPULATION, quick)?;
    progress(format!(
        "eval: learning {} from a simulated expert's demonstration",
        population.learned.join(", ")
    ));
    let files = learn_all(&population.learned)?;
    // The sessions run the skills just learned, not a second learning of the same ones.
    let skills = Population::skills_from(&files).map_err(|e| e.to_string())?;
    let (operators, sessions) = population::tagged(&population, mpc, &skills)?;
    let part = LearnedPart {
        population,
        files,
        operators,
    };
    Ok((part, sessions))
}

/// Measures the part's traces and writes its files into `out` ([`report`]).
pub fn measure(
    part: &LearnedPart,
    sessions: &[(Part, SessionSpec)],
    traces: &[SessionTrace],
    mpc: &MpcConfig,
    out: &Path,
    written: &mut Vec<PathBuf>,
) -> Result<LearnedSummary, String> {
    let specs: Vec<SessionSpec> = sessions.iter().map(|(_, s)| s.clone()).collect();
    let metrics = part
        .population
        .evaluate(
            &part.operators,
            &specs,
            traces,
            population::plan_speed_limit(mpc),
        )
        .map_err(|e| e.to_string())?;
    report(&part.files, metrics, out, written)
}

/// The learned skill files of `names`, learned from the simulated expert.
pub fn learn_all(names: &[String]) -> Result<Vec<SkillFile>, String> {
    names
        .iter()
        .map(|n| demonstrations::learned(n).map_err(|e| e.to_string()))
        .collect()
}

/// Two closed curves and their RMS distance (m).
type Aligned = (Vec<[f64; 2]>, Vec<[f64; 2]>, f64);

/// `(true, learned)` offsets `(along, lateral)` over one period at the expert's amplitude,
/// the learned one shifted to the phase that fits the truth best, and their RMS distance (m).
fn aligned_shapes(file: &SkillFile) -> Option<Aligned> {
    let truth = demonstrations::demonstration_shape(&file.name)?;
    const N: usize = 256;
    let at = |shape: &dyn PhaseShape, phi: f64| {
        let (s, w) = (shape.sigma(phi)[0], shape.omega(phi)[0]);
        [
            EXPERT_AMPLITUDE_M * s * w.cos(),
            EXPERT_AMPLITUDE_M * s * w.sin(),
        ]
    };
    let phis: Vec<f64> = (0..=N).map(|i| TAU * i as f64 / N as f64).collect();
    let t: Vec<[f64; 2]> = phis.iter().map(|&p| at(truth.as_ref(), p)).collect();
    let ms = |shift: f64| -> f64 {
        phis[..N]
            .iter()
            .zip(&t)
            .map(|(&p, a)| {
                let b = at(&file.shape, p + shift);
                (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
            })
            .sum::<f64>()
            / N as f64
    };
    let best = (0..720)
        .map(|k| TAU * k as f64 / 720.0)
        .min_by(|a, b| ms(*a).total_cmp(&ms(*b)))?;
    let l = phis.iter().map(|&p| at(&file.shape, p + best)).collect();
    let rms = ms(best).sqrt();
    Some((t, l, rms))
}

/// Summarises the learned population's metrics, writes the skill files, the table and the
/// figure into `out`.
pub fn report(
    files: &[SkillFile],
    metrics: PopulationMetrics,
    out: &Path,
    written: &mut Vec<PathBuf>,
) -> Result<LearnedSummary, String> {
    let mut skills = Vec::new();
    let mut panels = Vec::new();
    for f in files {
        let fit = f.fit.clone().unwrap_or_default();
        let (truth, learned, shape_rms) = aligned_shapes(f).unwrap_or_default();
        let mm = |v: Vec<[f64; 2]>| v.into_iter().map(|p| [1e3 * p[0], 1e3 * p[1]]).collect();
        panels.push(Panel {
            title: format!(
                "{}: learned shape vs the expert's pattern (RMS {:.2} mm)",
                f.name,
                1e3 * shape_rms
            ),
            x_label: "along the path (mm)".into(),
            y_label: "across (mm)".into(),
            equal_aspect: true,
            marks: vec![line(mm(truth), BLUE, 2.5), line(mm(learned), ORANGE, 1.5)],
            legend: vec![
                ("expert's pattern".into(), BLUE),
                ("learned from 20 s".into(), ORANGE),
            ],
            ..Panel::default()
        });
        skills.push(LearnedSkill {
            name: f.name.clone(),
            amplitude_mm: 1e3 * f.amplitude_m,
            frequency_per_m: f.frequency_per_m,
            harmonics: f.shape.sigma.order(),
            path_rms_mm: 1e3 * fit.path_rms_m,
            path_rms_fixed_mm: 1e3 * fit.path_rms_fixed_m,
            explained: fit.explained,
            shape_rms_mm: 1e3 * shape_rms,
        });
        write(out, &format!("{}.toml", f.name), &f.to_toml(), written)?;
    }
    let summary = LearnedSummary {
        skills,
        operators_n: metrics.operators_n,
        ident_accuracy: metrics.ident_accuracy,
        switch_delay_p50_s: metrics.switch_delay_p50_s,
        switch_delay_p95_s: metrics.switch_delay_p95_s,
        false_switches_per_min: metrics.false_switches_per_min,
        violations_sc: metrics.violations_sc,
        by_skill: metrics.by_skill,
    };
    write(
        out,
        "learned-skills.svg",
        &figure(&panels, 2, 460.0, 340.0),
        written,
    )?;
    write(out, "learned.md", &table(&summary), written)?;
    Ok(summary)
}

fn write(out: &Path, name: &str, text: &str, written: &mut Vec<PathBuf>) -> Result<(), String> {
    let path = out.join(name);
    std::fs::write(&path, text).map_err(|e| format!("writing {}: {e}", path.display()))?;
    written.push(path);
    Ok(())
}

/// The per-skill table of `learned.md`.
pub fn table(s: &LearnedSummary) -> String {
    let mut t = format!(
        "# Learned skills\n\nLearned from a simulated expert's 20 s demonstration at {:.0} mm and {:.0} /m:\n\n\
         | skill | amplitude (mm) | rate (/m) | harmonics | path RMS (mm) | one A, β (mm) | explained | shape vs truth (mm) |\n|---|---|---|---|---|---|---|---|\n",
        1e3 * EXPERT_AMPLITUDE_M,
        EXPERT_FREQUENCY_PER_M
    );
    for k in &s.skills {
        t += &format!(
            "| {} | {:.1} | {:.2} | {} | {:.2} | {:.2} | {:.4} | {:.2} |\n",
            k.name,
            k.amplitude_mm,
            k.frequency_per_m,
            k.harmonics,
            k.path_rms_mm,
            k.path_rms_fixed_mm,
            k.explained,
            k.shape_rms_mm
        );
    }
    t += &format!(
        "\n{} novices performing five skills: identification {:.1} %, switch delay p50 {:.2} s (p95 {:.2} s), {:.2} false switches a minute, {} SC violations.\n\n\
         | skill | identified | switch delay p50 (s) | switches | F_x DC | F_x SC | SC / DC |\n|---|---|---|---|---|---|---|\n",
        s.operators_n,
        100.0 * s.ident_accuracy,
        s.switch_delay_p50_s,
        s.switch_delay_p95_s,
        s.false_switches_per_min,
        s.violations_sc
    );
    for b in &s.by_skill {
        t += &format!(
            "| {} | {:.1} % | {:.2} | {} | {:.4} | {:.4} | {:.2} |\n",
            b.skill,
            100.0 * b.ident_accuracy,
            b.switch_delay_p50_s,
            b.switches,
            b.fx_dc,
            b.fx_sc,
            b.fx_sc / b.fx_dc
        );
    }
    t
}
