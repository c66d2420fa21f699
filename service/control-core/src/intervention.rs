//! The minimal-intervention baseline (method §5).
//!
//! (Not written yet.)
