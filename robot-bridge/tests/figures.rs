//! Speed figures for the report, run by hand in release:
//! `cargo test --release -p robot-bridge --test figures -- --ignored --nocapture`.
//! Prints, asserts nothing about time.

use std::hint::black_box;
use std::time::Instant;

use robot_bridge::fri::*;
use robot_bridge::sim::*;

/// Mean and worst time (µs) of `f(k)` for `k` in `0..n`, each call timed alone.
fn mean_and_worst_us(n: usize, mut f: impl FnMut(usize)) -> (f64, f64) {
    let (mut total, mut worst) = (0.0f64, 0.0f64);
    for k in 0..n {
        let start = Instant::now();
        f(k);
        let dt = start.elapsed().as_secs_f64();
        total += dt;
        worst = worst.max(dt);
    }
    (total / n as f64 * 1e6, worst * 1e6)
}

fn per_call(n: u32, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    for _ in 0..n {
        f();
    }
    start.elapsed().as_secs_f64() / f64::from(n)
}

#[test]
#[ignore = "timing figures, run by hand in release"]
fn figures() {
    let mut sim = SimController::new(SimConfig::default()).unwrap();
    let first = sim.cycle(0.0, &[]).unwrap();
    let m = first.measurement;
    let bytes = first.datagram;
    let (c, _) = build_reply(&m, &RemoteState::default(), &ReplyIntent::default());
    let cbytes = encode_command(&c);
    let n = 1_000_000;
    let dm = per_call(n, || {
        black_box(decode_measurement(black_box(&bytes)).unwrap());
    });
    let em = per_call(n, || {
        black_box(encode_measurement(black_box(&m)));
    });
    let dc = per_call(n, || {
        black_box(decode_command(black_box(&cbytes)).unwrap());
    });
    let ec = per_call(n, || {
        black_box(encode_command(black_box(&c)));
    });
    let br = per_call(n, || {
        black_box(build_reply(
            black_box(&m),
            &RemoteState::default(),
            &ReplyIntent::default(),
        ));
    });
    // A full simulated cycle in command mode, answered through the codec.
    let mut remote = RemoteState::default();
    let mut last = first;
    let intent = ReplyIntent {
        request_command_mode: true,
        ..ReplyIntent::default()
    };
    let cycles = 200_000u32;
    let start = Instant::now();
    for k in 1..=cycles {
        let now = f64::from(k) * 0.002;
        let (reply, next) = build_reply(&last.measurement, &remote, &intent);
        remote = next;
        let answer = encode_command(&reply);
        last = sim
            .cycle(
                now,
                &[Answer {
                    bytes: &answer,
                    arrival: now - 0.0017,
                }],
            )
            .unwrap();
    }
    let sc = start.elapsed().as_secs_f64() / f64::from(cycles);
    assert_eq!(sim.state(), State::Command);
    println!("decode_measurement {:.0} ns", dm * 1e9);
    println!("encode_measurement {:.0} ns", em * 1e9);
    println!("decode_command     {:.0} ns", dc * 1e9);
    println!("encode_command     {:.0} ns", ec * 1e9);
    println!("build_reply        {:.0} ns", br * 1e9);
    println!(
        "sim cycle (reply + encode + cycle + decode inside) {:.2} µs",
        sc * 1e6
    );
}

