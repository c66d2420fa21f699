//! The FRI 1.x codec against the documented layout (shared/docs/fri-lwr.md): sizes, every field
//! offset, byte order, round trips, and refusal of malformed datagrams without panicking.

use proptest::prelude::*;
use robot_bridge::fri::layout as off;
use robot_bridge::fri::*;

fn u16_at(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}
fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}
fn f32_at(b: &[u8], o: usize) -> f32 {
    f32::from_bits(u32_at(b, o))
}
fn i32_at(b: &[u8], o: usize) -> i32 {
    u32_at(b, o) as i32
}
fn assert_f32s(b: &[u8], o: usize, xs: &[f32], what: &str) {
    for (i, x) in xs.iter().enumerate() {
        assert_eq!(
            f32_at(b, o + 4 * i).to_bits(),
            x.to_bits(),
            "{what}[{i}] at {o}"
        );
    }
}

/// Distinct values `base + i/8` (exact in f32) for an array field.
fn marked<const N: usize>(base: f32) -> [f32; N] {
    std::array::from_fn(|i| base + i as f32 / 8.0)
}

/// A measurement whose every field holds a value unique to it.
fn marked_measurement() -> Measurement {
    Measurement {
        header: Header::measurement(0x1234, 0xBEEF),
        krl: KrlData {
            real_data: marked(100.0),
            int_data: std::array::from_fn(|i| -1000 - i as i32),
            bool_data: 0xA55A,
            fill: 0x0FF0,
        },
        intf: InterfaceState {
            timestamp: std::f32::consts::PI,
            state: State::Command,
            quality: Quality::Ok,
            desired_msr_sample_time: 0.002,
            desired_cmd_sample_time: 0.004,
            safety_limits: 7.5,
            stat: InterfaceStatistics {
                answer_rate: 0.97,
                latency: 0.0003,
                jitter: 0.00005,
                miss_rate: 0.03,
                miss_counter: 0xDEADBEEF,
            },
        },
        robot: RobotState {
            power: 0x7F,
            control: ControlStrategy::JointImpedance,
            error: 0x0102,
            warning: 0x0304,
            temperature: marked(200.0),
        },
        data: RobotData {
            msr_jnt_pos: marked(1.0),
            msr_cart_pos: marked(2.0),
            cmd_jnt_pos: marked(3.0),
            cmd_jnt_pos_fri_offset: marked(4.0),
            cmd_cart_pos: marked(5.0),
            cmd_cart_pos_fri_offset: marked(6.0),
            msr_jnt_trq: marked(7.0),
            est_ext_jnt_trq: marked(8.0),
            est_ext_tcp_ft: marked(9.0),
            jacobian: marked(10.0),
            mass_matrix: marked(20.0),
            gravity: marked(30.0),
        },
    }
}

fn marked_command() -> Command {
    Command {
        header: Header::command(0x4321, 0x1234),
        krl: marked_measurement().krl,
        cmd: RobotCommand {
            cmd_flags: CmdFlags::JOINT_IMPEDANCE | CmdFlags::CARTDAMP,
            jnt_pos: marked(41.0),
            cart_pos: marked(42.0),
            add_jnt_trq: marked(43.0),
            add_tcp_ft: marked(44.0),
            jnt_stiffness: marked(45.0),
            jnt_damping: marked(46.0),
            cart_stiffness: marked(47.0),
            cart_damping: marked(48.0),
        },
    }
}

#[test]
fn sizes_are_the_documented_ones() {
    assert_eq!(MEASUREMENT_SIZE, 916);
    assert_eq!(COMMAND_SIZE, 376);
    assert_eq!(off::HEADER_SIZE, 8);
    assert_eq!(off::KRL_SIZE, 132);
    assert_eq!(off::STATISTICS_SIZE, 20);
    assert_eq!(off::INTERFACE_SIZE, 40);
    assert_eq!(off::ROBOT_STATE_SIZE, 36);
    assert_eq!(off::ROBOT_DATA_SIZE, 700);
    assert_eq!(off::ROBOT_COMMAND_SIZE, 236);
    assert_eq!(encode_measurement(&Measurement::default()).len(), 916);
    assert_eq!(encode_command(&Command::default()).len(), 376);
}

