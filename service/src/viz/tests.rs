use super::*;
use foxglove::messages::scene_entity_deletion::Type as Deletion;

const MS: u64 = 1_000_000;
const T0: u64 = 1_700_000_000_000_000_000;

fn keys() -> RobotKeys {
    RobotKeys::new("lwr").unwrap()
}

fn record(stream: Stream, at: u64, msg: &impl Message) -> Record {
    Record {
        topic: keys().stream(stream),
        message_name: stream.message_name(),
        log_time_ns: at,
        publish_time_ns: at,
        data: msg.encode_to_vec(),
    }
}

fn joint_state(q: [f64; 7], board: [f64; 2]) -> v1::JointState {
    v1::JointState {
        q_measured: q.to_vec(),
        board: Some(v1::Vec2 {
            x: board[0],
            y: board[1],
        }),
        ..Default::default()
    }
}

fn board_pose() -> v1::BoardPose {
    v1::BoardPose {
        pose: Some(v1::Pose {
            position: Some(v1::Vec3 {
                x: 0.5,
                y: 0.0,
                z: 0.2,
            }),
            orientation: Some(v1::Quaternion {
                w: 1.0,
                x: 0.0,
                y: 0.0,
                z: 0.0,
            }),
        }),
        bounds: Some(v1::BoardBounds {
            min: Some(v1::Vec2 { x: -0.2, y: -0.1 }),
            max: Some(v1::Vec2 { x: 0.2, y: 0.1 }),
        }),
        ..Default::default()
    }
}

fn circle(id: u32) -> v1::Obstacle {
    v1::Obstacle {
        id,
        shape: Some(v1::obstacle::Shape::Circle(v1::Circle {
            center: Some(v1::Vec2 { x: 0.05, y: 0.0 }),
            radius: 0.02,
            velocity: None,
        })),
    }
}

fn on(out: &[Record], view: View) -> Vec<&Record> {
    let topic = keys().viz(view.name());
    out.iter().filter(|r| r.topic == topic).collect()
}

/// A shared plan of `n` knots 1 cm apart along the board's x axis.
fn shared_plan_along_x(n: usize) -> v1::JointPlan {
    v1::JointPlan {
        mode: v1::Mode::Shared as i32,
        points: (0..n)
            .map(|k| v1::JointPoint {
                board: Some(v1::Vec2 {
                    x: k as f64 * 0.01,
                    y: 0.0,
                }),
                ..Default::default()
            })
            .collect(),
        ..Default::default()
    }
}

fn q_test() -> [f64; 7] {
    [0.1, 0.5, -0.2, -1.2, 0.3, 0.8, -0.4]
}

#[test]
fn every_view_message_has_its_schema() {
    for v in View::ALL {
        let e = encoding(v.message_name()).expect("a view schema");
        assert!(!e.schema.is_empty());
        assert_eq!(crate::recorder::encoding(v.message_name()), e);
    }
    assert_eq!(
        encoding(DESCRIPTION_SCHEMA).unwrap().message_encoding,
        "json"
    );
    assert!(encoding("skillctl.v1.JointState").is_none());
    let e = crate::recorder::encoding("skillctl.v1.JointState");
    assert_eq!(e.schema, proto::FILE_DESCRIPTOR_SET);
}