/// The safety filter's step (7 joints): tracking a smooth plan, joining a far target, and
/// braking at the position bound (where the braking test bisects): mean and worst per call.
#[test]
#[ignore = "timing figures, run by hand in release"]
fn safety_filter_figures() {
    use robot_bridge::safety::{Demand, SafetyConfig, SafetyFilter};
    type Case = (&'static str, fn(usize) -> Demand);
    let cases: [Case; 3] = [
        ("tracking a sine", |k| {
            let t = k as f64 * 0.002;
            Demand::Track {
                q: [0.3 * (1.5 * t).sin(); 7],
                qd: [0.45 * (1.5 * t).cos(); 7],
            }
        }),
        ("joining a target 1 rad away", |_| Demand::Track {
            q: [1.0; 7],
            qd: [0.0; 7],
        }),
        ("running into the position bound", |k| Demand::Track {
            q: [3.0 * k as f64 * 0.002; 7],
            qd: [3.0; 7],
        }),
    ];
    for (what, demand) in cases {
        let mut f = SafetyFilter::new(SafetyConfig::default(), [0.0; 7]).unwrap();
        let demands: Vec<Demand> = (0..3000).map(demand).collect();
        let (mean, worst) = mean_and_worst_us(demands.len(), |k| {
            black_box(f.step(black_box(&demands[k])));
        });
        println!("safety step, {what}: mean {mean:.2} µs, max {worst:.1} µs");
    }
}

/// Taking one plan at the player, the FRI thread's work per plan between two answers: a signed
/// 1 s plan of 26 knots (the service's default horizon and knot spacing), checked, decoded,
/// validated and installed; mean and worst per plan (`link::MAX_PLANS_PER_CYCLE` bounds how
/// many one cycle takes). Then the bridge node's split of the same work: the plan gate in the
/// zenoh callback, and the FRI thread's share of a plan the gate verified.
#[test]
#[ignore = "timing figures, run by hand in release"]
fn plan_offer_figures() {
    use proto::signing::{PlanSigner, PlanVerifier};
    use proto::v1::{Header, JointPlan, JointPoint, Vec2};
    use proto::Message;
    use robot_bridge::plan::{Inbound, PlanConfig, PlanGate, PlanPlayer};
    let (signer, _) = PlanSigner::generate().unwrap();
    let plan = |seq: u64, stamp: f64| {
        JointPlan {
            header: Some(Header {
                stamp_s: stamp,
                seq,
                sender: "service".into(),
            }),
            points: (0..26)
                .map(|k| JointPoint {
                    t_s: stamp + 0.04 * k as f64,
                    q: vec![0.1 + 1e-3 * k as f64; 7],
                    qd: vec![0.025; 7],
                    board: Some(Vec2 { x: 0.1, y: 0.2 }),
                })
                .collect(),
            ..JointPlan::default()
        }
        .encode_to_vec()
    };
    for (what, signed) in [("signed", true), ("unsigned", false)] {
        let mut p = if signed {
            PlanPlayer::with_verifier(
                PlanConfig::default(),
                PlanVerifier::new(vec![signer.public_key()], "lwr"),
            )
        } else {
            PlanPlayer::new(PlanConfig::default())
        };
        let n = 2000u64;
        let plans: Vec<Vec<u8>> = (1..=n)
            .map(|k| {
                let bytes = plan(k, 1000.0 + 0.02 * k as f64);
                if signed {
                    signer.sign("lwr", bytes)
                } else {
                    bytes
                }
            })
            .collect();
        let (mean, worst) = mean_and_worst_us(plans.len(), |k| {
            let t = 1000.0 + 0.02 * (k + 1) as f64;
            black_box(p.offer_bytes(black_box(&plans[k]), t)).unwrap();
        });
        println!("plan offer, {what}: mean {mean:.1} µs, max {worst:.1} µs");
    }
    // The bridge node's split: the plan gate verifies in the zenoh callback, and the FRI
    // thread takes the verified plan without verifying it again.
    let verifier = PlanVerifier::new(vec![signer.public_key()], "lwr");
    let mut gate = PlanGate::new(&PlanConfig::default(), verifier.clone());
    let mut p = PlanPlayer::with_verifier(PlanConfig::default(), verifier);
    let signed: Vec<Vec<u8>> = (1..=2000u64)
        .map(|k| signer.sign("lwr", plan(k, 1000.0 + 0.02 * k as f64)))
        .collect();
    let mut admitted = Vec::with_capacity(signed.len());
    let (mean, worst) = mean_and_worst_us(signed.len(), |k| {
        let t = 1000.0 + 0.02 * (k + 1) as f64;
        admitted.push(Inbound::Verified(
            gate.admit(black_box(&signed[k]), t).unwrap(),
        ));
    });
    println!("plan gate (zenoh callback): mean {mean:.1} µs, max {worst:.1} µs");
    let (mean, worst) = mean_and_worst_us(admitted.len(), |k| {
        let t = 1000.0 + 0.02 * (k + 1) as f64;
        black_box(p.offer_inbound(black_box(&admitted[k]), t)).unwrap();
    });
    println!("plan offer, verified by the gate: mean {mean:.1} µs, max {worst:.1} µs");
}
