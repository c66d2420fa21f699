//! The service's inputs: a sequence of payloads on the joystick, obstacle, board-pose and
//! joint-state streams (any bytes) ingested by one controller: no panic, and every refusal is
//! counted. Input format: repeated `[stream selector u8][length u8][payload]`.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use proto::keys::Stream;
use service::config::ServiceConfig;
use service::controller::{Controller, Verdict};

const STREAMS: [Stream; 5] = [
    Stream::Joystick,
    Stream::Obstacles,
    Stream::BoardPose,
    Stream::JointState,
    Stream::JointPlan,
];

fn config() -> &'static ServiceConfig {
    static CONFIG: OnceLock<ServiceConfig> = OnceLock::new();
    CONFIG.get_or_init(ServiceConfig::default)
}

fuzz_target!(|data: &[u8]| {
    let mut c = Controller::new(config(), 100.0).expect("default config");
    let (mut rest, mut refused, mut now) = (data, 0u64, 100.0);
    while let [sel, len, tail @ ..] = rest {
        let n = usize::from(*len).min(tail.len());
        let (payload, next) = tail.split_at(n);
        let stream = STREAMS[usize::from(*sel) % STREAMS.len()];
        if let Verdict::Rejected { .. } = c.ingest(stream, payload, now) {
            refused += 1;
        }
        now += 0.001;
        rest = next;
    }
    // Every refused payload is counted (and some accepted ones count a refused part, e.g. an
    // echo the service never sent: `joint_state/echo_unknown`).
    let counted = c.rejections().values().sum::<u64>();
    assert!(counted >= refused, "{refused} refused, {counted} counted");
});
