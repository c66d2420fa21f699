use super::metrics::{recognised_at, settled_identification, Safety};
use super::*;
use crate::operator_model::NoviceProfile;
use control_core::constraints::Environment;
use control_core::error::CoreError;
use control_core::mpc::{Assist, Mode};
use control_core::optimize::PlanStatus;

/// Runs every session, without timing them.
pub(crate) fn run_all(sessions: &[SessionSpec]) -> Vec<SessionTrace> {
    sessions
        .iter()
        .map(|s| run_session(s, &mut ()).unwrap())
        .collect()
}

fn short_boundary() -> BoundaryExperiment {
    BoundaryExperiment {
        seeds: vec![1],
        skills: vec!["wave".into()],
        duration_s: 8.0,
        ..BoundaryExperiment::standard()
    }
}

#[test]
fn same_settings_and_seeds_give_the_same_traces_and_metrics() {
    let exp = short_boundary();
    let cfg = MeasureConfig::default();
    let once = || {
        let traces = run_all(&exp.sessions().unwrap());
        let metrics = exp.evaluate(&traces, &cfg).unwrap();
        (traces, metrics)
    };
    assert_eq!(once(), once());
}

#[test]
fn shared_control_keeps_the_board_and_the_pattern_where_direct_control_leaves_it() {
    let exp = short_boundary();
    let traces = run_all(&exp.sessions().unwrap());
    let m = exp.evaluate(&traces, &MeasureConfig::default()).unwrap();
    let (dc, mi, sc) = (
        m.mode("dc").unwrap(),
        m.mode("mi").unwrap(),
        m.mode("sc").unwrap(),
    );
    println!("{m:#?}");
    assert!(dc.safety.violating_cycles > 20, "{dc:?}");
    assert!(dc.safety.max_depth_m > 0.01, "{dc:?}");
    assert_eq!(mi.safety.violating_cycles, 0, "{mi:?}");
    assert_eq!(sc.safety.violating_cycles, 0, "{sc:?}");
    // Shared control keeps the pattern's amplitude; minimal intervention flattens it.
    let kept = |s: &ModeSummary| s.amplitude_kept_mean.unwrap();
    assert!(kept(sc) > 0.9, "{sc:?}");
    assert!(kept(sc) > kept(mi), "{sc:?} {mi:?}");
    // The boundary was in shared control's way, not only in the warm-up's.
    let sc_trace = &traces[2];
    assert_eq!(sc_trace.assist, Assist::Shared);
    assert!(
        sc_trace
            .cycles
            .iter()
            .filter(|c| c.mode == Mode::Shared && c.status == PlanStatus::Feasible)
            .count()
            > 20
    );
}

#[test]
fn the_switch_is_recognised_and_the_skills_identified() {
    let exp = SwitchExperiment {
        seeds: vec![3],
        duration_s: 10.0,
        switch_at_s: 5.0,
        ..SwitchExperiment::standard()
    };
    let traces = run_all(&exp.sessions());
    let m = exp.evaluate(&traces).unwrap();
    println!("{m:#?}");
    assert_eq!(m.recognised, 1);
    let run = &m.runs[0];
    // The commands switch after the operator's reaction lag.
    assert!((run.switch_s - 5.25).abs() < 1e-9, "{run:?}");
    let delay = run.delay_s.unwrap();
    assert!((0.0..1.5).contains(&delay), "{run:?}");
    assert!(m.accuracy > 0.9, "{m:?}");
}

#[test]
fn without_delays_the_robot_is_where_the_newest_plan_says() {
    let spec = SessionSpec::new(
        "free",
        crate::operator_model::OperatorScript::single(
            control_core::skill::builtin_skill("wave").unwrap(),
            5,
            NoviceProfile::novice(),
        ),
        Assist::Shared,
        World::Static(Environment::unconstrained()),
        3.0,
    );
    let trace = run_session(&spec, &mut ()).unwrap();
    assert_eq!(trace.cycles.len(), 151);
    assert!(trace.cycles.iter().all(|c| c.plan_error < 1e-12));
    assert!(trace.cycles.iter().all(|c| c.plan_jump < 1e-9));
    assert!(trace.cycles.iter().any(|c| c.mode == Mode::Shared));
    // The first cycle's plan starts where the operator starts.
    assert_eq!(trace.cycles[0].executed, spec.script.start);
}

