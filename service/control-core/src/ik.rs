//! Board frame and inverse kinematics for the LWR (method §7).
//!
//! (Not written yet.)