#[test]
fn joint_states_give_a_chain_from_the_base_to_the_tool_that_composes_to_the_fk() {
    let mut b = VizBuilder::new(&keys(), &LwrModel::default(), None);
    let out = b.take(&record(
        Stream::JointState,
        T0,
        &joint_state(q_test(), [0.0; 2]),
    ));
    let tf = on(&out, View::Tf);
    assert_eq!(tf.len(), 1);
    let msg = fg::FrameTransforms::decode(&tf[0].data[..]).unwrap();
    assert_eq!(msg.transforms.len(), N_JOINTS + 2);
    assert_eq!(msg.transforms[0].parent_frame_id, urdf::BASE_LINK);
    assert_eq!(msg.transforms.last().unwrap().child_frame_id, TOOL_FRAME);
    let mut pose = Isometry3::identity();
    for (k, t) in msg.transforms.iter().enumerate() {
        if k > 0 {
            assert_eq!(t.parent_frame_id, msg.transforms[k - 1].child_frame_id);
        }
        let (p, r) = (t.translation.unwrap(), t.rotation.unwrap());
        pose *= Isometry3::from_parts(
            nalgebra::Translation3::new(p.x, p.y, p.z),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                r.w, r.x, r.y, r.z,
            )),
        );
    }
    let fk = LwrModel::default().fk(&q_test()).unwrap();
    assert!((fk.translation.vector - pose.translation.vector).norm() < 1e-12);
    assert!(fk.rotation.angle_to(&pose.rotation) < 1e-12);
    // The description comes with the first record.
    let d = on(&out, View::RobotDescription);
    assert_eq!(d.len(), 1);
    let json: serde_json::Value = serde_json::from_slice(&d[0].data).unwrap();
    assert!(json["data"]
        .as_str()
        .unwrap()
        .contains("<robot name=\"lwr4plus\">"));
}

#[test]
fn views_keep_their_rates_whatever_the_input_rate() {
    let mut b = VizBuilder::new(&keys(), &LwrModel::default(), None);
    let mut counts = [0usize; View::ALL.len()];
    // 2 s of joint states at 1 kHz, board poses and obstacle updates at 100 Hz.
    for k in 0..2000u64 {
        let at = T0 + k * MS;
        let mut out = b.take(&record(
            Stream::JointState,
            at,
            &joint_state(q_test(), [0.0; 2]),
        ));
        if k % 10 == 0 {
            out.extend(b.take(&record(Stream::BoardPose, at, &board_pose())));
            let obstacles = v1::ObstacleUpdate {
                obstacles: vec![circle(1)],
                ..Default::default()
            };
            out.extend(b.take(&record(Stream::Obstacles, at, &obstacles)));
        }
        for (i, v) in View::ALL.iter().enumerate() {
            counts[i] += on(&out, *v).len();
        }
    }
    let [tf, scene, plan, paths, scene_points, plan_points, paths_points, description] = counts;
    // Every drawing goes out again as points.
    assert_eq!(
        [scene_points, plan_points, paths_points],
        [scene, plan, paths]
    );
    // Sent whenever the spacing has passed: every ceil(spacing) of the 1 ms or 10 ms inputs.
    let sent = |spacing: u64, input: u64| (2000 * MS).div_ceil(spacing.div_ceil(input) * input);
    // The board's transform rides on the arm's trees while joint states come.
    assert_eq!(tf as u64, sent(TF_PERIOD_NS, MS), "{counts:?}");
    assert_eq!(tf, 112);
    assert_eq!(scene as u64, sent(SCENE_PERIOD_NS, 10 * MS), "{counts:?}");
    assert_eq!(plan, 0);
    assert_eq!(paths as u64, sent(PATHS_PERIOD_NS, MS), "{counts:?}");
    assert_eq!(description, 1);
}

