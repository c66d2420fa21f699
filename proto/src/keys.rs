//! Key expressions of the service, the one place they are spelled.
//!
//! Every stream of one robot lives under `skillctl/<robot_id>/`; the last chunk names the stream,
//! so tools can subscribe to `skillctl/*/status` or `skillctl/<robot_id>/**`:
//!
//! | key | message | publisher |
//! |---|---|---|
//! | `skillctl/<robot>/joystick` | `JoystickSample` | operator client |
//! | `skillctl/<robot>/obstacles` | `ObstacleUpdate` | tracking system |
//! | `skillctl/<robot>/board_pose` | `BoardPose` | tracking system |
//! | `skillctl/<robot>/joint_plan` | `JointPlan` | service |
//! | `skillctl/<robot>/joint_state` | `JointState` | robot bridge |
//! | `skillctl/<robot>/status` | `ControllerStatus` | service |
//! | `skillctl/<robot>/bridge_status` | `BridgeStatus` | robot bridge |
//! | `skillctl/<robot>/rejected` | `RejectedInput` | robot bridge (refused plans); the service records its refusals under this key |
//! | `skillctl/<robot>/journal` | `ControllerJournal` | recordings only, never published: what `service replay` needs besides the inputs |
//! | `skillctl/<robot>/query` | queryable: active config and status | service |
//! | `skillctl/<robot>/alive/<role>` | liveliness tokens | each node |

/// First chunk of every key.
pub const ROOT: &str = "skillctl";

/// Liveliness roles of operator clients start with this, followed by the operator id.
pub const OPERATOR_ROLE_PREFIX: &str = "operator-";

/// The data streams of one robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stream {
    Joystick,
    Obstacles,
    BoardPose,
    JointPlan,
    JointState,
    Status,
    BridgeStatus,
    /// Refused inputs (`RejectedInput`).
    Rejected,
}

impl Stream {
    /// Every stream, in a fixed order.
    pub const ALL: [Stream; 8] = [
        Stream::Joystick,
        Stream::Obstacles,
        Stream::BoardPose,
        Stream::JointPlan,
        Stream::JointState,
        Stream::Status,
        Stream::BridgeStatus,
        Stream::Rejected,
    ];

    /// The key's last chunk.
    pub fn chunk(self) -> &'static str {
        match self {
            Stream::Joystick => "joystick",
            Stream::Obstacles => "obstacles",
            Stream::BoardPose => "board_pose",
            Stream::JointPlan => "joint_plan",
            Stream::JointState => "joint_state",
            Stream::Status => "status",
            Stream::BridgeStatus => "bridge_status",
            Stream::Rejected => "rejected",
        }
    }

    /// Fully qualified protobuf message name carried on this stream.
    pub fn message_name(self) -> &'static str {
        match self {
            Stream::Joystick => "skillctl.v1.JoystickSample",
            Stream::Obstacles => "skillctl.v1.ObstacleUpdate",
            Stream::BoardPose => "skillctl.v1.BoardPose",
            Stream::JointPlan => "skillctl.v1.JointPlan",
            Stream::JointState => "skillctl.v1.JointState",
            Stream::BridgeStatus => "skillctl.v1.BridgeStatus",
            Stream::Rejected => "skillctl.v1.RejectedInput",
            Stream::Status => "skillctl.v1.ControllerStatus",
        }
    }
}

/// A robot id that is a single, plain key chunk.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct RobotKeys {
    robot_id: String,
}

/// Why a robot id cannot be used in a key expression.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InvalidRobotId(pub String);

impl std::fmt::Display for InvalidRobotId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "robot id `{}` must be 1-64 characters of [A-Za-z0-9_-]",
            self.0
        )
    }
}

impl std::error::Error for InvalidRobotId {}

impl RobotKeys {
    /// Checks the id: 1–64 characters of `[A-Za-z0-9_-]` (no key-expression syntax).
    pub fn new(robot_id: &str) -> Result<Self, InvalidRobotId> {
        let ok = !robot_id.is_empty()
            && robot_id.len() <= 64
            && robot_id
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if ok {
            Ok(Self {
                robot_id: robot_id.to_owned(),
            })
        } else {
            Err(InvalidRobotId(robot_id.to_owned()))
        }
    }

    /// The robot id.
    pub fn robot_id(&self) -> &str {
        &self.robot_id
    }

    /// Key of a data stream.
    pub fn stream(&self, stream: Stream) -> String {
        format!("{ROOT}/{}/{}", self.robot_id, stream.chunk())
    }

    /// Recording topic of the controller's journal (`ControllerJournal`; never published).
    pub fn journal(&self) -> String {
        format!("{ROOT}/{}/journal", self.robot_id)
    }

    /// Topic of a viewer channel (`skillctl/<robot>/viz/<view>`, Foxglove schemas): in
    /// recordings and on the live Foxglove view, never on zenoh.
    pub fn viz(&self, view: &str) -> String {
        format!("{ROOT}/{}/viz/{view}", self.robot_id)
    }

    /// Fully qualified protobuf name of the journal's message.
    pub const JOURNAL_MESSAGE: &'static str = "skillctl.v1.ControllerJournal";

    /// Key of the service's queryable (active config and status).
    pub fn query(&self) -> String {
        format!("{ROOT}/{}/query", self.robot_id)
    }

    /// Liveliness token key of a node in a role (`service`, `bridge`, `operator-<id>`).
    pub fn alive(&self, role: &str) -> String {
        format!("{ROOT}/{}/alive/{role}", self.robot_id)
    }

    /// Liveliness token key of the operator client `id` (`alive/operator-<id>`).
    pub fn operator_alive(&self, id: &str) -> String {
        self.alive(&format!("{OPERATOR_ROLE_PREFIX}{id}"))
    }

    /// The operator id of a liveliness key `.../alive/operator-<id>`, if it is one.
    pub fn operator_of_alive<'k>(&self, key: &'k str) -> Option<&'k str> {
        key.strip_prefix(&self.alive(OPERATOR_ROLE_PREFIX))
            .filter(|id| !id.is_empty())
    }

    /// Liveliness selector for every node of this robot.
    pub fn alive_any(&self) -> String {
        format!("{ROOT}/{}/alive/**", self.robot_id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn last_chunk_names_the_stream() {
        let keys = RobotKeys::new("lwr-1").unwrap();
        for s in Stream::ALL {
            let k = keys.stream(s);
            assert!(k.starts_with("skillctl/lwr-1/"));
            assert_eq!(k.rsplit('/').next(), Some(s.chunk()));
        }
    }

    #[test]
    fn every_stream_names_a_message_of_the_schema() {
        for s in Stream::ALL {
            let name = s.message_name().strip_prefix("skillctl.v1.").unwrap();
            let declared = format!("\nmessage {name} {{");
            assert!(crate::SCHEMA_SOURCE.contains(&declared), "{s:?}");
        }
    }

    #[test]
    fn robot_ids_with_key_syntax_are_refused() {
        for bad in ["", "a/b", "*", "a**", "x$y", "a?b", "a#b", &"x".repeat(65)] {
            assert!(RobotKeys::new(bad).is_err(), "{bad}");
        }
        assert!(RobotKeys::new("LWR_4-plus").is_ok());
    }
}
