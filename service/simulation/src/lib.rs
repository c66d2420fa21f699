//! # simulation: simulated operators and the paper's experiments, in closed loop
//!
//! Everything here exists to test and measure `control-core`, never to run a robot, so the
//! deployed service does not link it (`cargo build --release -p service --no-default-features
//! --features node`):
//!
//! - [`operator_model`]: simulated novices, `h(t) = sat_V(g(t) · [u(S_k, θ(t)) + b + n(t)])`,
//!   an intended skill schedule plus tremor, drift, lag, bias and pauses;
//! - [`demonstrations`]: patterns that are not built in (a figure-eight, a zig-zag), for
//!   simulated experts to demonstrate and simulated novices to perform;
//! - [`scenario`]: the standard session (wave → cycloid on the demo board, a moving edge) shared
//!   by the benchmark, the experiments and the demo;
//! - [`experiments`]: closed-loop sessions `h_k → MPC → robot` with delays, the paper's
//!   experiments (IV-B to IV-E), the latency sweep and the operator population.
//!
//! Contract: pure and deterministic like the core it drives: no I/O, no clocks (the caller
//! times MPC steps through [`experiments::StepClock`]); the same settings and seeds give the
//! same traces bit for bit; bad settings are [`control_core::CoreError`]s.

pub mod demonstrations;
pub mod experiments;
pub mod operator_model;
pub mod scenario;