#[test]
fn the_scene_draws_the_board_and_each_obstacle_and_drops_what_is_gone() {
    let mut b = VizBuilder::new(&keys(), &LwrModel::default(), None);
    b.take(&record(Stream::BoardPose, T0, &board_pose()));
    let two = v1::ObstacleUpdate {
        obstacles: vec![circle(1), circle(2)],
        ..Default::default()
    };
    let out = b.take(&record(Stream::Obstacles, T0 + 200 * MS, &two));
    let scene = fg::SceneUpdate::decode(&on(&out, View::Scene)[0].data[..]).unwrap();
    let ids: Vec<_> = scene.entities.iter().map(|e| e.id.as_str()).collect();
    assert_eq!(ids, ["board", "obstacle/1", "obstacle/2"]);
    assert_eq!(scene.deletions[0].r#type, Deletion::All as i32);
    assert_eq!(scene.entities[1].lines[0].points.len(), 48);
    let one = v1::ObstacleUpdate {
        obstacles: vec![circle(2)],
        ..Default::default()
    };
    let out = b.take(&record(Stream::Obstacles, T0 + 400 * MS, &one));
    let scene = fg::SceneUpdate::decode(&on(&out, View::Scene)[0].data[..]).unwrap();
    let ids: Vec<_> = scene.entities.iter().map(|e| e.id.as_str()).collect();
    assert_eq!(ids, ["board", "obstacle/2"]);
    // Unchanged, the scene is sent again a second later (for a viewer that joins late).
    let out = b.take(&record(Stream::Obstacles, T0 + 900 * MS, &one));
    assert_eq!(on(&out, View::Scene).len(), 1, "a change is sent");
    let quiet = b.take(&record(
        Stream::JointState,
        T0 + 1500 * MS,
        &joint_state(q_test(), [0.0; 2]),
    ));
    assert!(on(&quiet, View::Scene).is_empty());
    let refresh = b.take(&record(
        Stream::JointState,
        T0 + 1901 * MS,
        &joint_state(q_test(), [0.0; 2]),
    ));
    assert_eq!(on(&refresh, View::Scene).len(), 1);
}

#[test]
fn the_direct_path_integrates_the_commands_from_the_executed_point() {
    let mut b = VizBuilder::new(&keys(), &LwrModel::default(), None);
    b.take(&record(
        Stream::JointState,
        T0,
        &joint_state(q_test(), [0.01, 0.02]),
    ));
    let mut last = Vec::new();
    for k in 0..=50u64 {
        let sample = v1::JoystickSample {
            velocity: Some(v1::Vec2 { x: 0.1, y: 0.0 }),
            deadman: true,
            ..Default::default()
        };
        let out = b.take(&record(Stream::Joystick, T0 + k * 20 * MS, &sample));
        if !on(&out, View::Paths).is_empty() {
            last = out;
        }
    }
    let paths = fg::SceneUpdate::decode(&on(&last, View::Paths)[0].data[..]).unwrap();
    let direct = paths.entities.iter().find(|e| e.id == "direct").unwrap();
    let points = &direct.lines[0].points;
    assert!((points[0].x - 0.01).abs() < 1e-12 && (points[0].y - 0.02).abs() < 1e-12);
    // 0.1 m/s for at most the 1 s of samples.
    let end = points.last().unwrap();
    assert!(end.x > 0.05 && end.x <= 0.01 + 0.1 + 1e-9, "{}", end.x);
    assert!((end.y - 0.02).abs() < 1e-12);
}

#[test]
fn plans_are_drawn_every_cycle_and_garbage_is_skipped() {
    let mut b = VizBuilder::new(&keys(), &LwrModel::default(), None);
    let plan = shared_plan_along_x(10);
    for k in 0..3 {
        let out = b.take(&record(Stream::JointPlan, T0 + k * 20 * MS, &plan));
        let p = fg::SceneUpdate::decode(&on(&out, View::Plan)[0].data[..]).unwrap();
        assert_eq!(p.entities[0].lines[0].points.len(), 10);
    }
    for stream in Stream::ALL {
        let junk = Record {
            topic: keys().stream(stream),
            message_name: stream.message_name(),
            log_time_ns: T0,
            publish_time_ns: T0,
            data: vec![0xff; 7],
        };
        let out = b.take(&junk);
        assert!(on(&out, View::Tf).is_empty() && on(&out, View::Plan).is_empty());
    }
}

#[test]
fn log_times_out_of_order_do_not_raise_the_rates() {
    // Plans logged at their stamps, inputs at their receipt, up to a cycle apart either way.
    let mut b = VizBuilder::new(&keys(), &LwrModel::default(), None);
    let mut scenes = 0;
    for k in 0..200u64 {
        let at = T0 + k * 10 * MS;
        let mut out = b.take(&record(Stream::BoardPose, at + 15 * MS, &board_pose()));
        out.extend(b.take(&record(
            Stream::JointState,
            at,
            &joint_state(q_test(), [0.0; 2]),
        )));
        scenes += on(&out, View::Scene).len();
    }
    // 2 s: every 90 ms at the newest time, as for ordered inputs.
    assert_eq!(scenes, 23);
}

#[test]
fn every_transforms_message_holds_the_whole_tree_from_the_first_record() {
    let configured = board_pose();
    let mut b = VizBuilder::new(&keys(), &LwrModel::default(), Some(configured));
    let sample = v1::JoystickSample::default();
    let first = b.take(&record(Stream::Joystick, T0, &sample));
    let tf = fg::FrameTransforms::decode(&on(&first, View::Tf)[0].data[..]).unwrap();
    let children: Vec<_> = tf
        .transforms
        .iter()
        .map(|t| t.child_frame_id.as_str())
        .collect();
    assert_eq!(
        children,
        [BOARD_FRAME],
        "the configured board before any joint state"
    );
    assert_eq!(on(&first, View::Scene).len(), 1, "and its scene");
    let mut sizes = Vec::new();
    for k in 1..200u64 {
        let at = T0 + k * 10 * MS;
        let mut out = b.take(&record(
            Stream::JointState,
            at,
            &joint_state(q_test(), [0.0; 2]),
        ));
        out.extend(b.take(&record(Stream::BoardPose, at + 5 * MS, &board_pose())));
        for r in on(&out, View::Tf) {
            sizes.push(
                fg::FrameTransforms::decode(&r.data[..])
                    .unwrap()
                    .transforms
                    .len(),
            );
        }
    }
    assert!(sizes.len() > 90, "{}", sizes.len());
    assert!(sizes.iter().all(|&n| n == N_JOINTS + 3), "{sizes:?}");
}

#[test]
fn the_tree_is_sent_again_after_a_quiet_second_for_late_viewers() {
    let mut b = VizBuilder::new(&keys(), &LwrModel::default(), Some(board_pose()));
    let sample = v1::JoystickSample::default();
    let mut sent = Vec::new();
    // 3 s of joystick samples alone at 50 Hz: no joint state, no board pose.
    for k in 0..150u64 {
        let at = T0 + k * 20 * MS;
        if !on(&b.take(&record(Stream::Joystick, at, &sample)), View::Tf).is_empty() {
            sent.push((at - T0) / MS);
        }
    }
    assert_eq!(sent, [0, 1000, 2000]);
}

fn cloud_of(out: &[Record], view: View) -> Vec<([f32; 3], [u8; 4])> {
    let r = on(out, view);
    assert_eq!(r.len(), 1, "{view:?}");
    assert_eq!(r[0].message_name, "foxglove.PointCloud");
    let c = fg::PointCloud::decode(&r[0].data[..]).unwrap();
    assert_eq!(c.frame_id, BOARD_FRAME);
    points::points_of(&c)
}

#[test]
fn every_drawing_goes_out_again_as_points_on_its_lines_in_the_board_frame() {
    let mut b = VizBuilder::new(&keys(), &LwrModel::default(), None);
    b.take(&record(Stream::BoardPose, T0, &board_pose()));
    // A tracked edge in the base frame: 0.1 m along x, at the board's centre (0.5, 0, 0.2).
    let edge = v1::Obstacle {
        id: 7,
        shape: Some(v1::obstacle::Shape::TrackedEdge(v1::TrackedEdge {
            pose: board_pose().pose,
            length: 0.1,
            ..Default::default()
        })),
    };
    let update = v1::ObstacleUpdate {
        obstacles: vec![circle(1), edge],
        ..Default::default()
    };
    let out = b.take(&record(Stream::Obstacles, T0 + 200 * MS, &update));
    let scene = cloud_of(&out, View::ScenePoints);
    let keep_out = [217, 26, 26, 255];
    let ring: Vec<_> = scene.iter().filter(|(_, c)| *c == keep_out).collect();
    // The circle (radius 0.02 about (0.05, 0)): 48 chords of 2.6 mm, a point each, on it.
    assert_eq!(ring.len(), 48);
    for (p, _) in &ring {
        let r = (p[0] as f64 - 0.05).hypot(p[1] as f64);
        assert!((r - 0.02).abs() < 2e-4, "{r}");
    }
    // The board's outline: 1.2 m of perimeter, every 5 mm.
    let outline = scene
        .iter()
        .filter(|(_, c)| *c == [77, 77, 77, 255])
        .count();
    assert!((240..=244).contains(&outline), "{outline}");
    // The edge, carried from the base frame into the board's: along x through the origin.
    let edge: Vec<_> = scene
        .iter()
        .filter(|(_, c)| *c == [179, 0, 179, 255])
        .collect();
    assert!((20..=21).contains(&edge.len()), "{}", edge.len());
    for (p, _) in &edge {
        assert!(
            p[0].abs() <= 0.05 + 1e-6 && p[1].abs() < 1e-6 && p[2].abs() < 1e-6,
            "{p:?}"
        );
    }

    let plan = shared_plan_along_x(11);
    let out = b.take(&record(Stream::JointPlan, T0 + 220 * MS, &plan));
    let plan = cloud_of(&out, View::PlanPoints);
    // 0.1 m at most 2 mm apart, in the shared plan's blue.
    assert!((50..=60).contains(&plan.len()), "{}", plan.len());
    assert!(plan
        .iter()
        .all(|(p, c)| *c == [26, 89, 242, 255] && p[1] == 0.0));
    assert!(plan
        .windows(2)
        .all(|w| w[1].0[0] > w[0].0[0] && w[1].0[0] - w[0].0[0] < 0.002 + 1e-6));
}

#[test]
fn a_drawing_of_any_size_is_sampled_more_coarsely_never_cut_short() {
    // A keep-out square of 100 m sides (the network's obstacles can be anything finite), and a
    // line with a NaN vertex.
    let side = 100.0;
    let square = [[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]];
    let line = |points: &[[f64; 2]], kind: fg::line_primitive::Type| fg::LinePrimitive {
        r#type: kind as i32,
        points: points
            .iter()
            .map(|p| fg::Point3 {
                x: p[0],
                y: p[1],
                z: 0.0,
            })
            .collect(),
        ..Default::default()
    };
    let update = fg::SceneUpdate {
        entities: vec![fg::SceneEntity {
            frame_id: BOARD_FRAME.into(),
            lines: vec![
                line(&square, fg::line_primitive::Type::LineLoop),
                line(
                    &[[0.0, 0.0], [f64::NAN, 0.0], [0.0, 0.0]],
                    fg::line_primitive::Type::LineStrip,
                ),
            ],
            ..Default::default()
        }],
        ..Default::default()
    };
    let to_board = |f: &str| (f == BOARD_FRAME).then(Isometry3::identity);
    let cloud = points::cloud(&update, T0, 0.002, to_board);
    let got = points::points_of(&cloud);
    assert!(got.len() <= points::MAX_POINTS && got.len() > points::MAX_POINTS - 10);
    assert!(got.iter().all(|(p, _)| p.iter().all(|c| c.is_finite())));
    // All four sides are there: the loop closes back to the origin.
    let near = |x: f32, y: f32| {
        got.iter()
            .any(|(p, _)| (p[0] - x).abs() < 0.1 && (p[1] - y).abs() < 0.1)
    };
    for (x, y) in [(50.0, 0.0), (100.0, 50.0), (50.0, 100.0), (0.0, 50.0)] {
        assert!(near(x, y), "no point near ({x}, {y})");
    }
    // An entity in a frame that cannot be placed is left out.
    let mut elsewhere = update.clone();
    elsewhere.entities[0].frame_id = "camera".into();
    assert!(points::cloud(&elsewhere, T0, 0.002, to_board)
        .data
        .is_empty());
}
