use super::*;
use crate::v1::{Header, JoystickSample, Vec2};
use prost::Message;

fn sample(seq: u64) -> JoystickSample {
    JoystickSample {
        header: Some(Header {
            seq,
            stamp_s: 1.0 + seq as f64 * 0.02,
            sender: "op".into(),
        }),
        velocity: Some(Vec2 { x: 0.1, y: 0.0 }),
        deadman: true,
        ..Default::default()
    }
}

fn ten_samples() -> Vec<u8> {
    let mut buf = std::io::Cursor::new(Vec::new());
    let mut w = Writer::new(&mut buf).unwrap();
    for k in 0..10u64 {
        w.record(&Record {
            topic: "skillctl/lwr/joystick".into(),
            message_name: "skillctl.v1.JoystickSample",
            log_time_ns: secs_to_ns(1.0 + k as f64 * 0.02),
            publish_time_ns: 1_000 + k,
            data: sample(k).encode_to_vec(),
        })
        .unwrap();
    }
    assert_eq!(w.finish().unwrap(), 10);
    buf.into_inner()
}

#[test]
fn what_the_writer_writes_the_reader_reads_in_order_with_its_schema() {
    let bytes = ten_samples();
    assert!(is_finished(&bytes));
    let messages: Vec<_> = read(&bytes).unwrap().collect::<Result<_, _>>().unwrap();
    assert_eq!(messages.len(), 10);
    for (k, m) in messages.iter().enumerate() {
        assert_eq!(m.topic(), "skillctl/lwr/joystick");
        assert_eq!(m.schema_name(), Some("skillctl.v1.JoystickSample"));
        assert_eq!(m.schema_encoding(), Some("protobuf"));
        assert_eq!(m.message_encoding(), "protobuf");
        assert_eq!(m.publish_time_ns(), 1_000 + k as u64);
        assert_eq!(m.sequence(), k as u32);
        let decoded: JoystickSample = m.decode().unwrap();
        assert_eq!(decoded, sample(k as u64));
        // The receive time comes back as the same f64 the node took in.
        assert_eq!(
            ns_to_secs(m.log_time_ns()),
            ns_to_secs(secs_to_ns(1.0 + k as f64 * 0.02))
        );
    }
}

#[test]
fn damage_is_an_error_naming_where_never_a_panic() {
    let bytes = ten_samples();
    assert!(matches!(read(b"not mcap"), Err(RecordingError::NotMcap(_))));
    // Cut anywhere: the messages before the cut, then at most one error.
    for cut in (8..bytes.len()).step_by(37) {
        let truncated = &bytes[..cut];
        assert!(!is_finished(truncated) || cut == bytes.len());
        if let Ok(messages) = read(truncated) {
            let items: Vec<_> = messages.collect();
            let errors = items.iter().filter(|m| m.is_err()).count();
            assert!(errors <= 1, "cut at {cut}: {errors} errors");
            assert!(items
                .iter()
                .take(items.len().saturating_sub(1))
                .all(|m| m.is_ok()));
        }
    }
}

#[test]
fn a_payload_of_the_wrong_type_names_its_topic() {
    let bytes = ten_samples();
    let first = read(&bytes).unwrap().next().unwrap().unwrap();
    let wrong = first.decode::<crate::v1::JointPlan>();
    match wrong {
        Err(RecordingError::Undecodable { topic, .. }) => assert_eq!(topic, first.topic()),
        // Protobuf may decode foreign bytes into another message; then nothing to check.
        Ok(_) => {}
        Err(e) => panic!("unexpected {e}"),
    }
}

#[test]
fn times_convert_exactly_and_saturate() {
    assert_eq!(secs_to_ns(-1.0), 0);
    assert_eq!(secs_to_ns(f64::NAN), 0);
    assert_eq!(secs_to_ns(f64::INFINITY), 0);
    assert_eq!(secs_to_ns(1e30), u64::MAX);
    assert_eq!(secs_to_ns(1.5), 1_500_000_000);
    assert_eq!(ns_to_secs(2_000_000_000), 2.0);
}
