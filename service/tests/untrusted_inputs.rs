//! Property tests of the service's input side: whatever arrives from the network (random bytes,
//! or well-formed messages with adversarial values: NaN, ±inf, huge, negative, out of order,
//! from many senders), the controller never panics, counts every refusal, and every plan it
//! publishes has finite, increasing times and finite joints inside the LWR's position limits.
//! The configuration parser gets the same treatment with random TOML.
//!
//! These run the pure `Controller` (no network, time passed in), so they are fast; the case
//! counts bound their time in CI (`PROPTEST_CASES` raises them for a longer fuzzing run).

use control_core::lwr::{JointLimits, N_JOINTS};
use proptest::prelude::*;
use proto::keys::Stream;
use proto::v1;
use proto::Message;
use service::config::ServiceConfig;
use service::controller::{Controller, Verdict};
use simulation::operator_model::{NoviceProfile, SimOperator};
use simulation::scenario::Scenario;

const T0: f64 = 1.0e9;

/// Any f64 at all, or a plausible one (so that the validation passes sometimes and the maths
/// downstream sees strange but accepted values).
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<f64>(),
        -1.0f64..1.0,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(1e300),
        Just(-1e-310),
    ]
}

fn vec2() -> impl Strategy<Value = Option<v1::Vec2>> {
    prop::option::weighted(
        0.9,
        (number(), number()).prop_map(|(x, y)| v1::Vec2 { x, y }),
    )
}

fn vec3() -> impl Strategy<Value = Option<v1::Vec3>> {
    prop::option::weighted(
        0.9,
        (number(), number(), number()).prop_map(|(x, y, z)| v1::Vec3 { x, y, z }),
    )
}

fn sender() -> impl Strategy<Value = String> {
    prop_oneof![Just("op-1".to_owned()), Just(String::new()), ".{0,40}"]
}

/// A header around the session's time, sometimes wildly off.
fn header() -> impl Strategy<Value = Option<v1::Header>> {
    prop::option::weighted(
        0.95,
        (
            prop_oneof![(-2.0f64..2.0).prop_map(|d| T0 + d), number()],
            prop_oneof![0u64..50, any::<u64>()],
            sender(),
        )
            .prop_map(|(stamp_s, seq, sender)| v1::Header {
                stamp_s,
                seq,
                sender,
            }),
    )
}

fn joystick() -> impl Strategy<Value = v1::JoystickSample> {
    (
        header(),
        vec2(),
        any::<bool>(),
        prop::option::of((number(), number(), any::<u64>()).prop_map(
            |(origin_stamp_s, received_s, origin_seq)| v1::ClockEcho {
                origin_stamp_s,
                received_s,
                origin_seq,
            },
        )),
        prop::collection::vec(any::<f32>(), 0..4),
    )
        .prop_map(
            |(header, velocity, deadman, status_echo, axes)| v1::JoystickSample {
                header,
                velocity,
                axes,
                buttons: 0,
                deadman,
                status_echo,
            },
        )
}

fn shape() -> impl Strategy<Value = Option<v1::obstacle::Shape>> {
    use v1::obstacle::Shape;
    let segment = (vec2(), vec2(), vec2(), number(), -2i32..3, number()).prop_map(
        |(a, b, velocity, angular_velocity, side, margin)| {
            Shape::Segment(v1::Segment {
                a,
                b,
                velocity,
                angular_velocity,
                side,
                margin,
            })
        },
    );
    let tracked = (
        vec3(),
        (number(), number(), number(), number()),
        number(),
        vec3(),
        vec3(),
        -2i32..3,
        number(),
    )
        .prop_map(|(position, (w, x, y, z), length, lin, ang, side, margin)| {
            Shape::TrackedEdge(v1::TrackedEdge {
                pose: Some(v1::Pose {
                    position,
                    orientation: Some(v1::Quaternion { w, x, y, z }),
                }),
                length,
                linear_velocity: lin,
                angular_velocity: ang,
                side,
                margin,
            })
        });
    prop::option::weighted(
        0.95,
        prop_oneof![
            (vec2(), vec2()).prop_map(|(min, max)| Shape::Bounds(v1::BoardBounds { min, max })),
            (vec2(), number())
                .prop_map(|(normal, offset)| Shape::HalfPlane(v1::HalfPlane { normal, offset })),
            (vec2(), number(), vec2()).prop_map(|(center, radius, velocity)| {
                Shape::Circle(v1::Circle {
                    center,
                    radius,
                    velocity,
                })
            }),
            segment,
            tracked,
        ],
    )
}

fn obstacles() -> impl Strategy<Value = v1::ObstacleUpdate> {
    (
        header(),
        prop::collection::vec(
            (any::<u32>(), shape()).prop_map(|(id, shape)| v1::Obstacle { id, shape }),
            0..80,
        ),
    )
        .prop_map(|(header, obstacles)| v1::ObstacleUpdate { header, obstacles })
}

