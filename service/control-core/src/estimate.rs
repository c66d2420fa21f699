//! Skill estimation (paper eqs. 7–8, method §2).
//!
//! (Not written yet.)
