//! The velocity profile in `service eval` (issue 16): the first operators of each group of the
//! standard population, run under both timing laws (`mpc.velocity_profile`) on the same
//! commands.
//!
//! Only the other law's shared-control sessions are run here. The direct-control sessions and
//! those under the configured law are the population's own: a subset of the population draws
//! each operator from that operator's own seeded stream, so its operators are the population's
//! first ones, and direct control does not depend on the timing law.
//!
//! Per law and skill: the robot's path-speed coefficient of variation within a settled
//! pattern period (`period_speed_cv`), F_x, and identification and violations; for `path`, the
//! shape it draws against the one the paper's law drew (`shape_distances`). Writes
//! `profile.md`; the figures go into `metrics.json` under `velocity_profile`.

use std::path::{Path, PathBuf};

use control_core::mpc::{Assist, MpcConfig};
use control_core::profile::VelocityProfile;
use serde::Serialize;
use simulation::experiments::population::{
    percentile, shape_distances, Population, PopulationOperator, SETTLE_S,
};
use simulation::experiments::{Part, SessionSpec, SessionTrace};

/// Operators per group of the population that the comparison runs.
pub const OPERATORS_PER_GROUP: usize = 4;
/// Both laws, in the order their sessions are queued.
const LAWS: [VelocityProfile; 2] = [VelocityProfile::Underlying, VelocityProfile::Path];

/// One skill under one law.
#[derive(Clone, Debug, Serialize)]
pub struct ProfileSkill {
    pub skill: String,
    pub speed_cv_p50: f64,
    pub speed_cv_p90: f64,
    pub periods: usize,
    pub fx_dc: f64,
    pub fx_sc: f64,
    /// RMS distance of each settled period's shape from the paper's law's (mm); NaN for it.
    pub shape_rms_mm_p50: f64,
    pub shape_rms_mm_p90: f64,
}

/// One law.
#[derive(Clone, Debug, Serialize)]
pub struct ProfileLaw {
    pub profile: VelocityProfile,
    pub ident_accuracy: f64,
    pub violations_sc: usize,
    pub plan_speed_max_ratio: f64,
    pub skills: Vec<ProfileSkill>,
}

/// The `velocity_profile` object of `metrics.json`.
#[derive(Clone, Debug, Serialize)]
pub struct ProfileSummary {
    pub operators_n: usize,
    /// The service's default law.
    pub default: VelocityProfile,
    pub laws: Vec<ProfileLaw>,
}

/// What [`sessions`] queues: the population subset, its operators and their sessions.
pub type Queued = (
    Population,
    Vec<PopulationOperator>,
    Vec<(Part, SessionSpec)>,
);

/// The law `mpc` does not run: the one whose sessions [`sessions`] adds.
fn other_law(mpc: &MpcConfig) -> VelocityProfile {
    match mpc.velocity_profile {
        VelocityProfile::Underlying => VelocityProfile::Path,
        VelocityProfile::Path => VelocityProfile::Underlying,
    }
}

/// The comparison's population subset, its operators, and the sessions it adds to the
/// population's: one shared-control session per operator under the other law.
pub fn sessions(population: &Population, mpc: &MpcConfig) -> Result<Queued, String> {
    let subset = population.subset(OPERATORS_PER_GROUP);
    let ops = subset.operators().map_err(|e| e.to_string())?;
    let cfg = MpcConfig {
        velocity_profile: other_law(mpc),
        ..mpc.clone()
    };
    let sessions = subset.sessions(&ops, &cfg).map_err(|e| e.to_string())?;
    let shared = sessions
        .into_iter()
        .filter(|s| s.mpc.assist == Assist::Shared)
        .map(|s| (Part::Population, s))
        .collect();
    Ok((subset, ops, shared))
}

/// The population's operators, sessions and traces (two per operator, direct control first),
/// which the comparison reuses.
pub type Main<'a> = (
    &'a [PopulationOperator],
    &'a [(Part, SessionSpec)],
    &'a [SessionTrace],
);

/// One law's sessions and traces, two per operator, direct control first.
type LawRun = (Vec<SessionSpec>, Vec<SessionTrace>);

