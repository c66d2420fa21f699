//! The live terminal view: a pure render of a [`ViewModel`] into a ratatui frame.
//!
//! Left: the board (its bounds), obstacles in red, the plan in yellow, the robot's trail in
//! [`TRAIL_COLOR`] with its newest point marked; right: mode, chosen skill, the posterior as
//! bars, latencies, stage times, rejections, hold reason and the operator's own command;
//! bottom: the keys. Contract: the frame's content is a function of the arguments only (so
//! tests render into ratatui's `TestBackend` and read the buffer).

use ratatui::layout::{Constraint, Direction, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Circle, Line as CanvasLine, Points, Rectangle};
use ratatui::widgets::{Block, Borders, Paragraph, Wrap};
use ratatui::Frame;

use crate::view::{CommandView, DrawnObstacle, StatusView, ViewModel};

/// Colour of the robot's trail.
pub const TRAIL_COLOR: Color = Color::Cyan;
/// Colour of the plan.
pub const PLAN_COLOR: Color = Color::Yellow;
/// Colour of obstacles.
pub const OBSTACLE_COLOR: Color = Color::Red;

/// Margin drawn around the board (m).
const BOARD_MARGIN: f64 = 0.03;
/// Width of a posterior bar (cells).
const BAR_CELLS: usize = 12;

/// Renders the whole view; `keyboard` adds the keyboard's keys to the help line.
pub fn render(frame: &mut Frame, vm: &ViewModel, now_s: f64, keyboard: bool) {
    let rows = Layout::default()
        .direction(Direction::Vertical)
        .constraints([Constraint::Min(5), Constraint::Length(1)])
        .split(frame.area());
    let cols = Layout::default()
        .direction(Direction::Horizontal)
        .constraints([Constraint::Percentage(58), Constraint::Percentage(42)])
        .split(rows[0]);
    render_board(frame, cols[0], vm);
    render_panel(frame, cols[1], vm, now_s);
    let help = if keyboard {
        "arrows/WASD velocity  x stop  space deadman  q quit"
    } else {
        "q quit"
    };
    frame.render_widget(
        Paragraph::new(Line::from(Span::styled(
            help,
            Style::default().fg(Color::DarkGray),
        ))),
        rows[1],
    );
}

fn half_plane_line(normal: [f64; 2], offset: f64, lo: [f64; 2], hi: [f64; 2]) -> Option<[f64; 4]> {
    // Points with n·x = offset across the drawn area: solve for the coordinate with the larger
    // normal component.
    let [nx, ny] = normal;
    if ny.abs() >= nx.abs() && ny != 0.0 {
        let y = |x: f64| (offset - nx * x) / ny;
        Some([lo[0], y(lo[0]), hi[0], y(hi[0])])
    } else if nx != 0.0 {
        let x = |y: f64| (offset - ny * y) / nx;
        Some([x(lo[1]), lo[1], x(hi[1]), hi[1]])
    } else {
        None
    }
}

