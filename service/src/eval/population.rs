//! The operator population of `service eval`: loads the population (TOML), runs its sessions
//! on the workers, measures them with the core, replays the detector over its settings, and
//! writes the per-operator table and the delay / false-switch figure.

use std::path::Path;

use control_core::identify::IdentifierConfig;
use control_core::mpc::MpcConfig;
use control_core::skill::Skill;
use simulation::experiments::population::{
    replay_detector, DetectorPoint, Population, PopulationMetrics, SETTLE_S,
};
use simulation::experiments::{Part, SessionTrace};

use crate::plot::{figure, line, Mark, Panel, BLUE, GREEN, ORANGE, RED};

type Operator = simulation::experiments::population::PopulationOperator;
type Tagged = (Part, simulation::experiments::SessionSpec);

/// The population shipped with the service (`config/population.toml`).
pub const DEFAULT_POPULATION: &str = include_str!("../../config/population.toml");

/// Parses a population file's text.
pub fn parse(text: &str) -> Result<Population, String> {
    let p: Population = toml::from_str(text).map_err(|e| format!("population: {e}"))?;
    p.validate().map_err(|e| format!("population: {e}"))?;
    Ok(p)
}

/// The learned-skills population shipped with the service (`config/population-learned.toml`).
pub const LEARNED_POPULATION: &str = include_str!("../../config/population-learned.toml");

/// The population of a run: `file`, or the shipped one; `quick` keeps one short operator per
/// group.
pub fn load(file: Option<&Path>, quick: bool) -> Result<Population, String> {
    load_or(file, DEFAULT_POPULATION, quick)
}

/// [`load`] with `default` as the shipped population's text.
pub fn load_or(file: Option<&Path>, default: &str, quick: bool) -> Result<Population, String> {
    let text = match file {
        Some(f) => {
            std::fs::read_to_string(f).map_err(|e| format!("reading {}: {e}", f.display()))?
        }
        None => default.to_string(),
    };
    let mut p = parse(&text)?;
    if quick {
        p = p.subset(1);
        p.duration_s = p.duration_s.min(16.0);
        for g in &mut p.groups {
            g.segment_s = [5.0, 6.0];
        }
    }
    Ok(p)
}

/// The plan speed limit the controller runs with (m/s).
pub fn plan_speed_limit(mpc: &MpcConfig) -> f64 {
    mpc.plan_limits.max_speed
}

/// The detector settings of the trade-off figure: the switch threshold at three switching
/// priors, around the controller's own setting.
pub fn detector_settings(base: IdentifierConfig) -> Vec<IdentifierConfig> {
    let mut out = Vec::new();
    for q in [0.003, 0.01, 0.03] {
        for th in [0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99] {
            out.push(IdentifierConfig {
                switch_probability: q,
                switch_threshold: th,
                ..base
            });
        }
    }
    out
}

/// The detector trade-off over the population's shared-control traces.
pub fn detector_frontier(
    population: &Population,
    traces: &[&SessionTrace],
    mpc: &MpcConfig,
) -> Result<Vec<DetectorPoint>, String> {
    replay_detector(
        traces,
        &detector_settings(mpc.identification),
        population.turn_threshold,
        SETTLE_S,
    )
    .map_err(|e| e.to_string())
}

/// Switch delay (p50, p95) against false switches per minute, one line per switching prior.
pub fn detector_figure(points: &[DetectorPoint], current: &PopulationMetrics) -> String {
    let mut marks = Vec::new();
    let mut legend = Vec::new();
    let colors = [BLUE, ORANGE, GREEN];
    let mut qs: Vec<f64> = points.iter().map(|p| p.switch_probability).collect();
    qs.dedup();
    for (i, q) in qs.iter().enumerate() {
        let of: Vec<&DetectorPoint> = points
            .iter()
            .filter(|p| p.switch_probability == *q)
            .collect();
        let c = colors[i % colors.len()];
        let pts = |f: fn(&DetectorPoint) -> f64| -> Vec<[f64; 2]> {
            of.iter()
                .map(|p| [p.false_switches_per_min, f(p)])
                .filter(|p| p[0].is_finite() && p[1].is_finite())
                .collect()
        };
        let p50 = pts(|p| p.switch_delay_p50_s);
        let p95 = pts(|p| p.switch_delay_p95_s);
        marks.push(line(p50.clone(), c, 1.5));
        marks.push(Mark::Points {
            points: p50,
            color: c,
            radius: 3.0,
        });
        marks.push(Mark::Line {
            points: p95,
            color: c,
            width: 1.2,
            dashed: true,
        });
        legend.push((format!("q = {q}: p50 (solid), p95 (dashed)"), c));
    }
    marks.push(Mark::Points {
        points: vec![[current.false_switches_per_min, current.switch_delay_p50_s]],
        color: RED,
        radius: 5.0,
    });
    legend.push(("this run (closed loop), p50".into(), RED));
    let panel = Panel {
        title: "switch delay against false switches as the detector setting varies (threshold 0.5–0.99)"
            .into(),
        x_label: "false switches per minute of steady skill".into(),
        y_label: "switch delay (s)".into(),
        marks,
        legend,
        ..Panel::default()
    };
    // Each switch's delay against the operator's pattern period: the information a detector
    // has after a delay d is d / period of a cycle of the new pattern.
    let pts: Vec<[f64; 2]> = current
        .operators
        .iter()
        .flat_map(|r| {
            let period = 1.0 / r.frequency_hz;
            r.switch_delays_s.iter().map(move |&d| [period, d])
        })
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .collect();
    let by_period = Panel {
        title: "each switch's delay against the operator's pattern period".into(),
        x_label: "pattern period (s)".into(),
        y_label: "switch delay (s)".into(),
        marks: vec![
            Mark::Points {
                points: pts,
                color: BLUE,
                radius: 2.5,
            },
            line(vec![[0.3, 0.3], [2.5, 2.5]], GREEN, 1.0),
        ],
        legend: vec![("delay = one period".into(), GREEN)],
        ..Panel::default()
    };
    figure(&[panel, by_period], 1, 900.0, 420.0)
}

