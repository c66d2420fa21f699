//! Drawing one [`Panel`] into its box: the map from data to pixels, then the axes, the marks and
//! the legend, in that order, as SVG text.

use super::{esc, fmt_tick, linear_ticks, quantile, Mark, Panel};
use std::fmt::Write;

/// Where a panel sits on the page and how data coordinates map into its plot area.
pub(super) struct Frame {
    ox: f64,
    oy: f64,
    h: f64,
    ml: f64,
    mt: f64,
    pw: f64,
    ph: f64,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    log: bool,
}

impl Frame {
    /// The frame of `panel` in a `w × h` box at `(ox, oy)`, widened for equal aspect.
    pub(super) fn new(panel: &Panel, ox: f64, oy: f64, w: f64, h: f64) -> Self {
        let (ml, mr, mt, mb) = (62.0, 14.0, 28.0, 46.0);
        let (pw, ph) = (w - ml - mr, h - mt - mb);
        let ((mut x0, mut x1), (mut y0, mut y1)) = panel.extent();
        if panel.equal_aspect {
            let sx = (x1 - x0) / pw;
            let sy = (y1 - y0) / ph;
            let s = sx.max(sy);
            let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
            (x0, x1) = (cx - 0.5 * s * pw, cx + 0.5 * s * pw);
            (y0, y1) = (cy - 0.5 * s * ph, cy + 0.5 * s * ph);
        }
        Frame {
            ox,
            oy,
            h,
            ml,
            mt,
            pw,
            ph,
            x0,
            x1,
            y0,
            y1,
            log: panel.log_y,
        }
    }

    /// Pixel row of data value `y`.
    fn fy(&self, y: f64) -> f64 {
        let (y0, y1) = (self.y0, self.y1);
        let t = if self.log {
            (y.max(1e-300).log10() - y0.log10()) / (y1.log10() - y0.log10())
        } else {
            (y - y0) / (y1 - y0)
        };
        self.oy + self.mt + self.ph * (1.0 - t)
    }

    /// Pixel column of data value `x`.
    fn fx(&self, x: f64) -> f64 {
        self.ox + self.ml + self.pw * (x - self.x0) / (self.x1 - self.x0)
    }

    /// The id of this panel's clip path.
    pub(super) fn clip_id(&self) -> String {
        format!("clip{}_{}", self.ox as i64, self.oy as i64)
    }

    /// The clip path and the white plot area.
    pub(super) fn write_background(&self, out: &mut String, clip: &str) {
        let (ox, oy, ml, mt, pw, ph) = (self.ox, self.oy, self.ml, self.mt, self.pw, self.ph);
        let _ = writeln!(
            out,
            r#"<defs><clipPath id="{clip}"><rect x="{:.1}" y="{:.1}" width="{pw:.1}" height="{ph:.1}"/></clipPath></defs>"#,
            ox + ml,
            oy + mt
        );
        let _ = writeln!(
            out,
            r##"<rect x="{:.1}" y="{:.1}" width="{pw:.1}" height="{ph:.1}" fill="white" stroke="#333"/>"##,
            ox + ml,
            oy + mt
        );
    }

    /// Ticks and grid lines on both axes: numeric or category ticks on x, decades or linear on y.
    pub(super) fn write_ticks(&self, out: &mut String, categories: &[String]) {
        let (ox, oy, ml, mt, pw, ph) = (self.ox, self.oy, self.ml, self.mt, self.pw, self.ph);
        let (x0, x1, y0, y1) = (self.x0, self.x1, self.y0, self.y1);
        let xt: Vec<(f64, String)> = if categories.is_empty() {
            linear_ticks(x0, x1)
                .into_iter()
                .map(|v| (v, fmt_tick(v)))
                .collect()
        } else {
            categories
                .iter()
                .enumerate()
                .map(|(i, c)| (i as f64, c.clone()))
                .collect()
        };
        for (v, label) in xt {
            let x = self.fx(v);
            let _ = writeln!(
                out,
                r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#ddd"/><text x="{x:.1}" y="{:.1}" font-size="11" text-anchor="middle">{}</text>"##,
                oy + mt,
                oy + mt + ph,
                oy + mt + ph + 15.0,
                esc(&label)
            );
        }
        let yt: Vec<f64> = if self.log {
            let (a, b) = (y0.log10().ceil() as i32, y1.log10().floor() as i32);
            (a..=b).map(|e| 10f64.powi(e)).collect()
        } else {
            linear_ticks(y0, y1)
        };
        for v in yt {
            let y = self.fy(v);
            let _ = writeln!(
                out,
                r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" font-size="11" text-anchor="end">{}</text>"##,
                ox + ml,
                ox + ml + pw,
                ox + ml - 5.0,
                y + 4.0,
                fmt_tick(v)
            );
        }
    }

