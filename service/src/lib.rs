//! # service: the skill-based shared-control service
//!
//! The imperative shell around `control-core`: configuration, the zenoh node, input validation,
//! the control loop, recording and the benchmark. Pure parts (latency estimation, the standard
//! scenario) are plain modules with tests; clocks, files and the network live in the others.

pub mod bench;
pub mod eval;
pub mod latency;
pub mod recorder;
