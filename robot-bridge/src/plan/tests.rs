use super::*;
use control_core::lwr::N_JOINTS;
use proto::v1::{Header, JointPoint};

pub(crate) fn plan(seq: u64, times: &[f64], q: impl Fn(f64) -> f64, offset: f64) -> JointPlan {
    JointPlan {
        header: Some(Header {
            stamp_s: times[0],
            seq,
            sender: "service".into(),
        }),
        points: times
            .iter()
            .map(|&t| JointPoint {
                t_s: t,
                q: vec![q(t); N_JOINTS],
                qd: vec![0.0; N_JOINTS],
                board: None,
            })
            .collect(),
        robot_clock_offset_s: offset,
        ..JointPlan::default()
    }
}

#[test]
fn executes_the_point_for_now_in_the_plan_clock() {
    let mut p = PlanPlayer::new(PlanConfig::default());
    // Service clock 100 s behind the robot clock.
    let msg = plan(1, &[0.0, 1.0, 2.0], |t| 0.1 * t, 100.0);
    p.offer(&msg, 100.5).unwrap();
    match p.demand(101.0) {
        Demand::Track { q, .. } => assert!((q[0] - 0.1).abs() < 1e-12),
        d => panic!("{d:?}"),
    }
    assert_eq!(p.demand(102.5), Demand::Stop, "past the end");
    let echo = p.echo().unwrap();
    assert_eq!((echo.origin_stamp_s, echo.received_s), (0.0, 100.5));
}

#[test]
fn a_future_plan_waits_for_its_first_knot() {
    let mut p = PlanPlayer::new(PlanConfig::default());
    p.offer(&plan(1, &[0.0, 10.0], |_| 0.1, 0.0), 0.0).unwrap();
    p.offer(&plan(2, &[2.0, 10.0], |_| 0.2, 0.0), 1.0).unwrap();
    assert!(matches!(p.demand(1.5), Demand::Track { q, .. } if q[0] == 0.1));
    assert!(matches!(p.demand(2.0), Demand::Track { q, .. } if q[0] == 0.2));
    assert!(p.pending().is_none());
}

#[test]
fn a_burst_of_waiting_plans_takes_over_in_turn_and_newer_plans_supersede_later_starts() {
    let mut p = PlanPlayer::new(PlanConfig::default());
    // A sender's stamps never go back, even where its plans start earlier.
    let stamped = |mut m: JointPlan, stamp: f64| {
        m.header.as_mut().unwrap().stamp_s = stamp;
        m
    };
    p.offer(&plan(1, &[0.0, 10.0], |_| 0.1, 0.0), 0.0).unwrap();
    // A stall delivers plans 2..=5 at once, starting at 1, 2, 3, 4.
    for k in 2..=5u64 {
        let start = (k - 1) as f64;
        p.offer(&plan(k, &[start, 10.0], |_| k as f64 * 0.1, 0.0), 0.5)
            .unwrap();
    }
    assert_eq!(p.pending_len(), 4);
    // The plan being played, by its joints (plan k holds k / 10).
    let q_at = |p: &mut PlanPlayer, t| match p.demand(t) {
        Demand::Track { q, .. } => (q[0] * 10.0).round() / 10.0,
        d => panic!("{d:?}"),
    };
    assert_eq!(q_at(&mut p, 0.9), 0.1);
    assert_eq!(q_at(&mut p, 1.0), 0.2);
    assert_eq!(q_at(&mut p, 2.5), 0.3);
    // Plan 6 starts at 3: plan 4 (start 3) and 5 (start 4) are superseded.
    p.offer(&stamped(plan(6, &[3.0, 10.0], |_| 0.6, 0.0), 4.5), 2.6)
        .unwrap();
    assert_eq!(p.pending_len(), 1);
    assert_eq!(q_at(&mut p, 3.0), 0.6);
    assert_eq!(q_at(&mut p, 5.0), 0.6);
    // A due plan ends every wait.
    p.offer(&plan(7, &[8.0, 10.0], |_| 0.7, 0.0), 5.0).unwrap();
    p.offer(&stamped(plan(8, &[4.0, 10.0], |_| 0.8, 0.0), 8.0), 5.0)
        .unwrap();
    assert_eq!(p.pending_len(), 0);
    assert_eq!(q_at(&mut p, 9.0), 0.8);
    // The wait is bounded.
    for k in 0..(MAX_PENDING as u64 + 10) {
        let start = 6.0 + k as f64 * 0.01;
        p.offer(
            &stamped(plan(9 + k, &[start, 10.0], |_| 0.0, 0.0), 8.0),
            5.5,
        )
        .unwrap();
    }
    assert_eq!(p.pending_len(), MAX_PENDING);
}