#[test]
fn layout_offsets_are_the_documented_ones() {
    // Documented: KRL 8, interface 140, robot state 180, robot data 216, msrJntPos 216, gravity
    // 888, cmdFlags 140, jntPos 144; the rest follow from the field widths.
    let measurement = [
        (off::SEND_SEQ_COUNT, 0),
        (off::REFL_SEQ_COUNT, 2),
        (off::PACKET_SIZE, 4),
        (off::DATAGRAM_ID, 6),
        (off::KRL, 8),
        (off::KRL_INT_DATA, 72),
        (off::KRL_BOOL_DATA, 136),
        (off::KRL_FILL, 138),
        (off::INTERFACE, 140),
        (off::STATE, 144),
        (off::QUALITY, 146),
        (off::DESIRED_MSR_SAMPLE_TIME, 148),
        (off::DESIRED_CMD_SAMPLE_TIME, 152),
        (off::SAFETY_LIMITS, 156),
        (off::ANSWER_RATE, 160),
        (off::LATENCY, 164),
        (off::JITTER, 168),
        (off::MISS_RATE, 172),
        (off::MISS_COUNTER, 176),
        (off::ROBOT_STATE, 180),
        (off::CONTROL, 182),
        (off::ERROR, 184),
        (off::WARNING, 186),
        (off::TEMPERATURE, 188),
        (off::ROBOT_DATA, 216),
        (off::MSR_JNT_POS, 216),
        (off::MSR_CART_POS, 244),
        (off::CMD_JNT_POS, 292),
        (off::CMD_JNT_POS_FRI_OFFSET, 320),
        (off::CMD_CART_POS, 348),
        (off::CMD_CART_POS_FRI_OFFSET, 396),
        (off::MSR_JNT_TRQ, 444),
        (off::EST_EXT_JNT_TRQ, 472),
        (off::EST_EXT_TCP_FT, 500),
        (off::JACOBIAN, 524),
        (off::MASS_MATRIX, 692),
        (off::GRAVITY, 888),
    ];
    let command = [
        (off::ROBOT_COMMAND, 140),
        (off::CMD_FLAGS, 140),
        (off::JNT_POS, 144),
        (off::CART_POS, 172),
        (off::ADD_JNT_TRQ, 220),
        (off::ADD_TCP_FT, 248),
        (off::JNT_STIFFNESS, 272),
        (off::JNT_DAMPING, 300),
        (off::CART_STIFFNESS, 328),
        (off::CART_DAMPING, 352),
    ];
    for (got, documented) in measurement.into_iter().chain(command) {
        assert_eq!(got, documented);
    }
}

