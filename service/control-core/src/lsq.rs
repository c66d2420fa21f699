//! Bounded nonlinear least squares (Levenberg–Marquardt) used by estimation and fit measures.
//!
//! (Not written yet.)
