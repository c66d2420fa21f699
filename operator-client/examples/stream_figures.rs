//! Figures of the operator client, measured in release on loopback:
//! `cargo run --release -p operator-client --example stream_figures [SECONDS]`.
//!
//! Prints the script source's cost per sample, the live view's render time per frame, and,
//! for a 50 Hz script stream and a 100 Hz tracker running together over zenoh, the receive
//! intervals, the publish-to-receive latency (one clock) and the publication lateness.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use operator_client::script::{ScriptConfig, ScriptSource};
use operator_client::source::CommandSource;
use operator_client::stream::{stream_script, stream_tracker, TrackerOptions};
use operator_client::tracker::TrackerScene;
use operator_client::view::ViewModel;
use proto::keys::{RobotKeys, Stream};
use proto::net::{free_tcp_endpoint, now_s, NetConfig};
use proto::v1::{ControllerStatus, Header, JoystickSample, ObstacleUpdate, Vec2};
use proto::Message;
use ratatui::backend::TestBackend;
use ratatui::Terminal;
use tokio::sync::watch;

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn summary(name: &str, unit_scale: f64, unit: &str, v: &mut [f64]) {
    if v.is_empty() {
        println!("{name}: no data");
        return;
    }
    let p50 = percentile(v, 0.5) * unit_scale;
    let p99 = percentile(v, 0.99) * unit_scale;
    let max = percentile(v, 1.0) * unit_scale;
    println!(
        "{name}: n={} p50 {p50:.3} {unit}, p99 {p99:.3} {unit}, max {max:.3} {unit}",
        v.len()
    );
}

fn script_cost() {
    let mut source = ScriptSource::new(&ScriptConfig {
        duration_s: Some(600.0),
        ..ScriptConfig::default()
    })
    .unwrap();
    let start = Instant::now();
    let mut n = 0;
    let mut now = 0.0;
    while let Some(t) = source.next_due(now) {
        source.command_at(t).unwrap();
        now = t;
        n += 1;
    }
    let us = start.elapsed().as_secs_f64() * 1e6 / n as f64;
    println!("script source: {n} samples (600 s at 50 Hz), {us:.2} us per sample");
}

fn render_cost() {
    let mut vm = ViewModel::new("lwr", "op1");
    for k in 0..3000 {
        let t = k as f64 * 0.02;
        vm.on_status(
            &ControllerStatus {
                header: Some(Header {
                    stamp_s: t,
                    seq: k + 1,
                    sender: "service".into(),
                }),
                chosen_skill: "wave".into(),
                board_position: Some(Vec2 {
                    x: 0.25 * (0.1 * t).cos(),
                    y: 0.15 * (0.7 * t).sin(),
                }),
                ..Default::default()
            },
            t,
        );
    }
    vm.plan = (0..100)
        .map(|i| [0.002 * i as f64, 0.05 * (0.3 * i as f64).sin()])
        .collect();
    let mut terminal = Terminal::new(TestBackend::new(160, 48)).unwrap();
    let frames = 200;
    let start = Instant::now();
    for _ in 0..frames {
        terminal
            .draw(|f| operator_client::render::render(f, &vm, 60.0, true))
            .unwrap();
    }
    let ms = start.elapsed().as_secs_f64() * 1e3 / frames as f64;
    println!(
        "render: {ms:.3} ms per frame (160x48, trail {} points, plan 100)",
        vm.trail.len()
    );
}

async fn loopback(seconds: f64) {
    let endpoint = free_tcp_endpoint().unwrap();
    let service = zenoh::open(NetConfig::listening(&[&endpoint]).zenoh_config().unwrap())
        .await
        .unwrap();
    let client = zenoh::open(NetConfig::connecting(&[&endpoint]).zenoh_config().unwrap())
        .await
        .unwrap();
    let keys = RobotKeys::new("figures").unwrap();
    let joy_rx: Arc<Mutex<Vec<(f64, f64)>>> = Arc::default();
    let obs_rx: Arc<Mutex<Vec<(f64, f64)>>> = Arc::default();
    let (j, o) = (joy_rx.clone(), obs_rx.clone());
    let _s1 = service
        .declare_subscriber(keys.stream(Stream::Joystick))
        .callback(move |s| {
            let m = JoystickSample::decode(&*s.payload().to_bytes()).unwrap();
            j.lock().unwrap().push((now_s(), m.header.unwrap().stamp_s));
        })
        .await
        .unwrap();
    let _s2 = service
        .declare_subscriber(keys.stream(Stream::Obstacles))
        .callback(move |s| {
            let m = ObstacleUpdate::decode(&*s.payload().to_bytes()).unwrap();
            o.lock().unwrap().push((now_s(), m.header.unwrap().stamp_s));
        })
        .await
        .unwrap();
    let (_stop_tx, stop_rx) = watch::channel(false);
    let scene = TrackerScene::default();
    let tracker_options = TrackerOptions {
        duration_s: Some(seconds),
        wait_for_subscriber: Some(Duration::from_secs(5)),
        ..TrackerOptions::default()
    };
    let mut on_tick = |_: &ObstacleUpdate| {};
    let tracker = stream_tracker(
        &client,
        &keys,
        &scene,
        &tracker_options,
        stop_rx.clone(),
        &mut on_tick,
    );
    let script = (seconds, Duration::from_secs(5));
    let commands = stream_script(&client, &keys, "op1", script, stop_rx);
    let (t, c) = tokio::join!(tracker, commands);
    let (t, c) = (t.unwrap(), c.unwrap());
    tokio::time::sleep(Duration::from_millis(200)).await;
    println!(
        "loopback {seconds} s: joystick published {}, max lateness {:.2} ms; tracker ticks {}",
        c.published,
        1e3 * c.max_lateness_s,
        t.ticks
    );
    for (name, rx) in [("joystick 50 Hz", joy_rx), ("obstacles 100 Hz", obs_rx)] {
        let rx = rx.lock().unwrap().clone();
        let mut latency: Vec<f64> = rx.iter().map(|(r, s)| r - s).collect();
        let mut intervals: Vec<f64> = rx.windows(2).map(|w| w[1].0 - w[0].0).collect();
        println!("{name}: received {}", rx.len());
        summary("  stamp-to-receive", 1e3, "ms", &mut latency);
        summary("  receive interval", 1e3, "ms", &mut intervals);
    }
}

fn main() {
    let seconds: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10.0);
    script_cost();
    render_cost();
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
        .block_on(loopback(seconds));
}
