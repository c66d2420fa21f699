//! The demo's figures (SVG, drawn with [`crate::plot`]) and its one-file HTML report: the
//! figures inline, the summary and every metric in a table.

use std::fmt::Write;
use std::path::{Path, PathBuf};

use crate::plot::{board_rect, figure, line, Mark, Panel, BLUE, GREEN, GREY, ORANGE, PURPLE, RED};

use super::analysis::{Context, DemoMetrics, Series};
use super::{RECORDING_FILE, REPORT_FILE};

/// The board: the executed trajectory against direct control, the edge's sweep and the
/// closest approach.
pub fn trajectory(series: &Series, ctx: &Context) -> String {
    let scenario = &ctx.scene.scenario;
    let (x0, x1) = scenario.edge_sweep;
    let mut marks = vec![
        board_rect(&ctx.scene.bounds),
        Mark::Rect {
            min: [x0, -0.3],
            max: [x1, 0.3],
            fill: RED,
            opacity: 0.12,
            stroke: None,
        },
    ];
    if let Some((tau, x)) = series.closest {
        let e = scenario.edge_at(tau);
        marks.push(line(vec![e.a, e.b], RED, 2.0));
        marks.push(Mark::Points {
            points: vec![x],
            color: RED,
            radius: 4.0,
        });
    }
    marks.push(line(series.direct.clone(), GREY, 1.0));
    marks.push(line(series.executed.clone(), BLUE, 1.2));
    marks.push(Mark::Points {
        points: vec![ctx.start],
        color: GREEN,
        radius: 4.0,
    });
    let panel = Panel::board_view(
        format!(
            "board trajectory over {:.0} s: executed vs direct control",
            series.session_end_s
        ),
        marks,
        vec![
            ("direct control (operator's raw commands)".into(), GREY),
            ("executed by the robot (measured joints, FK)".into(), BLUE),
            ("edge sweep / edge at closest approach".into(), RED),
            ("start".into(), GREEN),
        ],
    );
    figure(&[panel], 1, 900.0, 560.0)
}

