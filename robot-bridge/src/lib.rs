//! Robot bridge: joint plans to KUKA LWR commands over FRI 1.x.
//!
//! [`fri`] is the wire codec and the remote's reply rule; [`sim`] is a pure, deterministic
//! simulation of the LWR controller's side of FRI (for tests and demos without a robot).

pub mod fri;
pub mod sim;
