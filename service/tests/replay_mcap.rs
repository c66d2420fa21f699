//! The operator client's replay reads the service's MCAP recordings (written here by the
//! service's own recorder): the joystick channel of one robot and one sender, timed by the
//! operator's stamps. (Moved from operator-client/tests, which no longer depends on the service.)

use operator_client::replay::{load_file, load_mcap, McapSelection};
use proto::keys::{RobotKeys, Stream};
use proto::recording::Writer;
use proto::v1::{ControllerStatus, Header, JoystickSample, Vec2};
use proto::Message;
use service::recorder::{recorder, secs_to_ns, Record};

fn joystick(sender: &str, seq: u64, stamp_s: f64, vx: f64) -> JoystickSample {
    JoystickSample {
        header: Some(Header {
            stamp_s,
            seq,
            sender: sender.into(),
        }),
        velocity: Some(Vec2 { x: vx, y: -vx }),
        axes: vec![0.5, -0.5],
        buttons: 1,
        deadman: true,
        ..Default::default()
    }
}

fn record(
    rec: &mut Writer<&mut std::io::Cursor<Vec<u8>>>,
    robot: &str,
    m: &JoystickSample,
    log_s: f64,
) {
    let topic = RobotKeys::new(robot).unwrap().stream(Stream::Joystick);
    rec.record(&Record {
        topic,
        message_name: Stream::Joystick.message_name(),
        log_time_ns: secs_to_ns(log_s),
        publish_time_ns: secs_to_ns(m.header.as_ref().unwrap().stamp_s),
        data: m.encode_to_vec(),
    })
    .unwrap();
}

/// A session of `lwr`: op1 at 50 Hz with network jitter in the log times, one duplicate and
/// one sample logged out of order, plus the service's status channel.
fn recording(extra: impl FnOnce(&mut Writer<&mut std::io::Cursor<Vec<u8>>>)) -> Vec<u8> {
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut rec = recorder(&mut buf).unwrap();
        let t0 = 1_700_000_000.0;
        let mut order: Vec<u64> = (1..=20).collect();
        order.swap(5, 6);
        order.insert(10, 9);
        for (i, &seq) in order.iter().enumerate() {
            let stamp = t0 + 0.02 * (seq - 1) as f64;
            let m = joystick("op1", seq, stamp, 0.01 * seq as f64);
            record(&mut rec, "lwr", &m, stamp + 0.001 + 0.003 * (i % 3) as f64);
        }
        let status = ControllerStatus {
            header: Some(Header {
                stamp_s: t0,
                seq: 1,
                sender: "service".into(),
            }),
            ..Default::default()
        };
        rec.record(&Record {
            topic: RobotKeys::new("lwr").unwrap().stream(Stream::Status),
            message_name: Stream::Status.message_name(),
            log_time_ns: secs_to_ns(t0),
            publish_time_ns: secs_to_ns(t0),
            data: status.encode_to_vec(),
        })
        .unwrap();
        extra(&mut rec);
        rec.finish().unwrap();
    }
    buf.into_inner()
}

#[test]
fn the_joystick_channel_replays_in_stamp_order_with_the_operators_timing() {
    let bytes = recording(|_| {});
    let samples = load_mcap(&bytes, &McapSelection::default()).unwrap();
    assert_eq!(samples.len(), 20, "duplicate dropped, status ignored");
    for (k, s) in samples.iter().enumerate() {
        assert!(
            (s.t - 0.02 * k as f64).abs() < 1e-6,
            "sample {k} at {}",
            s.t
        );
        assert!((s.command.velocity[0] - 0.01 * (k + 1) as f64).abs() < 1e-12);
        assert_eq!(s.command.axes, vec![0.5, -0.5]);
        assert!(s.command.deadman);
    }
    // The same through the file loader.
    let dir = std::env::temp_dir().join(format!("opclient-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("session.mcap");
    std::fs::write(&path, &bytes).unwrap();
    assert_eq!(
        load_file(&path, &McapSelection::default()).unwrap(),
        samples
    );
    let bad = dir.join("session.txt");
    assert!(load_file(&bad, &McapSelection::default()).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn several_robots_or_operators_must_be_chosen() {
    let bytes = recording(|rec| {
        record(rec, "other", &joystick("op9", 1, 5.0, 0.2), 5.0);
        record(
            rec,
            "lwr",
            &joystick("op2", 1, 1_700_000_000.5, 0.3),
            1_700_000_000.5,
        );
    });
    let e = load_mcap(&bytes, &McapSelection::default()).unwrap_err();
    assert!(
        e.0.contains("several robots") && e.0.contains("skillctl/other/joystick"),
        "{e}"
    );
    let lwr = McapSelection {
        robot: Some("lwr".into()),
        sender: None,
    };
    let e = load_mcap(&bytes, &lwr).unwrap_err();
    assert!(
        e.0.contains("several operators") && e.0.contains("op2"),
        "{e}"
    );
    let op2 = McapSelection {
        robot: Some("lwr".into()),
        sender: Some("op2".into()),
    };
    let s = load_mcap(&bytes, &op2).unwrap();
    assert_eq!(s.len(), 1);
    assert_eq!(s[0].command.velocity[0], 0.3);
    assert!(load_mcap(b"not an mcap", &McapSelection::default()).is_err());
}