fn board_pose() -> impl Strategy<Value = v1::BoardPose> {
    (
        header(),
        vec3(),
        (number(), number(), number(), number()),
        prop::option::of((vec2(), vec2())),
    )
        .prop_map(|(header, position, (w, x, y, z), bounds)| v1::BoardPose {
            header,
            pose: Some(v1::Pose {
                position,
                orientation: Some(v1::Quaternion { w, x, y, z }),
            }),
            bounds: bounds.map(|(min, max)| v1::BoardBounds { min, max }),
        })
}

fn joint_state() -> impl Strategy<Value = v1::JointState> {
    (
        header(),
        prop::collection::vec(number(), 0..9),
        prop::collection::vec(number(), 0..9),
        any::<u32>(),
    )
        .prop_map(
            |(header, q_measured, q_commanded, fri_state)| v1::JointState {
                header,
                q_measured,
                q_commanded,
                fri_state,
                fri_quality: 3,
                plan_echo: None,
                board: None,
                controller_time_s: 0.0,
                commanding: None,
            },
        )
}

/// One hostile arrival.
#[derive(Clone, Debug)]
enum Arrival {
    Bytes(Stream, Vec<u8>),
    Joystick(v1::JoystickSample),
    Obstacles(v1::ObstacleUpdate),
    BoardPose(v1::BoardPose),
    JointState(v1::JointState),
}

impl Arrival {
    fn encoded(&self) -> (Stream, Vec<u8>) {
        match self {
            Self::Bytes(s, b) => (*s, b.clone()),
            Self::Joystick(m) => (Stream::Joystick, m.encode_to_vec()),
            Self::Obstacles(m) => (Stream::Obstacles, m.encode_to_vec()),
            Self::BoardPose(m) => (Stream::BoardPose, m.encode_to_vec()),
            Self::JointState(m) => (Stream::JointState, m.encode_to_vec()),
        }
    }
}

fn arrival() -> impl Strategy<Value = Arrival> {
    let stream = prop::sample::select(Stream::ALL.to_vec());
    prop_oneof![
        (stream, prop::collection::vec(any::<u8>(), 0..200))
            .prop_map(|(s, b)| Arrival::Bytes(s, b)),
        joystick().prop_map(Arrival::Joystick),
        obstacles().prop_map(Arrival::Obstacles),
        board_pose().prop_map(Arrival::BoardPose),
        joint_state().prop_map(Arrival::JointState),
    ]
}

/// The checks every published plan must pass, whatever came in.
fn check_plan(plan: &v1::JointPlan, limits: &JointLimits) -> Result<(), TestCaseError> {
    let mut last = f64::NEG_INFINITY;
    for p in &plan.points {
        prop_assert!(p.t_s.is_finite() && p.t_s > last, "plan times {:?}", p.t_s);
        last = p.t_s;
        prop_assert_eq!(p.q.len(), N_JOINTS);
        prop_assert!(p.q.iter().chain(&p.qd).all(|v| v.is_finite()));
        let q: [f64; N_JOINTS] = p.q.clone().try_into().unwrap();
        prop_assert!(limits.within_position_limits(&q, 0.0), "q {q:?}");
    }
    Ok(())
}

/// Runs a session: a genuine operator at 50 Hz, and the hostile arrivals spread over it. Returns
/// the number of refusals seen in verdicts and the sum of the status's counters of refused
/// messages.
fn session(hostile: &[Arrival], cycles: usize) -> Result<(u64, u64), TestCaseError> {
    let mut ctl = Controller::new(&ServiceConfig::default(), T0).unwrap();
    run(&mut ctl, hostile, cycles).map(|(refused, counted, _)| (refused, counted))
}

/// The session of [`session`] on `ctl`; also returns the last plan's mode.
fn run(
    ctl: &mut Controller,
    hostile: &[Arrival],
    cycles: usize,
) -> Result<(u64, u64, i32), TestCaseError> {
    let limits = JointLimits::controller();
    let mut op =
        SimOperator::new(Scenario::default().operator(3, NoviceProfile::expert())).unwrap();
    let mut refused = 0u64;
    let mut counted = 0u64;
    let mut mode = 0;
    let per_cycle = hostile.len().div_ceil(cycles).max(1);
    let mut hostile = hostile.iter();
    for k in 0..cycles {
        let now = T0 + 0.02 * k as f64;
        let s = op
            .sample(op.script().session_start() + 0.02 * k as f64)
            .unwrap();
        let genuine = v1::JoystickSample {
            header: Some(v1::Header {
                stamp_s: now,
                seq: k as u64 + 1,
                sender: "op-1".into(),
            }),
            velocity: Some(v1::Vec2 {
                x: s.h[0],
                y: s.h[1],
            }),
            deadman: true,
            ..Default::default()
        };
        if let Verdict::Rejected { .. } =
            ctl.ingest(Stream::Joystick, &genuine.encode_to_vec(), now + 0.001)
        {
            // A hostile sample under the genuine sender's name can make it look out of order.
            refused += 1;
        }
        for a in hostile.by_ref().take(per_cycle) {
            let (stream, bytes) = a.encoded();
            if let Verdict::Rejected { .. } = ctl.ingest(stream, &bytes, now + 0.002) {
                refused += 1;
            }
        }
        let cycle = ctl.step(now + 0.005, 0.0, &|| now + 0.006);
        check_plan(&cycle.plan, &limits)?;
        prop_assert!(cycle.status.theta_hat.iter().all(|v| v.is_finite()));
        prop_assert!(cycle.status.theta_star.iter().all(|v| v.is_finite()));
        // Refused echoes in accepted samples are counted too (`…/echo_*`), without a verdict.
        counted = cycle
            .status
            .rejections
            .iter()
            .filter(|r| !r.reason.contains("/echo_"))
            .map(|r| r.count)
            .sum();
        mode = cycle.plan.mode;
    }
    Ok((refused, counted, mode))
}

