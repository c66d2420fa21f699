//! The stand-in tracker on zenoh: the scene's `BoardPose` and `ObstacleUpdate` at the
//! tracker's rate, both with the control QoS (each message carries the full state, so a dropped
//! one is replaced by the next), under a liveliness token `alive/<tracker id>`.
//!
//! Contract: publishes until the duration is over or `stop` turns true; the first zenoh error
//! ends it (returned, with the key).

use std::time::Duration;

use proto::keys::{RobotKeys, Stream};
use proto::net::{control_publisher, now_s};
use proto::v1::ObstacleUpdate;
use proto::Message;
use tokio::sync::watch;
use tokio::time::Instant;

use super::{sleep_or_stop, wait_for_match, zerr, ClientError, Stamper};
use crate::source::RateSchedule;
use crate::tracker::TrackerScene;

/// How the stand-in tracker runs.
#[derive(Clone, Debug)]
pub struct TrackerOptions {
    /// Sender id and liveliness role.
    pub tracker_id: String,
    /// Publication rate (Hz) of both streams.
    pub rate_hz: f64,
    /// How long to run (s); `None` until stopped.
    pub duration_s: Option<f64>,
    /// Wait up to this long for a subscriber of the obstacle key before publishing (and fail if
    /// none comes); `None` publishes at once.
    pub wait_for_subscriber: Option<Duration>,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        Self {
            tracker_id: "tracker".into(),
            rate_hz: 100.0,
            duration_s: None,
            wait_for_subscriber: None,
        }
    }
}

/// What the tracker did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrackerReport {
    /// Ticks published (one `BoardPose` and one `ObstacleUpdate` each).
    pub ticks: u64,
    /// Stream time at the end (s).
    pub elapsed_s: f64,
}

/// Publishes the scene's board pose and obstacles at the tracker's rate, scenario time starting
/// at zero now. `on_tick` sees each tick's obstacle update.
pub async fn stream_tracker(
    session: &zenoh::Session,
    keys: &RobotKeys,
    scene: &TrackerScene,
    options: &TrackerOptions,
    mut stop: watch::Receiver<bool>,
    on_tick: &mut (dyn FnMut(&ObstacleUpdate) + Send),
) -> Result<TrackerReport, ClientError> {
    let mut schedule =
        RateSchedule::new(options.rate_hz, options.duration_s).map_err(|e| ClientError(e.0))?;
    let pose_key = keys.stream(Stream::BoardPose);
    let obstacles_key = keys.stream(Stream::Obstacles);
    let alive_key = keys.alive(&options.tracker_id);
    let _token = session
        .liveliness()
        .declare_token(&alive_key)
        .await
        .map_err(zerr("liveliness token", &alive_key))?;
    let pose_pub = control_publisher(session, pose_key.clone())
        .await
        .map_err(zerr("publisher", &pose_key))?;
    let obstacles_pub = control_publisher(session, obstacles_key.clone())
        .await
        .map_err(zerr("publisher", &obstacles_key))?;
    if let Some(wait) = options.wait_for_subscriber {
        wait_for_match(&obstacles_pub, &obstacles_key, wait).await?;
    }
    let mut pose_stamps = Stamper::new(&options.tracker_id);
    let mut obstacle_stamps = Stamper::new(&options.tracker_id);
    let mut report = TrackerReport::default();
    let start = Instant::now();
    while let Some(due) = schedule.next_due(start.elapsed().as_secs_f64()) {
        if sleep_or_stop(start + Duration::from_secs_f64(due), &mut stop).await {
            break;
        }
        let t = start.elapsed().as_secs_f64();
        let pose = scene.board_pose(pose_stamps.header(now_s()));
        pose_pub
            .put(pose.encode_to_vec())
            .await
            .map_err(zerr("publish", &pose_key))?;
        let obstacles = scene.obstacles(obstacle_stamps.header(now_s()), t);
        obstacles_pub
            .put(obstacles.encode_to_vec())
            .await
            .map_err(zerr("publish", &obstacles_key))?;
        report.ticks += 1;
        on_tick(&obstacles);
    }
    report.elapsed_s = start.elapsed().as_secs_f64();
    Ok(report)
}
