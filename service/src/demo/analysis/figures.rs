//! The demo's figures: the types of `metrics.json` and of the plotted series, the bridge's
//! counters, and the one-line summary.
//!
//! Contract: plain data, serialised with the field names as JSON keys; `BridgeFigures::of`
//! reads a bridge report without judging it.

use std::collections::BTreeMap;

use robot_bridge::fri::State;
use robot_bridge::node::NodeReport;
use robot_bridge::plan::PlanRejection;
use robot_bridge::sim::Transition;
use serde::Serialize;

/// The bridge's and the simulated controller's counters at the end of the run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct BridgeFigures {
    /// Plans the bridge accepted, refused (its validation) and dropped (inbox full).
    pub plans_accepted: u64,
    pub plans_rejected: u64,
    /// The refused plans by reason (`joint_plan/…`; only reasons that occurred).
    pub plans_rejected_by_reason: BTreeMap<String, u64>,
    pub plans_dropped: u64,
    /// FRI answers the bridge sent.
    pub answers: u64,
    pub answer_latency_mean_us: f64,
    pub answer_latency_max_us: f64,
    /// Datagrams the bridge's codec dropped.
    pub datagrams_dropped: u64,
    /// Controller cycles of the simulated LWR.
    pub sim_cycles: u64,
    pub sim_answers_in_time: u64,
    /// Answers that came after their cycle's deadline or reflected an older measurement.
    pub sim_answers_late: u64,
    /// Cycles without an answer in time (the controller's `miss_counter`).
    pub sim_answers_missed: u64,
    pub sim_answers_stray: u64,
    pub sim_datagrams_rejected: u64,
    /// Forced fallbacks of the controller to monitor mode, and each one's session time (s)
    /// and fault.
    pub fallbacks_to_monitor: u64,
    pub fallbacks: Vec<FallbackFigure>,
    /// FRI state and bridge activity after the bridge stopped.
    pub final_fri_state: String,
    pub final_activity: String,
    /// The bridge left command mode at the end (the controller reports monitor mode).
    pub left_command_mode: bool,
}

impl BridgeFigures {
    pub fn of(r: &NodeReport) -> Self {
        let s = &r.link.status;
        let mut f = Self {
            plans_accepted: s.plan_counters.accepted,
            plans_rejected: s.plan_counters.total_rejected(),
            plans_rejected_by_reason: PlanRejection::ALL
                .iter()
                .map(|&why| (why.reason().to_owned(), s.plan_counters.rejected(why)))
                .filter(|(_, n)| *n > 0)
                .collect(),
            plans_dropped: r.plans_dropped_full,
            answers: s.counters.answers,
            answer_latency_mean_us: 1e6 * r.link.latency.mean_s,
            answer_latency_max_us: 1e6 * r.link.latency.max_s,
            datagrams_dropped: s.counters.total_dropped(),
            final_fri_state: format!("{:?}", s.fri_state),
            final_activity: format!("{:?}", s.activity),
            left_command_mode: s.fri_state != State::Command,
            ..Self::default()
        };
        if let Some(sim) = &r.sim {
            let c = &sim.snapshot.counters;
            f.sim_cycles = sim.snapshot.cycles;
            f.sim_answers_in_time = c.in_time;
            f.sim_answers_late = c.late;
            f.sim_answers_missed = u64::from(sim.snapshot.stats.miss_counter);
            f.sim_answers_stray = c.stray;
            f.sim_datagrams_rejected = c.rejected;
            f.fallbacks_to_monitor = c.faults;
            let transitions = &sim.snapshot.transitions;
            f.fallbacks = transitions
                .iter()
                .enumerate()
                .filter_map(|(i, (wall, t))| match t {
                    Transition::Fallback(fault) => Some(FallbackFigure {
                        wall_s: *wall,
                        resumed_wall_s: transitions[i + 1..]
                            .iter()
                            .find(|(_, t)| *t == Transition::EnteredCommand)
                            .map(|(w, _)| *w),
                        fault: format!("{fault:?}"),
                        ..FallbackFigure::default()
                    }),
                    _ => None,
                })
                .collect();
        }
        f
    }
}

/// One forced fallback of the simulated controller to monitor mode.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FallbackFigure {
    /// Session time (s) of the fallback, and of the return to command mode.
    pub at_s: f64,
    pub resumed_at_s: Option<f64>,
    #[serde(skip)]
    pub wall_s: f64,
    #[serde(skip)]
    pub resumed_wall_s: Option<f64>,
    pub fault: String,
}

