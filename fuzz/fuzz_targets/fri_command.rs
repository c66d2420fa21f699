//! The FRI command decoder and the simulated controller's handling of any answer: no panic; a
//! command that decodes encodes back to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_bridge::fri::{decode_command, encode_command};
use robot_bridge::sim::{Answer, SimConfig, SimController};

fuzz_target!(|data: &[u8]| {
    if let Ok(c) = decode_command(data) {
        assert_eq!(&encode_command(&c)[..], data, "encode(decode(b)) != b");
    }
    let mut sim = SimController::new(SimConfig::default()).expect("default config");
    sim.cycle(0.0, &[]).expect("first cycle");
    let answer = [Answer {
        bytes: data,
        arrival: 0.0005,
    }];
    let out = sim.cycle(0.002, &answer).expect("cycle");
    assert!(out
        .measurement
        .data
        .msr_jnt_pos
        .iter()
        .all(|q| q.is_finite()));
});