#[test]
fn refusals_are_counted_by_reason() {
    let mut p = PlanPlayer::new(PlanConfig::default());
    let ok = plan(5, &[0.0, 1.0], |_| 0.0, 0.0);
    p.offer(&ok, 0.0).unwrap();
    let mut cases: Vec<(JointPlan, PlanRejection)> = Vec::new();
    let mut m = ok.clone();
    m.header = None;
    cases.push((m, PlanRejection::Header));
    let mut m = plan(6, &[0.0, 1.0], |_| 0.0, 0.0);
    m.points.clear();
    cases.push((m, PlanRejection::Length));
    let mut m = plan(6, &[0.0, 1.0], |_| 0.0, 0.0);
    m.points[1].q.pop();
    cases.push((m, PlanRejection::WrongJointCount));
    let mut m = plan(6, &[0.0, 1.0], |_| 0.0, 0.0);
    m.points[1].qd[2] = f64::NAN;
    cases.push((m, PlanRejection::NonFinite));
    cases.push((
        plan(6, &[0.0, 1.0], |_| 0.0, f64::INFINITY),
        PlanRejection::NonFinite,
    ));
    cases.push((
        plan(6, &[1.0, 1.0], |_| 0.0, 0.0),
        PlanRejection::NotIncreasing,
    ));
    cases.push((
        plan(6, &[0.0, 1.0], |_| 3.5, 0.0),
        PlanRejection::OutOfLimits,
    ));
    cases.push((plan(6, &[-5.0, -1.0], |_| 0.0, 0.0), PlanRejection::Stale));
    cases.push((
        plan(6, &[9.0, 10.0], |_| 0.0, 0.0),
        PlanRejection::TooFarAhead,
    ));
    cases.push((
        plan(5, &[0.0, 1.0], |_| 0.0, 0.0),
        PlanRejection::OutOfOrder,
    ));
    for (m, why) in &cases {
        assert_eq!(p.offer(m, 0.0), Err(*why));
    }
    assert_eq!(
        p.offer_bytes(&[0xff, 0xff, 0xff], 0.0),
        Err(PlanRejection::Decode)
    );
    let c = p.counters();
    assert_eq!(c.accepted, 1);
    assert_eq!(c.total_rejected(), cases.len() as u64 + 1);
    assert_eq!(c.rejected(PlanRejection::NonFinite), 2);
    // The current plan survived every refusal.
    assert_eq!(p.current().unwrap().seq, 5);
}

#[test]
fn stale_plans_still_echo_and_restarted_senders_are_accepted() {
    let mut p = PlanPlayer::new(PlanConfig::default());
    assert_eq!(
        p.offer(&plan(3, &[-5.0, -1.0], |_| 0.0, 0.0), 0.0),
        Err(PlanRejection::Stale)
    );
    assert_eq!(p.echo().unwrap().origin_seq, 3);
    p.offer(&plan(10, &[0.0, 1.0], |_| 0.0, 0.0), 0.0).unwrap();
    // Restart: seq back to 1 but the stamp is 5 s later.
    p.offer(&plan(1, &[5.0, 6.0], |_| 0.0, 0.0), 5.0).unwrap();
    assert_eq!(p.current().unwrap().seq, 1);
    assert_eq!(p.echo().unwrap().origin_seq, 1);
}

#[test]
fn gaps_in_a_senders_seq_count_as_missing_plans() {
    let mut p = PlanPlayer::new(PlanConfig::default());
    p.offer(&plan(3, &[0.0, 1.0], |_| 0.0, 0.0), 0.0).unwrap();
    p.offer(&plan(4, &[0.1, 1.0], |_| 0.0, 0.0), 0.1).unwrap();
    // 5 and 6 never arrive; a refused plan still counts as received.
    p.offer(&plan(7, &[-5.0, -1.0], |_| 0.0, 0.0), 0.2)
        .unwrap_err();
    assert_eq!(p.counters().missing, 2);
    // A replay, and a restarted sender (seq back to 1), are no gap.
    p.offer(&plan(4, &[0.1, 1.0], |_| 0.0, 0.0), 0.3)
        .unwrap_err();
    p.offer(&plan(1, &[5.0, 6.0], |_| 0.0, 0.0), 5.0).unwrap();
    assert_eq!(p.counters().missing, 2);
}