/// The part of segment `a b` inside the rectangle `[lo, hi]` (Liang–Barsky), if any: the
/// canvas drops lines with an end outside its bounds, and edges are longer than the board.
pub fn clip_segment(a: [f64; 2], b: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> Option<[f64; 4]> {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for axis in 0..2 {
        for (p, q) in [
            (-d[axis], a[axis] - lo[axis]),
            (d[axis], hi[axis] - a[axis]),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
    }
    (t0 <= t1).then(|| {
        [
            a[0] + t0 * d[0],
            a[1] + t0 * d[1],
            a[0] + t1 * d[0],
            a[1] + t1 * d[1],
        ]
    })
}

fn render_board(frame: &mut Frame, area: Rect, vm: &ViewModel) {
    let lo = [
        vm.board_min[0] - BOARD_MARGIN,
        vm.board_min[1] - BOARD_MARGIN,
    ];
    let hi = [
        vm.board_max[0] + BOARD_MARGIN,
        vm.board_max[1] + BOARD_MARGIN,
    ];
    let trail: Vec<(f64, f64)> = vm.trail.iter().map(|p| (p[0], p[1])).collect();
    let plan: Vec<(f64, f64)> = vm.plan.iter().map(|p| (p[0], p[1])).collect();
    let title = format!(
        " board {} (trail {}, plan {}) ",
        vm.robot_id,
        if vm.trail_from_joint_state {
            "from joint states"
        } else {
            "from status"
        },
        vm.plan.len()
    );
    let canvas = Canvas::default()
        .block(Block::default().borders(Borders::ALL).title(title))
        .marker(Marker::Braille)
        .x_bounds([lo[0], hi[0]])
        .y_bounds([lo[1], hi[1]])
        .paint(|ctx| {
            ctx.draw(&Rectangle {
                x: vm.board_min[0],
                y: vm.board_min[1],
                width: vm.board_max[0] - vm.board_min[0],
                height: vm.board_max[1] - vm.board_min[1],
                color: Color::Gray,
            });
            ctx.layer();
            for o in &vm.obstacles {
                let line = |[x1, y1, x2, y2]: [f64; 4]| CanvasLine {
                    x1,
                    y1,
                    x2,
                    y2,
                    color: OBSTACLE_COLOR,
                };
                match o {
                    &DrawnObstacle::Segment { a, b, .. } => {
                        if let Some(clipped) = clip_segment(a, b, lo, hi) {
                            ctx.draw(&line(clipped));
                        }
                    }
                    &DrawnObstacle::Circle { center, radius } => ctx.draw(&Circle {
                        x: center[0],
                        y: center[1],
                        radius,
                        color: OBSTACLE_COLOR,
                    }),
                    &DrawnObstacle::HalfPlane { normal, offset } => {
                        let clipped = half_plane_line(normal, offset, lo, hi)
                            .and_then(|[x1, y1, x2, y2]| clip_segment([x1, y1], [x2, y2], lo, hi));
                        if let Some(clipped) = clipped {
                            ctx.draw(&line(clipped));
                        }
                    }
                    DrawnObstacle::Polygon { vertices } => {
                        let n = vertices.len();
                        for i in 0..n {
                            let (a, b) = (vertices[i], vertices[(i + 1) % n]);
                            if let Some(clipped) = clip_segment(a, b, lo, hi) {
                                ctx.draw(&line(clipped));
                            }
                        }
                    }
                    DrawnObstacle::Tracked { .. } => {}
                }
            }
            ctx.layer();
            ctx.draw(&Points {
                coords: &plan,
                color: PLAN_COLOR,
            });
            ctx.layer();
            ctx.draw(&Points {
                coords: &trail,
                color: TRAIL_COLOR,
            });
            if let Some(p) = vm.trail.back() {
                ctx.print(
                    p[0],
                    p[1],
                    Span::styled("●", Style::default().fg(Color::White)),
                );
            }
        });
    frame.render_widget(canvas, area);
}

fn bar(p: f64) -> String {
    let filled = ((p.clamp(0.0, 1.0) * BAR_CELLS as f64).round() as usize).min(BAR_CELLS);
    format!("{}{}", "█".repeat(filled), "░".repeat(BAR_CELLS - filled))
}

fn ms(v: Option<f64>) -> String {
    v.map_or("-".into(), |d| format!("{d:.1} ms"))
}

fn render_panel(frame: &mut Frame, area: Rect, vm: &ViewModel, now_s: f64) {
    let mut lines: Vec<Line> = Vec::new();
    lines.push(Line::from(format!(
        "robot {}  operator {}",
        vm.robot_id, vm.operator_id
    )));
    match &vm.status {
        None => lines.push(Line::from(Span::styled(
            "no status from the service yet",
            Style::default().fg(Color::Yellow),
        ))),
        Some(s) => status_lines(&mut lines, vm, s, now_s),
    }
    if !vm.plan.is_empty() {
        lines.push(Line::from(format!(
            "plan {} pts {} {}",
            vm.plan.len(),
            vm.plan_mode,
            vm.plan_skill
        )));
    }
    lines.push(Line::from(""));
    command_lines(&mut lines, &vm.command);
    frame.render_widget(
        Paragraph::new(lines).wrap(Wrap { trim: false }).block(
            Block::default()
                .borders(Borders::ALL)
                .title(" shared control "),
        ),
        area,
    );
}

/// The panel's lines about the service's status `s` (mode, skill, posterior, delays, stage
/// times, rejections, hold reason, the age of the status).
fn status_lines(lines: &mut Vec<Line>, vm: &ViewModel, s: &StatusView, now_s: f64) {
    let bold = Style::default().add_modifier(Modifier::BOLD);
    let dim = Style::default().fg(Color::DarkGray);
    let skill = if s.chosen_skill.is_empty() {
        "-"
    } else {
        s.chosen_skill.as_str()
    };
    lines.push(Line::from(vec![
        Span::raw("mode "),
        Span::styled(s.mode.clone(), bold),
        Span::raw("  skill "),
        Span::styled(skill.to_string(), bold.fg(Color::Green)),
        Span::raw(format!("  confidence {:.0} %", 100.0 * s.confidence)),
    ]));
    if s.misfit {
        lines.push(Line::from(Span::styled(
            "skill lost: following the stick",
            Style::default().fg(Color::Yellow),
        )));
    }
    if !s.operator_in_control.is_empty() {
        lines.push(Line::from(format!("in control: {}", s.operator_in_control)));
    }
    if let Some(r) = vm.recent_refusal(now_s) {
        lines.push(Line::from(Span::styled(
            r.to_string(),
            Style::default().fg(Color::Red),
        )));
    }
    for (name, p) in &s.posterior {
        lines.push(Line::from(format!("{name:<8} {} {p:.2}", bar(*p))));
    }
    if s.infeasible {
        lines.push(Line::from(Span::styled(
            "plan infeasible (best effort)",
            Style::default().fg(Color::Red),
        )));
    }
    if !s.hold_reason.is_empty() {
        lines.push(Line::from(Span::styled(
            format!("hold: {}", s.hold_reason),
            Style::default().fg(Color::Yellow),
        )));
    }
    lines.push(Line::from(""));
    lines.push(Line::from(format!(
        "delay op {}  robot {}",
        ms(s.operator_delay_ms),
        ms(s.robot_delay_ms)
    )));
    lines.push(Line::from(format!(
        "lead {:.0} ms{}",
        s.lead_ms,
        if s.lead_exceeds_horizon {
            " > horizon!"
        } else {
            ""
        }
    )));
    let [est, id, opt, ik, cycle] = s.times_us;
    lines.push(Line::from(format!(
        "µs est {est:.0} id {id:.0} opt {opt:.0} ik {ik:.0}"
    )));
    lines.push(Line::from(format!("cycle {cycle:.0} µs")));
    let total: u64 = s.rejections.iter().map(|r| r.1).sum();
    lines.push(Line::from(format!("rejected {total}")));
    for (reason, count) in s.rejections.iter().filter(|r| r.1 > 0) {
        lines.push(Line::from(Span::styled(format!("  {reason} {count}"), dim)));
    }
    if let Some(age) = vm.status_age_s(now_s) {
        lines.push(Line::from(Span::styled(
            format!("status age {age:.1} s"),
            if age > 1.0 {
                Style::default().fg(Color::Red)
            } else {
                dim
            },
        )));
    }
}

/// The panel's lines about the operator's own command: velocity, deadman, samples sent.
fn command_lines(lines: &mut Vec<Line>, c: &CommandView) {
    lines.push(Line::from(vec![
        Span::raw(format!(
            "cmd ({:+.3}, {:+.3}) m/s ",
            c.velocity[0], c.velocity[1]
        )),
        if c.deadman {
            Span::styled("ENABLED", Style::default().fg(Color::Green))
        } else {
            Span::styled("deadman off", Style::default().fg(Color::Red))
        },
    ]));
    lines.push(Line::from(format!("sent {}  {}", c.published, c.source)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_are_clipped_to_the_drawn_area() {
        let (lo, hi) = ([-0.3, -0.2], [0.3, 0.2]);
        // A vertical edge longer than the board: cut at the top and bottom.
        assert_eq!(
            clip_segment([-0.1, -0.3], [-0.1, 0.3], lo, hi),
            Some([-0.1, -0.2, -0.1, 0.2])
        );
        // Inside: unchanged; outside: nothing.
        assert_eq!(
            clip_segment([0.0, 0.0], [0.1, 0.1], lo, hi),
            Some([0.0, 0.0, 0.1, 0.1])
        );
        assert_eq!(clip_segment([-0.4, -0.3], [-0.4, 0.3], lo, hi), None);
        // A diagonal through a corner region.
        let [x1, y1, x2, y2] = clip_segment([-0.5, -0.5], [0.5, 0.5], lo, hi).unwrap();
        assert!((x1 + 0.2).abs() < 1e-12 && (y1 + 0.2).abs() < 1e-12);
        assert!((x2 - 0.2).abs() < 1e-12 && (y2 - 0.2).abs() < 1e-12);
    }
}
