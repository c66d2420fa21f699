//! The controller on a simulated network: virtual time, fixed one-way delays, clock offsets.

use super::*;
use control_core::constraints::{MovingEdge, Obstacle};
use control_core::skill::builtin_skill;
use proto::Message;
use simulation::operator_model::{NoviceProfile, OperatorScript, SimOperator};

const DT: f64 = 0.02;
/// The compute-time estimate the simulated network's cycles are given (s).
const COMPUTE_S: f64 = 0.001;

fn header(stamp_s: f64, seq: u64, sender: &str) -> Option<v1::Header> {
    Some(v1::Header {
        stamp_s,
        seq,
        sender: sender.into(),
    })
}

fn stick(stamp_s: f64, seq: u64, h: [f64; 2], deadman: bool) -> v1::JoystickSample {
    v1::JoystickSample {
        header: header(stamp_s, seq, "op"),
        velocity: Some(v1::Vec2 { x: h[0], y: h[1] }),
        deadman,
        ..Default::default()
    }
}

/// Operator and robot behind fixed delays, with their own clocks; the service at 50 Hz.
struct Net {
    ctl: Controller,
    t: f64,
    d_op: f64,
    d_r: f64,
    off_op: f64,
    off_r: f64,
    echo: bool,
    op_seq: u64,
    js_seq: u64,
    /// (arrival at the service, stream, payload)
    to_service: Vec<(f64, Stream, Vec<u8>)>,
    /// (arrival at the operator, status header)
    to_operator: Vec<(f64, v1::Header)>,
    /// (arrival at the robot, plan)
    to_robot: Vec<(f64, v1::JointPlan)>,
    op_has: Option<v1::ClockEcho>,
    robot_has: Option<(f64, v1::JointPlan)>,
    /// Extra delays of successive plans on the way to the robot (cycled; empty: none). The
    /// link keeps order, as TCP does: a plan never arrives before the one sent before it.
    down_jitter: Vec<f64>,
    last_down_arrival: f64,
    /// Per plan sent: (arrival, when its first knot is due), both robot clock.
    robot_log: Vec<(f64, f64)>,
    /// What the joint states report: commanding (None: not reported) and the measured joints.
    commanding: Option<bool>,
    q_measured: Vec<f64>,
}

impl Net {
    fn new(cfg: &ServiceConfig, d_op: f64, d_r: f64, off_op: f64, off_r: f64) -> Self {
        let t = 1000.0;
        Self {
            ctl: Controller::new(cfg, t).unwrap(),
            t,
            d_op,
            d_r,
            off_op,
            off_r,
            echo: true,
            op_seq: 0,
            js_seq: 0,
            to_service: Vec::new(),
            to_operator: Vec::new(),
            to_robot: Vec::new(),
            op_has: None,
            robot_has: None,
            down_jitter: Vec::new(),
            last_down_arrival: f64::NEG_INFINITY,
            robot_log: Vec::new(),
            commanding: None,
            q_measured: Vec::new(),
        }
    }

    /// One cycle: the operator sends `h` (if any), the robot reports, the service steps.
    fn cycle(&mut self, h: Option<([f64; 2], bool)>) -> Cycle {
        let t = self.t;
        for (arrive, hd) in self.to_operator.iter() {
            if *arrive <= t {
                self.op_has = Some(v1::ClockEcho {
                    origin_stamp_s: hd.stamp_s,
                    received_s: arrive + self.off_op,
                    origin_seq: hd.seq,
                });
            }
        }
        self.to_operator.retain(|(a, _)| *a > t);
        for (arrive, plan) in self.to_robot.iter() {
            if *arrive <= t {
                self.robot_has = Some((arrive + self.off_r, plan.clone()));
            }
        }
        self.to_robot.retain(|(a, _)| *a > t);
        if let Some((h, deadman)) = h {
            self.op_seq += 1;
            let mut msg = stick(t + self.off_op, self.op_seq, h, deadman);
            if self.echo {
                msg.status_echo = self.op_has;
            }
            self.to_service
                .push((t + self.d_op, Stream::Joystick, msg.encode_to_vec()));
        }
        self.js_seq += 1;
        let js = v1::JointState {
            header: header(t + self.off_r, self.js_seq, "bridge"),
            plan_echo: self.robot_has.as_ref().map(|(received, p)| {
                let h = p.header.clone().unwrap();
                v1::ClockEcho {
                    origin_stamp_s: h.stamp_s,
                    received_s: *received,
                    origin_seq: h.seq,
                }
            }),
            commanding: self.commanding,
            q_measured: self.q_measured.clone(),
            ..Default::default()
        };
        self.to_service
            .push((t + self.d_r, Stream::JointState, js.encode_to_vec()));
        let mut due: Vec<_> = self
            .to_service
            .iter()
            .filter(|m| m.0 <= t)
            .cloned()
            .collect();
        due.sort_by(|a, b| a.0.total_cmp(&b.0));
        self.to_service.retain(|m| m.0 > t);
        for (arrive, stream, bytes) in due {
            self.ctl.ingest(stream, &bytes, arrive);
        }
        let cycle = self.ctl.step(t, COMPUTE_S, &|| t);
        self.to_operator
            .push((t + self.d_op, cycle.status.header.clone().unwrap()));
        let extra = match self.down_jitter.len() {
            0 => 0.0,
            n => self.down_jitter[self.robot_log.len() % n],
        };
        let arrive = (t + self.d_r + extra).max(self.last_down_arrival);
        self.last_down_arrival = arrive;
        if let Some(first) = cycle.plan.points.first() {
            self.robot_log.push((
                arrive + self.off_r,
                first.t_s + cycle.plan.robot_clock_offset_s,
            ));
        }
        self.to_robot.push((arrive, cycle.plan.clone()));
        self.t += DT;
        cycle
    }
}

