//! Speed figures for the report, run by hand in release:
//! `cargo test --release -p robot-bridge --test figures -- --ignored --nocapture`.
//! Prints, asserts nothing about time.

use std::hint::black_box;
use std::time::Instant;

use robot_bridge::fri::*;
use robot_bridge::sim::*;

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
        let (mut total, mut worst) = (0.0f64, 0.0f64);
        let n = 3000;
        for k in 0..n {
            let d = demand(k);
            let start = Instant::now();
            black_box(f.step(black_box(&d)));
            let dt = start.elapsed().as_secs_f64();
            total += dt;
            worst = worst.max(dt);
        }
        println!(
            "safety step, {what}: mean {:.2} µs, max {:.1} µs",
            total / n as f64 * 1e6,
            worst * 1e6
        );
    }
}
