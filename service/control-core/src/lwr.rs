//! The KUKA LWR 4+ model: DH parameters, joint limits, forward kinematics, Jacobian.
//!
//! (Not written yet.)
