//! Trajectory optimisation by SQP with Clarabel (paper eqs. 9–10, method §4).
//!
//! (Not written yet.)