/// A network without delays or offsets, after `cycles` cycles of the standard wave with the
/// deadman held; the operator goes on from there.
fn streaming(cfg: &ServiceConfig, cycles: usize) -> (Net, SimOperator) {
    let mut net = Net::new(cfg, 0.0, 0.0, 0.0, 0.0);
    let mut op = wave_operator();
    for k in 0..cycles {
        let s = op.sample(k as f64 * DT).unwrap();
        net.cycle(Some((s.h, true)));
    }
    (net, op)
}

/// A novice drawing the standard wave (as in `service bench`).
fn wave_operator() -> SimOperator {
    let script =
        OperatorScript::single(builtin_skill("wave").unwrap(), 11, NoviceProfile::novice());
    SimOperator::new(script).unwrap()
}

fn mode(m: i32) -> v1::Mode {
    v1::Mode::try_from(m).unwrap()
}

#[test]
fn on_a_jittery_stalling_robot_link_plans_start_only_once_they_have_arrived() {
    // As `service relay` models 200 ms jitter and 10 % loss on TCP: per plan U(0, 0.2) s, and
    // one in ten 0.2 s more (a retransmission), delivered in order.
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let jitter: Vec<f64> = (0..997)
        .map(|_| 0.2 * uniform() + if uniform() < 0.1 { 0.2 } else { 0.0 })
        .collect();
    let cfg = ServiceConfig::default();
    let mut net = Net::new(&cfg, 0.01, 0.01, 0.0, 2.0);
    net.down_jitter = jitter;
    let mut op = wave_operator();
    let mut shared = 0;
    for k in 0..750 {
        let s = op.sample(k as f64 * DT).unwrap();
        let c = net.cycle(Some((s.h, true)));
        shared += usize::from(k >= 250 && mode(c.plan.mode) == v1::Mode::Shared);
    }
    assert!(shared > 400, "{shared} of 500 cycles in shared control");
    // After the first seconds (the window fills), plans are due no earlier than they arrive, by
    // the bridge's rule (robot time ≥ first knot + the plan's offset estimate) — but for a delay
    // longer than any of the last seconds', which no window foresees: rare, and short.
    let late: Vec<f64> = net.robot_log[250..]
        .iter()
        .map(|&(arrive, due)| arrive - due)
        .filter(|&l| l > 1e-9)
        .collect();
    assert!(
        late.len() <= 5 && late.iter().all(|&l| l < 0.05),
        "{} of 500 plans late: {late:?}",
        late.len()
    );
    let lead = net.ctl.step(net.t, COMPUTE_S, &|| net.t).status.lead_s;
    // The lead covers the slowest arrival of the last seconds (at most 0.41 s here).
    assert!(lead > 0.3 && lead < 0.5, "lead {lead}");
}

#[test]
fn a_wave_through_delays_gives_shared_plans_over_the_full_lead() {
    let cfg = ServiceConfig::default();
    let (d_op, d_r, off_op, off_r) = (0.1, 0.05, 5.0, -3.0);
    let mut net = Net::new(&cfg, d_op, d_r, off_op, off_r);
    let mut op = wave_operator();
    let mut modes = Vec::new();
    let mut last = None;
    let mut chosen = Vec::new();
    for k in 0..400 {
        let s = op.sample(k as f64 * DT).unwrap();
        let c = net.cycle(Some((s.h, true)));
        modes.push(mode(c.plan.mode));
        if mode(c.plan.mode) == v1::Mode::Shared {
            assert_eq!(c.status.chosen_skill, c.plan.skill);
            chosen.push(c.status.chosen_skill.clone());
        }
        for p in &c.plan.points {
            assert_eq!(p.q.len(), 7);
            assert!(p.q.iter().chain(&p.qd).all(|v| v.is_finite()));
        }
        last = Some(c);
    }
    let c = last.unwrap();
    let first_active = modes.iter().position(|m| *m != v1::Mode::Hold).unwrap();
    assert_eq!(modes[first_active], v1::Mode::MinimalIntervention);
    assert!(
        modes.iter().rev().take(50).all(|m| *m == v1::Mode::Shared),
        "{modes:?}"
    );
    assert!(chosen.len() > 150);
    // The core's identifier settles on the wave most of the time (it wavers towards the
    // cycloid now and then; that is the core's identification accuracy, not the shell's).
    let waves = chosen.iter().filter(|s| *s == "wave").count();
    assert!(waves * 2 > chosen.len(), "{waves} of {}", chosen.len());
    let op_lat = c.status.operator.unwrap();
    let robot = c.status.robot.unwrap();
    assert!((op_lat.clock_offset_s - off_op).abs() < 1e-6, "{op_lat:?}");
    assert!((op_lat.delay_s - d_op).abs() < 1e-6, "{op_lat:?}");
    assert!((robot.clock_offset_s - off_r).abs() < 1e-6, "{robot:?}");
    assert!((robot.delay_s - d_r).abs() < 1e-6, "{robot:?}");
    assert!((c.plan.robot_clock_offset_s - off_r).abs() < 1e-6);
    // Lead: both delays, one cycle, and the compute-time estimate the cycle was given.
    let lead = d_op + d_r + DT + COMPUTE_S;
    assert!(
        (c.status.lead_s - lead).abs() < 1e-9,
        "{} s",
        c.status.lead_s
    );
    assert!(!c.status.lead_exceeds_horizon);
    // The plan starts when it reaches the robot (this cycle's time + computation + the robot's
    // delay, in the service clock), from where the previous plan is then, and covers a horizon.
    // (The cycle's time is the newest sample's time + the operator's delay, give or take a
    // cycle by rounding of the virtual times.)
    let newest_sample_time = net.t - DT - d_op;
    let first = c.plan.points.first().unwrap().t_s;
    let last_t = c.plan.points.last().unwrap().t_s;
    let arrival = newest_sample_time + d_op + d_r;
    assert!(
        first > arrival - DT - 1e-9 && first < arrival + DT + 0.05,
        "{first} vs {arrival}"
    );
    assert!(last_t >= first + 0.99);
    assert_eq!(c.status.operator_in_control, "op");
    assert!(c.status.rejections.is_empty(), "{:?}", c.status.rejections);
}

