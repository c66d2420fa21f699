//! Skill identification: a posterior over skills with a switching prior (method §3).
//!
//! (Not written yet.)
