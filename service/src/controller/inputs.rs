//! Decoding and validation of network inputs, and their conversion into core types.
//!
//! Every function here takes untrusted bytes or decoded messages and returns either a typed
//! value or the reason it was refused (a short, stable word; the caller prefixes the stream).
//! Nothing panics on any input.

use std::collections::{HashMap, VecDeque};

use control_core::constraints::Board;
use control_core::ik::{BoardFrame, QUATERNION_NORM_TOLERANCE};
use nalgebra::Vector3;
use proto::v1;

mod obstacles;
pub use obstacles::{intersect, obstacle_set, ObstacleSet};

/// Why an input was refused (the part after `<stream>/`).
pub type Reason = &'static str;

/// Longest accepted sender id.
const MAX_SENDER_LEN: usize = 64;
/// Most axes in a joystick sample.
const MAX_AXES: usize = 32;
/// How far a raw axis may exceed ±1 (rounding in clients).
const AXIS_TOLERANCE: f64 = 1e-3;
/// Tolerance on a half-plane normal's norm; within it the normal is normalised.
pub(super) const NORMAL_TOLERANCE: f64 = 1e-3;
/// Shortest edge accepted (m), also after projection onto the board.
pub(super) const MIN_EDGE_LENGTH: f64 = 1e-6;
/// Senders whose sequence numbers are remembered per stream.
const MAX_SENDERS: usize = 32;

/// A header that passed the basic checks.
pub struct CheckedHeader<'a> {
    pub stamp_s: f64,
    pub seq: u64,
    pub sender: &'a str,
}

/// Checks a header: present, finite stamp, plain sender id.
pub fn check_header(header: &Option<v1::Header>) -> Result<CheckedHeader<'_>, Reason> {
    let h = header.as_ref().ok_or("missing_header")?;
    if !h.stamp_s.is_finite() {
        return Err("non_finite");
    }
    let plain = !h.sender.is_empty()
        && h.sender.len() <= MAX_SENDER_LEN
        && h.sender.chars().all(|c| !c.is_control());
    if !plain {
        return Err("bad_sender");
    }
    Ok(CheckedHeader {
        stamp_s: h.stamp_s,
        seq: h.seq,
        sender: &h.sender,
    })
}

/// Sequence numbers and stamps per sender of one stream: each sender's `seq` and stamp must
/// increase. A sender silent for longer than `restart_after` may start over (a restarted
/// client). Bounded: the least recently heard sender is forgotten.
#[derive(Debug)]
pub struct SequenceTracker {
    last: HashMap<String, (u64, f64, f64)>,
    restart_after: f64,
}

impl SequenceTracker {
    pub fn new(restart_after: f64) -> Self {
        Self {
            last: HashMap::new(),
            restart_after,
        }
    }

    /// Whether `seq` from `sender`, received at `received`, is newer than everything seen from
    /// it (`duplicate`, `out_of_order` otherwise).
    pub fn check(&self, sender: &str, seq: u64, received: f64) -> Result<(), Reason> {
        match self.last.get(sender) {
            Some(&(_, _, heard)) if received - heard > self.restart_after => Ok(()),
            Some(&(last_seq, _, _)) if seq == last_seq => Err("duplicate"),
            Some(&(last_seq, _, _)) if seq < last_seq => Err("out_of_order"),
            _ => Ok(()),
        }
    }

    /// Whether `stamp` is later than the sender's last accepted one (checked after freshness,
    /// so that a stamp far in the past reads as `stale`).
    pub fn check_stamp(&self, sender: &str, stamp: f64, received: f64) -> Result<(), Reason> {
        match self.last.get(sender) {
            Some(&(_, _, heard)) if received - heard > self.restart_after => Ok(()),
            Some(&(_, last_stamp, _)) if stamp <= last_stamp => Err("out_of_order"),
            _ => Ok(()),
        }
    }

    /// Remembers an accepted message.
    pub fn accept(&mut self, sender: &str, seq: u64, stamp: f64, received: f64) {
        if !self.last.contains_key(sender) && self.last.len() >= MAX_SENDERS {
            if let Some(oldest) = self
                .last
                .iter()
                .min_by(|a, b| a.1 .2.total_cmp(&b.1 .2))
                .map(|(k, _)| k.clone())
            {
                self.last.remove(&oldest);
            }
        }
        self.last.insert(sender.to_owned(), (seq, stamp, received));
    }
}