/// Counts the bracketing calls of a session.
#[derive(Default)]
struct CountingClock {
    begun: usize,
    ended: usize,
}

impl StepClock for CountingClock {
    fn step_begins(&mut self) {
        assert_eq!(self.begun, self.ended);
        self.begun += 1;
    }
    fn step_ends(&mut self) {
        self.ended += 1;
    }
}

#[test]
fn delays_hold_the_robot_until_a_plan_arrives_and_compensation_keeps_it_on_time() {
    let sweep = LatencySweep {
        one_way_ms: vec![0.0, 100.0],
        seeds: vec![1],
        duration_s: 6.0,
        ..LatencySweep::standard()
    };
    let specs = sweep.sessions();
    assert_eq!(specs.len(), 4);
    let mut clock = CountingClock::default();
    let traces: Vec<SessionTrace> = specs
        .iter()
        .map(|s| run_session(s, &mut clock).unwrap())
        .collect();
    assert_eq!(clock.begun, 4 * 301);
    assert_eq!(clock.ended, clock.begun);
    // Without delay compensation changes nothing.
    assert_eq!(traces[0].cycles, traces[1].cycles);
    // A plan needs 100 ms to reach the robot (five cycles), and the first samples 100 ms to
    // reach the service.
    let delayed = &traces[2];
    assert!(delayed.cycles[..10]
        .iter()
        .all(|c| c.executed == specs[2].script.start));
    assert_eq!(delayed.cycles[0].mode, Mode::Hold);
    let m = sweep.evaluate(&traces).unwrap();
    println!("{m:#?}");
    let row = |ms: f64, c: bool| {
        m.rows
            .iter()
            .find(|r| r.one_way_ms == ms && r.compensated == c)
            .unwrap()
    };
    assert_eq!(row(0.0, true).plan_error_rms, 0.0);
    // Played from their start, the plans run 2 × 100 ms late: the robot trails the newest plan
    // more than when it runs on the plans' time axis, and the late plans cross the edge's margin
    // that the compensated ones keep.
    assert!(row(100.0, false).plan_error_rms > 1.5 * row(100.0, true).plan_error_rms);
    assert!(row(100.0, false).safety.violating_cycles > 0);
    assert_eq!(row(100.0, true).safety.violating_cycles, 0);
    // Either way plans follow each other without jumps: compensated ones take over from the
    // previous plan at the time they reach the robot (`MpcInput::commit_until`).
    assert!(row(100.0, false).max_plan_jump_m < 1e-9);
    assert!(row(100.0, true).max_plan_jump_m < 1e-9);
}

#[test]
fn the_user_study_pairs_the_modes_on_the_same_commands() {
    let study = UserStudy {
        participants: vec![Participant {
            seed: 7,
            profile: "novice".into(),
        }],
        skills: vec!["cycloid".into()],
        duration_s: 6.0,
        ..UserStudy::standard()
    };
    let specs = study.sessions().unwrap();
    assert_eq!(specs.len(), 2);
    let traces = run_all(&specs);
    let commands = |t: &SessionTrace| t.cycles.iter().map(|c| c.command).collect::<Vec<_>>();
    assert_eq!(commands(&traces[0]), commands(&traces[1]));
    // Direct control is direct from the first cycle: no warm-up in minimal intervention.
    assert!(traces[0]
        .cycles
        .iter()
        .all(|c| c.mode != Mode::MinimalIntervention));
    let m = study.evaluate(&traces, &MeasureConfig::default()).unwrap();
    println!("{m:#?}");
    assert_eq!(m.trials.len(), 2);
    assert_eq!(m.trials[0].fh, m.trials[1].fh);
    assert!(m.trials.iter().all(|t| t.fx.is_finite() && t.fx > 0.0));
    assert_eq!(m.group("cycloid", "sc").unwrap().n, 1);
    assert_eq!(m.paired[0].participants, 1);
}

