//! Sequential little-endian reading and writing of the two datagrams, in the field order of
//! [`super::layout`], and the acceptance checks of a received datagram.

use thiserror::Error;

use super::types::{
    CmdFlags, Command, ControlStrategy, Header, InterfaceState, InterfaceStatistics, KrlData,
    Measurement, Quality, RobotCommand, RobotData, RobotState, State,
};
use super::{COMMAND_DATAGRAM_ID, COMMAND_SIZE, MEASUREMENT_DATAGRAM_ID, MEASUREMENT_SIZE};

/// Why a received datagram was refused; each variant is its own [`FriErrorKind`] for counting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum FriError {
    /// The datagram is not exactly the size of its kind.
    #[error("datagram of {got} bytes, expected {expected}")]
    WrongSize { expected: usize, got: usize },
    /// The header's datagram id is not that of the expected kind.
    #[error("datagram id {got:#06x}, expected {expected:#06x}")]
    WrongDatagramId { expected: u16, got: u16 },
    /// The header's `packetSize` disagrees with the datagram's length.
    #[error("packetSize field is {got}, expected {expected}")]
    WrongPacketSize { expected: u16, got: u16 },
    /// A `state`, `quality` or `control` value that FRI 1.x does not define.
    #[error("unknown {field} value {value}")]
    UnknownEnum { field: &'static str, value: u16 },
    /// A float the receiver acts on is NaN or infinite.
    #[error("{field} is not finite")]
    NonFinite { field: &'static str },
}

/// The kind of a [`FriError`], without its details (for rejection counters).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FriErrorKind {
    WrongSize,
    WrongDatagramId,
    WrongPacketSize,
    UnknownEnum,
    NonFinite,
}

impl FriError {
    /// The kind of this error.
    pub fn kind(&self) -> FriErrorKind {
        match self {
            Self::WrongSize { .. } => FriErrorKind::WrongSize,
            Self::WrongDatagramId { .. } => FriErrorKind::WrongDatagramId,
            Self::WrongPacketSize { .. } => FriErrorKind::WrongPacketSize,
            Self::UnknownEnum { .. } => FriErrorKind::UnknownEnum,
            Self::NonFinite { .. } => FriErrorKind::NonFinite,
        }
    }
}

/// Decodes a measurement datagram (KRC → PC).
///
/// Checks, in this order: length is [`MEASUREMENT_SIZE`], datagram id is
/// [`MEASUREMENT_DATAGRAM_ID`], `packetSize` is [`MEASUREMENT_SIZE`], `state`, `quality` and
/// `control` are defined values, and `timestamp`, both desired sample times, `msrJntPos`,
/// `cmdJntPos`, `cmdJntPosFriOffset` and their mirror sum are finite. Other floats (KRL user data,
/// statistics, Cartesian and dynamic quantities) are passed on as received.
pub fn decode_measurement(bytes: &[u8]) -> Result<Measurement, FriError> {
    let mut r = Reader::exact(bytes, MEASUREMENT_SIZE)?;
    let header = r.header(MEASUREMENT_DATAGRAM_ID, MEASUREMENT_SIZE)?;
    let krl = r.krl();
    let timestamp = r.f32();
    let state_raw = r.u16();
    let quality_raw = r.u16();
    let intf = InterfaceState {
        timestamp,
        state: State::Off,
        quality: Quality::Unacceptable,
        desired_msr_sample_time: r.f32(),
        desired_cmd_sample_time: r.f32(),
        safety_limits: r.f32(),
        stat: InterfaceStatistics {
            answer_rate: r.f32(),
            latency: r.f32(),
            jitter: r.f32(),
            miss_rate: r.f32(),
            miss_counter: r.u32(),
        },
    };
    let power = r.u16();
    let control_raw = r.u16();
    let robot = RobotState {
        power,
        control: ControlStrategy::Other,
        error: r.u16(),
        warning: r.u16(),
        temperature: r.f32s(),
    };
    let data = RobotData {
        msr_jnt_pos: r.f32s(),
        msr_cart_pos: r.f32s(),
        cmd_jnt_pos: r.f32s(),
        cmd_jnt_pos_fri_offset: r.f32s(),
        cmd_cart_pos: r.f32s(),
        cmd_cart_pos_fri_offset: r.f32s(),
        msr_jnt_trq: r.f32s(),
        est_ext_jnt_trq: r.f32s(),
        est_ext_tcp_ft: r.f32s(),
        jacobian: r.f32s(),
        mass_matrix: r.f32s(),
        gravity: r.f32s(),
    };
    debug_assert_eq!(r.pos, MEASUREMENT_SIZE, "layout and reader disagree");

    let intf = InterfaceState {
        state: wire_enum("state", state_raw, State::from_wire)?,
        quality: wire_enum("quality", quality_raw, Quality::from_wire)?,
        ..intf
    };
    let robot = RobotState {
        control: wire_enum("control", control_raw, ControlStrategy::from_wire)?,
        ..robot
    };
    check_finite("timestamp", &[intf.timestamp])?;
    check_finite("desiredMsrSampleTime", &[intf.desired_msr_sample_time])?;
    check_finite("desiredCmdSampleTime", &[intf.desired_cmd_sample_time])?;
    check_finite("msrJntPos", &data.msr_jnt_pos)?;
    check_finite("cmdJntPos", &data.cmd_jnt_pos)?;
    check_finite("cmdJntPosFriOffset", &data.cmd_jnt_pos_fri_offset)?;
    check_finite("cmdJntPos + cmdJntPosFriOffset", &data.mirrored_jnt_pos())?;
    // Mirrored into every answer's cartPos, which a controller refuses when not finite (found
    // by fuzzing: a NaN here made the bridge send answers the controller drops).
    check_finite("msrCartPos", &data.msr_cart_pos)?;
    Ok(Measurement {
        header,
        krl,
        intf,
        robot,
        data,
    })
}