#[test]
fn without_echoes_the_operator_clock_comes_from_receipt_times() {
    let cfg = ServiceConfig::default();
    let mut net = Net::new(&cfg, 0.1, 0.0, 2.0, 0.0);
    net.echo = false;
    let mut op = wave_operator();
    let mut c = None;
    for k in 0..100 {
        let s = op.sample(k as f64 * DT).unwrap();
        c = Some(net.cycle(Some((s.h, true))));
    }
    let c = c.unwrap();
    let op_lat = c.status.operator.unwrap();
    assert_eq!(
        op_lat.samples, 0,
        "receipt-time estimate is marked by zero echoes"
    );
    // Offset minus the (unobservable) delay: samples are put at their receipt.
    assert!(
        (op_lat.clock_offset_s - (2.0 - 0.1)).abs() < 1e-9,
        "{op_lat:?}"
    );
    assert_eq!(op_lat.delay_s, 0.0);
    assert_ne!(mode(c.plan.mode), v1::Mode::Hold);
}

#[test]
fn deadman_and_a_stopped_stream_hold_and_the_plan_stops() {
    let cfg = ServiceConfig::default();
    for release in [true, false] {
        let mut net = Net::new(&cfg, 0.0, 0.0, 0.0, 0.0);
        let mut op = wave_operator();
        for k in 0..100 {
            let s = op.sample(k as f64 * DT).unwrap();
            net.cycle(Some((s.h, true)));
        }
        let mut held = Vec::new();
        for k in 100..200 {
            let s = op.sample(k as f64 * DT).unwrap();
            let input = release.then_some((s.h, false));
            held.push(net.cycle(input));
        }
        let reason = if release {
            "deadman released"
        } else {
            "input stale"
        };
        let tail = &held[50..];
        assert!(tail.iter().all(|c| mode(c.plan.mode) == v1::Mode::Hold));
        assert!(
            tail.iter().all(|c| c.status.hold_reason == reason),
            "{}",
            tail[0].status.hold_reason
        );
        // Stopped: zero joint velocity and the same place, cycle after cycle.
        let end = |c: &Cycle| c.plan.points.last().unwrap().q.clone();
        for c in tail {
            assert!(c
                .plan
                .points
                .iter()
                .all(|p| p.qd.iter().all(|v| v.abs() < 1e-9)));
            assert_eq!(end(c), end(&tail[0]));
        }
    }
}

#[test]
fn a_second_stream_under_the_operators_id_is_not_assisted_and_control_comes_back() {
    let cfg = ServiceConfig::default();
    let (mut net, mut op) = streaming(&cfg, 100);
    // A stranger claims the operator's id, seqs far ahead, fresh stamps, pushing diagonally, five
    // samples a cycle; the genuine stream goes on.
    let mut stranger_seq = 1_000_000_000;
    let mut during = Vec::new();
    for k in 100..150 {
        let t = net.t;
        for j in 0..5 {
            stranger_seq += 1;
            let forged = stick(t - 0.004 + 0.001 * j as f64, stranger_seq, [0.2, 0.2], true);
            net.ctl
                .ingest(Stream::Joystick, &forged.encode_to_vec(), t - 0.001);
        }
        let s = op.sample(k as f64 * DT).unwrap();
        during.push(net.cycle(Some((s.h, true))));
    }
    // Within a few cycles nobody is assisted: the robot holds for the conflict.
    let held = &during[5..];
    assert!(
        held.iter()
            .all(|c| mode(c.plan.mode) == v1::Mode::Hold
                && c.status.hold_reason == "operator conflict"),
        "{:?}",
        held.iter()
            .map(|c| (mode(c.plan.mode), c.status.hold_reason.clone()))
            .collect::<Vec<_>>()
    );
    // The stranger stops: once its stream has been silent for `max_past_s`, the genuine samples
    // are taken again, the conflict clears and shared control resumes.
    let mut after = Vec::new();
    for k in 150..400 {
        let s = op.sample(k as f64 * DT).unwrap();
        after.push(net.cycle(Some((s.h, true))));
    }
    assert!(after[..10]
        .iter()
        .all(|c| mode(c.plan.mode) == v1::Mode::Hold));
    assert!(
        after[200..]
            .iter()
            .all(|c| c.status.hold_reason.is_empty() && mode(c.plan.mode) != v1::Mode::Hold),
        "{:?}",
        after[200].status.hold_reason
    );
}