/// Per law (in [`LAWS`]' order), the `2 × ops` sessions and traces of the comparison: the
/// population's, with the other law's shared-control ones in their place under that law.
fn by_law(
    ops: &[PopulationOperator],
    (main_ops, main_specs, main_traces): Main,
    added: (&[(Part, SessionSpec)], &[SessionTrace]),
    mpc: &MpcConfig,
) -> Result<Vec<LawRun>, String> {
    if added.0.len() != ops.len() || added.1.len() != ops.len() {
        return Err(format!(
            "velocity profile: {} traces for {} operators",
            added.1.len(),
            ops.len()
        ));
    }
    // Each operator's place in the population.
    let main_index = ops
        .iter()
        .map(|op| {
            main_ops
                .iter()
                .position(|m| m.label == op.label)
                .filter(|&i| 2 * i + 1 < main_traces.len() && 2 * i + 1 < main_specs.len())
                .ok_or_else(|| format!("velocity profile: {} is not in the population", op.label))
        })
        .collect::<Result<Vec<usize>, String>>()?;
    let mut out = Vec::new();
    for law in LAWS {
        let (mut specs, mut traces) = (Vec::new(), Vec::new());
        for (j, &i) in main_index.iter().enumerate() {
            specs.push(main_specs[2 * i].1.clone());
            traces.push(main_traces[2 * i].clone());
            let (spec, trace) = if law == mpc.velocity_profile {
                (&main_specs[2 * i + 1].1, &main_traces[2 * i + 1])
            } else {
                (&added.0[j].1, &added.1[j])
            };
            specs.push(spec.clone());
            traces.push(trace.clone());
        }
        out.push((specs, traces));
    }
    Ok(out)
}

/// Measures the comparison (the population's sessions, and those [`sessions`] added, in its
/// order) and writes `profile.md`.
pub fn report(
    (population, ops): (&Population, &[PopulationOperator]),
    main: Main,
    added: (&[(Part, SessionSpec)], &[SessionTrace]),
    mpc: &MpcConfig,
    out: &Path,
    files: &mut Vec<PathBuf>,
) -> Result<ProfileSummary, String> {
    let runs = by_law(ops, main, added, mpc)?;
    let window = SETTLE_S;
    let limit = super::population::plan_speed_limit(mpc);
    let mut laws = Vec::new();
    for (law, (specs, traces)) in LAWS.iter().zip(&runs) {
        let m = population
            .evaluate(ops, specs, traces, limit)
            .map_err(|e| e.to_string())?;
        let skills = m
            .by_skill
            .iter()
            .enumerate()
            .filter(|(_, s)| s.speed_periods > 0)
            .map(|(i, s)| {
                let mut shape = Vec::new();
                if *law != VelocityProfile::Underlying {
                    // SC traces are the odd ones; the reference law's come first.
                    let retimed = traces.iter().skip(1).step_by(2);
                    let reference = runs[0].1.iter().skip(1).step_by(2);
                    for ((a, b), op) in retimed.zip(reference).zip(ops) {
                        let from = a.cycles.first().map_or(0.0, |c| c.t) + window;
                        shape.extend(shape_distances(a, b, i, 1.0 / op.frequency_hz, from));
                    }
                }
                ProfileSkill {
                    skill: s.skill.clone(),
                    speed_cv_p50: s.speed_cv_p50,
                    speed_cv_p90: s.speed_cv_p90,
                    periods: s.speed_periods,
                    fx_dc: s.fx_dc,
                    fx_sc: s.fx_sc,
                    shape_rms_mm_p50: 1e3 * percentile(&shape, 0.5),
                    shape_rms_mm_p90: 1e3 * percentile(&shape, 0.9),
                }
            })
            .collect();
        laws.push(ProfileLaw {
            profile: *law,
            ident_accuracy: m.ident_accuracy,
            violations_sc: m.violations_sc,
            plan_speed_max_ratio: m.plan_speed_max_ratio,
            skills,
        });
    }
    let summary = ProfileSummary {
        operators_n: ops.len(),
        default: mpc.velocity_profile,
        laws,
    };
    super::write(out, "profile.md", &table(&summary), files)?;
    Ok(summary)
}

/// The comparison table of `profile.md`.
pub fn table(s: &ProfileSummary) -> String {
    let mut t = format!(
        "# Velocity profile\n\n{} novices of the standard population on the same commands under \
         both timing laws (`mpc.velocity_profile`; the default is `{}`). Speed CV: the robot's \
         path speed within a settled pattern period. Shape: RMS distance of each period from \
         the path the `underlying` law drew, once shifted onto it.\n\n\
         | law | skill | speed CV p50 | p90 | periods | F_x DC | F_x SC | shape p50 (mm) | p90 (mm) |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        s.operators_n,
        law_name(s.default)
    );
    for law in &s.laws {
        for k in &law.skills {
            t += &format!(
                "| {} | {} | {:.3} | {:.3} | {} | {:.4} | {:.4} | {:.2} | {:.2} |\n",
                law_name(law.profile),
                k.skill,
                k.speed_cv_p50,
                k.speed_cv_p90,
                k.periods,
                k.fx_dc,
                k.fx_sc,
                k.shape_rms_mm_p50,
                k.shape_rms_mm_p90
            );
        }
    }
    t += "\n";
    for law in &s.laws {
        t += &format!(
            "- {}: identification {:.1} %, {} SC violations, fastest plan {:.2} of the limit.\n",
            law_name(law.profile),
            100.0 * law.ident_accuracy,
            law.violations_sc,
            law.plan_speed_max_ratio
        );
    }
    t
}

/// The law's name in configuration.
fn law_name(p: VelocityProfile) -> &'static str {
    match p {
        VelocityProfile::Underlying => "underlying",
        VelocityProfile::Path => "path",
    }
}
