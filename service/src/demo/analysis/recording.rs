//! A demo recording read back: the messages the measures need, decoded, in recording order.
//!
//! Contract: every message on the robot's status, joint-state, joystick, obstacle and refusal
//! channels decodes or the whole read is an error naming the topic; plans and board poses are
//! counted, not decoded.

use std::collections::BTreeMap;
use std::path::Path;

use proto::keys::{RobotKeys, Stream};
use proto::v1;

use crate::node::rejected_topic;

/// The messages of a demo recording, decoded, in recording order.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// Messages per channel topic.
    pub channels: BTreeMap<String, u64>,
    pub statuses: Vec<v1::ControllerStatus>,
    pub plans: u64,
    pub joint_states: Vec<v1::JointState>,
    pub joystick: Vec<v1::JoystickSample>,
    pub obstacles: Vec<v1::ObstacleUpdate>,
    pub board_poses: u64,
    pub rejected: Vec<v1::RejectedInput>,
}

impl Recording {
    /// Reads the MCAP file at `path` (the streams of robot `keys`).
    pub fn read(path: &Path, keys: &RobotKeys) -> Result<Self, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("reading {}: {e}", path.display()))?;
        Self::parse(&bytes, keys).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Decodes an MCAP recording.
    pub fn parse(bytes: &[u8], keys: &RobotKeys) -> Result<Self, String> {
        let key = |s: Stream| keys.stream(s);
        let (status, plan, state, joystick, obstacles, pose, rejected) = (
            key(Stream::Status),
            key(Stream::JointPlan),
            key(Stream::JointState),
            key(Stream::Joystick),
            key(Stream::Obstacles),
            key(Stream::BoardPose),
            rejected_topic(keys),
        );
        let mut rec = Recording::default();
        let decoded = |e: proto::recording::RecordingError| format!("recording: {e}");
        let stream = proto::recording::read(bytes).map_err(|e| e.to_string())?;
        for message in stream {
            let m = message.map_err(|e| e.to_string())?;
            let topic = m.topic();
            *rec.channels.entry(topic.to_owned()).or_default() += 1;
            if topic == status {
                rec.statuses.push(m.decode().map_err(decoded)?);
            } else if topic == plan {
                rec.plans += 1;
            } else if topic == state {
                rec.joint_states.push(m.decode().map_err(decoded)?);
            } else if topic == joystick {
                rec.joystick.push(m.decode().map_err(decoded)?);
            } else if topic == obstacles {
                rec.obstacles.push(m.decode().map_err(decoded)?);
            } else if topic == pose {
                rec.board_poses += 1;
            } else if topic == rejected {
                rec.rejected.push(m.decode().map_err(decoded)?);
            }
        }
        Ok(rec)
    }
}
