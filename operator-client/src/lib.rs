//! # operator-client: the operator's side of skill-based shared control
//!
//! An operator commands a board velocity `h(t) ∈ ℝ²` (m/s) and watches what the service makes
//! of it. This crate produces `h` from a real joystick ([`joystick`], through [`mapping`]: axis
//! selection, inversion, dead band, scale, deadman), from the keyboard, from simulated operators
//! ([`script`], `simulation::operator_model`) or from recordings ([`replay`]); streams it as
//! `JoystickSample`s ([`stream`]); stands in for the tracking system with the standard
//! scenario's board and moving edge ([`tracker`]); and shows the service's state live
//! ([`view`] is the view-model, [`render`] its pure ratatui rendering, [`ui`] the terminal).
//!
//! The [`joystick`] module needs the opt-in feature `joystick` (gilrs, which links the system's
//! libudev); everything else builds with the Rust toolchain alone.
//!
//! Contract: the mapping, sources, tracker messages, view-model and rendering are pure (time is
//! an argument); the zenoh plumbing takes an open session so tests and the integration run the
//! same code as the binary; inputs from the network are decoded and checked, never trusted.

#[cfg(feature = "joystick")]
pub mod joystick;
pub mod mapping;
pub mod render;
pub mod replay;
pub mod script;
pub mod source;
pub mod stream;
pub mod tracker;
pub mod ui;
pub mod view;