/// The skill posterior of the shared cycles, with the scheduled switch and its recognition.
pub fn posterior(series: &Series, metrics: &DemoMetrics) -> String {
    let colors = [GREY, BLUE, ORANGE, PURPLE, GREEN];
    let mut marks: Vec<Mark> = series
        .posterior
        .iter()
        .enumerate()
        .map(|(i, (_, pts))| Mark::Points {
            points: pts.clone(),
            color: colors[i % colors.len()],
            radius: 1.3,
        })
        .collect();
    let mut legend: Vec<(String, &'static str)> = series
        .posterior
        .iter()
        .enumerate()
        .map(|(i, (name, _))| (format!("P({name})"), colors[i % colors.len()]))
        .collect();
    if let Some(s) = metrics.switch_at_s {
        marks.push(Mark::VLine {
            x: s,
            color: RED,
            dashed: true,
        });
        legend.push(("true switch (wave → cycloid)".into(), RED));
    }
    if let Some(r) = metrics.switch_recognised_at_s {
        marks.push(Mark::VLine {
            x: r,
            color: GREEN,
            dashed: false,
        });
        legend.push(("recognised for good".into(), GREEN));
    }
    let panel = Panel {
        title: "skill posterior in shared control".into(),
        x_label: "session time (s)".into(),
        y_label: "probability".into(),
        marks,
        legend,
        legend_right: true,
        x_range: Some((0.0, series.session_end_s.max(1.0))),
        y_range: Some((-0.02, 1.05)),
        ..Panel::default()
    };
    figure(&[panel], 1, 900.0, 360.0)
}

/// Per-cycle solve times, plan latency and the robot's clearance to the edge.
pub fn timing(series: &Series, metrics: &DemoMetrics) -> String {
    let end = series.session_end_s.max(1.0);
    let cycles = Panel {
        title: format!(
            "service cycle (p50 {:.2} ms, p99 {:.2} ms)",
            metrics.cycle_us_p50 / 1e3,
            metrics.cycle_us_p99 / 1e3
        ),
        x_label: "session time (s)".into(),
        y_label: "cycle time (µs)".into(),
        log_y: true,
        marks: vec![Mark::Points {
            points: series.cycle_us.clone(),
            color: BLUE,
            radius: 1.3,
        }],
        x_range: Some((0.0, end)),
        ..Panel::default()
    };
    let latency = Panel {
        title: format!(
            "plan stamp → bridge receipt (p50 {:.2} ms, p99 {:.2} ms)",
            metrics.plan_latency.p50_ms, metrics.plan_latency.p99_ms
        ),
        x_label: "session time (s)".into(),
        y_label: "latency (ms)".into(),
        log_y: true,
        marks: vec![Mark::Points {
            points: series
                .plan_latency_ms
                .iter()
                .copied()
                .filter(|p| (0.0..=end).contains(&p[0]))
                .collect(),
            color: ORANGE,
            radius: 1.3,
        }],
        x_range: Some((0.0, end)),
        ..Panel::default()
    };
    let margin = metrics.violations.edge_margin_m;
    let (lo, hi) = series
        .edge_clearance
        .iter()
        .fold((margin, margin), |(lo, hi), p| (lo.min(p[1]), hi.max(p[1])));
    let pad = 0.05 * (hi - lo).max(0.01);
    let (lo, hi) = (lo - pad, hi + pad);
    let mut marks: Vec<Mark> = metrics
        .bridge
        .fallbacks
        .iter()
        .map(|f| Mark::Rect {
            min: [f.at_s, lo],
            max: [f.resumed_at_s.unwrap_or(end), hi],
            fill: GREY,
            opacity: 0.3,
            stroke: None,
        })
        .collect();
    marks.push(line(
        series
            .edge_clearance
            .iter()
            .copied()
            .filter(|p| (0.0..=end).contains(&p[0]))
            .collect(),
        BLUE,
        1.0,
    ));
    marks.push(Mark::Line {
        points: vec![[0.0, margin], [end, margin]],
        color: RED,
        width: 1.5,
        dashed: true,
    });
    let clearance = Panel {
        title: "robot's signed distance to the moving edge".into(),
        x_label: "session time (s)".into(),
        y_label: "distance (m)".into(),
        marks,
        legend: vec![
            ("robot".into(), BLUE),
            (format!("margin {:.0} mm", 1e3 * margin), RED),
            ("FRI fallback to monitor (arm held)".into(), GREY),
        ],
        legend_right: true,
        x_range: Some((0.0, end)),
        y_range: Some((lo, hi)),
        ..Panel::default()
    };
    figure(&[cycles, latency, clearance], 1, 900.0, 300.0)
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Every leaf of a JSON value with its dotted path.
fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
    use serde_json::Value;
    let key = |k: &str| {
        if prefix.is_empty() {
            k.to_owned()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        Value::Object(map) if !map.is_empty() => {
            for (k, v) in map {
                flatten(&key(k), v, out);
            }
        }
        Value::Object(_) => out.push((prefix.to_owned(), "(none)".into())),
        Value::Number(n) => out.push((
            prefix.to_owned(),
            match (n.as_u64(), n.as_i64(), n.as_f64()) {
                (Some(u), _, _) => u.to_string(),
                (_, Some(i), _) => i.to_string(),
                (_, _, Some(f)) => format!("{f:.6}")
                    .trim_end_matches('0')
                    .trim_end_matches('.')
                    .to_owned(),
                _ => n.to_string(),
            },
        )),
        Value::Null => out.push((prefix.to_owned(), "—".into())),
        Value::String(s) => out.push((prefix.to_owned(), s.clone())),
        other => out.push((prefix.to_owned(), other.to_string())),
    }
}

/// An SVG document without its XML declaration, for inlining.
fn inline(svg: &str) -> &str {
    match svg.find("<svg") {
        Some(i) => &svg[i..],
        None => svg,
    }
}

/// The HTML report: one self-contained file.
pub fn html(summary: &str, metrics: &DemoMetrics, figures: &[(&str, &str, String)]) -> String {
    let mut out = String::new();
    let _ = write!(
        out,
        r#"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Skill-based shared control — demo report</title>
<style>
body {{ font-family: "DejaVu Sans", Arial, sans-serif; max-width: 960px; margin: 1em auto; color: #222; }}
table {{ border-collapse: collapse; font-size: 13px; }}
td, th {{ border: 1px solid #ccc; padding: 2px 8px; text-align: left; }}
td.v {{ text-align: right; font-family: monospace; }}
p.caption {{ font-size: 13px; color: #555; }}
svg {{ max-width: 100%; height: auto; }}
</style></head><body>
<h1>Skill-based shared control — demo report</h1>
<p><b>{}</b></p>
<p>Service, robot bridge against the simulated LWR controller (FRI over UDP), a simulated novice
operator (wave, then cycloid) and a stand-in tracker with a moving straight edge, all on zenoh over
loopback. Everything below is measured from the recording <a href="{RECORDING_FILE}">{RECORDING_FILE}</a>
(every input and output of the service) and the nodes' own counters.</p>
"#,
        esc(summary)
    );
    for (title, caption, svg) in figures {
        let _ = write!(
            out,
            "<h2>{}</h2>\n{}\n<p class=\"caption\">{}</p>\n",
            esc(title),
            inline(svg),
            esc(caption)
        );
    }
    let mut rows = Vec::new();
    flatten(
        "",
        &serde_json::to_value(metrics).unwrap_or_default(),
        &mut rows,
    );
    out.push_str("<h2>Metrics</h2>\n<p class=\"caption\">The same as metrics.json.</p>\n<table>\n<tr><th>metric</th><th>value</th></tr>\n");
    for (k, v) in rows {
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td class=\"v\">{}</td></tr>",
            esc(&k),
            esc(&v)
        );
    }
    out.push_str("</table>\n</body></html>\n");
    out
}

/// Writes the figures and the report into `out`; returns the report's path.
pub fn write(
    out: &Path,
    metrics: &DemoMetrics,
    series: &Series,
    ctx: &Context,
    summary: &str,
    files: &mut Vec<PathBuf>,
) -> Result<PathBuf, String> {
    let figures = [
        (
            "trajectory.svg",
            "Board trajectory",
            "Blue: where the robot went (measured joint positions through the LWR model's FK, in \
             board coordinates). Grey: where direct control would have gone (the operator's raw \
             commands integrated from the same start). Rectangle: the tracker's board; red band: \
             the edge's sweep (the robot keeps to its right).",
            trajectory(series, ctx),
        ),
        (
            "posterior.svg",
            "Skill posterior",
            "The identifier's posterior per skill in the shared-control cycles; red dashed: the \
             operator's scheduled switch from wave to cycloid; green: from when on every shared \
             cycle chose the cycloid.",
            posterior(series, metrics),
        ),
        (
            "timing.svg",
            "Solve times, latency, clearance",
            "Whole service cycle per cycle (estimation, identification, optimisation, IK); plan \
             stamp to its receipt by the bridge; the robot's signed distance to the edge, grey where the \
             simulated controller had fallen back to monitor mode (missed FRI answers) and held \
             the arm until the bridge re-armed.",
            timing(series, metrics),
        ),
    ];
    let mut inlined = Vec::new();
    for (name, title, caption, svg) in figures {
        let path = out.join(name);
        std::fs::write(&path, &svg).map_err(|e| format!("writing {}: {e}", path.display()))?;
        files.push(path);
        inlined.push((title, caption, svg));
    }
    let path = out.join(REPORT_FILE);
    std::fs::write(&path, html(summary, metrics, &inlined))
        .map_err(|e| format!("writing {}: {e}", path.display()))?;
    files.push(path.clone());
    Ok(path)
}