/// A client restarted under its id counts its seqs from 1 again: its samples are refused as out
/// of order until `limits.max_past_s` after the last one taken, and they also mean a conflict,
/// whose hold ends [`operator::CONFLICT_WINDOW_S`] after the last refusal. Measured: 67 cycles
/// held (`operator conflict`), the last 1.42 s after the restart; without the conflict rule 38
/// cycles (`input stale`), the last 1.00 s after.
#[test]
fn an_operator_client_restarted_under_its_id_is_assisted_again_within_two_seconds() {
    let cfg = ServiceConfig::default();
    let (mut net, mut op) = streaming(&cfg, 100);
    // The client restarts at once: its seqs start from 1 again.
    net.op_seq = 0;
    let mut after = Vec::new();
    for k in 100..300 {
        let s = op.sample(k as f64 * DT).unwrap();
        after.push(net.cycle(Some((s.h, true))));
    }
    let held: Vec<_> = after
        .iter()
        .map(|c| c.status.hold_reason.clone())
        .filter(|r| !r.is_empty())
        .collect();
    let last_held = after
        .iter()
        .rposition(|c| !c.status.hold_reason.is_empty())
        .map_or(0, |k| k + 1);
    println!(
        "restart: {} cycles held ({:?}), the last {:.2} s after the restart",
        held.len(),
        held.iter().collect::<std::collections::BTreeSet<_>>(),
        last_held as f64 * DT
    );
    assert!(
        last_held as f64 * DT <= 2.0,
        "held until {last_held} cycles"
    );
    assert!(after[last_held..]
        .iter()
        .all(|c| mode(c.plan.mode) != v1::Mode::Hold));
}

fn rejections(ctl: &Controller) -> Vec<(String, u64)> {
    ctl.rejections()
        .iter()
        .map(|(k, v)| (k.clone(), *v))
        .collect()
}

/// Joystick payloads a controller must refuse once it accepted "op"'s sample 1 at 100 s:
/// (payload, receipt time, reason).
fn bad_joystick_cases() -> Vec<(Vec<u8>, f64, &'static str)> {
    vec![
        (vec![0xff, 0x13, 0x37], 100.1, "joystick/decode"),
        (
            stick(100.1, 2, [f64::NAN, 0.0], true).encode_to_vec(),
            100.1,
            "joystick/non_finite",
        ),
        (
            stick(f64::INFINITY, 2, [0.0, 0.0], true).encode_to_vec(),
            100.1,
            "joystick/non_finite",
        ),
        (
            stick(100.1, 2, [3.0, 0.0], true).encode_to_vec(),
            100.1,
            "joystick/too_fast",
        ),
        (
            stick(100.1, 1, [0.1, 0.0], true).encode_to_vec(),
            100.1,
            "joystick/duplicate",
        ),
        (
            stick(100.1, 0, [0.1, 0.0], true).encode_to_vec(),
            100.1,
            "joystick/out_of_order",
        ),
        (
            stick(99.5, 5, [0.1, 0.0], true).encode_to_vec(),
            100.1,
            "joystick/out_of_order",
        ),
        (
            stick(100.1 - 30.0 + 99.9, 6, [0.1, 0.0], true).encode_to_vec(),
            100.1,
            "joystick/future",
        ),
        (
            v1::JoystickSample::default().encode_to_vec(),
            100.1,
            "joystick/missing_header",
        ),
    ]
}

#[test]
fn bad_joystick_samples_are_refused_by_reason() {
    let cfg = ServiceConfig::default();
    let mut ctl = Controller::new(&cfg, 100.0).unwrap();
    let ok = |ctl: &mut Controller, stamp: f64, seq: u64| {
        ctl.ingest(
            Stream::Joystick,
            &stick(stamp, seq, [0.1, 0.0], true).encode_to_vec(),
            stamp,
        )
    };
    assert_eq!(ok(&mut ctl, 100.0, 1), Verdict::Accepted { stamp_s: 100.0 });
    for (bytes, at, reason) in &bad_joystick_cases() {
        assert_eq!(
            ctl.ingest(Stream::Joystick, bytes, *at),
            Verdict::Rejected {
                reason: (*reason).into()
            }
        );
    }
    // A sample far in the past (aligned by the receipt clock), then a good one still works.
    let old = stick(100.2, 7, [0.1, 0.0], true).encode_to_vec();
    assert_eq!(
        ctl.ingest(Stream::Joystick, &old, 105.0),
        Verdict::Rejected {
            reason: "joystick/stale".into()
        }
    );
    assert!(matches!(ok(&mut ctl, 100.3, 8), Verdict::Accepted { .. }));
    // Another operator cannot take over while the first one is fresh.
    let mut other = stick(100.31, 1, [0.1, 0.0], true);
    other.header.as_mut().unwrap().sender = "intruder".into();
    assert_eq!(
        ctl.ingest(Stream::Joystick, &other.encode_to_vec(), 100.31),
        Verdict::Rejected {
            reason: "joystick/not_in_control".into()
        }
    );
    // An echo of a status we never sent is counted, the sample itself is fine.
    let mut echoing = stick(100.32, 9, [0.1, 0.0], true);
    echoing.status_echo = Some(v1::ClockEcho {
        origin_stamp_s: 1.0,
        received_s: 2.0,
        origin_seq: 77,
    });
    assert!(matches!(
        ctl.ingest(Stream::Joystick, &echoing.encode_to_vec(), 100.32),
        Verdict::Accepted { .. }
    ));
    let r = rejections(&ctl);
    let count = |k: &str| r.iter().find(|(n, _)| n == k).map_or(0, |e| e.1);
    assert_eq!(count("joystick/non_finite"), 2);
    assert_eq!(count("joystick/out_of_order"), 2);
    assert_eq!(count("joystick/echo_unknown"), 1);
    assert_eq!(count("joystick/stale"), 1);
    // Status lists them.
    let c = ctl.step(100.33, 0.0, &|| 100.33);
    assert_eq!(c.status.rejections.len(), r.len());
}

