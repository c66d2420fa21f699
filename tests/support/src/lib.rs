//! What the integration tests of every package share.
//!
//! - [`cargo`]: the packages a build resolves (`cargo tree`), for tests of documented builds.
//! - [`net`]: zenoh sessions on loopback (explicit endpoints, multicast scouting off), a pair of
//!   them, and decoding what subscribers receive.
//! - [`wait`]: polling with a deadline that panics naming what it waited for.
//! - [`child`]: a spawned binary that is killed when the test fails, and its exit with stderr.
//! - [`build`]: headers, joystick samples and joint-plan points as the nodes send them.
//!
//! Contract: test code only. Every helper panics with a message on failure (that is the test
//! failing), and none leaves a process or session behind a panicking test.

pub mod build;
pub mod cargo;
pub mod child;
pub mod net;
pub mod wait;

/// The number of proptest cases: `PROPTEST_CASES` if set (a documented long run sets 10 000),
/// else `default` (what CI runs).
pub fn proptest_cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}
