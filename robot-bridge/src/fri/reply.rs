//! The remote's answer to a measurement: header bookkeeping, mirroring, and the KRL request for
//! command mode.
//!
//! Given the last measurement `m` and the remote's intent, the answer `c` is
//!
//! ```text
//! c.header   = (sendSeqCount = s, reflSeqCount = m.sendSeqCount, packetSize = 376, id = 0x1005)
//! c.jntPos   = target                               if m.state = CMD, power on, target finite
//!            = m.cmdJntPos + m.cmdJntPosFriOffset   otherwise (mirroring)
//! ```
//!
//! and the remote's counter advances `s ← s + 1 (mod 2¹⁶)`. Added torques are only sent with a
//! target; stiffness and damping always (they must be valid at the switch). `cmdFlags` may only
//! change in monitor mode, so the flags are latched while the KRC reports command mode. The
//! Cartesian pose is always mirrored from `msrCartPos` (the project commands joints; the document
//! only defines joint mirroring). Everything here is a pure function of its arguments.

use super::types::{CmdFlags, Command, Header, KrlData, Measurement, RobotCommand, State};
use super::{FRI_CART_VEC, FRI_USER_SIZE, LBR_MNJ};

/// Where in the KRL user data the remote asks for command mode and where the KRL program
/// acknowledges it. Conventions differ per lab's KRL program, so this is configuration.
///
/// The default is the integer convention `intData[1]`: the remote sends `1` to ask for command
/// mode (the KRL program then calls `friStart` once quality is good) and `0` to ask for monitor
/// mode (`friStop`); the KRL program echoes `1` in the measurement's `intData[1]` while in
/// command mode and `0` otherwise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KrlRequest {
    slot: Slot,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Slot {
    Int {
        index: usize,
        request: i32,
        idle: i32,
    },
    Bool {
        bit: usize,
    },
}

impl Default for KrlRequest {
    fn default() -> Self {
        Self {
            slot: Slot::Int {
                index: 1,
                request: 1,
                idle: 0,
            },
        }
    }
}

/// `int:INDEX:REQUEST:IDLE` or `bool:BIT`, as the bridge's `--krl` and its `fri.krl` read it.
impl std::fmt::Display for KrlRequest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.slot {
            Slot::Int {
                index,
                request,
                idle,
            } => write!(f, "int:{index}:{request}:{idle}"),
            Slot::Bool { bit } => write!(f, "bool:{bit}"),
        }
    }
}

impl std::str::FromStr for KrlRequest {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let parts: Vec<&str> = s.split(':').collect();
        let bad = || {
            format!(
                "`{s}`: expected int:INDEX:REQUEST:IDLE (REQUEST != IDLE) or bool:BIT, indices 0-15"
            )
        };
        match parts.as_slice() {
            ["int", i, r, d] => {
                let (i, r, d) = (
                    i.parse().map_err(|_| bad())?,
                    r.parse().map_err(|_| bad())?,
                    d.parse().map_err(|_| bad())?,
                );
                Self::int(i, r, d).ok_or_else(bad)
            }
            ["bool", b] => Self::bool(b.parse().map_err(|_| bad())?).ok_or_else(bad),
            _ => Err(bad()),
        }
    }
}

impl KrlRequest {
    /// Request through `intData[index]`: `request` asks for command mode, `idle` for monitor
    /// mode. `None` if `index >= 16` or the two values coincide.
    pub fn int(index: usize, request: i32, idle: i32) -> Option<Self> {
        (index < FRI_USER_SIZE && request != idle).then_some(Self {
            slot: Slot::Int {
                index,
                request,
                idle,
            },
        })
    }

    /// Request through bool `bit` of `boolData` (set asks for command mode). `None` if
    /// `bit >= 16`.
    pub fn bool(bit: usize) -> Option<Self> {
        (bit < FRI_USER_SIZE).then_some(Self {
            slot: Slot::Bool { bit },
        })
    }