fn record(t: f64, mode: Mode, chosen: Option<usize>, truth: usize) -> CycleRecord {
    CycleRecord {
        t,
        mode,
        status: PlanStatus::Unconstrained,
        chosen,
        truth: Some(truth),
        posterior: Vec::new(),
        command: [0.0; 2],
        intended_velocity: [0.0; 2],
        pausing: false,
        dc_position: [0.0; 2],
        intended_position: [0.0; 2],
        executed: [0.0; 2],
        executed_velocity: [0.0; 2],
        plan_error: 0.0,
        plan_jump: 0.0,
        violation: if t > 2.0 { 0.01 } else { 0.0 },
        edge_clearance: None,
        board_clearance: Some(0.1 - t),
        sqp_iterations: 0,
        qp_solves: 0,
        estimation_iterations: 0,
        detail: Default::default(),
    }
}

#[test]
fn recognition_waits_for_the_last_change_and_ignores_other_modes() {
    // Truth switches from skill 1 to 2 at t = 1; the controller flips back for two cycles,
    // then holds on; a hold at t = 3 interrupts shared control.
    let chosen = [1, 1, 2, 1, 1, 2, 2, 2, 2, 2];
    let mut cycles: Vec<CycleRecord> = chosen
        .iter()
        .enumerate()
        .map(|(k, &c)| {
            let t = 0.5 * k as f64;
            record(t, Mode::Shared, Some(c), if t < 1.0 { 1 } else { 2 })
        })
        .collect();
    cycles[6] = record(3.0, Mode::Hold, None, 2);
    let trace = SessionTrace {
        label: "synthetic".into(),
        assist: Assist::Shared,
        skills: vec!["line".into(), "wave".into(), "cycloid".into()],
        switch_times: vec![1.0],
        delays: Delays::NONE,
        cycles,
    };
    assert_eq!(recognised_at(&trace, 2, 1.0), Some(2.5));
    assert_eq!(recognised_at(&trace, 1, 1.0), None);
    // Settled (1 s after the switch and after each shared entry): t = 2.0 (wrong), 2.5 and,
    // after the entry at 3.5, 4.5.
    assert_eq!(settled_identification(&trace, 1.0), (2, 3));
    let s = Safety::of(&trace, 0.0);
    assert_eq!((s.violating_cycles, s.cycles), (5, 10));
    assert!((s.min_board_clearance_m.unwrap() - (0.1 - 4.5)).abs() < 1e-12);
    assert_eq!(Safety::of(&trace, 4.0).cycles, 2);
}

#[test]
fn bad_settings_are_errors() {
    let base = SwitchExperiment::standard().sessions().remove(0);
    let mut long_delay = base.clone();
    long_delay.delays = Delays::symmetric(1.5, true);
    assert!(matches!(
        run_session(&long_delay, &mut ()),
        Err(CoreError::OutOfRange { .. })
    ));
    let mut no_substeps = base.clone();
    no_substeps.robot_substeps = 0;
    assert!(matches!(
        run_session(&no_substeps, &mut ()),
        Err(CoreError::InvalidConfig(_))
    ));
    let mut negative = base.clone();
    negative.duration_s = -1.0;
    assert!(run_session(&negative, &mut ()).is_err());
    assert!(matches!(
        profile_named("casual"),
        Err(CoreError::Unknown { .. })
    ));
    assert!(script_from_centre("spiral", 1, NoviceProfile::clean(), [0.0; 2], 0.0).is_err());
    // Traces must match the sessions.
    assert!(SwitchExperiment::standard().evaluate(&[]).is_err());
}
