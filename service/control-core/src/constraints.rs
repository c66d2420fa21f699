//! The environment: board bounds, half-planes, circles, moving straight edges, speed limits.
//!
//! (Not written yet.)
