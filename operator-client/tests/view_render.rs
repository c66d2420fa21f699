//! The live view rendered into ratatui's TestBackend shows the skill and the trail of a
//! scripted session (a view-model fed with synthetic status and plans built from the script).

use operator_client::render::{render, OBSTACLE_COLOR, PLAN_COLOR, TRAIL_COLOR};
use operator_client::script::{ProfilePreset, ScriptConfig, ScriptSource};
use operator_client::source::CommandSource;
use operator_client::view::ViewModel;
use proto::v1::{
    obstacle::Shape, ControllerStatus, Header, JointPlan, JointPoint, Mode, Obstacle,
    ObstacleUpdate, PeerLatency, Rejection, Segment, SkillProbability, StageTimes, Vec2,
};
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::style::Color;
use ratatui::Terminal;

const W: u16 = 110;
const H: u16 = 32;

fn header(seq: u64) -> Option<Header> {
    Some(Header {
        stamp_s: 1000.0 + 0.02 * seq as f64,
        seq,
        sender: "service".into(),
    })
}

/// A status as the service would send it while the operator draws the wave.
fn status(seq: u64, position: [f64; 2]) -> ControllerStatus {
    ControllerStatus {
        header: header(seq),
        mode: Mode::Shared as i32,
        chosen_skill: "wave".into(),
        skills: ["line", "wave", "cycloid"]
            .iter()
            .zip([0.05, 0.9, 0.05])
            .map(|(s, p)| SkillProbability {
                skill: s.to_string(),
                probability: p,
                ..Default::default()
            })
            .collect(),
        times: Some(StageTimes {
            estimate_us: 310.0,
            identify_us: 40.0,
            optimize_us: 1800.0,
            ik_us: 420.0,
            cycle_us: 2700.0,
        }),
        operator: Some(PeerLatency {
            clock_offset_s: 0.0,
            delay_s: 0.0012,
            samples: 40,
        }),
        rejections: vec![Rejection {
            reason: "joystick/out_of_order".into(),
            count: 2,
        }],
        lead_s: 0.045,
        board_position: Some(Vec2 {
            x: position[0],
            y: position[1],
        }),
        ..Default::default()
    }
}

/// Feeds 12 s of a scripted novice into a view-model: the trail from the status, a plan that
/// continues the operator's path for a second, the scenario's edge.
fn scripted_view() -> ViewModel {
    let mut source = ScriptSource::new(&ScriptConfig {
        duration_s: Some(12.0),
        profile: ProfilePreset::Novice,
        seed: 4,
        ..ScriptConfig::default()
    })
    .unwrap();
    let mut vm = ViewModel::new("lwr", "op1");
    let mut positions = Vec::new();
    let mut now = 0.0;
    while let Some(t) = source.next_due(now) {
        source.command_at(t).unwrap();
        positions.push((t, source.last_sample().unwrap().dc_position));
        now = t;
    }
    let (current, ahead) = positions.split_at(positions.len() - 50);
    let mut seq = 0;
    for (t, p) in current {
        seq += 1;
        vm.on_status(&status(seq, *p), 1000.0 + t);
    }
    // The last second stands in for the plan: where the operator is about to go.
    vm.on_plan(&JointPlan {
        header: header(seq),
        mode: Mode::Shared as i32,
        skill: "wave".into(),
        points: ahead
            .iter()
            .map(|(_, p)| JointPoint {
                board: Some(Vec2 { x: p[0], y: p[1] }),
                ..Default::default()
            })
            .collect(),
        ..Default::default()
    });
    // At 3 s into its sweep the edge is inside the board (and longer than it).
    let edge = simulation::scenario::Scenario::default().edge_at(3.0);
    vm.on_obstacles(&ObstacleUpdate {
        header: header(1),
        obstacles: vec![Obstacle {
            id: 1,
            shape: Some(Shape::Segment(Segment {
                a: Some(Vec2 {
                    x: edge.a[0],
                    y: edge.a[1],
                }),
                b: Some(Vec2 {
                    x: edge.b[0],
                    y: edge.b[1],
                }),
                side: -1,
                ..Default::default()
            })),
        }],
    });
    vm
}

