//! Byte offsets of every FRI 1.x field, derived from the field order and widths of
//! `shared/docs/fri-lwr.md` (each offset is the previous one plus the previous field's width).
//!
//! The codec reads and writes sequentially in the same order; the integration tests check both
//! the codec against these offsets and these offsets against the documented numbers, and the
//! `const` assertions below pin the part sizes at compile time.

use super::{FRI_CART_FRM_DIM, FRI_CART_VEC, FRI_USER_SIZE, LBR_MNJ};

const U16: usize = 2;
const U32: usize = 4;
const F32: usize = 4;
const JNT: usize = F32 * LBR_MNJ;
const FRM: usize = F32 * FRI_CART_FRM_DIM;
const VEC: usize = F32 * FRI_CART_VEC;

// ---- sizes of the parts -------------------------------------------------------------------
/// Header: four `u16`.
pub const HEADER_SIZE: usize = 4 * U16;
/// KRL data: 16 `f32`, 16 `i32`, `boolData u16`, `fill u16`.
pub const KRL_SIZE: usize = FRI_USER_SIZE * F32 + FRI_USER_SIZE * U32 + 2 * U16;
/// Interface statistics: four `f32` and `missCounter u32`.
pub const STATISTICS_SIZE: usize = 4 * F32 + U32;
/// Interface state: timestamp, state, quality, two sample times, safety limits, statistics.
pub const INTERFACE_SIZE: usize = F32 + 2 * U16 + 3 * F32 + STATISTICS_SIZE;
/// Robot state: four `u16` and seven temperatures.
pub const ROBOT_STATE_SIZE: usize = 4 * U16 + JNT;
/// Robot data: all measured and commanded joint/Cartesian quantities and the dynamics.
pub const ROBOT_DATA_SIZE: usize =
    5 * JNT + 3 * FRM + VEC + FRI_CART_VEC * JNT + LBR_MNJ * JNT + JNT;
/// Robot command: `cmdFlags u32` and the targets.
pub const ROBOT_COMMAND_SIZE: usize = U32 + JNT + FRM + JNT + VEC + 2 * JNT + 2 * VEC;
/// Measurement datagram: header, KRL, interface state, robot state, robot data.
pub const MEASUREMENT_SIZE: usize =
    HEADER_SIZE + KRL_SIZE + INTERFACE_SIZE + ROBOT_STATE_SIZE + ROBOT_DATA_SIZE;
/// Command datagram: header, KRL, robot command.
pub const COMMAND_SIZE: usize = HEADER_SIZE + KRL_SIZE + ROBOT_COMMAND_SIZE;

const _: () = assert!(HEADER_SIZE == 8 && KRL_SIZE == 132 && STATISTICS_SIZE == 20);
const _: () = assert!(INTERFACE_SIZE == 40 && ROBOT_STATE_SIZE == 36);
const _: () = assert!(ROBOT_DATA_SIZE == 700 && ROBOT_COMMAND_SIZE == 236);
const _: () = assert!(MEASUREMENT_SIZE == 916 && COMMAND_SIZE == 376);

// ---- header (both datagrams) --------------------------------------------------------------
pub const SEND_SEQ_COUNT: usize = 0;
pub const REFL_SEQ_COUNT: usize = SEND_SEQ_COUNT + U16;
pub const PACKET_SIZE: usize = REFL_SEQ_COUNT + U16;
pub const DATAGRAM_ID: usize = PACKET_SIZE + U16;

// ---- KRL data (both datagrams) ------------------------------------------------------------
pub const KRL: usize = HEADER_SIZE;
pub const KRL_REAL_DATA: usize = KRL;
pub const KRL_INT_DATA: usize = KRL_REAL_DATA + FRI_USER_SIZE * F32;
pub const KRL_BOOL_DATA: usize = KRL_INT_DATA + FRI_USER_SIZE * U32;
pub const KRL_FILL: usize = KRL_BOOL_DATA + U16;

// ---- measurement: interface state ---------------------------------------------------------
pub const INTERFACE: usize = KRL + KRL_SIZE;
pub const TIMESTAMP: usize = INTERFACE;
pub const STATE: usize = TIMESTAMP + F32;
pub const QUALITY: usize = STATE + U16;
pub const DESIRED_MSR_SAMPLE_TIME: usize = QUALITY + U16;
pub const DESIRED_CMD_SAMPLE_TIME: usize = DESIRED_MSR_SAMPLE_TIME + F32;
pub const SAFETY_LIMITS: usize = DESIRED_CMD_SAMPLE_TIME + F32;
pub const STATISTICS: usize = SAFETY_LIMITS + F32;
pub const ANSWER_RATE: usize = STATISTICS;
pub const LATENCY: usize = ANSWER_RATE + F32;
pub const JITTER: usize = LATENCY + F32;
pub const MISS_RATE: usize = JITTER + F32;
pub const MISS_COUNTER: usize = MISS_RATE + F32;

// ---- measurement: robot state -------------------------------------------------------------
pub const ROBOT_STATE: usize = INTERFACE + INTERFACE_SIZE;
pub const POWER: usize = ROBOT_STATE;
pub const CONTROL: usize = POWER + U16;
pub const ERROR: usize = CONTROL + U16;
pub const WARNING: usize = ERROR + U16;
pub const TEMPERATURE: usize = WARNING + U16;

// ---- measurement: robot data --------------------------------------------------------------
pub const ROBOT_DATA: usize = ROBOT_STATE + ROBOT_STATE_SIZE;
pub const MSR_JNT_POS: usize = ROBOT_DATA;
pub const MSR_CART_POS: usize = MSR_JNT_POS + JNT;
pub const CMD_JNT_POS: usize = MSR_CART_POS + FRM;
pub const CMD_JNT_POS_FRI_OFFSET: usize = CMD_JNT_POS + JNT;
pub const CMD_CART_POS: usize = CMD_JNT_POS_FRI_OFFSET + JNT;
pub const CMD_CART_POS_FRI_OFFSET: usize = CMD_CART_POS + FRM;
pub const MSR_JNT_TRQ: usize = CMD_CART_POS_FRI_OFFSET + FRM;
pub const EST_EXT_JNT_TRQ: usize = MSR_JNT_TRQ + JNT;
pub const EST_EXT_TCP_FT: usize = EST_EXT_JNT_TRQ + JNT;
pub const JACOBIAN: usize = EST_EXT_TCP_FT + VEC;
pub const MASS_MATRIX: usize = JACOBIAN + FRI_CART_VEC * JNT;
pub const GRAVITY: usize = MASS_MATRIX + LBR_MNJ * JNT;

// ---- command: robot command ---------------------------------------------------------------
pub const ROBOT_COMMAND: usize = KRL + KRL_SIZE;
pub const CMD_FLAGS: usize = ROBOT_COMMAND;
pub const JNT_POS: usize = CMD_FLAGS + U32;
pub const CART_POS: usize = JNT_POS + JNT;
pub const ADD_JNT_TRQ: usize = CART_POS + FRM;
pub const ADD_TCP_FT: usize = ADD_JNT_TRQ + JNT;
pub const JNT_STIFFNESS: usize = ADD_TCP_FT + VEC;
pub const JNT_DAMPING: usize = JNT_STIFFNESS + JNT;
pub const CART_STIFFNESS: usize = JNT_DAMPING + JNT;
pub const CART_DAMPING: usize = CART_STIFFNESS + VEC;

const _: () = assert!(GRAVITY + JNT == MEASUREMENT_SIZE);
const _: () = assert!(CART_DAMPING + VEC == COMMAND_SIZE);
