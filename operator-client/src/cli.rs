//! The command line of `operator-client`.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use proto::net::NetArgs;
use simulation::scenario::Scenario;

#[derive(Parser, Debug)]
#[command(
    name = "operator-client",
    version,
    about = "Operator client of the shared-control service"
)]
pub struct Cli {
    #[command(flatten)]
    pub common: Common,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Args, Debug)]
pub struct Common {
    /// Robot id (key chunk of every stream).
    #[arg(long, global = true, default_value = "lwr")]
    pub robot: String,
    #[command(flatten)]
    pub net: NetArgs,
    /// Node id: Header.sender and liveliness role (operator-<id>, or the tracker's id).
    #[arg(long, global = true)]
    pub id: Option<String>,
    /// Publication rate in Hz (default 50 for operators, 100 for the tracker).
    #[arg(long, global = true)]
    pub rate: Option<f64>,
    /// Print a status line per second instead of the live view.
    #[arg(long, global = true)]
    pub headless: bool,
    /// Also write every published operator sample to this CSV (t_s, vx, vy, deadman, buttons):
    /// a demonstration for `service skill learn`, or a session for `replay`.
    #[arg(long, global = true, value_name = "FILE.csv")]
    pub record_csv: Option<PathBuf>,
    /// Wait this long for the service to subscribe before streaming (0: do not wait).
    #[arg(long, global = true, default_value_t = 30.0)]
    pub wait_s: f64,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// A real gamepad or joystick (gilrs).
    Joystick(JoystickArgs),
    /// The keyboard as a stick (live view only).
    Keyboard(KeyboardArgs),
    /// A simulated operator (simulation::operator_model).
    Script(ScriptArgs),
    /// Replay recorded samples (.csv or the service's .mcap) with their original timing.
    Replay(ReplayArgs),
    /// A stand-in tracker: the board pose and the scenario's moving edge.
    Obstacle(ObstacleArgs),
}

#[derive(Args, Debug)]
#[cfg_attr(not(feature = "joystick"), allow(dead_code))]
pub struct JoystickArgs {
    /// List the connected devices and exit.
    #[arg(long)]
    pub list: bool,
    /// Which connected device (0 = first).
    #[arg(long, default_value_t = 0)]
    pub device: usize,
    /// Axis driving board x1: left-x, left-y, left-z, right-x, right-y, right-z, dpad-x, dpad-y or 0-7.
    #[arg(long, default_value = "left-x")]
    pub x_axis: String,
    /// Axis driving board x2.
    #[arg(long, default_value = "left-y")]
    pub y_axis: String,
    #[arg(long)]
    pub invert_x: bool,
    #[arg(long)]
    pub invert_y: bool,
    /// Dead band in raw units, [0, 1).
    #[arg(long, default_value_t = 0.05)]
    pub dead_band: f64,
    /// Board speed at full deflection (m/s).
    #[arg(long, default_value_t = 0.3)]
    pub scale: f64,
    /// Deadman button: south, east, north, west, c, z, lt, lt2, rt, rt2, select, start, mode,
    /// lthumb, rthumb, dpad-*, 0-18, or none (always enabled).
    #[arg(long, default_value = "south")]
    pub deadman: String,
    /// How long to wait for a device to appear (s).
    #[arg(long, default_value_t = 1.0)]
    pub device_wait_s: f64,
}

#[derive(Args, Debug)]
pub struct KeyboardArgs {
    /// Velocity step per key press (m/s).
    #[arg(long, default_value_t = 0.02)]
    pub step: f64,
    /// Largest speed per axis (m/s).
    #[arg(long, default_value_t = 0.2)]
    pub max: f64,
}

#[derive(Args, Debug)]
pub struct ScriptArgs {
    /// Skills meant in turn, comma separated: line, wave, cycloid, or the demonstration
    /// patterns figure8 and zigzag.
    #[arg(long, default_value = "wave,cycloid", value_delimiter = ',')]
    pub skills: Vec<String>,
    /// Time between skill switches (s).
    #[arg(long, default_value_t = simulation::operator_model::DEFAULT_SWITCH_S)]
    pub switch_s: f64,
    /// Operator profile: clean, expert, novice, poor.
    #[arg(long, default_value = "novice")]
    pub profile: String,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Session length (s); 0 runs until stopped.
    #[arg(long, default_value_t = 40.0)]
    pub duration_s: f64,
    /// Follow a straight line instead of keeping to the board: a demonstration to record
    /// (`--record-csv`) for `service skill learn`.
    #[arg(long)]
    pub straight: bool,
}

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// A .csv (columns t_s, vx, vy[, deadman, buttons, axis0..]) or a service .mcap recording.
    pub file: PathBuf,
    /// MCAP: robot id of the recorded joystick channel (if the file has several).
    #[arg(long)]
    pub from_robot: Option<String>,
    /// MCAP: the recorded operator (if the file has several).
    #[arg(long)]
    pub sender: Option<String>,
}

#[derive(Args, Debug)]
pub struct ObstacleArgs {
    /// How the edge is reported: segment (board coordinates), tracked (3-D pose), both, none.
    #[arg(long, default_value = "segment")]
    pub edge: String,
    /// Board position in the robot base frame x,y,z (m); default the demo board.
    #[arg(long, value_delimiter = ',', num_args = 3)]
    pub board_position: Option<Vec<f64>>,
    /// Board orientation w,x,y,z; default the demo board.
    #[arg(long, value_delimiter = ',', num_args = 4)]
    pub board_quaternion: Option<Vec<f64>>,
    /// Usable board inset from the demo board's edges (m).
    #[arg(long, default_value_t = Scenario::default().inset)]
    pub inset: f64,
    /// A keep-out zone on the board: a polygon's vertices x1,y1,x2,y2,... in board
    /// coordinates (m), at least three; repeatable. Sent with a margin of --keep-out-margin.
    #[arg(long, value_delimiter = ',', value_name = "X1,Y1,X2,Y2,...")]
    pub keep_out: Vec<f64>,
    /// How many numbers each --keep-out has (2 per vertex); default all of them, one zone.
    #[arg(long)]
    pub keep_out_vertices: Option<usize>,
    /// The distance the robot keeps from the keep-out zones (m).
    #[arg(long, default_value_t = 0.01)]
    pub keep_out_margin: f64,
    /// Run time (s); 0 runs until stopped.
    #[arg(long, default_value_t = 0.0)]
    pub duration_s: f64,
}