fn segment(a: [f64; 2], b: [f64; 2]) -> v1::Obstacle {
    v1::Obstacle {
        id: 1,
        shape: Some(v1::obstacle::Shape::Segment(v1::Segment {
            a: Some(v1::Vec2 { x: a[0], y: a[1] }),
            b: Some(v1::Vec2 { x: b[0], y: b[1] }),
            side: -1,
            margin: 0.01,
            ..Default::default()
        })),
    }
}

fn update(stamp: f64, seq: u64, obstacles: Vec<v1::Obstacle>) -> Vec<u8> {
    v1::ObstacleUpdate {
        header: header(stamp, seq, "tracker"),
        obstacles,
    }
    .encode_to_vec()
}

/// `ctl` refuses `bytes` on `stream` (received at 10 s) for `why`.
fn refuse(ctl: &mut Controller, stream: Stream, bytes: &[u8], why: &str) {
    assert_eq!(
        ctl.ingest(stream, bytes, 10.0),
        Verdict::Rejected {
            reason: format!("{}/{why}", stream.chunk())
        }
    )
}

/// A tracked edge (id 3) lying in the demo board's plane through board (0.1, 0.05), along the
/// robot's y axis (board −x1) for a unit `w`, moving at −0.1 m/s in base y.
fn tracked_edge(w: f64) -> v1::Obstacle {
    let centre = BoardFrame::demo().point([0.1, 0.05], 0.0);
    v1::Obstacle {
        id: 3,
        shape: Some(v1::obstacle::Shape::TrackedEdge(v1::TrackedEdge {
            pose: Some(v1::Pose {
                position: Some(v1::Vec3 {
                    x: centre.x,
                    y: centre.y,
                    z: centre.z,
                }),
                // Identity rotation: the edge runs along base x̂... rotated about z by 90°.
                orientation: Some(v1::Quaternion {
                    w,
                    x: 0.0,
                    y: 0.0,
                    z: w,
                }),
            }),
            length: 0.2,
            linear_velocity: Some(v1::Vec3 {
                x: 0.0,
                y: -0.1,
                z: 0.0,
            }),
            side: 1,
            margin: 0.01,
            ..Default::default()
        })),
    }
}

/// An encoded board pose at (0.7, 0, 0.2) with orientation `q` (w, x, y, z), ±0.2 × ±0.1 m.
fn board_pose(q: [f64; 4], seq: u64) -> Vec<u8> {
    v1::BoardPose {
        header: header(10.0 + seq as f64 * 0.01, seq, "tracker"),
        pose: Some(v1::Pose {
            position: Some(v1::Vec3 {
                x: 0.7,
                y: 0.0,
                z: 0.2,
            }),
            orientation: Some(v1::Quaternion {
                w: q[0],
                x: q[1],
                y: q[2],
                z: q[3],
            }),
        }),
        bounds: Some(v1::BoardBounds {
            min: Some(v1::Vec2 { x: -0.2, y: -0.1 }),
            max: Some(v1::Vec2 { x: 0.2, y: 0.1 }),
        }),
    }
    .encode_to_vec()
}

/// The accepted [`tracked_edge`] is the tracker's third edge, converted to the board: along x1
/// through (0.1, 0.05), 0.2 m long, moving at +0.1 m/s in x1, keeping to its left.
fn assert_tracked_edge_is_on_the_board(ctl: &Controller) {
    let (set, _) = ctl.tracker.obstacles.clone().unwrap();
    let edges: Vec<MovingEdge> = set
        .obstacles
        .iter()
        .filter_map(Obstacle::as_edge)
        .copied()
        .collect();
    assert_eq!(edges.len(), 3);
    let e = edges[2];
    // Base ŷ is board −e1: the edge runs along x1 through (0.1, 0.05), and the tracker's
    // −y velocity is +x1 on the board.
    let mid = [(e.a[0] + e.b[0]) / 2.0, (e.a[1] + e.b[1]) / 2.0];
    assert!(
        (mid[0] - 0.1).abs() < 1e-9 && (mid[1] - 0.05).abs() < 1e-9,
        "{e:?}"
    );
    assert!(((e.b[0] - e.a[0]).abs() - 0.2).abs() < 1e-9 && (e.b[1] - e.a[1]).abs() < 1e-9);
    assert!((e.velocity[0] - 0.1).abs() < 1e-9 && e.velocity[1].abs() < 1e-9);
    assert_eq!(e.side, control_core::constraints::Side::Left);
}