/// The per-operator table as Markdown.
pub fn table(m: &PopulationMetrics) -> String {
    let f = |v: f64, d: usize| {
        if v.is_finite() {
            format!("{v:.d$}")
        } else {
            "–".into()
        }
    };
    let mut s = String::from(
        "| operator | κ_turn 1/m | A cm | f Hz | v m/s | skills | ident % | turns % | straights % | max delay s | missed | false/min | fid. wave | fid. cycloid | tremor SC/DC | plan v max | viol. SC |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &m.operators {
        let turn = if r.steering == simulation::experiments::population::Steering::Board {
            f(r.turn_curvature, 1)
        } else {
            "open".into()
        };
        s.push_str(&format!(
            "| {} | {turn} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.label,
            f(100.0 * r.amplitude_m, 1),
            f(r.frequency_hz, 2),
            f(r.speed_mps, 3),
            r.skills,
            f(100.0 * r.ident_accuracy, 1),
            f(100.0 * r.ident_accuracy_turns, 1),
            f(100.0 * r.ident_accuracy_straights, 1),
            f(r.switch_delay_max_s, 2),
            r.unrecognised,
            f(r.false_switches_per_min, 2),
            f(r.fidelity_ratio_wave, 2),
            f(r.fidelity_ratio_cycloid, 2),
            f(r.tremor_ratio, 2),
            f(r.plan_speed_max_mps, 2),
            r.violations_sc,
        ));
    }
    s
}

/// The sessions of the population against `skills`, tagged for the shared runner.
pub fn tagged(
    population: &Population,
    mpc: &MpcConfig,
    skills: &[Skill],
) -> Result<(Vec<Operator>, Vec<Tagged>), String> {
    let ops = population.operators().map_err(|e| e.to_string())?;
    let sessions = population
        .sessions_with(&ops, mpc, skills)
        .map_err(|e| e.to_string())?
        .into_iter()
        .map(|s| (Part::Population, s))
        .collect();
    Ok((ops, sessions))
}

/// Measures the population's traces and writes `detector.svg` and `population.md` into `out`.
#[allow(clippy::too_many_arguments)]
pub fn measure(
    population: &Population,
    operators: &[Operator],
    sessions: &[Tagged],
    traces: &[SessionTrace],
    mpc: &MpcConfig,
    out: &Path,
    files: &mut Vec<std::path::PathBuf>,
) -> Result<PopulationMetrics, String> {
    let specs: Vec<_> = sessions.iter().map(|(_, s)| s.clone()).collect();
    let metrics = population
        .evaluate(operators, &specs, traces, plan_speed_limit(mpc))
        .map_err(|e| e.to_string())?;
    let shared: Vec<&SessionTrace> = traces.iter().skip(1).step_by(2).collect();
    let points = detector_frontier(population, &shared, mpc)?;
    for (name, text) in [
        ("detector.svg", detector_figure(&points, &metrics)),
        ("population.md", table(&metrics)),
        (
            "detector.json",
            serde_json::to_string_pretty(&points).map_err(|e| e.to_string())?,
        ),
    ] {
        let path = out.join(name);
        std::fs::write(&path, text).map_err(|e| format!("writing {}: {e}", path.display()))?;
        files.push(path);
    }
    Ok(metrics)
}
