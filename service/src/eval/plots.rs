//! The figures of `service eval`, one SVG document each.

use control_core::constraints::Board;
use simulation::experiments::{ConstraintMetrics, LatencyMetrics, SessionTrace, UserStudyMetrics};
use simulation::scenario::Scenario;

use crate::plot::{board_rect, figure, line, Mark, Panel, BLUE, GREEN, GREY, ORANGE, PURPLE, RED};

fn path(trace: &SessionTrace, until: f64) -> Vec<[f64; 2]> {
    trace
        .cycles
        .iter()
        .take_while(|c| c.t <= until)
        .map(|c| c.executed)
        .collect()
}

/// Board trajectories: the moving edge (DC vs SC) and the static boundary (DC, MI, SC).
pub fn trajectories(
    edge_dc: &SessionTrace,
    edge_sc: &SessionTrace,
    scenario: &Scenario,
    edge_until: f64,
    boundary: [&SessionTrace; 3],
    strip: &Board,
) -> String {
    let (x0, x1) = scenario.edge_sweep;
    let mut edge_marks = vec![
        board_rect(&scenario.board()),
        Mark::Rect {
            min: [x0, -0.3],
            max: [x1, 0.3],
            fill: RED,
            opacity: 0.12,
            stroke: None,
        },
    ];
    // Where the edge was when the robot came closest to it.
    if let Some(c) = edge_sc
        .cycles
        .iter()
        .filter(|c| c.t <= edge_until)
        .min_by(|a, b| {
            a.edge_clearance
                .unwrap_or(f64::INFINITY)
                .total_cmp(&b.edge_clearance.unwrap_or(f64::INFINITY))
        })
    {
        let e = scenario.edge_at(c.t);
        edge_marks.push(Mark::Line {
            points: vec![e.a, e.b],
            color: RED,
            width: 2.0,
            dashed: false,
        });
        edge_marks.push(Mark::Points {
            points: vec![c.executed],
            color: RED,
            radius: 4.0,
        });
    }
    edge_marks.push(line(path(edge_dc, edge_until), GREY, 1.0));
    edge_marks.push(line(path(edge_sc, edge_until), BLUE, 1.2));
    let edge_panel = Panel::board_view(
        format!("IV-D moving edge, first {edge_until:.0} s"),
        edge_marks,
        vec![
            ("direct control".into(), GREY),
            ("shared control".into(), BLUE),
            ("edge sweep / closest approach".into(), RED),
        ],
    );
    let [dc, mi, sc] = boundary;
    let boundary_panel = Panel {
        title: "IV-C static boundary (wave, heading into the top edge)".into(),
        x_label: "board x (m)".into(),
        y_label: "board y (m)".into(),
        equal_aspect: true,
        marks: vec![
            board_rect(strip),
            line(path(dc, f64::INFINITY), GREY, 1.0),
            line(path(mi, f64::INFINITY), ORANGE, 1.0),
            line(path(sc, f64::INFINITY), BLUE, 1.2),
        ],
        legend: vec![
            ("direct control".into(), GREY),
            ("minimal intervention".into(), ORANGE),
            ("shared control".into(), BLUE),
        ],
        y_range: Some((-0.2, 0.3)),
        ..Panel::default()
    };
    figure(&[edge_panel, boundary_panel], 1, 900.0, 430.0)
}