#[test]
fn measurement_fields_are_written_at_their_offsets() {
    let m = marked_measurement();
    let b = encode_measurement(&m);
    assert_eq!(u16_at(&b, 0), 0x1234);
    assert_eq!(u16_at(&b, 2), 0xBEEF);
    assert_eq!(u16_at(&b, 4), 916);
    assert_eq!(u16_at(&b, 6), 0x2006);
    assert_f32s(&b, 8, &m.krl.real_data, "realData");
    for i in 0..16 {
        assert_eq!(i32_at(&b, 72 + 4 * i), m.krl.int_data[i], "intData[{i}]");
    }
    assert_eq!(u16_at(&b, 136), 0xA55A);
    assert_eq!(u16_at(&b, 138), 0x0FF0);
    assert_eq!(f32_at(&b, 140), std::f32::consts::PI);
    assert_eq!(u16_at(&b, 144), 2);
    assert_eq!(u16_at(&b, 146), 2);
    assert_eq!(f32_at(&b, 148), 0.002);
    assert_eq!(f32_at(&b, 152), 0.004);
    assert_eq!(f32_at(&b, 156), 7.5);
    assert_eq!(f32_at(&b, 160), 0.97);
    assert_eq!(f32_at(&b, 164), 0.0003);
    assert_eq!(f32_at(&b, 168), 0.00005);
    assert_eq!(f32_at(&b, 172), 0.03);
    assert_eq!(u32_at(&b, 176), 0xDEADBEEF);
    assert_eq!(u16_at(&b, 180), 0x7F);
    assert_eq!(u16_at(&b, 182), 3);
    assert_eq!(u16_at(&b, 184), 0x0102);
    assert_eq!(u16_at(&b, 186), 0x0304);
    assert_f32s(&b, 188, &m.robot.temperature, "temperature");
    let d = &m.data;
    assert_f32s(&b, 216, &d.msr_jnt_pos, "msrJntPos");
    assert_f32s(&b, 244, &d.msr_cart_pos, "msrCartPos");
    assert_f32s(&b, 292, &d.cmd_jnt_pos, "cmdJntPos");
    assert_f32s(&b, 320, &d.cmd_jnt_pos_fri_offset, "cmdJntPosFriOffset");
    assert_f32s(&b, 348, &d.cmd_cart_pos, "cmdCartPos");
    assert_f32s(&b, 396, &d.cmd_cart_pos_fri_offset, "cmdCartPosFriOffset");
    assert_f32s(&b, 444, &d.msr_jnt_trq, "msrJntTrq");
    assert_f32s(&b, 472, &d.est_ext_jnt_trq, "estExtJntTrq");
    assert_f32s(&b, 500, &d.est_ext_tcp_ft, "estExtTcpFT");
    assert_f32s(&b, 524, &d.jacobian, "jacobian");
    assert_f32s(&b, 692, &d.mass_matrix, "massMatrix");
    assert_f32s(&b, 888, &d.gravity, "gravity");
    assert_eq!(f32_at(&b, 912), d.gravity[6]); // the last field ends the datagram
    assert_eq!(decode_measurement(&b), Ok(m));
}

#[test]
fn command_fields_are_written_at_their_offsets() {
    let c = marked_command();
    let b = encode_command(&c);
    assert_eq!(u16_at(&b, 0), 0x4321);
    assert_eq!(u16_at(&b, 2), 0x1234);
    assert_eq!(u16_at(&b, 4), 376);
    assert_eq!(u16_at(&b, 6), 0x1005);
    assert_f32s(&b, 8, &c.krl.real_data, "realData");
    assert_eq!(i32_at(&b, 72), c.krl.int_data[0]);
    assert_eq!(u16_at(&b, 136), 0xA55A);
    assert_eq!(u32_at(&b, 140), 0x0001 | 0x0004 | 0x0010 | 0x0020 | 0x2000);
    let k = &c.cmd;
    assert_f32s(&b, 144, &k.jnt_pos, "jntPos");
    assert_f32s(&b, 172, &k.cart_pos, "cartPos");
    assert_f32s(&b, 220, &k.add_jnt_trq, "addJntTrq");
    assert_f32s(&b, 248, &k.add_tcp_ft, "addTcpFT");
    assert_f32s(&b, 272, &k.jnt_stiffness, "jntStiffness");
    assert_f32s(&b, 300, &k.jnt_damping, "jntDamping");
    assert_f32s(&b, 328, &k.cart_stiffness, "cartStiffness");
    assert_f32s(&b, 352, &k.cart_damping, "cartDamping");
    assert_eq!(f32_at(&b, 372), k.cart_damping[5]);
    assert_eq!(decode_command(&b), Ok(c));
}

#[test]
fn pi_is_the_byte_order_self_test() {
    assert_eq!(std::f32::consts::PI.to_bits(), 0x40490FDB);
    let b = encode_measurement(&marked_measurement());
    assert_eq!(&b[140..144], &[0xDB, 0x0F, 0x49, 0x40]);
    let mut c = marked_command();
    c.cmd.jnt_pos[0] = std::f32::consts::PI;
    assert_eq!(&encode_command(&c)[144..148], &[0xDB, 0x0F, 0x49, 0x40]);
}

