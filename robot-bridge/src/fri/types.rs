//! The typed parts of the two FRI 1.x datagrams, field for field (names are the wire names in
//! snake case; units rad, m, Nm, s).

use super::{
    COMMAND_DATAGRAM_ID, COMMAND_SIZE, FRI_CART_FRM_DIM, FRI_CART_VEC, FRI_USER_SIZE, LBR_MNJ,
    MEASUREMENT_DATAGRAM_ID, MEASUREMENT_SIZE,
};

/// Datagram header, the same for both directions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Header {
    /// The sender's own counter, incremented per datagram (wraps).
    pub send_seq_count: u16,
    /// The last `send_seq_count` received from the other side.
    pub refl_seq_count: u16,
    /// Size of the whole datagram in bytes.
    pub packet_size: u16,
    /// [`MEASUREMENT_DATAGRAM_ID`] or [`COMMAND_DATAGRAM_ID`].
    pub datagram_id: u16,
}

impl Header {
    /// A measurement header with the correct size and id.
    pub fn measurement(send_seq_count: u16, refl_seq_count: u16) -> Self {
        Self {
            send_seq_count,
            refl_seq_count,
            packet_size: MEASUREMENT_SIZE as u16,
            datagram_id: MEASUREMENT_DATAGRAM_ID,
        }
    }

    /// A command header with the correct size and id.
    pub fn command(send_seq_count: u16, refl_seq_count: u16) -> Self {
        Self {
            send_seq_count,
            refl_seq_count,
            packet_size: COMMAND_SIZE as u16,
            datagram_id: COMMAND_DATAGRAM_ID,
        }
    }
}

/// User data exchanged with the KRL program (`$FRI_FRM_REA/INT/BOOL` and `$FRI_TO_*`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct KrlData {
    pub real_data: [f32; FRI_USER_SIZE],
    pub int_data: [i32; FRI_USER_SIZE],
    /// Bit `i` is KRL bool `i`.
    pub bool_data: u16,
    /// Padding on the wire; carried through unchanged.
    pub fill: u16,
}

impl KrlData {
    /// KRL bool `i` (false for `i >= 16`).
    pub fn bool_at(&self, i: usize) -> bool {
        i < FRI_USER_SIZE && self.bool_data & (1 << i) != 0
    }

    /// Sets KRL bool `i` (ignored for `i >= 16`).
    pub fn set_bool(&mut self, i: usize, value: bool) {
        if i < FRI_USER_SIZE {
            let bit = 1u16 << i;
            self.bool_data = if value {
                self.bool_data | bit
            } else {
                self.bool_data & !bit
            };
        }
    }
}

/// Interface state of the FRI session.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[repr(u16)]
pub enum State {
    #[default]
    Off = 0,
    /// Monitor mode: the remote mirrors, the KRC ignores targets.
    Monitor = 1,
    /// Command mode: the KRC follows the remote's targets.
    Command = 2,
}

/// Communication quality as judged by the KRC from answer rate, latency and jitter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
#[repr(u16)]
pub enum Quality {
    /// Commanding not allowed.
    #[default]
    Unacceptable = 0,
    Bad = 1,
    Ok = 2,
    Perfect = 3,
}

/// Active control strategy (KRL strategy numbers 10, 20, 30 map to 1, 2, 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[repr(u16)]
pub enum ControlStrategy {
    #[default]
    Other = 0,
    Position = 1,
    CartesianImpedance = 2,
    JointImpedance = 3,
}

macro_rules! wire_enum {
    ($t:ty { $($v:ident),* }) => {
        impl $t {
            /// The enum for a wire value, `None` if the value is not defined.
            pub fn from_wire(value: u16) -> Option<Self> {
                [$(<$t>::$v),*].into_iter().find(|v| *v as u16 == value)
            }
            /// The wire value.
            pub fn to_wire(self) -> u16 {
                self as u16
            }
        }
    };
}
wire_enum!(State {
    Off,
    Monitor,
    Command
});
wire_enum!(Quality {
    Unacceptable,
    Bad,
    Ok,
    Perfect
});
wire_enum!(ControlStrategy {
    Other,
    Position,
    CartesianImpedance,
    JointImpedance
});

/// Statistics the KRC computes from the reflected sequence counters and answer times.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InterfaceStatistics {
    /// Fraction of cycles answered in time, in `[0, 1]`.
    pub answer_rate: f32,
    /// Mean answer latency (s).
    pub latency: f32,
    /// Spread of the answer latency (s).
    pub jitter: f32,
    /// Fraction of cycles not answered in time, in `[0, 1]`.
    pub miss_rate: f32,
    /// Missed answers since the interface was opened.
    pub miss_counter: u32,
}

/// Interface state part of a measurement.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InterfaceState {
    /// Controller time stamp (s).
    pub timestamp: f32,
    pub state: State,
    pub quality: Quality,
    /// Cycle time of the measurements (s).
    pub desired_msr_sample_time: f32,
    /// Cycle time expected of the commands (s).
    pub desired_cmd_sample_time: f32,
    pub safety_limits: f32,
    pub stat: InterfaceStatistics,
}

/// Robot state part of a measurement.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotState {
    /// Drive power, a bit per drive; drivers test it for non-zero.
    pub power: u16,
    pub control: ControlStrategy,
    pub error: u16,
    pub warning: u16,
    /// Drive temperatures.
    pub temperature: [f32; LBR_MNJ],
}