#[test]
fn obstacles_and_board_poses_are_validated_and_converted() {
    let cfg = ServiceConfig::default();
    let mut ctl = Controller::new(&cfg, 10.0).unwrap();
    refuse(
        &mut ctl,
        Stream::Obstacles,
        &update(10.0, 1, vec![segment([0.1, 0.0], [0.1, 0.0])]),
        "zero_length",
    );
    refuse(
        &mut ctl,
        Stream::Obstacles,
        &update(10.0, 1, vec![segment([f64::NAN, 0.0], [0.1, 0.0])]),
        "non_finite",
    );
    let mut two = vec![
        segment([0.0, 0.0], [0.1, 0.0]),
        segment([0.0, 0.0], [0.1, 0.0]),
    ];
    refuse(
        &mut ctl,
        Stream::Obstacles,
        &update(10.0, 1, two.clone()),
        "duplicate_id",
    );
    two[1].id = 2;
    refuse(
        &mut ctl,
        Stream::Obstacles,
        &update(10.0, 1, vec![tracked_edge(1.0)]),
        "non_unit_quaternion",
    );
    let half = std::f64::consts::FRAC_1_SQRT_2;
    two.push(tracked_edge(half));
    assert!(matches!(
        ctl.ingest(Stream::Obstacles, &update(10.0, 1, two), 10.0),
        Verdict::Accepted { .. }
    ));
    assert_tracked_edge_is_on_the_board(&ctl);

    // Board pose: a non-unit quaternion is refused; a good one moves the board frame.
    refuse(
        &mut ctl,
        Stream::BoardPose,
        &board_pose([1.0, 1.0, 0.0, 0.0], 1),
        "non_unit_quaternion",
    );
    assert!(matches!(
        ctl.ingest(
            Stream::BoardPose,
            &board_pose([0.5, 0.5, -0.5, -0.5], 1),
            10.0
        ),
        Verdict::Accepted { .. }
    ));
    assert!((ctl.board_frame().origin().x - 0.7).abs() < 1e-12);
    assert_eq!(ctl.environment().unwrap().board.unwrap().max, [0.2, 0.1]);
}

fn keep_out(vertices: &[[f64; 2]], margin: f64) -> v1::Obstacle {
    v1::Obstacle {
        id: 7,
        shape: Some(v1::obstacle::Shape::Polygon(v1::Polygon {
            vertices: vertices
                .iter()
                .map(|v| v1::Vec2 { x: v[0], y: v[1] })
                .collect(),
            velocity: None,
            margin,
        })),
    }
}

#[test]
fn a_keep_out_polygon_is_validated_and_the_plans_keep_out_of_it() {
    let cfg = ServiceConfig::default();
    let mut net = Net::new(&cfg, 0.0, 0.0, 0.0, 0.0);
    let t0 = net.t;
    let many: Vec<[f64; 2]> = (0..65)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 65.0;
            [0.1 * a.cos(), 0.1 * a.sin()]
        })
        .collect();
    let square = [[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]];
    for (k, (zone, margin, why)) in [
        (
            &[[0.0, 0.0], [0.1, 0.1], [0.1, 0.0], [0.0, 0.1]][..],
            0.01,
            "not_simple",
        ),
        (&[[0.0, 0.0], [0.1, 0.0]][..], 0.01, "too_few_vertices"),
        (&many[..], 0.01, "too_many_vertices"),
        (
            &[[0.0, 0.0], [f64::NAN, 0.0], [0.0, 0.1]][..],
            0.01,
            "non_finite",
        ),
        (&square[..], -0.01, "negative_margin"),
    ]
    .into_iter()
    .enumerate()
    {
        let bytes = update(t0, k as u64 + 1, vec![keep_out(zone, margin)]);
        assert_eq!(
            net.ctl.ingest(Stream::Obstacles, &bytes, t0),
            Verdict::Rejected {
                reason: format!("obstacles/{why}")
            }
        );
    }
    // A notched zone in the wave's way (this novice draws it towards −x), reported every cycle;
    // the plans bend around it.
    let notched = [
        [-0.14, -0.06],
        [-0.20, -0.06],
        [-0.20, 0.06],
        [-0.17, 0.0],
        [-0.14, 0.06],
    ];
    let run = plans_around(&notched);
    println!("notched zone: {run:?}");
    assert!(
        run.active > 100,
        "the zone was in the way in {} cycles",
        run.active
    );
    // The optimiser holds the rows on its grid; the plan's points lie between grid points,
    // where a path bending round a corner cuts it by a little (measured: 1.9 mm). Where it found
    // no admissible plan, the plan brakes along the previous one's path, which kept the zone's
    // margin, so the braking plans keep it too (before they did, 7 of 500 cycles published the
    // optimiser's best effort, the deepest 6.4 mm inside the zone).
    assert!(
        run.closest > 0.01 - 2.5e-3,
        "a plan came {} m from the zone",
        run.closest
    );
    // A best effort is published only when braking would violate more; none did here.
    assert!(run.best_effort.is_empty(), "{run:?}");
}