#[test]
fn enumerations_and_flags_have_the_documented_values() {
    assert_eq!(
        [State::Off, State::Monitor, State::Command].map(State::to_wire),
        [0, 1, 2]
    );
    let q = [
        Quality::Unacceptable,
        Quality::Bad,
        Quality::Ok,
        Quality::Perfect,
    ];
    assert_eq!(q.map(Quality::to_wire), [0, 1, 2, 3]);
    assert!(Quality::Perfect > Quality::Ok && Quality::Bad > Quality::Unacceptable);
    use ControlStrategy::*;
    let c = [Other, Position, CartesianImpedance, JointImpedance];
    assert_eq!(c.map(ControlStrategy::to_wire), [0, 1, 2, 3]);
    for v in 0..=3 {
        assert_eq!(Quality::from_wire(v).map(Quality::to_wire), Some(v));
        assert_eq!(ControlStrategy::from_wire(v).map(|c| c.to_wire()), Some(v));
    }
    assert_eq!(State::from_wire(3), None);
    assert_eq!(Quality::from_wire(4), None);
    let flags = [
        (CmdFlags::JNTPOS, 0x0001),
        (CmdFlags::JNTTRQ, 0x0004),
        (CmdFlags::JNTSTIFF, 0x0010),
        (CmdFlags::JNTDAMP, 0x0020),
        (CmdFlags::CARTPOS, 0x0100),
        (CmdFlags::TCPFT, 0x0400),
        (CmdFlags::CARTSTIFF, 0x1000),
        (CmdFlags::CARTDAMP, 0x2000),
        (CmdFlags::JOINT_POSITION, 0x0001),
        (CmdFlags::JOINT_IMPEDANCE, 0x0035),
    ];
    for (f, v) in flags {
        assert_eq!(f.0, v);
    }
    assert!(CmdFlags::JOINT_IMPEDANCE.contains(CmdFlags::JNTSTIFF));
    assert!(!CmdFlags::JOINT_POSITION.contains(CmdFlags::JNTTRQ));
}

fn patched(mut b: Vec<u8>, at: usize, bytes: &[u8]) -> Vec<u8> {
    b[at..at + bytes.len()].copy_from_slice(bytes);
    b
}

#[test]
fn malformed_measurements_are_distinct_errors() {
    let good = encode_measurement(&marked_measurement()).to_vec();
    let kind = |b: &[u8]| decode_measurement(b).map(|_| ()).map_err(|e| e.kind());
    assert_eq!(kind(&good), Ok(()));
    for len in [0, 8, 376, 915, 917, 2000] {
        let mut b = good.clone();
        b.resize(len, 0);
        assert_eq!(
            decode_measurement(&b),
            Err(FriError::WrongSize {
                expected: 916,
                got: len
            })
        );
    }
    let wrong_id = patched(good.clone(), 6, &0x1005u16.to_le_bytes());
    assert_eq!(
        decode_measurement(&wrong_id),
        Err(FriError::WrongDatagramId {
            expected: 0x2006,
            got: 0x1005
        })
    );
    let wrong_size = patched(good.clone(), 4, &376u16.to_le_bytes());
    assert_eq!(
        decode_measurement(&wrong_size),
        Err(FriError::WrongPacketSize {
            expected: 916,
            got: 376
        })
    );
    for (at, field) in [(144, "state"), (146, "quality"), (182, "control")] {
        let b = patched(good.clone(), at, &9u16.to_le_bytes());
        assert_eq!(
            decode_measurement(&b),
            Err(FriError::UnknownEnum { field, value: 9 })
        );
    }
    let nan = f32::NAN.to_le_bytes();
    let inf = f32::INFINITY.to_le_bytes();
    for (at, field) in [
        (140, "timestamp"),
        (148, "desiredMsrSampleTime"),
        (152, "desiredCmdSampleTime"),
        (216 + 24, "msrJntPos"),
        (292, "cmdJntPos"),
        (320 + 8, "cmdJntPosFriOffset"),
        // Mirrored into the answer's cartPos (found by fuzzing, fuzz/README.md).
        (244 + 12, "msrCartPos"),
    ] {
        for bad in [nan, inf] {
            let b = patched(good.clone(), at, &bad);
            assert_eq!(decode_measurement(&b), Err(FriError::NonFinite { field }));
        }
    }
    // Finite parts whose mirror sum overflows.
    let big = f32::MAX.to_le_bytes();
    let b = patched(patched(good.clone(), 292, &big), 320, &big);
    assert_eq!(kind(&b), Err(FriErrorKind::NonFinite));
    // Fields the bridge does not act on are passed on even when not finite.
    let b = patched(good.clone(), 888, &nan);
    assert!(decode_measurement(&b).unwrap().data.gravity[0].is_nan());
}

