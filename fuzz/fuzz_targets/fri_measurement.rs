//! The FRI measurement decoder and the bridge core's answer to any datagram: no panic; a
//! datagram that decodes encodes back to the same bytes; the answer is a well-formed command
//! whose joints are finite and inside the position limits.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_bridge::bridge::{BridgeConfig, BridgeCore};
use robot_bridge::fri::{decode_command, decode_measurement, encode_measurement};

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = decode_measurement(data) {
        assert_eq!(&encode_measurement(&m)[..], data, "encode(decode(b)) != b");
    }
    let mut core = BridgeCore::new(BridgeConfig::default()).expect("default config");
    for now in [10.0, 10.002, 10.004] {
        match core.on_datagram(data, now) {
            Ok(reply) => {
                let c = decode_command(&reply.datagram).expect("the answer decodes");
                let limits = core.config().safety.limits;
                if reply.commanding {
                    for (j, q) in c.cmd.jnt_pos.iter().enumerate() {
                        assert!(f64::from(q.abs()) <= limits.pos[j], "target out of limits");
                    }
                }
            }
            Err(_) => assert!(core.status().counters.total_dropped() > 0),
        }
    }
});