/// Encodes a measurement datagram exactly as given (the header is not corrected; use
/// [`Header::measurement`] for a valid one).
pub fn encode_measurement(m: &Measurement) -> [u8; MEASUREMENT_SIZE] {
    let mut w = Writer::<MEASUREMENT_SIZE>::new();
    w.header(&m.header);
    w.krl(&m.krl);
    let i = &m.intf;
    w.f32(i.timestamp);
    w.u16(i.state.to_wire());
    w.u16(i.quality.to_wire());
    w.f32(i.desired_msr_sample_time);
    w.f32(i.desired_cmd_sample_time);
    w.f32(i.safety_limits);
    w.f32(i.stat.answer_rate);
    w.f32(i.stat.latency);
    w.f32(i.stat.jitter);
    w.f32(i.stat.miss_rate);
    w.u32(i.stat.miss_counter);
    let s = &m.robot;
    w.u16(s.power);
    w.u16(s.control.to_wire());
    w.u16(s.error);
    w.u16(s.warning);
    w.f32s(&s.temperature);
    let d = &m.data;
    w.f32s(&d.msr_jnt_pos);
    w.f32s(&d.msr_cart_pos);
    w.f32s(&d.cmd_jnt_pos);
    w.f32s(&d.cmd_jnt_pos_fri_offset);
    w.f32s(&d.cmd_cart_pos);
    w.f32s(&d.cmd_cart_pos_fri_offset);
    w.f32s(&d.msr_jnt_trq);
    w.f32s(&d.est_ext_jnt_trq);
    w.f32s(&d.est_ext_tcp_ft);
    w.f32s(&d.jacobian);
    w.f32s(&d.mass_matrix);
    w.f32s(&d.gravity);
    w.finish()
}

/// Decodes a command datagram (PC → KRC).
///
/// Checks, in this order: length is [`COMMAND_SIZE`], datagram id is [`COMMAND_DATAGRAM_ID`],
/// `packetSize` is [`COMMAND_SIZE`], and every float of the robot command is finite (the KRC may
/// act on any of them, depending on `cmdFlags`). `cmdFlags` keeps unknown bits; KRL user data is
/// passed on as received.
pub fn decode_command(bytes: &[u8]) -> Result<Command, FriError> {
    let mut r = Reader::exact(bytes, COMMAND_SIZE)?;
    let header = r.header(COMMAND_DATAGRAM_ID, COMMAND_SIZE)?;
    let krl = r.krl();
    let cmd = RobotCommand {
        cmd_flags: CmdFlags(r.u32()),
        jnt_pos: r.f32s(),
        cart_pos: r.f32s(),
        add_jnt_trq: r.f32s(),
        add_tcp_ft: r.f32s(),
        jnt_stiffness: r.f32s(),
        jnt_damping: r.f32s(),
        cart_stiffness: r.f32s(),
        cart_damping: r.f32s(),
    };
    debug_assert_eq!(r.pos, COMMAND_SIZE, "layout and reader disagree");
    check_finite("jntPos", &cmd.jnt_pos)?;
    check_finite("cartPos", &cmd.cart_pos)?;
    check_finite("addJntTrq", &cmd.add_jnt_trq)?;
    check_finite("addTcpFT", &cmd.add_tcp_ft)?;
    check_finite("jntStiffness", &cmd.jnt_stiffness)?;
    check_finite("jntDamping", &cmd.jnt_damping)?;
    check_finite("cartStiffness", &cmd.cart_stiffness)?;
    check_finite("cartDamping", &cmd.cart_damping)?;
    Ok(Command { header, krl, cmd })
}