fn draw(vm: &ViewModel) -> Buffer {
    let mut terminal = Terminal::new(TestBackend::new(W, H)).unwrap();
    terminal
        .draw(|f| render(f, vm, 1000.0 + 12.1, true))
        .unwrap();
    terminal.backend().buffer().clone()
}

fn text(buf: &Buffer) -> String {
    (0..H)
        .map(|y| {
            (0..W)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Columns of drawn cells of colour `color`.
fn cells_of(buf: &Buffer, color: Color) -> Vec<u16> {
    let mut xs = Vec::new();
    for y in 0..H {
        for x in 0..W {
            let c = &buf[(x, y)];
            if c.fg == color && c.symbol() != " " && c.symbol() != "\u{2800}" {
                xs.push(x);
            }
        }
    }
    xs
}

#[test]
fn the_view_shows_the_skill_posterior_and_figures() {
    let buf = draw(&scripted_view());
    let screen = text(&buf);
    if std::env::var_os("SHOW_VIEW").is_some() {
        eprintln!("{screen}");
    }
    assert!(screen.contains("mode shared  skill wave"), "{screen}");
    assert!(
        screen.contains("wave     ") && screen.contains("0.90"),
        "{screen}"
    );
    assert!(
        screen.contains("cycloid") && screen.contains("0.05"),
        "{screen}"
    );
    assert!(screen.contains("delay op 1.2 ms"), "{screen}");
    assert!(screen.contains("cycle 2700"), "{screen}");
    assert!(screen.contains("rejected 2"), "{screen}");
    assert!(screen.contains("joystick/out_of_order 2"), "{screen}");
    assert!(screen.contains("space deadman"), "{screen}");
}

#[test]
fn a_lost_skill_is_shown_and_clears_with_the_next_status() {
    let mut vm = scripted_view();
    assert!(!text(&draw(&vm)).contains("skill lost"));
    let lost = ControllerStatus {
        mode: Mode::MinimalIntervention as i32,
        misfit: true,
        ..status(10_000, [0.0, 0.0])
    };
    vm.on_status(&lost, 1020.0);
    let screen = text(&draw(&vm));
    assert!(screen.contains("mode minimal-intervention"), "{screen}");
    assert!(
        screen.contains("skill lost: following the stick"),
        "{screen}"
    );
    vm.on_status(&status(10_001, [0.0, 0.0]), 1020.02);
    assert!(!text(&draw(&vm)).contains("skill lost"));
}

#[test]
fn the_trail_is_drawn_where_the_operator_went() {
    let vm = scripted_view();
    let buf = draw(&vm);
    let trail = cells_of(&buf, TRAIL_COLOR);
    let plan = cells_of(&buf, PLAN_COLOR);
    assert!(trail.len() > 40, "trail cells: {}", trail.len());
    assert!(!plan.is_empty());
    assert!(
        cells_of(&buf, OBSTACLE_COLOR).len() >= H as usize / 2,
        "the edge spans the board"
    );
    // The script starts right of centre moving left: the trail spans a good part of the
    // board's width, from its right half leftwards.
    let (lo, hi) = (*trail.iter().min().unwrap(), *trail.iter().max().unwrap());
    assert!(hi - lo > 15, "trail spans columns {lo}..{hi}");
    let board_cols = (W as f64 * 0.58) as u16;
    assert!(hi > board_cols / 2, "{hi} vs {board_cols}");

    // Without a trail nothing is drawn in the trail's colour.
    let mut empty = vm.clone();
    empty.trail.clear();
    assert!(cells_of(&draw(&empty), TRAIL_COLOR).is_empty());
}