#[test]
fn keep_out_zones_in_the_way_are_never_entered() {
    // Zones in the wave operator's way that it runs into and gets round: two rectangles, a
    // notch and a U open towards the operator, a thin wall, and two triangles. Without the
    // braking, the optimiser's best efforts were published: 46 cycles at the notch (40 inside,
    // 17.3 mm deep), 56 at the U (all inside, 14.7 mm) and 60 at the wall (6 inside, 2.9 mm).
    let zones: [&[[f64; 2]]; 7] = [
        &[[-0.20, -0.06], [-0.14, -0.06], [-0.14, 0.06], [-0.20, 0.06]],
        &[[-0.20, -0.02], [-0.12, -0.02], [-0.12, 0.08], [-0.20, 0.08]],
        &[
            [-0.14, -0.06],
            [-0.20, -0.06],
            [-0.20, 0.06],
            [-0.14, 0.06],
            [-0.19, 0.0],
        ],
        &[
            [-0.14, -0.06],
            [-0.20, -0.06],
            [-0.20, 0.06],
            [-0.14, 0.06],
            [-0.14, 0.03],
            [-0.18, 0.03],
            [-0.18, -0.03],
            [-0.14, -0.03],
        ],
        &[[-0.16, -0.08], [-0.15, -0.08], [-0.15, 0.08], [-0.16, 0.08]],
        &[[-0.20, -0.06], [-0.12, 0.0], [-0.20, 0.06]],
        &[[-0.12, -0.06], [-0.20, 0.0], [-0.12, 0.06]],
    ];
    let runs: Vec<KeepOutRun> = zones.iter().map(|z| plans_around(z)).collect();
    for (zone, run) in zones.iter().zip(&runs) {
        println!("{zone:?}: {run:?}");
    }
    for run in &runs {
        assert!(run.active > 50, "{run:?}");
        assert!(run.closest > 0.01 - 2.5e-3, "{run:?}");
        assert!(run.best_effort.is_empty(), "{run:?}");
    }
    // Minimal intervention, retried from standing still when the operator's command leads its
    // SQP astray, finds an admissible plan in every cycle here. Without that retry the cycles
    // braked instead (22–31 at the notch, the U and the wall, up to 29 in a row); braking stays
    // the last resort (`mpc::tests::an_inadmissible_plan_gives_way_to_braking_…`), and a pause
    // must never become a trap.
    assert!(runs.iter().all(|r| r.braked_in_a_row <= 50), "{runs:?}");
}

/// What 500 cycles of the wave operator did beside a keep-out zone (margin 10 mm).
#[derive(Debug)]
struct KeepOutRun {
    /// Cycles with the zone's rows active.
    active: usize,
    /// The closest any plan but a best effort came to the zone (m, signed: inside < 0).
    closest: f64,
    /// Cycles that braked for want of an admissible plan, and the most in a row.
    braked: usize,
    braked_in_a_row: usize,
    /// The distances of the best efforts published (flagged `infeasible`).
    best_effort: Vec<f64>,
}

fn plans_around(zone: &[[f64; 2]]) -> KeepOutRun {
    let cfg = ServiceConfig::default();
    let mut net = Net::new(&cfg, 0.0, 0.0, 0.0, 0.0);
    let core = control_core::constraints::Polygon {
        margin: 0.01,
        ..control_core::constraints::Polygon::fixed(zone.to_vec())
    };
    let mut op = wave_operator();
    let mut run = KeepOutRun {
        active: 0,
        closest: f64::INFINITY,
        braked: 0,
        braked_in_a_row: 0,
        best_effort: Vec::new(),
    };
    let mut streak = 0;
    for k in 0..500 {
        let bytes = update(net.t, 10 + k, vec![keep_out(zone, 0.01)]);
        let verdict = net.ctl.ingest(Stream::Obstacles, &bytes, net.t);
        assert!(matches!(verdict, Verdict::Accepted { .. }), "{verdict:?}");
        let s = op.sample(k as f64 * DT).unwrap();
        let c = net.cycle(Some((s.h, true)));
        let nearest = c
            .plan
            .points
            .iter()
            .filter_map(|p| p.board)
            .map(|p| core.signed_distance([p.x, p.y], 0.0).0)
            .fold(f64::INFINITY, f64::min);
        let braked = c.status.hold_reason == "no admissible plan";
        run.braked += usize::from(braked);
        streak = if braked { streak + 1 } else { 0 };
        run.braked_in_a_row = run.braked_in_a_row.max(streak);
        if c.status.infeasible {
            run.best_effort.push(nearest);
        } else {
            run.closest = run.closest.min(nearest);
        }
        let polygon = c.status.constraints.iter().find(|a| a.kind == "polygon");
        run.active += usize::from(polygon.is_some_and(|a| a.active > 0));
    }
    run
}

