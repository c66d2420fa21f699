//! # control-core: the pure maths of skill-based shared control
//!
//! An operator streams joystick commands `h_k ∈ ℝ²` (board velocities). Over a window of them the
//! core fits, for every skill `i`, the parameters `θ_i` of a clothoid-plus-pattern model
//! `u(s; θ_i)` (estimation), decides which skill the operator is performing (identification),
//! then bends the chosen model to satisfy the environment's constraints with the least change,
//!
//! ```text
//! θ* = argmin_θ ‖θ − θ̂‖²_W   s.t.  x(s_j; θ) ∈ X(ẽ),  u(s_j; θ) ∈ U,  θ ∈ Θ   on a horizon grid,
//! ```
//!
//! and publishes the plan `x(v0* (t − t_c); θ*)` as MPC. The shared control method is the
//! paper's (`shared/paper/`), made precise by `shared/docs/method.md`.
//!
//! Contract of the whole crate: pure and deterministic. No I/O, no clocks (time is an argument),
//! no global state; bad input is a [`CoreError`], never a panic.

pub mod constraints;
pub mod error;
pub mod estimate;
pub mod identify;
pub mod ik;
pub mod intervention;
pub mod joint_plan;
pub mod lsq;
pub mod lwr;
pub mod measures;
pub mod model;
pub mod mpc;
pub mod optimize;
pub mod profile;
pub mod skill;
#[cfg(test)]
mod testing;
pub mod trajectory;

pub use error::{CoreError, CoreResult};
