//! # service: the skill-based shared-control service
//!
//! The imperative shell around `control-core`: [`config`] (TOML over defaults), [`controller`]
//! (input validation, clock alignment and the cycle, without the network), [`node`] (the zenoh
//! node and its fixed-rate loop), [`recorder`] (MCAP), [`replay`] (a recording fed back through
//! the controller, compared with what it recorded), [`latency`] (clock estimation from
//! echoes), the benchmarks ([`bench`], [`latency_bench`]), the experiments ([`eval`]), the
//! one-command demo of the whole system ([`demo`]: service, robot bridge, operator and tracker
//! in one process, with a report), the SVG plotter both draw with ([`plot`]), `skill learn` ([`learn`]), simulated peers
//! for tests ([`peers`]), a relay playing a bad link ([`relay`]) and a site's zenoh router
//! ([`router`]). Pure parts are plain modules with tests; clocks, files and the network
//! live in `node`, `recorder`, `peers` and `relay`.
//!
//! The deployed service is `run`, `print-config`, `doctor`, `keygen` and `router`:
//! `cargo build --release -p service --no-default-features --features node` links the core,
//! proto and zenoh only (feature `node`: [`node`], [`router`], [`security`] and the binary).
//! Without features the library is the shell without the network (controller, config,
//! recorder, replay, latency), for the fuzz targets. The default feature `tools` adds the demo, the benchmarks, the experiments, the
//! simulated peers and the relay, with the robot bridge, the operator client and the
//! simulations they drive.

#[cfg(feature = "tools")]
pub mod bench;
pub mod config;
pub mod controller;
#[cfg(feature = "tools")]
pub mod demo;
#[cfg(feature = "tools")]
pub mod eval;
pub mod latency;
#[cfg(feature = "tools")]
pub mod latency_bench;
#[cfg(feature = "tools")]
pub mod learn;
#[cfg(feature = "node")]
pub mod node;
#[cfg(feature = "node")]
pub mod outlet;
#[cfg(feature = "tools")]
pub mod peers;
#[cfg(feature = "tools")]
pub mod plot;
pub mod recorder;
#[cfg(feature = "tools")]
pub mod relay;
pub mod replay;
#[cfg(feature = "node")]
pub mod router;
#[cfg(feature = "node")]
pub mod security;
pub mod viz;

/// The tokio runtime of a command, on several threads or the current one, with every driver.
/// Failing to start one is said on stderr and is the command's exit code (1).
#[cfg(feature = "node")]
pub fn async_runtime(
    multi_thread: bool,
) -> Result<tokio::runtime::Runtime, std::process::ExitCode> {
    let mut builder = if multi_thread {
        tokio::runtime::Builder::new_multi_thread()
    } else {
        tokio::runtime::Builder::new_current_thread()
    };
    builder.enable_all().build().map_err(|e| {
        eprintln!("error: cannot start the async runtime: {e}");
        std::process::ExitCode::FAILURE
    })
}
