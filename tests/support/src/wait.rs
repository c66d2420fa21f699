//! Waiting for a condition, with a deadline that names what was waited for.

use std::time::{Duration, Instant};

/// Polls `ok` every 5 ms until it holds; panics naming `what` after `timeout`. Returns how long
/// it took.
pub async fn until(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) -> Duration {
    let start = Instant::now();
    while !ok() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    start.elapsed()
}

/// Calls `step` until it returns `Some`, failing the test naming `what` after `timeout`. For
/// loops that read a stream until a message of interest arrives.
pub async fn first<T, F: std::future::Future<Output = Option<T>>>(
    what: &str,
    timeout: Duration,
    mut step: impl FnMut() -> F,
) -> T {
    let start = Instant::now();
    loop {
        if let Some(t) = step().await {
            return t;
        }
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
    }
}
