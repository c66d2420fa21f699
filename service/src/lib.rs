//! # service: the skill-based shared-control service
//!
//! The imperative shell around `control-core`: configuration, the zenoh node, input validation,
//! the control loop, recording and the benchmark. Pure parts (latency estimation, input
//! validation) are plain modules with tests; I/O lives in the node and recorder.

pub mod latency;
pub mod recorder;
