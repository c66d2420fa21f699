//! The tracking system's link: the board pose and the obstacles, each sender's stamps aligned
//! through its own receipt clock, and the environment the cycle plans in.
//!
//! Contract: [`Controller::board_pose`] and [`Controller::obstacles`] take in one payload or
//! refuse it with a reason, changing nothing on refusal; stale tracker data holds the plan
//! ([`Controller::tracker_hold`]); bounds that do not overlap give no environment.

use std::collections::HashMap;

use control_core::constraints::{Board, Environment};
use proto::v1;
use proto::Message;

use super::inputs::{
    self, check_board_pose, check_fresh, check_header, intersect, obstacle_set, ObstacleSet,
    ReceiptClock, SequenceTracker,
};
use super::{Controller, DECODE, RECEIPT_WINDOW};

/// What the tracking system reported.
pub(super) struct Tracker {
    pub(super) pose_seq: SequenceTracker,
    pub(super) obstacle_seq: SequenceTracker,
    pub(super) clocks: HashMap<String, ReceiptClock>,
    /// Time of the newest board pose (service clock) and its bounds.
    pub(super) pose: Option<(f64, Option<Board>)>,
    /// The newest obstacle set and its time (service clock).
    pub(super) obstacles: Option<(ObstacleSet, f64)>,
}

impl Tracker {
    /// Nothing reported yet; a sender silent for `restart` s may restart its sequence.
    pub(super) fn new(restart: f64) -> Self {
        Self {
            pose_seq: SequenceTracker::new(restart),
            obstacle_seq: SequenceTracker::new(restart),
            clocks: HashMap::new(),
            pose: None,
            obstacles: None,
        }
    }
}

impl Controller {
    /// Aligns a tracker stamp through that tracker's receipt clock and checks its freshness.
    fn tracker_time(
        &mut self,
        sender: &str,
        stamp: f64,
        received: f64,
    ) -> Result<f64, &'static str> {
        let limits = &self.cfg.limits;
        if !self.tracker.clocks.contains_key(sender) && self.tracker.clocks.len() >= 32 {
            self.tracker.clocks.clear();
        }
        let clock = self
            .tracker
            .clocks
            .entry(sender.to_owned())
            .or_insert_with(|| ReceiptClock::new(RECEIPT_WINDOW));
        let offset = clock.offset().unwrap_or(stamp - received);
        let t = stamp - offset;
        if let Err(why) = check_fresh(t, received, limits.max_past_s, limits.max_future_s) {
            clock.refused();
            return Err(why);
        }
        clock.observe(stamp - received);
        Ok(t.min(received))
    }

    pub(super) fn board_pose(
        &mut self,
        payload: &[u8],
        received: f64,
    ) -> Result<f64, inputs::Reason> {
        let msg = v1::BoardPose::decode(payload).map_err(|_| DECODE)?;
        let h = check_header(&msg.header)?;
        let pose = check_board_pose(&msg)?;
        self.tracker.pose_seq.check(h.sender, h.seq, received)?;
        let t = self.tracker_time(h.sender, h.stamp_s, received)?;
        self.tracker
            .pose_seq
            .check_stamp(h.sender, h.stamp_s, received)?;
        self.tracker
            .pose_seq
            .accept(h.sender, h.seq, h.stamp_s, received);
        self.planner.set_frame(pose.frame);
        self.tracker.pose = Some((t, pose.bounds));
        Ok(h.stamp_s)
    }

    pub(super) fn obstacles(
        &mut self,
        payload: &[u8],
        received: f64,
    ) -> Result<f64, inputs::Reason> {
        let msg = v1::ObstacleUpdate::decode(payload).map_err(|_| DECODE)?;
        let h = check_header(&msg.header)?;
        self.tracker.obstacle_seq.check(h.sender, h.seq, received)?;
        // Shapes are checked before the stamp is taken into the tracker's clock.
        let frame = *self.planner.frame();
        let mut set = obstacle_set(&msg, received, &frame, self.cfg.limits.max_obstacles)?;
        let t = self.tracker_time(h.sender, h.stamp_s, received)?;
        self.tracker
            .obstacle_seq
            .check_stamp(h.sender, h.stamp_s, received)?;
        for o in &mut set.obstacles {
            o.as_kind_mut().restamp(t);
        }
        self.tracker
            .obstacle_seq
            .accept(h.sender, h.seq, h.stamp_s, received);
        self.tracker.obstacles = Some((set, t));
        Ok(h.stamp_s)
    }

    /// Why the shell holds (stale tracker data), if it does.
    pub(super) fn tracker_hold(&self, now: f64) -> Option<&'static str> {
        let timeout = self.cfg.limits.tracker_timeout_s;
        if self.tracker.pose.is_some_and(|(t, _)| now - t > timeout) {
            return Some("board pose stale");
        }
        if self
            .tracker
            .obstacles
            .as_ref()
            .is_some_and(|(_, t)| now - t > timeout)
        {
            return Some("obstacles stale");
        }
        None
    }

    /// The environment: the board (config, tracked pose's bounds, obstacle bounds intersected)
    /// and the newest obstacle set. `None` when the bounds do not overlap.
    pub(super) fn environment(&self) -> Option<Environment> {
        let mut board = self
            .tracker
            .pose
            .and_then(|(_, b)| b)
            .unwrap_or_else(|| self.cfg.board.bounds());
        let mut env = Environment::unconstrained();
        if let Some((set, _)) = &self.tracker.obstacles {
            if let Some(b) = set.bounds {
                board = intersect(board, b)?;
            }
            env.obstacles.clone_from(&set.obstacles);
        }
        env.board = Some(board);
        Some(env)
    }
}
