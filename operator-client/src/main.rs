//! `operator-client`: joystick, keyboard, simulated operators, replay and a stand-in tracker,
//! with a live terminal view (or `--headless` status lines). See `operator-client --help`.

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::Parser;
use control_core::constraints::Polygon;
use control_core::ik::BoardFrame;
#[cfg(feature = "joystick")]
use operator_client::joystick::{self, parse_axis, parse_button};
use operator_client::mapping::KeyboardStick;
#[cfg(feature = "joystick")]
use operator_client::mapping::{AxisBinding, StickMapping};
use operator_client::replay::{load_file, CsvRecorder, McapSelection, ReplaySource};
use operator_client::script::{ProfilePreset, ScriptConfig, ScriptSource};
#[cfg(feature = "joystick")]
use operator_client::source::SharedSource;
use operator_client::source::{CommandSource, KeyboardSource, RateSchedule};
use operator_client::stream::{
    monitor, open_session, stream_commands, stream_tracker, watch_refusals, ClientError,
    StreamOptions, StreamReport, TrackerOptions,
};
use operator_client::tracker::{EdgeReport, TrackerScene};
use operator_client::ui;
use operator_client::view::ViewModel;
use proto::keys::RobotKeys;
use proto::net::NetConfig;
use simulation::scenario::Scenario;
use tokio::sync::watch;

mod cli;

#[cfg(feature = "joystick")]
use cli::JoystickArgs;
use cli::{Cli, Command, Common, ObstacleArgs};

/// The keep-out zones of `--keep-out`.
fn keep_out_zones(a: &ObstacleArgs) -> Result<Vec<Polygon>, ClientError> {
    operator_client::tracker::keep_out_zones(&a.keep_out, a.keep_out_vertices, a.keep_out_margin)
        .map_err(fail)
}

fn duration(s: f64) -> Option<f64> {
    (s > 0.0).then_some(s)
}

fn fail(msg: impl std::fmt::Display) -> ClientError {
    ClientError(msg.to_string())
}

/// Stops on Ctrl-C (outside the live view, where the terminal is raw).
fn stop_on_ctrl_c(stop: watch::Sender<bool>) {
    tokio::spawn(async move {
        if tokio::signal::ctrl_c().await.is_ok() {
            let _ = stop.send(true);
        }
    });
}

#[cfg(feature = "joystick")]
fn mapping_of(a: &JoystickArgs) -> Result<StickMapping, ClientError> {
    let mapping = StickMapping {
        x: AxisBinding {
            index: parse_axis(&a.x_axis).map_err(fail)?,
            inverted: a.invert_x,
        },
        y: AxisBinding {
            index: parse_axis(&a.y_axis).map_err(fail)?,
            inverted: a.invert_y,
        },
        dead_band: a.dead_band,
        scale_mps: a.scale,
        deadman_button: parse_button(&a.deadman).map_err(fail)?,
    };
    mapping.validate().map_err(fail)?;
    Ok(mapping)
}

/// The view's task: the stream's exit, or the view's (Ok(true): the operator quit).
type ViewTask = tokio::task::JoinHandle<std::io::Result<bool>>;

/// The live terminal view (quitting it stops the stream) or, headless, status lines and a
/// stop on Ctrl-C; both run until `done`.
fn start_view(
    live: bool,
    view: Arc<Mutex<ViewModel>>,
    keyboard: Option<operator_client::source::SharedKeyboard>,
    done: Arc<AtomicBool>,
    stop_tx: watch::Sender<bool>,
) -> ViewTask {
    if live {
        tokio::task::spawn_blocking(move || {
            let quit = ui::run_terminal(view, keyboard, done);
            let _ = stop_tx.send(true);
            quit
        })
    } else {
        stop_on_ctrl_c(stop_tx);
        tokio::spawn(async move {
            ui::run_headless(view, done).await;
            Ok::<bool, std::io::Error>(true)
        })
    }
}

async fn join_view(task: ViewTask) -> Result<(), ClientError> {
    match task.await {
        Ok(Ok(_)) => Ok(()),
        Ok(Err(e)) => Err(fail(format!("terminal: {e}"))),
        Err(e) => Err(fail(format!("view task: {e}"))),
    }
}

