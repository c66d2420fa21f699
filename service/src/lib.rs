//! # service: the skill-based shared-control service
//!
//! The imperative shell around `control-core`: [`config`] (TOML over defaults), [`controller`]
//! (input validation, clock alignment and the cycle, without the network), [`node`] (the zenoh
//! node and its fixed-rate loop), [`recorder`] (MCAP), [`latency`] (clock estimation from
//! echoes), the benchmarks ([`bench`], [`latency_bench`]), the experiments ([`eval`]), the
//! one-command demo of the whole system ([`demo`]: service, robot bridge, operator and tracker
//! in one process, with a report), the SVG plotter both draw with ([`plot`]), simulated peers
//! for tests ([`peers`]), a relay playing a bad link ([`relay`]) and a site's zenoh router
//! ([`router`]). Pure parts are plain modules with tests; clocks, files and the network
//! live in `node`, `recorder`, `peers` and `relay`.

pub mod bench;
pub mod config;
pub mod controller;
pub mod demo;
pub mod eval;
pub mod latency;
pub mod latency_bench;
pub mod node;
pub mod peers;
pub mod plot;
pub mod recorder;
pub mod relay;
pub mod router;
pub mod security;
