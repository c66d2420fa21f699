//! The MPC step: a deterministic state machine over direct, shared, minimal-intervention and hold modes.
//!
//! (Not written yet.)