    /// Writes the remote's wish into the KRL data of a command.
    pub fn write_request(&self, krl: &mut KrlData, command_mode: bool) {
        self.write(krl, command_mode);
    }

    /// Whether the KRL data of a command asks for command mode (the KRL program's reading).
    pub fn is_requested(&self, krl: &KrlData) -> bool {
        self.read(krl)
    }

    /// Writes the KRL program's acknowledgement into the KRL data of a measurement.
    pub fn write_ack(&self, krl: &mut KrlData, in_command_mode: bool) {
        self.write(krl, in_command_mode);
    }

    /// Whether the KRL data of a measurement acknowledges command mode (the remote's reading).
    pub fn is_acknowledged(&self, krl: &KrlData) -> bool {
        self.read(krl)
    }

    fn write(&self, krl: &mut KrlData, on: bool) {
        match self.slot {
            Slot::Int {
                index,
                request,
                idle,
            } => {
                if let Some(v) = krl.int_data.get_mut(index) {
                    *v = if on { request } else { idle };
                }
            }
            Slot::Bool { bit } => krl.set_bool(bit, on),
        }
    }

    fn read(&self, krl: &KrlData) -> bool {
        match self.slot {
            Slot::Int { index, request, .. } => krl.int_data.get(index) == Some(&request),
            Slot::Bool { bit } => krl.bool_at(bit),
        }
    }
}

/// What the remote carries from one answer to the next.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RemoteState {
    /// `sendSeqCount` of the next answer.
    pub send_seq_count: u16,
    /// The `cmdFlags` in effect (latched while the KRC is in command mode).
    pub cmd_flags: CmdFlags,
}

/// What the remote wants this cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplyIntent {
    /// Ask the KRL program for command mode (`false` asks for monitor mode).
    pub request_command_mode: bool,
    /// Wanted `cmdFlags`; takes effect only while the KRC is not in command mode.
    pub cmd_flags: CmdFlags,
    /// Joint target (rad); sent only in command mode with power on. `None` holds (mirrors).
    pub jnt_pos: Option<[f32; LBR_MNJ]>,
    /// Added joint torque (Nm); sent together with a target, zero otherwise.
    pub add_jnt_trq: [f32; LBR_MNJ],
    /// Joint stiffness (Nm/rad) and damping (normalised), always sent.
    pub jnt_stiffness: [f32; LBR_MNJ],
    pub jnt_damping: [f32; LBR_MNJ],
    /// Cartesian stiffness and damping, always sent.
    pub cart_stiffness: [f32; FRI_CART_VEC],
    pub cart_damping: [f32; FRI_CART_VEC],
    /// KRL user data to send; the request slot of `convention` is overwritten.
    pub krl: KrlData,
    /// The KRL request convention.
    pub convention: KrlRequest,
}

impl Default for ReplyIntent {
    fn default() -> Self {
        Self {
            request_command_mode: false,
            cmd_flags: CmdFlags::JOINT_POSITION,
            jnt_pos: None,
            add_jnt_trq: [0.0; LBR_MNJ],
            jnt_stiffness: [0.0; LBR_MNJ],
            jnt_damping: [0.0; LBR_MNJ],
            cart_stiffness: [0.0; FRI_CART_VEC],
            cart_damping: [0.0; FRI_CART_VEC],
            krl: KrlData::default(),
            convention: KrlRequest::default(),
        }
    }
}

/// Whether an answer to `m` carries the remote's targets (command mode with power on) rather than
/// mirroring the controller.
pub fn commands_allowed(m: &Measurement) -> bool {
    m.intf.state == State::Command && m.robot.is_power_on()
}

