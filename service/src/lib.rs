//! # service: the skill-based shared-control service
//!
//! The imperative shell around `control-core`: configuration, the zenoh node, input validation,
//! the control loop, recording and the benchmark. Pure parts (latency estimation, the standard
//! scenario) are plain modules with tests; clocks, files and the network live in the others.

pub mod bench;
pub mod config;
pub mod controller;
pub mod latency;
pub mod latency_bench;
pub mod node;
pub mod peers;
pub mod recorder;
pub mod relay;
