//! Simulated novice operators: intended skill plus tremor, drift, lag, bias, pauses, switches.
//!
//! (Not written yet.)