/// Clock alignment without echoes, from receipt times alone: `d = stamp − received` is the
/// offset minus the (unknown, positive) delay, so the largest `d` of a recent window is the
/// offset minus the smallest delay. Aligning with it puts every sample at or before its receipt
/// (ages are never negative) and treats the fastest delivery as instantaneous; the one-way delay
/// itself is not observable this way (it reads as 0).
#[derive(Clone, Debug)]
pub struct ReceiptClock {
    window: VecDeque<f64>,
    capacity: usize,
    refused_in_a_row: usize,
}

/// After this many consecutive refusals by freshness, the receipt clock starts over (it may have
/// been seeded by a bad first sample).
const RECEIPT_RESET_AFTER: usize = 16;

impl ReceiptClock {
    pub fn new(capacity: usize) -> Self {
        Self {
            window: VecDeque::with_capacity(capacity.max(1)),
            capacity: capacity.max(1),
            refused_in_a_row: 0,
        }
    }

    /// The offset estimate (peer clock − ours), if any sample was seen.
    pub fn offset(&self) -> Option<f64> {
        self.window.iter().copied().reduce(f64::max)
    }

    /// An accepted sample's `stamp − received`.
    pub fn observe(&mut self, d: f64) {
        if self.window.len() == self.capacity {
            self.window.pop_front();
        }
        self.window.push_back(d);
        self.refused_in_a_row = 0;
    }

    /// A sample refused as stale or from the future; enough in a row reset the estimate.
    pub fn refused(&mut self) {
        self.refused_in_a_row += 1;
        if self.refused_in_a_row >= RECEIPT_RESET_AFTER {
            self.window.clear();
            self.refused_in_a_row = 0;
        }
    }
}

/// Refuses a message whose aligned stamp `t` (service clock) is too old or in the future at its
/// receipt.
pub fn check_fresh(t: f64, received: f64, max_past: f64, max_future: f64) -> Result<(), Reason> {
    if received - t > max_past {
        Err("stale")
    } else if t - received > max_future {
        Err("future")
    } else {
        Ok(())
    }
}

/// A joystick sample's content, validated.
pub struct Stick {
    pub velocity: [f64; 2],
    pub deadman: bool,
}

/// Checks the content of a joystick sample (the header is checked separately).
pub fn check_stick(msg: &v1::JoystickSample, max_speed: f64) -> Result<Stick, Reason> {
    let v = msg.velocity.as_ref().ok_or("missing_velocity")?;
    if !(v.x.is_finite() && v.y.is_finite() && msg.axes.iter().all(|a| a.is_finite())) {
        return Err("non_finite");
    }
    if msg.axes.len() > MAX_AXES
        || msg
            .axes
            .iter()
            .any(|a| f64::from(a.abs()) > 1.0 + AXIS_TOLERANCE)
    {
        return Err("axis_range");
    }
    if v.x.hypot(v.y) > max_speed {
        return Err("too_fast");
    }
    Ok(Stick {
        velocity: [v.x, v.y],
        deadman: msg.deadman,
    })
}

/// The echo's four stamps, if it is complete and finite.
pub fn echo_stamps(echo: &v1::ClockEcho) -> Option<(f64, f64, u64)> {
    (echo.origin_stamp_s.is_finite() && echo.received_s.is_finite()).then_some((
        echo.origin_stamp_s,
        echo.received_s,
        echo.origin_seq,
    ))
}

/// Stamps of our own recent messages, to check that an echo echoes something we sent.
#[derive(Debug)]
pub struct SentStamps {
    sent: VecDeque<(u64, f64)>,
    capacity: usize,
}

impl SentStamps {
    pub fn new(capacity: usize) -> Self {
        Self {
            sent: VecDeque::with_capacity(capacity),
            capacity,
        }
    }

    pub fn push(&mut self, seq: u64, stamp: f64) {
        if self.sent.len() == self.capacity {
            self.sent.pop_front();
        }
        self.sent.push_back((seq, stamp));
    }