/// The last status line and what was published.
fn print_summary(view: &Mutex<ViewModel>, report: &StreamReport) {
    if let Ok(vm) = view.lock() {
        println!("{}", vm.status_line(proto::net::now_s()));
    }
    println!(
        "published {} samples in {:.1} s ({} with a status echo), max lateness {:.1} ms",
        report.published,
        report.elapsed_s,
        report.echoed,
        1e3 * report.max_lateness_s
    );
    if let Some(note) = report.rate_note() {
        eprintln!("{note}");
    }
}

async fn run_operator(
    common: &Common,
    keys: RobotKeys,
    mut source: Box<dyn CommandSource>,
    keyboard: Option<operator_client::source::SharedKeyboard>,
) -> Result<(), ClientError> {
    let operator_id = common.id.clone().unwrap_or_else(|| "op1".into());
    let live = !common.headless;
    if live && !ui::terminal_available() {
        return Err(fail(
            "the live view needs a terminal: run with --headless for status lines",
        ));
    }
    let session = open_session(&net_config(common)).await?;
    let view = Arc::new(Mutex::new(ViewModel::new(keys.robot_id(), &operator_id)));
    let _monitor = monitor(&session, &keys, view.clone()).await?;
    let view_refused = view.clone();
    let _refusals = watch_refusals(&session, &keys, &operator_id, move |r| {
        if let Ok(mut vm) = view_refused.lock() {
            vm.on_refusal(r, proto::net::now_s());
        }
    })
    .await?;
    let (stop_tx, stop_rx) = watch::channel(false);
    let done = Arc::new(AtomicBool::new(false));
    let ui_task = start_view(live, view.clone(), keyboard, done.clone(), stop_tx.clone());
    let options = StreamOptions {
        operator_id,
        wait_for_subscriber: (common.wait_s > 0.0).then(|| Duration::from_secs_f64(common.wait_s)),
    };
    if options.wait_for_subscriber.is_some() && !live {
        eprintln!(
            "waiting for a subscriber of {}",
            keys.stream(proto::keys::Stream::Joystick)
        );
    }
    let view_in = view.clone();
    let recorder = Arc::new(Mutex::new(
        common
            .record_csv
            .as_deref()
            .map(CsvRecorder::create)
            .transpose()
            .map_err(fail)?,
    ));
    let recorder_in = recorder.clone();
    let mut on_sample = move |s: &proto::v1::JoystickSample, label: String| {
        if let Ok(mut vm) = view_in.lock() {
            vm.on_command(s, label);
        }
        if let Some(rec) = recorder_in.lock().ok().as_mut().and_then(|r| r.as_mut()) {
            rec.record(s);
        }
    };
    let result = stream_commands(
        &session,
        &keys,
        &options,
        source.as_mut(),
        stop_rx,
        &mut on_sample,
    )
    .await;
    done.store(true, Ordering::Relaxed);
    join_view(ui_task).await?;
    drop(stop_tx);
    let report = result?;
    if let Some(rec) = recorder.lock().ok().and_then(|mut r| r.take()) {
        rec.finish().map_err(fail)?;
    }
    print_summary(&view, &report);
    let _ = session.close().await;
    Ok(())
}

fn net_config(c: &Common) -> NetConfig {
    c.net.net_config()
}

async fn run_obstacle(
    common: &Common,
    keys: RobotKeys,
    a: &ObstacleArgs,
) -> Result<(), ClientError> {
    let scenario = Scenario {
        inset: a.inset,
        ..Scenario::default()
    };
    let frame = match (&a.board_position, &a.board_quaternion) {
        (None, None) => BoardFrame::demo(),
        (p, q) => {
            let demo = BoardFrame::demo();
            let o = demo.origin();
            let r = demo.rotation();
            let p = p.clone().unwrap_or_else(|| vec![o.x, o.y, o.z]);
            let q = q.clone().unwrap_or_else(|| vec![r.w, r.i, r.j, r.k]);
            BoardFrame::from_pose([p[0], p[1], p[2]], [q[0], q[1], q[2], q[3]])
                .map_err(|e| fail(format!("board pose: {e}")))?
        }
    };
    let scene = TrackerScene {
        bounds: scenario.board(),
        scenario,
        frame,
        edge: EdgeReport::parse(&a.edge).map_err(fail)?,
        keep_out: keep_out_zones(a)?,
    };
    let options = TrackerOptions {
        tracker_id: common.id.clone().unwrap_or_else(|| "tracker".into()),
        rate_hz: common.rate.unwrap_or(100.0),
        duration_s: duration(a.duration_s),
        wait_for_subscriber: None,
    };
    let session = open_session(&net_config(common)).await?;
    let (stop_tx, stop_rx) = watch::channel(false);
    stop_on_ctrl_c(stop_tx.clone());
    let mut last_print = proto::net::now_s();
    let mut ticks = 0u64;
    let mut on_tick = move |u: &proto::v1::ObstacleUpdate| {
        ticks += 1;
        let now = proto::net::now_s();
        if now - last_print >= 1.0 {
            last_print = now;
            let edge = u.obstacles.iter().find_map(|o| match &o.shape {
                Some(proto::v1::obstacle::Shape::Segment(s)) => {
                    Some((s.a.unwrap_or_default().x, s.velocity.unwrap_or_default().x))
                }
                _ => None,
            });
            match edge {
                Some((x, vx)) => {
                    println!("tracker {ticks} ticks, edge x={x:+.3} m vx={vx:+.3} m/s")
                }
                None => println!("tracker {ticks} ticks, {} obstacles", u.obstacles.len()),
            }
        }
    };
    let report = stream_tracker(&session, &keys, &scene, &options, stop_rx, &mut on_tick).await?;
    drop(stop_tx);
    println!(
        "published {} board poses and obstacle updates in {:.1} s",
        report.ticks, report.elapsed_s
    );
    let _ = session.close().await;
    Ok(())
}