#[test]
fn stale_tracker_data_holds_but_no_tracker_at_all_does_not() {
    let cfg = ServiceConfig::default();
    // No tracker: the configured board serves and the plan runs.
    let (mut net, mut op) = streaming(&cfg, 50);
    assert_eq!(
        net.ctl.environment().unwrap().board.unwrap(),
        cfg.board.bounds()
    );
    let t = net.t;
    let bytes = update(t, 1, vec![segment([-0.25, -0.2], [-0.25, 0.2])]);
    assert!(matches!(
        net.ctl.ingest(Stream::Obstacles, &bytes, t),
        Verdict::Accepted { .. }
    ));
    let mut last = None;
    for k in 50..100 {
        let s = op.sample(k as f64 * DT).unwrap();
        last = Some(net.cycle(Some((s.h, true))));
    }
    let c = last.unwrap();
    assert_eq!(mode(c.plan.mode), v1::Mode::Hold);
    assert_eq!(c.status.hold_reason, "obstacles stale");
}

#[test]
fn a_lead_longer_than_the_horizon_is_flagged() {
    // Samples 0.6 s old on arrival: the deadman timeout must allow for the link.
    let mut cfg = ServiceConfig::default();
    cfg.mpc.stale_after = 1.5;
    let mut net = Net::new(&cfg, 0.6, 0.5, 0.0, 0.0);
    let mut op = wave_operator();
    let mut c = None;
    for k in 0..200 {
        let s = op.sample(k as f64 * DT).unwrap();
        c = Some(net.cycle(Some((s.h, true))));
    }
    let c = c.unwrap();
    assert!(c.status.lead_s > 1.1, "{}", c.status.lead_s);
    assert!(c.status.lead_exceeds_horizon && c.plan.lead_exceeds_horizon);
}

#[test]
fn a_bridge_not_commanding_holds_the_service_and_its_return_restarts_from_the_measured_joints() {
    let cfg = ServiceConfig::default();
    let mut net = Net::new(&cfg, 0.01, 0.01, 0.0, 0.0);
    net.commanding = Some(true);
    let mut op = wave_operator();
    let mut k = 0;
    let mut drive = |net: &mut Net, n: usize| {
        (0..n)
            .map(|_| {
                let s = op.sample(k as f64 * DT).unwrap();
                k += 1;
                net.cycle(Some((s.h, true)))
            })
            .collect::<Vec<_>>()
    };
    let before = drive(&mut net, 300);
    assert_eq!(mode(before.last().unwrap().plan.mode), v1::Mode::Shared);
    // The bridge leaves command mode; the arm stops somewhere else than the service planned:
    // further along the last plan's path (a posture of the planner's, 0.2 s ahead).
    net.commanding = Some(false);
    let points = &before.last().unwrap().plan.points;
    net.q_measured = points[points.len().min(6) - 1].q.clone();
    let moved = net
        .q_measured
        .iter()
        .zip(&points[0].q)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(moved > 0.01, "{moved}");
    let held = drive(&mut net, 50);
    for c in &held[5..] {
        assert_eq!(mode(c.plan.mode), v1::Mode::Hold);
        assert_eq!(c.status.hold_reason, "robot not commanding");
    }
    // Back in command mode: the next plans start at the measured joints.
    net.commanding = Some(true);
    let after = drive(&mut net, 10);
    let first = &after[5].plan.points[0].q;
    let gap = first
        .iter()
        .zip(&net.q_measured)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        gap < 0.02,
        "the plan starts {gap} rad from the measured joints"
    );
    // Older bridges (no report) never hold the service.
    let mut net = Net::new(&cfg, 0.01, 0.01, 0.0, 0.0);
    let mut op = wave_operator();
    let plans: Vec<Cycle> = (0..300)
        .map(|k| net.cycle(Some((op.sample(k as f64 * DT).unwrap().h, true))))
        .collect();
    assert!(plans[250..]
        .iter()
        .all(|c| c.status.hold_reason != "robot not commanding"));
}

#[test]
fn a_bridge_that_starts_commanding_away_from_the_board_is_planned_for_from_the_preferred_posture() {
    // `robot-bridge --sim` starts its arm at a home posture away from the board: planning from
    // that posture's IK branch ran into "ik failed" within centimetres.
    let cfg = ServiceConfig::default();
    let mut net = Net::new(&cfg, 0.01, 0.01, 0.0, 0.0);
    net.commanding = Some(true);
    net.q_measured = robot_bridge::sim::SimConfig::default().initial_q.to_vec();
    let mut op = wave_operator();
    let cycles: Vec<Cycle> = (0..300)
        .map(|k| net.cycle(Some((op.sample(k as f64 * DT).unwrap().h, true))))
        .collect();
    let failed = cycles
        .iter()
        .filter(|c| c.status.hold_reason == "ik failed")
        .count();
    assert_eq!(failed, 0);
    assert_eq!(mode(cycles.last().unwrap().plan.mode), v1::Mode::Shared);
}

#[test]
fn refusals_from_outside_are_bounded_in_kinds_and_saturate() {
    // As a replayed recording may count them: any reasons, any counts.
    let cfg = ServiceConfig::default();
    let mut ctl = Controller::new(&cfg, 100.0).unwrap();
    ctl.count_rejection("joystick/queue_full", u64::MAX);
    ctl.count_rejection("joystick/queue_full", 2);
    for k in 0..1000 {
        ctl.count_rejection(&format!("made/up/{k}"), 1);
    }
    let r = ctl.rejections();
    assert_eq!(r.len(), MAX_REASONS + 1);
    assert_eq!(r["joystick/queue_full"], u64::MAX);
    assert_eq!(r[OTHER_REASONS], 1000 - (MAX_REASONS as u64 - 1));
}