    /// Whether `(seq, stamp)` is one of ours (exactly: it is the same double on the wire).
    pub fn contains(&self, seq: u64, stamp: f64) -> bool {
        let first = self.sent.front().map_or(u64::MAX, |s| s.0);
        seq >= first
            && self
                .sent
                .get((seq - first) as usize)
                .is_some_and(|&(s, t)| s == seq && t == stamp)
    }

    /// The stamp we sent `seq` with, if it is still remembered.
    pub fn stamp(&self, seq: u64) -> Option<f64> {
        let first = self.sent.front()?.0;
        let &(s, t) = self
            .sent
            .get(usize::try_from(seq.checked_sub(first)?).ok()?)?;
        (s == seq).then_some(t)
    }
}

/// A validated board pose.
pub struct CheckedBoardPose {
    pub frame: BoardFrame,
    pub bounds: Option<Board>,
}

pub(super) fn vec2(v: &Option<v1::Vec2>) -> Result<[f64; 2], Reason> {
    finite_vec2(v.as_ref().ok_or("missing_field")?)
}

pub(super) fn finite_vec2(v: &v1::Vec2) -> Result<[f64; 2], Reason> {
    if v.x.is_finite() && v.y.is_finite() {
        Ok([v.x, v.y])
    } else {
        Err("non_finite")
    }
}

pub(super) fn vec2_or_zero(v: &Option<v1::Vec2>) -> Result<[f64; 2], Reason> {
    if v.is_some() {
        vec2(v)
    } else {
        Ok([0.0; 2])
    }
}

pub(super) fn vec3_or_zero(v: &Option<v1::Vec3>) -> Result<Vector3<f64>, Reason> {
    match v {
        None => Ok(Vector3::zeros()),
        Some(v) if v.x.is_finite() && v.y.is_finite() && v.z.is_finite() => {
            Ok(Vector3::new(v.x, v.y, v.z))
        }
        Some(_) => Err("non_finite"),
    }
}

pub(super) fn finite_number(x: f64) -> Result<f64, Reason> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err("non_finite")
    }
}

pub(super) fn bounds(b: &v1::BoardBounds) -> Result<Board, Reason> {
    let (min, max) = (vec2(&b.min)?, vec2(&b.max)?);
    if min[0] < max[0] && min[1] < max[1] {
        Ok(Board { min, max })
    } else {
        Err("empty_bounds")
    }
}

/// A pose's position and rotation; the quaternion must be unit within the core's tolerance.
pub(super) fn pose(p: &Option<v1::Pose>) -> Result<([f64; 3], [f64; 4]), Reason> {
    let p = p.as_ref().ok_or("missing_field")?;
    let pos = p.position.as_ref().ok_or("missing_field")?;
    let q = p.orientation.as_ref().ok_or("missing_field")?;
    let position = [pos.x, pos.y, pos.z];
    let quaternion = [q.w, q.x, q.y, q.z];
    if !position.iter().chain(&quaternion).all(|v| v.is_finite()) {
        return Err("non_finite");
    }
    let norm = quaternion.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err("non_unit_quaternion");
    }
    Ok((position, quaternion))
}

/// Checks a board pose message's content.
pub fn check_board_pose(msg: &v1::BoardPose) -> Result<CheckedBoardPose, Reason> {
    let (position, quaternion) = pose(&msg.pose)?;
    let frame = BoardFrame::from_pose(position, quaternion).map_err(|_| "non_unit_quaternion")?;
    let bounds = msg.bounds.as_ref().map(bounds).transpose()?;
    Ok(CheckedBoardPose { frame, bounds })
}

/// Checks a joint state's joints (empty is allowed: a bridge may not know them yet).
pub fn check_joint_state(msg: &v1::JointState) -> Result<(), Reason> {
    for q in [&msg.q_measured, &msg.q_commanded] {
        if !(q.is_empty() || q.len() == control_core::lwr::N_JOINTS) {
            return Err("wrong_length");
        }
        if !q.iter().all(|v| v.is_finite()) {
            return Err("non_finite");
        }
    }
    Ok(())
}