#[test]
fn malformed_commands_are_distinct_errors() {
    let good = encode_command(&marked_command()).to_vec();
    assert!(decode_command(&good).is_ok());
    let measurement = encode_measurement(&marked_measurement());
    assert_eq!(
        decode_command(&measurement).map_err(|e| e.kind()),
        Err(FriErrorKind::WrongSize)
    );
    assert_eq!(
        decode_measurement(&good).map_err(|e| e.kind()),
        Err(FriErrorKind::WrongSize)
    );
    let wrong_id = patched(good.clone(), 6, &0x2006u16.to_le_bytes());
    assert_eq!(
        decode_command(&wrong_id).map_err(|e| e.kind()),
        Err(FriErrorKind::WrongDatagramId)
    );
    let wrong_size = patched(good.clone(), 4, &916u16.to_le_bytes());
    assert_eq!(
        decode_command(&wrong_size).map_err(|e| e.kind()),
        Err(FriErrorKind::WrongPacketSize)
    );
    for (at, field) in [
        (144, "jntPos"),
        (172, "cartPos"),
        (220, "addJntTrq"),
        (248, "addTcpFT"),
        (272, "jntStiffness"),
        (300, "jntDamping"),
        (328, "cartStiffness"),
        (372, "cartDamping"),
    ] {
        let b = patched(good.clone(), at, &f32::NAN.to_le_bytes());
        assert_eq!(decode_command(&b), Err(FriError::NonFinite { field }));
    }
}

// ---- property tests ------------------------------------------------------------------------

/// Finite floats over the whole range, small enough that a mirror sum cannot overflow.
fn float() -> impl Strategy<Value = f32> {
    prop_oneof![
        any::<u32>()
            .prop_map(f32::from_bits)
            .prop_filter("finite", |x| x.is_finite() && x.abs() < 1e38),
        -4.0f32..4.0,
    ]
}

fn filled<T: Copy + Default, const N: usize>(it: &mut impl Iterator<Item = T>) -> [T; N] {
    std::array::from_fn(|_| it.next().unwrap_or_default())
}

prop_compose! {
    fn arb_krl()(f in prop::collection::vec(float(), 16),
                 i in prop::collection::vec(any::<i32>(), 16),
                 bool_data in any::<u16>(), fill in any::<u16>()) -> KrlData {
        KrlData {
            real_data: filled(&mut f.into_iter()),
            int_data: filled(&mut i.into_iter()),
            bool_data,
            fill,
        }
    }
}

prop_compose! {
    fn arb_measurement()(seq in any::<(u16, u16)>(), krl in arb_krl(),
                         f in prop::collection::vec(float(), 220),
                         u in any::<(u16, u16, u16, u32)>(),
                         e in (0u16..3, 0u16..4, 0u16..4)) -> Measurement {
        let mut f = f.into_iter();
        Measurement {
            header: Header::measurement(seq.0, seq.1),
            krl,
            intf: InterfaceState {
                timestamp: filled::<f32, 1>(&mut f)[0],
                state: State::from_wire(e.0).unwrap(),
                quality: Quality::from_wire(e.1).unwrap(),
                desired_msr_sample_time: filled::<f32, 1>(&mut f)[0],
                desired_cmd_sample_time: filled::<f32, 1>(&mut f)[0],
                safety_limits: filled::<f32, 1>(&mut f)[0],
                stat: InterfaceStatistics {
                    answer_rate: filled::<f32, 1>(&mut f)[0],
                    latency: filled::<f32, 1>(&mut f)[0],
                    jitter: filled::<f32, 1>(&mut f)[0],
                    miss_rate: filled::<f32, 1>(&mut f)[0],
                    miss_counter: u.3,
                },
            },
            robot: RobotState {
                power: u.0,
                control: ControlStrategy::from_wire(e.2).unwrap(),
                error: u.1,
                warning: u.2,
                temperature: filled(&mut f),
            },
            data: RobotData {
                msr_jnt_pos: filled(&mut f),
                msr_cart_pos: filled(&mut f),
                cmd_jnt_pos: filled(&mut f),
                cmd_jnt_pos_fri_offset: filled(&mut f),
                cmd_cart_pos: filled(&mut f),
                cmd_cart_pos_fri_offset: filled(&mut f),
                msr_jnt_trq: filled(&mut f),
                est_ext_jnt_trq: filled(&mut f),
                est_ext_tcp_ft: filled(&mut f),
                jacobian: filled(&mut f),
                mass_matrix: filled(&mut f),
                gravity: filled(&mut f),
            },
        }
    }
}