/// Facts of the run that are not in the recording.
#[derive(Clone, Debug)]
pub struct RunFacts {
    pub cycles: u64,
    pub overruns: u64,
    pub inputs_accepted: u64,
    pub recorded: u64,
    pub samples_sent: u64,
    pub stream_s: f64,
    pub tracker_ticks: u64,
    pub wall_s: f64,
    pub bridge: BridgeFigures,
}

/// Constraint outcome of the executed trajectory.
#[derive(Clone, Debug, Serialize)]
pub struct Violations {
    /// Service cycles in which a robot sample left the board or came closer to the edge than
    /// its margin (by more than `tolerance_m`), over the whole recording from the tracker's
    /// start.
    pub violating_cycles: usize,
    /// Cycles that had robot samples (from the tracker's start on).
    pub cycles_checked: usize,
    /// Robot samples checked, and those violating.
    pub samples: usize,
    pub violating_samples: usize,
    /// Robot samples taken outside command mode (fallbacks, start, stop).
    pub samples_not_commanding: usize,
    /// Of those, the cycles of the operator's session, and of these the ones outside every FRI
    /// fallback and its recovery (from the fallback to `recovery_s` after the return to
    /// command mode; during a fallback the controller holds the arm still and the edge moves
    /// over it): what the control system let through while the link worked.
    pub violating_cycles_session: usize,
    pub violating_cycles_outside_fallbacks: usize,
    /// Cycles after the operator stopped (the hold and the stop).
    pub violating_cycles_after_session: usize,
    pub recovery_s: f64,
    /// Deepest violation (m).
    pub max_depth_m: f64,
    /// Smallest signed distance to the moving edge (m; the margin not subtracted).
    pub min_edge_clearance_m: Option<f64>,
    /// The margin the robot must keep from the edge (m).
    pub edge_margin_m: f64,
    /// Smallest distance inside the board (m; negative: off it).
    pub min_board_clearance_m: Option<f64>,
    pub tolerance_m: f64,
    /// The same check on the direct-control path: operator samples that violate.
    pub direct_control_violating_samples: usize,
    pub direct_control_samples: usize,
}

/// A latency distribution (ms).
#[derive(Clone, Debug, Default, Serialize)]
pub struct LatencyFigures {
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    pub samples: usize,
}

/// Everything in `metrics.json`. Field names are the JSON keys.
#[derive(Clone, Debug, Serialize)]
pub struct DemoMetrics {
    /// Length of the operator's stream (s) and of the whole run (s).
    pub duration_s: f64,
    pub wall_s: f64,
    /// Service cycles, and cycles skipped because one ran over its period.
    pub cycles: u64,
    pub overruns: u64,
    pub plans_published: u64,
    /// Plans the bridge took from the network (accepted + refused by its validation).
    pub plans_received_by_bridge: u64,
    pub plans_accepted_by_bridge: u64,
    pub plans_rejected_by_bridge: u64,
    /// Plans dropped because the bridge's inbox was full.
    pub plans_dropped_by_bridge: u64,
    pub joystick_samples_sent: u64,
    pub tracker_ticks: u64,
    pub inputs_accepted: u64,
    /// Inputs the service refused, by reason, and in total.
    pub rejected_inputs: BTreeMap<String, u64>,
    pub rejected_inputs_total: u64,
    /// Share of the session's cycles per mode.
    pub mode_shares: BTreeMap<String, f64>,
    /// The scheduled wave → cycloid switch (session time, s), and whether it fell in the session.
    pub switch_at_s: Option<f64>,
    /// When the operator's commands switch (the switch plus the operator's reaction lag).
    pub switch_commands_at_s: Option<f64>,
    pub switch_recognised: bool,
    /// From when on every shared cycle chose the cycloid (session time, s).
    pub switch_recognised_at_s: Option<f64>,
    /// `switch_recognised_at_s − switch_at_s`.
    pub switch_delay_s: Option<f64>,
    /// Share of settled shared cycles whose chosen skill is the script's (module docs).
    pub ident_accuracy: Option<f64>,
    pub ident_cycles: usize,
    pub ident_settle_s: f64,
    /// The robot's path speed (FK of the measured joints) within each settled shared period
    /// of a patterned skill: its coefficient of variation, per skill (`mpc.velocity_profile`).
    pub path_speed_cv: Vec<PathSpeedCv>,
    pub violations: Violations,
    /// Whole service cycle (status stage times) over the session (µs).
    pub cycle_us_p50: f64,
    pub cycle_us_p99: f64,
    pub cycle_us_max: f64,
    /// Plan stamp → bridge receipt (from the bridge's plan echoes; one machine clock).
    pub plan_latency: LatencyFigures,
    /// The service's own one-way delay estimates at the end (`PeerLatency`, ms).
    pub robot_delay_ms: Option<f64>,
    pub operator_delay_ms: Option<f64>,
    pub bridge: BridgeFigures,
    /// The arm moved less than 1e-4 rad in every joint over the recording's last 0.25 s.
    pub robot_at_rest_at_end: bool,
    /// At rest, in hold, and out of command mode.
    pub robot_stopped_at_end: bool,
    pub final_mode: String,
    /// Messages the service recorded, and per channel as read back.
    pub recorded_messages: u64,
    pub channels: BTreeMap<String, u64>,
}