/// The genuine operator still gets through when garbage floods every stream: shared control
/// is reached and held.
#[test]
fn a_genuine_operator_gets_through_a_flood_of_garbage() {
    let garbage: Vec<Arrival> = (0..2000u32)
        .map(|i| {
            let stream = Stream::ALL[i as usize % Stream::ALL.len()];
            let bytes = (0..(i % 97)).map(|j| (i * 31 + j * 7) as u8).collect();
            Arrival::Bytes(stream, bytes)
        })
        .collect();
    let cfg = ServiceConfig::default();
    let mut ctl = Controller::new(&cfg, T0).unwrap();
    let (refused, counted, mode) = run(&mut ctl, &garbage, 400).unwrap();
    assert_eq!(refused, counted);
    assert!(
        refused > 1500,
        "only {refused} of 2000 garbage payloads refused"
    );
    assert_eq!(mode, v1::Mode::Shared as i32);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: test_support::proptest_cases(48), ..ProptestConfig::default() })]

    /// Hostile arrivals mixed into a genuine session: no panic, plans always sane, and every
    /// refusal is counted exactly once in the published status.
    #[test]
    fn hostile_inputs_never_break_the_plans(hostile in prop::collection::vec(arrival(), 1..120)) {
        let (refused, counted) = session(&hostile, 60)?;
        prop_assert_eq!(refused, counted, "refusals in verdicts vs counted in the status");
    }

    /// Random bytes on every stream are refused (none is a valid message of the wrong kind by
    /// accident often enough to matter) and counted.
    #[test]
    fn random_bytes_are_refused_and_counted(
        stream in prop::sample::select(Stream::ALL.to_vec()),
        bytes in prop::collection::vec(any::<u8>(), 0..512),
    ) {
        let mut ctl = Controller::new(&ServiceConfig::default(), T0).unwrap();
        let verdict = ctl.ingest(stream, &bytes, T0);
        let counted: u64 = ctl.rejections().values().sum();
        prop_assert_eq!(counted, u64::from(matches!(verdict, Verdict::Rejected { .. })));
        check_plan(&ctl.step(T0 + 0.02, 0.0, &|| T0 + 0.02).plan, &JointLimits::controller())?;
    }

    /// Random configuration text never panics the parser; what it accepts, the controller runs.
    #[test]
    fn random_config_text_is_parsed_or_refused(text in ".{0,200}") {
        if let Ok(cfg) = ServiceConfig::from_toml(&text) {
            let mut ctl = Controller::new(&cfg, T0).unwrap();
            check_plan(&ctl.step(T0, 0.0, &|| T0).plan, &JointLimits::controller())?;
        }
    }

    /// Valid keys with hostile values: refused with an error, or accepted and runnable.
    #[test]
    fn hostile_config_values_are_refused_or_run(
        key in prop::sample::select(vec![
            "rate_hz", "limits.max_speed", "limits.max_future_s", "limits.max_past_s",
            "limits.tracker_timeout_s", "limits.queue_capacity", "limits.max_obstacles",
            "mpc.stale_after", "mpc.optimization.horizon", "mpc.optimization.steps",
            "board.standoff", "board.start",
        ]),
        value in prop_oneof![
            Just("nan".to_owned()), Just("inf".to_owned()), Just("-inf".to_owned()),
            Just("-1".to_owned()), Just("0".to_owned()), Just("1e308".to_owned()),
            Just("\"text\"".to_owned()), Just("[1e9, -1e9]".to_owned()),
            (-1.0e3f64..1.0e3).prop_map(|v| format!("{v:?}")),
            (0u64..100_000).prop_map(|v| v.to_string()),
        ],
    ) {
        let (table, leaf) = match key.rsplit_once('.') {
            Some((t, l)) => (Some(t), l),
            None => (None, key),
        };
        let text = match table {
            Some(t) => format!("[{t}]\n{leaf} = {value}\n"),
            None => format!("{leaf} = {value}\n"),
        };
        if let Ok(cfg) = ServiceConfig::from_toml(&text) {
            match Controller::new(&cfg, T0) {
                Ok(mut ctl) => {
                    check_plan(&ctl.step(T0, 0.0, &|| T0).plan, &JointLimits::controller())?;
                }
                Err(e) => prop_assert!(false, "accepted `{text}` but the controller refused: {e}"),
            }
        }
    }
}
