//! A small SVG plotter, shared by `service eval` and `service demo`: panels with linear or log
//! axes, lines, points, rectangles, box plots, bars and legends, written as text (no
//! dependency). [`figure`] lays panels out on a grid as one standalone SVG document.

use std::fmt::Write;

mod frame;
use frame::Frame;

/// Colours used throughout, by role.
pub const GREY: &str = "#7f7f7f";
pub const BLUE: &str = "#1f77b4";
pub const ORANGE: &str = "#ff7f0e";
pub const GREEN: &str = "#2ca02c";
pub const RED: &str = "#d62728";
pub const PURPLE: &str = "#9467bd";

/// Something drawn in data coordinates.
#[derive(Clone, Debug)]
pub enum Mark {
    Line {
        points: Vec<[f64; 2]>,
        color: &'static str,
        width: f64,
        dashed: bool,
    },
    Points {
        points: Vec<[f64; 2]>,
        color: &'static str,
        radius: f64,
    },
    Rect {
        min: [f64; 2],
        max: [f64; 2],
        fill: &'static str,
        opacity: f64,
        stroke: Option<&'static str>,
    },
    VLine {
        x: f64,
        color: &'static str,
        dashed: bool,
    },
    /// A box plot at `x` of `values` (min, quartiles, max).
    BoxPlot {
        x: f64,
        half_width: f64,
        values: Vec<f64>,
        color: &'static str,
    },
    Text {
        at: [f64; 2],
        text: String,
        color: &'static str,
    },
}

/// One set of axes.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_y: bool,
    /// Same scale on both axes (board plots).
    pub equal_aspect: bool,
    /// Category names at x = 0, 1, 2, … instead of numeric ticks.
    pub categories: Vec<String>,
    pub marks: Vec<Mark>,
    pub legend: Vec<(String, &'static str)>,
    /// Legend in the top-right corner instead of the top-left.
    pub legend_right: bool,
    /// Fixed ranges; computed from the marks when `None`.
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
}

impl Panel {
    /// A plan view of the standard scenario's board and the edge's sweep beside it: board
    /// metres at equal scale, over one fixed extent, so that the demo's and `eval`'s board
    /// figures compare at a glance.
    pub fn board_view(
        title: String,
        marks: Vec<Mark>,
        legend: Vec<(String, &'static str)>,
    ) -> Self {
        Panel {
            title,
            x_label: "board x (m)".into(),
            y_label: "board y (m)".into(),
            equal_aspect: true,
            marks,
            legend,
            x_range: Some((-0.45, 0.35)),
            y_range: Some((-0.32, 0.32)),
            ..Panel::default()
        }
    }
}

/// A solid line.
pub fn line(points: Vec<[f64; 2]>, color: &'static str, width: f64) -> Mark {
    Mark::Line {
        points,
        color,
        width,
        dashed: false,
    }
}

/// A board's usable area: light fill, dark outline.
pub fn board_rect(b: &control_core::constraints::Board) -> Mark {
    Mark::Rect {
        min: b.min,
        max: b.max,
        fill: "#f4f4f4",
        opacity: 1.0,
        stroke: Some("#222"),
    }
}

/// Quartiles (linear interpolation) of non-empty sorted `v`.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos.fract());
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] + frac * (sorted[j] - sorted[i])
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Ticks at 1-2-5 steps covering `[lo, hi]`.
fn linear_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

fn fmt_tick(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

impl Panel {
    fn extent(&self) -> ((f64, f64), (f64, f64)) {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let mut add = |p: [f64; 2]| {
            if p[0].is_finite() && p[1].is_finite() && (!self.log_y || p[1] > 0.0) {
                x0 = x0.min(p[0]);
                x1 = x1.max(p[0]);
                y0 = y0.min(p[1]);
                y1 = y1.max(p[1]);
            }
        };
        for m in &self.marks {
            match m {
                Mark::Line { points, .. } | Mark::Points { points, .. } => {
                    points.iter().for_each(|p| add(*p))
                }
                Mark::Rect { min, max, .. } => {
                    add(*min);
                    add(*max);
                }
                Mark::BoxPlot {
                    x,
                    half_width,
                    values,
                    ..
                } => {
                    for v in values {
                        add([x - half_width, *v]);
                        add([x + half_width, *v]);
                    }
                }
                Mark::VLine { .. } | Mark::Text { .. } => {}
            }
        }
        if !self.categories.is_empty() {
            x0 = -0.5;
            x1 = self.categories.len() as f64 - 0.5;
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, if self.log_y { 1.0 } else { 0.0 }, 10.0);
        }
        let pad = |a: f64, b: f64, log: bool| {
            if log {
                let (la, lb) = (a.log10(), b.log10());
                let p = 0.05 * (lb - la).max(0.5);
                (10f64.powf(la - p), 10f64.powf(lb + p))
            } else {
                let p = 0.05 * (b - a).max(1e-9);
                (a - p, b + p)
            }
        };
        let xr = self.x_range.unwrap_or(if self.categories.is_empty() {
            pad(x0, x1, false)
        } else {
            (x0, x1)
        });
        let yr = self.y_range.unwrap_or_else(|| pad(y0, y1, self.log_y));
        (xr, yr)
    }

    /// Renders the panel into a `w × h` box at `(ox, oy)`.
    fn render(&self, out: &mut String, ox: f64, oy: f64, w: f64, h: f64) {
        let frame = Frame::new(self, ox, oy, w, h);
        let clip = frame.clip_id();
        frame.write_background(out, &clip);
        // Ticks and grid.
        frame.write_ticks(out, &self.categories);
        frame.write_labels(out, self);
        let _ = writeln!(out, r#"<g clip-path="url(#{clip})">"#);
        for m in &self.marks {
            frame.write_mark(out, m);
        }
        let _ = writeln!(out, "</g>");
        frame.write_legend(out, self);
    }
}

/// Panels on a grid of `columns`, each `panel_w × panel_h` pixels.
pub fn figure(panels: &[Panel], columns: usize, panel_w: f64, panel_h: f64) -> String {
    let columns = columns.max(1);
    let rows = panels.len().div_ceil(columns);
    let (w, h) = (panel_w * columns as f64, panel_h * rows as f64);
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans, Arial, sans-serif">
<rect width="100%" height="100%" fill="white"/>"#
    );
    for (i, p) in panels.iter().enumerate() {
        let (c, r) = (i % columns, i / columns);
        p.render(
            &mut out,
            c as f64 * panel_w,
            r as f64 * panel_h,
            panel_w,
            panel_h,
        );
    }
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests;