prop_compose! {
    fn arb_command()(seq in any::<(u16, u16)>(), krl in arb_krl(), flags in any::<u32>(),
                     f in prop::collection::vec(float(), 60)) -> Command {
        let mut f = f.into_iter();
        Command {
            header: Header::command(seq.0, seq.1),
            krl,
            cmd: RobotCommand {
                cmd_flags: CmdFlags(flags),
                jnt_pos: filled(&mut f),
                cart_pos: filled(&mut f),
                add_jnt_trq: filled(&mut f),
                add_tcp_ft: filled(&mut f),
                jnt_stiffness: filled(&mut f),
                jnt_damping: filled(&mut f),
                cart_stiffness: filled(&mut f),
                cart_damping: filled(&mut f),
            },
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn measurement_round_trips(m in arb_measurement()) {
        let b = encode_measurement(&m);
        let back = decode_measurement(&b).unwrap();
        prop_assert_eq!(back, m);
        prop_assert_eq!(encode_measurement(&back), b);
    }

    #[test]
    fn command_round_trips(c in arb_command()) {
        let b = encode_command(&c);
        let back = decode_command(&b).unwrap();
        prop_assert_eq!(back, c);
        prop_assert_eq!(encode_command(&back), b);
    }

    /// Any byte string that decodes re-encodes to itself, bit for bit (NaN payloads included).
    #[test]
    fn valid_headers_with_random_bodies(body in prop::collection::vec(any::<u8>(), 916)) {
        let mut b = body.clone();
        b[4..6].copy_from_slice(&916u16.to_le_bytes());
        b[6..8].copy_from_slice(&0x2006u16.to_le_bytes());
        match decode_measurement(&b) {
            Ok(m) => prop_assert_eq!(encode_measurement(&m).to_vec(), b),
            Err(e) => prop_assert!(matches!(
                e.kind(),
                FriErrorKind::UnknownEnum | FriErrorKind::NonFinite
            )),
        }
        let mut c = body[..376].to_vec();
        c[4..6].copy_from_slice(&376u16.to_le_bytes());
        c[6..8].copy_from_slice(&0x1005u16.to_le_bytes());
        match decode_command(&c) {
            Ok(k) => prop_assert_eq!(encode_command(&k).to_vec(), c),
            Err(e) => prop_assert_eq!(e.kind(), FriErrorKind::NonFinite),
        }
    }

    #[test]
    fn garbage_never_panics(b in prop::collection::vec(any::<u8>(), 0..1200)) {
        let m = decode_measurement(&b);
        let c = decode_command(&b);
        if b.len() != 916 {
            prop_assert_eq!(m.map_err(|e| e.kind()).err(), Some(FriErrorKind::WrongSize));
        }
        if b.len() != 376 {
            prop_assert_eq!(c.map_err(|e| e.kind()).err(), Some(FriErrorKind::WrongSize));
        }
    }

    #[test]
    fn garbage_of_the_right_size_never_panics(
        m in prop::collection::vec(any::<u8>(), 916),
        c in prop::collection::vec(any::<u8>(), 376),
    ) {
        let _ = decode_measurement(&m);
        let _ = decode_command(&c);
    }
}