impl RobotState {
    /// Whether any drive is powered.
    pub fn is_power_on(&self) -> bool {
        self.power != 0
    }
}

/// Robot data part of a measurement: measured and commanded quantities and the dynamics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotData {
    pub msr_jnt_pos: [f32; LBR_MNJ],
    pub msr_cart_pos: [f32; FRI_CART_FRM_DIM],
    /// Joint position commanded by the KRL program (without the FRI offset).
    pub cmd_jnt_pos: [f32; LBR_MNJ],
    /// Offset added by FRI; the total command is `cmd_jnt_pos + cmd_jnt_pos_fri_offset`.
    pub cmd_jnt_pos_fri_offset: [f32; LBR_MNJ],
    pub cmd_cart_pos: [f32; FRI_CART_FRM_DIM],
    pub cmd_cart_pos_fri_offset: [f32; FRI_CART_FRM_DIM],
    pub msr_jnt_trq: [f32; LBR_MNJ],
    pub est_ext_jnt_trq: [f32; LBR_MNJ],
    /// Estimated external force/torque at the TCP: Fx Fy Fz Tz Ty Tx.
    pub est_ext_tcp_ft: [f32; FRI_CART_VEC],
    /// 6×7 row-major, rows X Y Z RZ RY RX.
    pub jacobian: [f32; FRI_CART_VEC * LBR_MNJ],
    /// 7×7 row-major.
    pub mass_matrix: [f32; LBR_MNJ * LBR_MNJ],
    pub gravity: [f32; LBR_MNJ],
}

impl Default for RobotData {
    fn default() -> Self {
        Self {
            msr_jnt_pos: [0.0; LBR_MNJ],
            msr_cart_pos: [0.0; FRI_CART_FRM_DIM],
            cmd_jnt_pos: [0.0; LBR_MNJ],
            cmd_jnt_pos_fri_offset: [0.0; LBR_MNJ],
            cmd_cart_pos: [0.0; FRI_CART_FRM_DIM],
            cmd_cart_pos_fri_offset: [0.0; FRI_CART_FRM_DIM],
            msr_jnt_trq: [0.0; LBR_MNJ],
            est_ext_jnt_trq: [0.0; LBR_MNJ],
            est_ext_tcp_ft: [0.0; FRI_CART_VEC],
            jacobian: [0.0; FRI_CART_VEC * LBR_MNJ],
            mass_matrix: [0.0; LBR_MNJ * LBR_MNJ],
            gravity: [0.0; LBR_MNJ],
        }
    }
}

impl RobotData {
    /// The joint position the KRC currently commands in total, `cmdJntPos + cmdJntPosFriOffset`:
    /// what a remote must send back to mirror.
    pub fn mirrored_jnt_pos(&self) -> [f32; LBR_MNJ] {
        std::array::from_fn(|i| self.cmd_jnt_pos[i] + self.cmd_jnt_pos_fri_offset[i])
    }
}

/// Measurement datagram (KRC → PC, 916 bytes, id 0x2006).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Measurement {
    pub header: Header,
    pub krl: KrlData,
    pub intf: InterfaceState,
    pub robot: RobotState,
    pub data: RobotData,
}

/// Which parts of a [`RobotCommand`] the KRC is to use. Only change it in monitor mode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct CmdFlags(pub u32);

impl CmdFlags {
    pub const NONE: Self = Self(0);
    pub const JNTPOS: Self = Self(0x0001);
    pub const JNTTRQ: Self = Self(0x0004);
    pub const JNTSTIFF: Self = Self(0x0010);
    pub const JNTDAMP: Self = Self(0x0020);
    pub const CARTPOS: Self = Self(0x0100);
    pub const TCPFT: Self = Self(0x0400);
    pub const CARTSTIFF: Self = Self(0x1000);
    pub const CARTDAMP: Self = Self(0x2000);
    /// Joint position control.
    pub const JOINT_POSITION: Self = Self::JNTPOS;
    /// Joint impedance control.
    pub const JOINT_IMPEDANCE: Self =
        Self(Self::JNTPOS.0 | Self::JNTTRQ.0 | Self::JNTSTIFF.0 | Self::JNTDAMP.0);

    /// Whether every flag of `other` is set.
    pub fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }
}

impl std::ops::BitOr for CmdFlags {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        Self(self.0 | rhs.0)
    }
}

/// Robot command part of a command datagram.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotCommand {
    pub cmd_flags: CmdFlags,
    pub jnt_pos: [f32; LBR_MNJ],
    pub cart_pos: [f32; FRI_CART_FRM_DIM],
    pub add_jnt_trq: [f32; LBR_MNJ],
    pub add_tcp_ft: [f32; FRI_CART_VEC],
    pub jnt_stiffness: [f32; LBR_MNJ],
    pub jnt_damping: [f32; LBR_MNJ],
    pub cart_stiffness: [f32; FRI_CART_VEC],
    pub cart_damping: [f32; FRI_CART_VEC],
}

/// Command datagram (PC → KRC, 376 bytes, id 0x1005).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Command {
    pub header: Header,
    pub krl: KrlData,
    pub cmd: RobotCommand,
}
