//! Writes the seed corpus of the fuzz targets (`fuzz/seeds/<target>/`): well-formed inputs of
//! every decoder, from the pure parts themselves. Run from the repository root:
//! `cargo run --release -p robot-bridge --example fuzz_seeds`.

use std::fs;
use std::path::Path;

use control_core::ik::DEMO_BOARD_POSITION;
use proto::v1::{
    BoardPose, Circle, ClockEcho, Header, JointPlan, JointPoint, JointState, JoystickSample,
    Obstacle, ObstacleUpdate, Pose, Quaternion, Vec2, Vec3,
};
use proto::Message;
use robot_bridge::bridge::{BridgeConfig, BridgeCore};
use robot_bridge::fri::State;
use robot_bridge::sim::{Answer, SimConfig, SimController};

const HOME: [f64; 7] = [0.0, 0.5, 0.0, -1.0, 0.0, 0.5, 0.0];

fn header(stamp_s: f64, seq: u64, sender: &str) -> Option<Header> {
    Some(Header {
        stamp_s,
        seq,
        sender: sender.into(),
    })
}

fn write(target: &str, name: &str, bytes: &[u8]) -> std::io::Result<()> {
    let dir = Path::new("fuzz/seeds").join(target);
    fs::create_dir_all(&dir)?;
    fs::write(dir.join(name), bytes)
}

/// One service-input chunk: `[stream selector][length][payload]` (see service_inputs.rs).
fn chunk(selector: u8, payload: &[u8]) -> Vec<u8> {
    let n = payload.len().min(255);
    let mut out = vec![selector, n as u8];
    out.extend_from_slice(&payload[..n]);
    out
}

fn plan(seq: u64, t0: f64, amplitude: f64, echo: bool) -> JointPlan {
    JointPlan {
        header: header(t0, seq, "service"),
        points: (0..6)
            .map(|i| {
                let t = t0 + 0.4 * i as f64;
                JointPoint {
                    t_s: t,
                    q: HOME.map(|q| q + amplitude * (t * 3.0).sin()).to_vec(),
                    qd: HOME.map(|_| 3.0 * amplitude * (t * 3.0).cos()).to_vec(),
                    board: None,
                }
            })
            .collect(),
        joint_state_echo: echo.then_some(ClockEcho {
            origin_stamp_s: t0,
            received_s: t0,
            origin_seq: 1,
        }),
        ..JointPlan::default()
    }
}

/// FRI datagrams of both directions, in monitor and in command mode, from the simulated
/// controller talking to the bridge core.
fn write_fri_seeds() -> std::io::Result<()> {
    let mut sim = SimController::new(SimConfig::default()).expect("sim");
    let mut core = BridgeCore::new(BridgeConfig::default()).expect("core");
    let (mut pending, mut k) = (None, 0u32);
    let (mut seen_monitor, mut seen_command) = (false, false);
    while !(seen_monitor && seen_command) && k < 1000 {
        let now = f64::from(k) * 0.002;
        let answers: Vec<Answer> = pending
            .iter()
            .map(|b: &[u8; 376]| Answer {
                bytes: b,
                arrival: now - 0.0017,
            })
            .collect();
        let out = sim.cycle(now, &answers).expect("cycle");
        let reply = core.on_datagram(&out.datagram, now).expect("reply");
        let mode = out.measurement.intf.state;
        if (mode == State::Monitor && !seen_monitor) || (reply.commanding && !seen_command) {
            let name = if reply.commanding {
                "command"
            } else {
                "monitor"
            };
            write("fri_measurement", &format!("{name}.bin"), &out.datagram)?;
            write("fri_command", &format!("{name}.bin"), &reply.datagram)?;
            seen_monitor |= mode == State::Monitor;
            seen_command |= reply.commanding;
        }
        pending = Some(reply.datagram);
        k += 1;
    }
    Ok(())
}

/// Three plans: a wave, one with a joint-state echo, and a hold.
fn write_plan_seeds() -> std::io::Result<()> {
    // Plans: near the joint_plan target's robot time (it starts commanding within ~0.3 s).
    write(
        "joint_plan",
        "wave.bin",
        &plan(1, 0.0, 0.1, false).encode_to_vec(),
    )?;
    write(
        "joint_plan",
        "echo.bin",
        &plan(2, 0.2, 0.05, true).encode_to_vec(),
    )?;
    write(
        "joint_plan",
        "hold.bin",
        &plan(3, 0.1, 0.0, false).encode_to_vec(),
    )?;
    Ok(())
}

/// One chunk per service input stream, and all of them in one file; `pose` is the board pose.
fn write_service_input_seeds(pose: &[u8]) -> std::io::Result<()> {
    // Service inputs (selectors as in service_inputs.rs: 0 joystick, 1 obstacles, 2 board
    // pose, 3 joint state).
    let stick = JoystickSample {
        header: header(100.0, 1, "operator"),
        velocity: Some(Vec2 { x: 0.05, y: 0.0 }),
        deadman: true,
        ..JoystickSample::default()
    }
    .encode_to_vec();
    let obstacles = ObstacleUpdate {
        header: header(100.0, 1, "tracker"),
        obstacles: vec![Obstacle {
            id: 1,
            shape: Some(proto::v1::obstacle::Shape::Circle(Circle {
                center: Some(Vec2 { x: 0.1, y: 0.1 }),
                radius: 0.02,
                velocity: None,
            })),
        }],
    }
    .encode_to_vec();
    let state = JointState {
        header: header(100.0, 1, "bridge"),
        q_measured: HOME.to_vec(),
        q_commanded: HOME.to_vec(),
        fri_state: 2,
        fri_quality: 3,
        commanding: Some(true),
        ..JointState::default()
    }
    .encode_to_vec();
    let mut all = Vec::new();
    for (sel, payload) in [
        (0, &stick[..]),
        (1, &obstacles[..]),
        (2, pose),
        (3, &state[..]),
    ] {
        let name = ["joystick", "obstacles", "board_pose", "joint_state"][usize::from(sel)];
        write(
            "service_inputs",
            &format!("{name}.bin"),
            &chunk(sel, payload),
        )?;
        all.extend(chunk(sel, payload));
    }
    write("service_inputs", "all.bin", &all)?;
    Ok(())
}

fn main() -> std::io::Result<()> {
    write_fri_seeds()?;
    write_plan_seeds()?;

    let [x, y, z] = DEMO_BOARD_POSITION;
    let pose = BoardPose {
        header: header(100.0, 1, "tracker"),
        pose: Some(Pose {
            position: Some(Vec3 { x, y, z }),
            orientation: Some(Quaternion {
                w: 1.0,
                x: 0.0,
                y: 0.0,
                z: 0.0,
            }),
        }),
        bounds: None,
    }
    .encode_to_vec();
    write("board_pose", "demo.bin", &pose)?;

    write_service_input_seeds(&pose)?;

    let config = fs::read("service/config/default.toml")?;
    write("service_config", "default.toml", &config)?;
    println!("seeds written to fuzz/seeds/");
    Ok(())
}
