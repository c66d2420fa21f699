//! Fit measures F_h and F_x (paper eqs. 11–12, method §8).
//!
//! (Not written yet.)