/// The answer to measurement `last` and the remote's next state (see the module docs).
///
/// A target with a non-finite element is never sent: the answer mirrors instead, so that a
/// numerical failure upstream holds the robot rather than being refused by the KRC.
pub fn build_reply(
    last: &Measurement,
    state: &RemoteState,
    intent: &ReplyIntent,
) -> (Command, RemoteState) {
    let cmd_flags = if last.intf.state == State::Command {
        state.cmd_flags
    } else {
        intent.cmd_flags
    };
    let target = intent
        .jnt_pos
        .filter(|q| commands_allowed(last) && q.iter().all(|x| x.is_finite()));
    let mut krl = intent.krl;
    intent
        .convention
        .write_request(&mut krl, intent.request_command_mode);
    let cmd = RobotCommand {
        cmd_flags,
        jnt_pos: target.unwrap_or_else(|| last.data.mirrored_jnt_pos()),
        cart_pos: last.data.msr_cart_pos,
        add_jnt_trq: if target.is_some() {
            intent.add_jnt_trq
        } else {
            [0.0; LBR_MNJ]
        },
        add_tcp_ft: [0.0; FRI_CART_VEC],
        jnt_stiffness: intent.jnt_stiffness,
        jnt_damping: intent.jnt_damping,
        cart_stiffness: intent.cart_stiffness,
        cart_damping: intent.cart_damping,
    };
    let command = Command {
        header: Header::command(state.send_seq_count, last.header.send_seq_count),
        krl,
        cmd,
    };
    let next = RemoteState {
        send_seq_count: state.send_seq_count.wrapping_add(1),
        cmd_flags,
    };
    (command, next)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fri::{Quality, COMMAND_DATAGRAM_ID, COMMAND_SIZE};

    fn measurement(state: State, power: u16) -> Measurement {
        let mut m = Measurement {
            header: Header::measurement(4711, 3),
            ..Measurement::default()
        };
        m.intf.state = state;
        m.intf.quality = Quality::Perfect;
        m.robot.power = power;
        m.data.cmd_jnt_pos = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
        m.data.cmd_jnt_pos_fri_offset = [0.01, -0.02, 0.0, 0.0, 0.0, 0.0, 0.5];
        m.data.msr_jnt_pos = [9.0; LBR_MNJ]; // deliberately not what mirroring uses
        m
    }

    fn intent_with_target() -> ReplyIntent {
        ReplyIntent {
            request_command_mode: true,
            jnt_pos: Some([1.0, -1.0, 0.5, -0.5, 0.25, -0.25, 0.0]),
            add_jnt_trq: [2.0; LBR_MNJ],
            jnt_stiffness: [1000.0; LBR_MNJ],
            jnt_damping: [0.7; LBR_MNJ],
            ..ReplyIntent::default()
        }
    }

    #[test]
    fn header_reflects_and_counter_increments_and_wraps() {
        let m = measurement(State::Monitor, 0x7f);
        let state = RemoteState {
            send_seq_count: u16::MAX,
            cmd_flags: CmdFlags::JOINT_POSITION,
        };
        let (c, next) = build_reply(&m, &state, &ReplyIntent::default());
        assert_eq!(c.header.send_seq_count, u16::MAX);
        assert_eq!(c.header.refl_seq_count, 4711);
        assert_eq!(usize::from(c.header.packet_size), COMMAND_SIZE);
        assert_eq!(c.header.datagram_id, COMMAND_DATAGRAM_ID);
        assert_eq!(next.send_seq_count, 0);
        let (c2, _) = build_reply(&m, &next, &ReplyIntent::default());
        assert_eq!(c2.header.send_seq_count, 0);
    }

    #[test]
    fn monitor_mode_mirrors_commanded_plus_offset() {
        let m = measurement(State::Monitor, 0x7f);
        let (c, _) = build_reply(&m, &RemoteState::default(), &intent_with_target());
        assert_eq!(c.cmd.jnt_pos, m.data.mirrored_jnt_pos());
        assert_eq!(c.cmd.jnt_pos[0], 0.1 + 0.01);
        assert_eq!(c.cmd.jnt_pos[6], 0.7 + 0.5);
        assert_eq!(c.cmd.add_jnt_trq, [0.0; LBR_MNJ]);
        assert_eq!(c.cmd.jnt_stiffness, [1000.0; LBR_MNJ]);
    }

    #[test]
    fn power_off_mirrors_even_in_command_mode() {
        let m = measurement(State::Command, 0);
        let (c, _) = build_reply(&m, &RemoteState::default(), &intent_with_target());
        assert_eq!(c.cmd.jnt_pos, m.data.mirrored_jnt_pos());
    }

    #[test]
    fn command_mode_with_power_sends_target() {
        let m = measurement(State::Command, 0x7f);
        let intent = intent_with_target();
        let (c, _) = build_reply(&m, &RemoteState::default(), &intent);
        assert_eq!(Some(c.cmd.jnt_pos), intent.jnt_pos);
        assert_eq!(c.cmd.add_jnt_trq, [2.0; LBR_MNJ]);
        // No target: hold by mirroring.
        let hold = ReplyIntent {
            jnt_pos: None,
            ..intent
        };
        let (c, _) = build_reply(&m, &RemoteState::default(), &hold);
        assert_eq!(c.cmd.jnt_pos, m.data.mirrored_jnt_pos());
    }

    #[test]
    fn non_finite_target_is_never_sent() {
        let m = measurement(State::Command, 0x7f);
        let mut intent = intent_with_target();
        intent.jnt_pos = Some([0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let (c, _) = build_reply(&m, &RemoteState::default(), &intent);
        assert_eq!(c.cmd.jnt_pos, m.data.mirrored_jnt_pos());
    }

    #[test]
    fn cmd_flags_change_only_outside_command_mode() {
        let latched = RemoteState {
            send_seq_count: 0,
            cmd_flags: CmdFlags::JOINT_POSITION,
        };
        let intent = ReplyIntent {
            cmd_flags: CmdFlags::JOINT_IMPEDANCE,
            ..intent_with_target()
        };
        let (c, next) = build_reply(&measurement(State::Command, 0x7f), &latched, &intent);
        assert_eq!(c.cmd.cmd_flags, CmdFlags::JOINT_POSITION);
        assert_eq!(next.cmd_flags, CmdFlags::JOINT_POSITION);
        let (c, next) = build_reply(&measurement(State::Monitor, 0x7f), &latched, &intent);
        assert_eq!(c.cmd.cmd_flags, CmdFlags::JOINT_IMPEDANCE);
        assert_eq!(next.cmd_flags, CmdFlags::JOINT_IMPEDANCE);
    }

    #[test]
    fn default_convention_is_int_data_1() {
        let m = measurement(State::Monitor, 0x7f);
        let mut intent = ReplyIntent::default();
        intent.krl.int_data[1] = 42; // overwritten by the request slot
        intent.krl.int_data[2] = 42; // user data passed through
        let (c, _) = build_reply(&m, &RemoteState::default(), &intent);
        assert_eq!(c.krl.int_data[1], 0);
        assert_eq!(c.krl.int_data[2], 42);
        intent.request_command_mode = true;
        let (c, _) = build_reply(&m, &RemoteState::default(), &intent);
        assert_eq!(c.krl.int_data[1], 1);
        assert!(KrlRequest::default().is_requested(&c.krl));
    }

    #[test]
    fn other_conventions_and_their_validation() {
        assert!(KrlRequest::int(16, 1, 0).is_none());
        assert!(KrlRequest::int(3, 5, 5).is_none());
        assert!(KrlRequest::bool(16).is_none());
        let by_int = KrlRequest::int(15, -7, 3).unwrap();
        let mut krl = KrlData::default();
        by_int.write_request(&mut krl, true);
        assert_eq!(krl.int_data[15], -7);
        assert!(by_int.is_requested(&krl));
        by_int.write_request(&mut krl, false);
        assert_eq!(krl.int_data[15], 3);
        assert!(!by_int.is_requested(&krl));
        let by_bool = KrlRequest::bool(15).unwrap();
        by_bool.write_ack(&mut krl, true);
        assert_eq!(krl.bool_data, 0x8000);
        assert!(by_bool.is_acknowledged(&krl));
        by_bool.write_ack(&mut krl, false);
        assert_eq!(krl.bool_data, 0);
    }
}