async fn run(cli: Cli) -> Result<(), ClientError> {
    let common = &cli.common;
    let keys = RobotKeys::new(&common.robot).map_err(fail)?;
    let rate = common.rate.unwrap_or(50.0);
    match &cli.command {
        #[cfg(feature = "joystick")]
        Command::Joystick(a) => {
            let wait = Duration::from_secs_f64(a.device_wait_s.max(0.0));
            if a.list {
                let names = joystick::list_devices(wait).map_err(fail)?;
                if names.is_empty() {
                    return Err(fail("no joystick or gamepad found"));
                }
                for (i, n) in names.iter().enumerate() {
                    println!("{i}: {n}");
                }
                return Ok(());
            }
            let mapping = mapping_of(a)?;
            let device = joystick::open_device(a.device, mapping, wait).map_err(fail)?;
            let schedule = RateSchedule::new(rate, None).map_err(fail)?;
            let label = format!("joystick {}", device.name);
            let source = SharedSource::new(schedule, device.latest.clone(), label);
            let result = run_operator(common, keys, Box::new(source), None).await;
            drop(device);
            result
        }
        #[cfg(not(feature = "joystick"))]
        Command::Joystick(_) => Err(fail(
            "this operator-client was built without joystick support. Joysticks need the system \
             package libudev-dev (and pkg-config): `sudo apt-get install libudev-dev pkg-config`, \
             then `cargo build --release -p operator-client --features joystick`",
        )),
        Command::Keyboard(a) => {
            if common.headless {
                return Err(fail("keyboard control needs the live view (no --headless)"));
            }
            if !(a.step > 0.0 && a.max >= a.step && a.max <= 10.0) {
                return Err(fail("keyboard: need 0 < step <= max <= 10 m/s"));
            }
            let stick = Arc::new(Mutex::new(KeyboardStick::new(a.step, a.max)));
            let schedule = RateSchedule::new(rate, None).map_err(fail)?;
            let source = KeyboardSource::new(schedule, stick.clone());
            run_operator(common, keys, Box::new(source), Some(stick)).await
        }
        Command::Script(a) => {
            let config = ScriptConfig {
                skills: a.skills.clone(),
                switch_s: a.switch_s,
                profile: ProfilePreset::parse(&a.profile).map_err(fail)?,
                seed: a.seed,
                duration_s: duration(a.duration_s),
                rate_hz: rate,
                straight: a.straight,
            };
            let source = ScriptSource::new(&config).map_err(fail)?;
            run_operator(common, keys, Box::new(source), None).await
        }
        Command::Replay(a) => {
            let selection = McapSelection {
                robot: a.from_robot.clone(),
                sender: a.sender.clone(),
            };
            let samples = load_file(&a.file, &selection).map_err(fail)?;
            let source = ReplaySource::new(samples, a.file.display().to_string());
            run_operator(common, keys, Box::new(source), None).await
        }
        Command::Obstacle(a) => run_obstacle(common, keys, a).await,
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // zenoh's warnings would scribble over the live view: silent there unless RUST_LOG says.
    let default_filter = if cli.common.headless || matches!(cli.command, Command::Obstacle(_)) {
        "warn"
    } else {
        "off"
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| default_filter.into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