/// The curves of the figures.
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// Robot board points over the session.
    pub executed: Vec<[f64; 2]>,
    /// The direct-control path.
    pub direct: Vec<[f64; 2]>,
    /// Closest approach of the robot to the edge: tracker time and the robot's point.
    pub closest: Option<(f64, [f64; 2])>,
    /// Per skill, `(τ, probability)` of the shared cycles.
    pub posterior: Vec<(String, Vec<[f64; 2]>)>,
    /// `(τ, µs)` of the whole cycle, and `(τ of the plan, ms)` of plan → bridge latency.
    pub cycle_us: Vec<[f64; 2]>,
    pub plan_latency_ms: Vec<[f64; 2]>,
    /// `(τ, signed distance to the edge)` of the robot samples.
    pub edge_clearance: Vec<[f64; 2]>,
    pub session_end_s: f64,
}

/// The one-line summary.
pub fn summary_line(m: &DemoMetrics) -> String {
    let pct = |x: Option<f64>| x.map_or("-".to_owned(), |v| format!("{:.0} %", 100.0 * v));
    let switch = match (m.switch_at_s, m.switch_delay_s) {
        (None, _) => "no switch in the session".to_owned(),
        (Some(_), Some(d)) => format!("switch recognised {d:.2} s after it"),
        (Some(_), None) => "switch NOT recognised".to_owned(),
    };
    format!(
        "demo {:.1} s: {} cycles, {} plans published, {} received by the bridge; shared {}; {}; \
         identification {}; violating cycles: {} in the session, {} of them outside FRI fallbacks \
         ({} fallbacks to monitor), {} after it; min edge clearance {}; cycle p50 {:.2} ms p99 {:.2} ms; plan latency p50 {:.2} ms p99 {:.2} ms; {} inputs rejected; robot {}",
        m.duration_s,
        m.cycles,
        m.plans_published,
        m.plans_received_by_bridge,
        pct(m.mode_shares.get("shared").copied()),
        switch,
        pct(m.ident_accuracy),
        m.violations.violating_cycles_session,
        m.violations.violating_cycles_outside_fallbacks,
        m.bridge.fallbacks_to_monitor,
        m.violations.violating_cycles_after_session,
        m.violations
            .min_edge_clearance_m
            .map_or("-".to_owned(), |d| format!("{:.1} mm", 1e3 * d)),
        m.cycle_us_p50 / 1e3,
        m.cycle_us_p99 / 1e3,
        m.plan_latency.p50_ms,
        m.plan_latency.p99_ms,
        m.rejected_inputs_total,
        if m.robot_stopped_at_end {
            "stopped"
        } else {
            "NOT stopped"
        }
    )
}

/// Why the arm spent the session out of command mode, when the simulated controller's timing
/// is the reason and real-time scheduling was not asked for (`rt_priority`), from the bridge's
/// counters `b` and the session's `mode_shares`: a loaded machine delays the bridge's 2 ms FRI
/// answers, the controller refuses command mode (or falls back from it) and the service holds.
/// `None` when the timing was not at fault.
pub fn timing_hint(
    b: &BridgeFigures,
    mode_shares: &BTreeMap<String, f64>,
    rt_priority: Option<i32>,
) -> Option<String> {
    let late = b.sim_answers_late + b.sim_answers_missed;
    let never_commanded = mode_shares.keys().all(|k| k == "hold");
    if rt_priority.is_some() || late == 0 || (b.fallbacks_to_monitor == 0 && !never_commanded) {
        return None;
    }
    let what = if never_commanded {
        "never entered command mode".to_owned()
    } else {
        match b.fallbacks_to_monitor {
            1 => "fell back to monitor mode once".to_owned(),
            n => format!("fell back to monitor mode {n} times"),
        }
    };
    Some(format!(
        "note: the simulated controller {what}: {late} of its {} FRI answers came late or not \
         at all (a loaded machine); --rt-priority 20 (needs CAP_SYS_NICE or root) keeps them in \
         time",
        b.sim_cycles
    ))
}

/// The path speed's coefficient of variation within the settled periods of one skill.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PathSpeedCv {
    pub skill: String,
    pub p50: f64,
    pub p90: f64,
    pub periods: usize,
}