/// Encodes a command datagram exactly as given (the header is not corrected; use
/// [`Header::command`] or [`super::build_reply`] for a valid one).
pub fn encode_command(c: &Command) -> [u8; COMMAND_SIZE] {
    let mut w = Writer::<COMMAND_SIZE>::new();
    w.header(&c.header);
    w.krl(&c.krl);
    let k = &c.cmd;
    w.u32(k.cmd_flags.0);
    w.f32s(&k.jnt_pos);
    w.f32s(&k.cart_pos);
    w.f32s(&k.add_jnt_trq);
    w.f32s(&k.add_tcp_ft);
    w.f32s(&k.jnt_stiffness);
    w.f32s(&k.jnt_damping);
    w.f32s(&k.cart_stiffness);
    w.f32s(&k.cart_damping);
    w.finish()
}

fn wire_enum<T>(field: &'static str, value: u16, f: fn(u16) -> Option<T>) -> Result<T, FriError> {
    f(value).ok_or(FriError::UnknownEnum { field, value })
}

fn check_finite(field: &'static str, xs: &[f32]) -> Result<(), FriError> {
    if xs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(FriError::NonFinite { field })
    }
}

/// Reads fields in order. Its buffer has been checked to be the datagram's exact size, so reads
/// never run past the end; should the layout ever disagree, a read past the end yields zeros
/// instead of panicking (and the debug assertions at the end of each decoder catch it in tests).
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn exact(buf: &'a [u8], expected: usize) -> Result<Self, FriError> {
        if buf.len() == expected {
            Ok(Self { buf, pos: 0 })
        } else {
            Err(FriError::WrongSize {
                expected,
                got: buf.len(),
            })
        }
    }

    fn bytes<const N: usize>(&mut self) -> [u8; N] {
        let out = self
            .buf
            .get(self.pos..self.pos.saturating_add(N))
            .and_then(|s| <[u8; N]>::try_from(s).ok())
            .unwrap_or([0; N]);
        self.pos = self.pos.saturating_add(N);
        out
    }

    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.bytes())
    }

    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }

    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.bytes())
    }

    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.bytes())
    }

    fn f32s<const N: usize>(&mut self) -> [f32; N] {
        std::array::from_fn(|_| self.f32())
    }

    fn header(&mut self, datagram_id: u16, size: usize) -> Result<Header, FriError> {
        let h = Header {
            send_seq_count: self.u16(),
            refl_seq_count: self.u16(),
            packet_size: self.u16(),
            datagram_id: self.u16(),
        };
        if h.datagram_id != datagram_id {
            return Err(FriError::WrongDatagramId {
                expected: datagram_id,
                got: h.datagram_id,
            });
        }
        // Both sizes are below 1000, so the cast is exact.
        if usize::from(h.packet_size) != size {
            return Err(FriError::WrongPacketSize {
                expected: size as u16,
                got: h.packet_size,
            });
        }
        Ok(h)
    }

    fn krl(&mut self) -> KrlData {
        KrlData {
            real_data: self.f32s(),
            int_data: std::array::from_fn(|_| self.i32()),
            bool_data: self.u16(),
            fill: self.u16(),
        }
    }
}

/// Writes fields in order into a datagram of `N` bytes (a write past the end is dropped rather
/// than panicking; the debug assertion in [`Writer::finish`] catches a layout mismatch in tests).
struct Writer<const N: usize> {
    buf: [u8; N],
    pos: usize,
}

impl<const N: usize> Writer<N> {
    fn new() -> Self {
        Self {
            buf: [0; N],
            pos: 0,
        }
    }

    fn bytes(&mut self, b: &[u8]) {
        if let Some(dst) = self.buf.get_mut(self.pos..self.pos.saturating_add(b.len())) {
            dst.copy_from_slice(b);
        }
        self.pos = self.pos.saturating_add(b.len());
    }

    fn u16(&mut self, x: u16) {
        self.bytes(&x.to_le_bytes());
    }

    fn u32(&mut self, x: u32) {
        self.bytes(&x.to_le_bytes());
    }

    fn i32(&mut self, x: i32) {
        self.bytes(&x.to_le_bytes());
    }

    fn f32(&mut self, x: f32) {
        self.bytes(&x.to_le_bytes());
    }

    fn f32s(&mut self, xs: &[f32]) {
        xs.iter().for_each(|&x| self.f32(x));
    }

    fn header(&mut self, h: &Header) {
        self.u16(h.send_seq_count);
        self.u16(h.refl_seq_count);
        self.u16(h.packet_size);
        self.u16(h.datagram_id);
    }

    fn krl(&mut self, k: &KrlData) {
        self.f32s(&k.real_data);
        k.int_data.iter().for_each(|&x| self.i32(x));
        self.u16(k.bool_data);
        self.u16(k.fill);
    }

    fn finish(self) -> [u8; N] {
        debug_assert_eq!(self.pos, N, "layout and writer disagree");
        self.buf
    }
}
