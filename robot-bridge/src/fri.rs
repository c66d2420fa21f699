//! The FRI 1.x wire format of the KUKA LWR: typed datagrams and their byte codec.
//!
//! Every cycle `T` (1–100 ms) the controller (KRC) sends one **measurement** datagram
//! `m_k ∈ B⁹¹⁶` and the remote PC answers with one **command** datagram `c_k ∈ B³⁷⁶`. The codec is
//! the pair of maps
//!
//! ```text
//! decode: B^n → Measurement ∪ FriError      encode: Measurement → B⁹¹⁶
//! decode: B^n → Command ∪ FriError          encode: Command → B³⁷⁶
//! ```
//!
//! with `decode(encode(x)) = x` for every well-formed `x` (finite checked floats, known enum
//! values, correct header) and `encode(decode(b)) = b` for every byte string `b` that decodes.
//! The layout is that of `shared/docs/fri-lwr.md`: little-endian, fields `u16/u32/i32/f32`, no
//! padding, so each part's size is the sum of its fields (see [`layout`] for every offset).
//!
//! Contract: no function here panics on any input. A measurement is accepted only if it is exactly
//! [`MEASUREMENT_SIZE`] bytes, has datagram id [`MEASUREMENT_DATAGRAM_ID`], a `packetSize` equal
//! to its length, known `state/quality/control` values, and finite floats in the fields a bridge
//! acts on (time stamps, sample times, joint positions, the measured Cartesian pose it mirrors);
//! every other outcome is a distinct
//! [`FriError`] kind so that the bridge can count rejections. [`build_reply`] builds the remote's
//! answer to a measurement (mirroring in monitor mode).

mod codec;
pub mod layout;
mod reply;
mod types;

pub use codec::{decode_command, decode_measurement, encode_command, encode_measurement};
pub use codec::{FriError, FriErrorKind};
pub use reply::{build_reply, commands_allowed, KrlRequest, RemoteState, ReplyIntent};
pub use types::{
    CmdFlags, Command, ControlStrategy, Header, InterfaceState, InterfaceStatistics, KrlData,
    Measurement, Quality, RobotCommand, RobotData, RobotState, State,
};

/// Number of joints (`LBR_MNJ`).
pub const LBR_MNJ: usize = 7;
/// Number of each kind of KRL user value (`FRI_USER_SIZE`).
pub const FRI_USER_SIZE: usize = 16;
/// Floats of a Cartesian frame: row-major 3×4, translation at indices 3, 7, 11.
pub const FRI_CART_FRM_DIM: usize = 12;
/// Floats of a Cartesian vector (force/torque, stiffness, damping).
pub const FRI_CART_VEC: usize = 6;
/// Datagram id of a measurement (KRC → PC).
pub const MEASUREMENT_DATAGRAM_ID: u16 = 0x2006;
/// Datagram id of a command (PC → KRC).
pub const COMMAND_DATAGRAM_ID: u16 = 0x1005;
/// Size of a measurement datagram in bytes.
pub const MEASUREMENT_SIZE: usize = layout::MEASUREMENT_SIZE;
/// Size of a command datagram in bytes.
pub const COMMAND_SIZE: usize = layout::COMMAND_SIZE;
/// The FRI version this layout belongs to.
pub const FRI_VERSION: &str = "1.0.4101.8198";
/// The FRI cycle the bridge and the simulated controller assume until the controller reports
/// its own (s): 2 ms, the usual LWR setting (`shared/docs/fri-lwr.md`).
pub const DEFAULT_CYCLE_S: f64 = 0.002;
/// The usual UDP port of the remote PC.
pub const DEFAULT_REMOTE_PORT: u16 = 49938;