    /// The title above the plot area and the two axis labels.
    pub(super) fn write_labels(&self, out: &mut String, panel: &Panel) {
        let (ox, oy, ml, mt, pw, ph, h) =
            (self.ox, self.oy, self.ml, self.mt, self.pw, self.ph, self.h);
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{:.1}" font-size="13" font-weight="bold" text-anchor="middle">{}</text>"#,
            ox + ml + 0.5 * pw,
            oy + 18.0,
            esc(&panel.title)
        );
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{:.1}" font-size="12" text-anchor="middle">{}</text>"#,
            ox + ml + 0.5 * pw,
            oy + h - 8.0,
            esc(&panel.x_label)
        );
        let _ = writeln!(
            out,
            r#"<text transform="translate({:.1},{:.1}) rotate(-90)" font-size="12" text-anchor="middle">{}</text>"#,
            ox + 14.0,
            oy + mt + 0.5 * ph,
            esc(&panel.y_label)
        );
    }

    /// One mark, in data coordinates, inside the clip group.
    pub(super) fn write_mark(&self, out: &mut String, m: &Mark) {
        match m {
            Mark::Line {
                points,
                color,
                width,
                dashed,
            } => self.write_line(out, points, color, *width, *dashed),
            Mark::Points {
                points,
                color,
                radius,
            } => {
                for p in points.iter().filter(|p| !self.log || p[1] > 0.0) {
                    let _ = writeln!(
                        out,
                        r#"<circle cx="{:.1}" cy="{:.1}" r="{radius}" fill="{color}" fill-opacity="0.7"/>"#,
                        self.fx(p[0]),
                        self.fy(p[1])
                    );
                }
            }
            Mark::Rect {
                min,
                max,
                fill,
                opacity,
                stroke,
            } => {
                let (xa, xb) = (self.fx(min[0]), self.fx(max[0]));
                let (ya, yb) = (self.fy(max[1]), self.fy(min[1]));
                let stroke = stroke.map_or(String::new(), |s| {
                    format!(r#" stroke="{s}" stroke-width="1.5""#)
                });
                let _ = writeln!(
                    out,
                    r#"<rect x="{xa:.1}" y="{ya:.1}" width="{:.1}" height="{:.1}" fill="{fill}" fill-opacity="{opacity}"{stroke}/>"#,
                    (xb - xa).max(0.0),
                    (yb - ya).max(0.0)
                );
            }
            Mark::VLine { x, color, dashed } => {
                let dash = if *dashed {
                    r#" stroke-dasharray="6,4""#
                } else {
                    ""
                };
                let _ = writeln!(
                    out,
                    r#"<line x1="{0:.1}" y1="{1:.1}" x2="{0:.1}" y2="{2:.1}" stroke="{color}" stroke-width="1.5"{dash}/>"#,
                    self.fx(*x),
                    self.oy + self.mt,
                    self.oy + self.mt + self.ph
                );
            }
            Mark::BoxPlot {
                x,
                half_width,
                values,
                color,
            } => self.write_box_plot(out, *x, *half_width, values, color),
            Mark::Text { at, text, color } => {
                let _ = writeln!(
                    out,
                    r#"<text x="{:.1}" y="{:.1}" font-size="11" fill="{color}" text-anchor="middle">{}</text>"#,
                    self.fx(at[0]),
                    self.fy(at[1]),
                    esc(text)
                );
            }
        }
    }

    /// A polyline whose pen lifts over non-finite points (and non-positive ones on a log axis).
    fn write_line(
        &self,
        out: &mut String,
        points: &[[f64; 2]],
        color: &str,
        width: f64,
        dashed: bool,
    ) {
        let mut d = String::new();
        let mut pen_up = true;
        for p in points {
            if !(p[0].is_finite() && p[1].is_finite()) || (self.log && p[1] <= 0.0) {
                pen_up = true;
                continue;
            }
            let _ = write!(
                d,
                "{}{:.1},{:.1} ",
                if pen_up { "M" } else { "L" },
                self.fx(p[0]),
                self.fy(p[1])
            );
            pen_up = false;
        }
        let dash = if dashed {
            r#" stroke-dasharray="5,4""#
        } else {
            ""
        };
        let _ = writeln!(
            out,
            r#"<path d="{d}" fill="none" stroke="{color}" stroke-width="{width}" stroke-linejoin="round"{dash}/>"#
        );
    }

    /// A box plot at `x` of the drawable `values`; nothing when none are drawable.
    fn write_box_plot(
        &self,
        out: &mut String,
        x: f64,
        half_width: f64,
        values: &[f64],
        color: &str,
    ) {
        let mut v: Vec<f64> = values
            .iter()
            .copied()
            .filter(|v| v.is_finite() && (!self.log || *v > 0.0))
            .collect();
        if v.is_empty() {
            return;
        }
        v.sort_by(f64::total_cmp);
        let q = [0.0, 0.25, 0.5, 0.75, 1.0].map(|q| self.fy(quantile(&v, q)));
        let (xa, xb, xc) = (self.fx(x - half_width), self.fx(x + half_width), self.fx(x));
        let _ = writeln!(
            out,
            r#"<line x1="{xc:.1}" y1="{:.1}" x2="{xc:.1}" y2="{:.1}" stroke="{color}"/><rect x="{xa:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{color}" fill-opacity="0.25" stroke="{color}" stroke-width="1.5"/><line x1="{xa:.1}" y1="{:.1}" x2="{xb:.1}" y2="{:.1}" stroke="{color}" stroke-width="2.5"/>"#,
            q[0],
            q[4],
            q[3],
            xb - xa,
            (q[1] - q[3]).max(0.5),
            q[2],
            q[2]
        );
    }

    /// The legend swatches and names, top-left or top-right.
    pub(super) fn write_legend(&self, out: &mut String, panel: &Panel) {
        let (ox, oy, ml, mt, pw) = (self.ox, self.oy, self.ml, self.mt, self.pw);
        for (i, (name, color)) in panel.legend.iter().enumerate() {
            let lx = if panel.legend_right {
                ox + ml + pw - 190.0
            } else {
                ox + ml + 10.0
            };
            let ly = oy + mt + 16.0 + 16.0 * i as f64;
            let _ = writeln!(
                out,
                r#"<rect x="{:.1}" y="{:.1}" width="14" height="4" fill="{color}"/><text x="{:.1}" y="{:.1}" font-size="11">{}</text>"#,
                lx,
                ly - 4.0,
                lx + 20.0,
                ly + 1.0,
                esc(name)
            );
        }
    }
}