/// Posterior over skills against time, with the true switch and its recognition.
pub fn posterior(traces: &[(&str, &SessionTrace, Option<f64>)]) -> String {
    let colors = [GREY, BLUE, ORANGE, PURPLE, GREEN];
    let panels: Vec<Panel> = traces
        .iter()
        .map(|(title, trace, recognised)| {
            let mut marks: Vec<Mark> = trace
                .skills
                .iter()
                .enumerate()
                .map(|(i, _)| {
                    let pts = trace
                        .cycles
                        .iter()
                        .map(|c| [c.t, c.posterior.get(i).copied().unwrap_or(f64::NAN)])
                        .collect();
                    line(pts, colors[i % colors.len()], 1.3)
                })
                .collect();
            for &s in &trace.switch_times {
                marks.push(Mark::VLine {
                    x: s,
                    color: RED,
                    dashed: true,
                });
            }
            if let Some(r) = recognised {
                marks.push(Mark::VLine {
                    x: *r,
                    color: GREEN,
                    dashed: false,
                });
            }
            let mut legend: Vec<(String, &'static str)> = trace
                .skills
                .iter()
                .enumerate()
                .map(|(i, s)| (format!("P({s})"), colors[i % colors.len()]))
                .collect();
            legend.push(("true switch".into(), RED));
            legend.push(("recognised".into(), GREEN));
            Panel {
                title: title.to_string(),
                x_label: "time (s)".into(),
                y_label: "posterior".into(),
                marks,
                legend,
                y_range: Some((-0.02, 1.02)),
                ..Panel::default()
            }
        })
        .collect();
    figure(&panels, 1, 900.0, 300.0)
}

/// `F_h` and `F_x` box plots per skill and mode, with each participant's value.
pub fn user_study(m: &UserStudyMetrics) -> String {
    let groups: Vec<(String, String)> = m
        .groups
        .iter()
        .map(|g| (g.skill.clone(), g.mode.clone()))
        .collect();
    let panel = |title: &str, label: &str, value: fn(&simulation::experiments::Trial) -> f64| {
        let mut marks = Vec::new();
        for (i, (skill, mode)) in groups.iter().enumerate() {
            let color = if mode == "sc" { BLUE } else { GREY };
            let values: Vec<f64> = m
                .trials
                .iter()
                .filter(|t| &t.skill == skill && &t.mode == mode)
                .map(value)
                .collect();
            let n = values.len().max(1) as f64;
            marks.push(Mark::Points {
                points: values
                    .iter()
                    .enumerate()
                    .map(|(k, v)| [i as f64 - 0.25 + 0.5 * (k as f64 + 0.5) / n, *v])
                    .collect(),
                color,
                radius: 3.0,
            });
            marks.push(Mark::BoxPlot {
                x: i as f64,
                half_width: 0.28,
                values,
                color,
            });
        }
        Panel {
            title: title.into(),
            y_label: label.into(),
            log_y: true,
            categories: groups
                .iter()
                .map(|(s, mode)| format!("{s} {}", mode.to_uppercase()))
                .collect(),
            marks,
            ..Panel::default()
        }
    };
    figure(
        &[
            panel("F_h of the commands (m²/s³)", "F_h", |t| t.fh),
            panel("F_x of the robot's path (m²/s)", "F_x", |t| t.fx),
        ],
        2,
        520.0,
        380.0,
    )
}

/// Violating cycles and deepest violation per mode, IV-C and IV-D.
pub fn violations(boundary: &ConstraintMetrics, edge: &ConstraintMetrics) -> String {
    let modes = ["dc", "mi", "sc"];
    let colors = [GREY, ORANGE, BLUE];
    let top = |value: fn(&simulation::experiments::ModeSummary) -> f64| {
        let max = [boundary, edge]
            .iter()
            .flat_map(|e| e.modes.iter().map(value))
            .fold(0.0f64, f64::max);
        Some((0.0, 1.35 * max.max(1e-3)))
    };
    let bars = |value: fn(&simulation::experiments::ModeSummary) -> f64, log: bool| {
        let mut marks = Vec::new();
        for (g, exp) in [boundary, edge].iter().enumerate() {
            for (k, mode) in modes.iter().enumerate() {
                let Some(s) = exp.mode(mode) else { continue };
                let v = value(s);
                let x = g as f64 + (k as f64 - 1.0) * 0.25;
                marks.push(Mark::Rect {
                    min: [x - 0.11, if log { 1e-3 } else { 0.0 }],
                    max: [x + 0.11, v.max(if log { 1e-3 } else { 0.0 })],
                    fill: colors[k],
                    opacity: 0.85,
                    stroke: None,
                });
                marks.push(Mark::Text {
                    at: [x, v.max(if log { 1e-3 } else { 0.0 })],
                    text: format!("{v:.3}"),
                    color: "#222",
                });
            }
        }
        marks
    };
    fn percent(s: &simulation::experiments::ModeSummary) -> f64 {
        100.0 * s.safety.violating_cycles as f64 / s.safety.cycles.max(1) as f64
    }
    fn depth_mm(s: &simulation::experiments::ModeSummary) -> f64 {
        1e3 * s.safety.max_depth_m
    }
    let legend = vec![
        ("direct control".into(), GREY),
        ("minimal intervention".into(), ORANGE),
        ("shared control".into(), BLUE),
    ];
    let categories = vec![
        "IV-C static boundary".to_string(),
        "IV-D moving edge".to_string(),
    ];
    figure(
        &[
            Panel {
                title: "cycles with a violation (%)".into(),
                y_label: "% of cycles".into(),
                categories: categories.clone(),
                marks: bars(percent, false),
                y_range: top(percent),
                legend: legend.clone(),
                legend_right: true,
                ..Panel::default()
            },
            Panel {
                title: "deepest violation (mm)".into(),
                y_label: "mm".into(),
                categories,
                marks: bars(depth_mm, false),
                y_range: top(depth_mm),
                legend,
                legend_right: true,
                ..Panel::default()
            },
        ],
        2,
        520.0,
        380.0,
    )
}

/// The latency sweep: errors against the one-way delay, with and without compensation.
pub fn latency(m: &LatencyMetrics) -> String {
    let series = |compensated: bool, value: fn(&simulation::experiments::LatencyRow) -> f64| {
        m.rows
            .iter()
            .filter(|r| r.compensated == compensated)
            .map(|r| [r.one_way_ms, value(r)])
            .collect::<Vec<_>>()
    };
    let panel = |title: &str, y: &str, value: fn(&simulation::experiments::LatencyRow) -> f64| {
        let (on, off) = (series(true, value), series(false, value));
        Panel {
            title: title.into(),
            x_label: "one-way delay, each way (ms)".into(),
            y_label: y.into(),
            marks: vec![
                line(on.clone(), BLUE, 1.8),
                Mark::Points {
                    points: on,
                    color: BLUE,
                    radius: 3.5,
                },
                line(off.clone(), RED, 1.8),
                Mark::Points {
                    points: off,
                    color: RED,
                    radius: 3.5,
                },
            ],
            legend: vec![
                ("compensated (plan time axis)".into(), BLUE),
                ("played from start on arrival".into(), RED),
            ],
            ..Panel::default()
        }
    };
    figure(
        &[
            panel(
                "robot velocity vs operator's intent (RMS, m/s)",
                "m/s",
                |r| r.velocity_error_rms,
            ),
            panel("robot vs newest plan (RMS, mm)", "mm", |r| {
                1e3 * r.plan_error_rms
            }),
            panel("largest plan hand-over jump (mm)", "mm", |r| {
                1e3 * r.max_plan_jump_m
            }),
            panel("cycles with a violation", "cycles", |r| {
                r.safety.violating_cycles as f64
            }),
        ],
        2,
        520.0,
        340.0,
    )
}

/// Histogram of per-cycle MPC step times (log-spaced bins), with p50 and p99.
pub fn cycle_times(us: &[f64], p50: f64, p99: f64) -> String {
    let positive: Vec<f64> = us.iter().copied().filter(|v| *v > 0.0).collect();
    let (lo, hi) = positive
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(*v), b.max(*v)));
    let mut marks = Vec::new();
    if !positive.is_empty() {
        let (llo, lhi) = (
            lo.log10().floor(),
            hi.log10().ceil().max(lo.log10().floor() + 1.0),
        );
        let bins = (20.0 * (lhi - llo)) as usize;
        let mut counts = vec![0usize; bins];
        for v in &positive {
            let b = ((v.log10() - llo) / (lhi - llo) * bins as f64) as usize;
            counts[b.min(bins - 1)] += 1;
        }
        for (b, &n) in counts.iter().enumerate() {
            let e0 = llo + (lhi - llo) * b as f64 / bins as f64;
            let e1 = llo + (lhi - llo) * (b + 1) as f64 / bins as f64;
            marks.push(Mark::Rect {
                min: [e0, 0.0],
                max: [e1, n as f64],
                fill: BLUE,
                opacity: 0.8,
                stroke: None,
            });
        }
        marks.push(Mark::VLine {
            x: p50.max(1e-3).log10(),
            color: GREEN,
            dashed: false,
        });
        marks.push(Mark::VLine {
            x: p99.max(1e-3).log10(),
            color: RED,
            dashed: true,
        });
    }
    figure(
        &[Panel {
            title: format!(
                "MPC step wall time, shared-control sessions ({} cycles)",
                us.len()
            ),
            x_label: "log10 of the step time (µs)".into(),
            y_label: "cycles".into(),
            marks,
            legend: vec![
                (format!("p50 {p50:.0} µs"), GREEN),
                (format!("p99 {p99:.0} µs"), RED),
            ],
            ..Panel::default()
        }],
        1,
        900.0,
        360.0,
    )
}
