//! # service: the skill-based shared-control service
//!
//! The imperative shell around `control-core`: [`config`] (TOML over defaults), [`controller`]
//! (input validation, clock alignment and the cycle, without the network), [`node`] (the zenoh
//! node and its fixed-rate loop), [`recorder`] (MCAP), [`latency`] (clock estimation from
//! echoes), the benchmarks ([`bench`], [`latency_bench`]) and simulated peers for tests and demos
//! ([`peers`], [`relay`]), and a site's zenoh router ([`router`]). Pure parts are plain modules with tests; clocks, files and the network
//! live in `node`, `recorder`, `peers` and `relay`.

pub mod bench;
pub mod config;
pub mod controller;
pub mod eval;
pub mod latency;
pub mod latency_bench;
pub mod node;
pub mod peers;
pub mod recorder;
pub mod relay;
pub mod router;
