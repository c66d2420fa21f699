//! Signed plans at the bridge's player: only plans signed for this robot by a trusted key are
//! executed; forged ones change no bookkeeping; replays of genuine ones are refused.

use proto::signing::{PlanSigner, PlanVerifier};
use proto::v1::{Header, JointPlan, JointPoint};
use proto::Message;
use robot_bridge::plan::{
    Inbound, PlanConfig, PlanGate, PlanPlayer, PlanRejection, FAR_BURST, FAR_RATE_HZ, NEAR_SEQS,
};

const ROBOT: &str = "lwr";

/// A plan from `sender` stamped `stamp`, with knots over [stamp, stamp + 1] s.
fn plan(sender: &str, seq: u64, stamp: f64, q0: f64) -> Vec<u8> {
    JointPlan {
        header: Some(Header {
            stamp_s: stamp,
            seq,
            sender: sender.into(),
        }),
        points: (0..5)
            .map(|k| JointPoint {
                t_s: stamp + 0.25 * k as f64,
                q: vec![q0; 7],
                qd: vec![0.0; 7],
                board: None,
            })
            .collect(),
        ..JointPlan::default()
    }
    .encode_to_vec()
}

fn trusting(signer: &PlanSigner) -> PlanVerifier {
    PlanVerifier::new(vec![signer.public_key()], ROBOT)
}

fn player(signer: &PlanSigner) -> PlanPlayer {
    PlanPlayer::with_verifier(PlanConfig::default(), trusting(signer))
}

fn gate(signer: &PlanSigner) -> PlanGate {
    PlanGate::new(&PlanConfig::default(), trusting(signer))
}

#[test]
fn forged_plans_are_refused_before_any_bookkeeping() {
    let (service, _) = PlanSigner::generate().unwrap();
    let (attacker, _) = PlanSigner::generate().unwrap();
    let mut p = player(&service);
    assert!(p.verifies());
    let t = 1000.0;
    p.offer_bytes(&service.sign(ROBOT, plan("service", 1, t, 0.1)), t)
        .unwrap();
    let echo = p.echo();
    // Claims to be the service, far ahead in seq and stamp: unsigned, signed by another key,
    // signed for another robot, a genuine signature on altered bytes.
    let forged = [
        plan("service", 1_000_000, t + 0.01, 1.0),
        attacker.sign(ROBOT, plan("service", 1_000_000, t + 0.01, 1.0)),
        service.sign("other-robot", plan("service", 1_000_000, t + 0.01, 1.0)),
        {
            let mut b = service.sign(ROBOT, plan("service", 2, t + 0.01, 0.1));
            b[20] ^= 0x40;
            b
        },
    ];
    for bytes in &forged {
        assert_eq!(
            p.offer_bytes(bytes, t + 0.01),
            Err(PlanRejection::Signature)
        );
    }
    assert_eq!(p.counters().rejected(PlanRejection::Signature), 4);
    assert_eq!(p.echo(), echo, "a forged plan is not echoed");
    // The genuine service's next plan is accepted: the forged seq moved nothing.
    p.offer_bytes(
        &service.sign(ROBOT, plan("service", 2, t + 0.02, 0.1)),
        t + 0.02,
    )
    .unwrap();
    assert_eq!(p.counters().accepted, 2);
    assert_eq!(p.current().unwrap().seq, 2);
    // A decoded plan cannot be verified, so it is refused.
    let decoded = JointPlan::decode(&plan("service", 3, t + 0.03, 0.1)[..]).unwrap();
    assert_eq!(p.offer(&decoded, t + 0.03), Err(PlanRejection::Signature));
}

#[test]
fn replays_of_genuine_plans_are_refused() {
    let (service, _) = PlanSigner::generate().unwrap();
    let mut p = player(&service);
    let t = 2000.0;
    let first = service.sign(ROBOT, plan("service", 1, t, 0.1));
    let second = service.sign(ROBOT, plan("service", 2, t + 0.02, 0.1));
    p.offer_bytes(&first, t).unwrap();
    p.offer_bytes(&second, t + 0.02).unwrap();
    assert_eq!(
        p.offer_bytes(&second, t + 0.03),
        Err(PlanRejection::OutOfOrder)
    );
    assert_eq!(
        p.offer_bytes(&first, t + 0.03),
        Err(PlanRejection::OutOfOrder)
    );
    // The service restarts (seq from 1, stamps later than the restart gap): accepted.
    let restarted = service.sign(ROBOT, plan("service", 1, t + 5.0, 0.1));
    p.offer_bytes(&restarted, t + 5.0).unwrap();
    // A plan captured before the restart has a higher seq but an older stamp: refused, even
    // where it has not ended yet in robot time.
    let captured = service.sign(ROBOT, plan("service", 50, t + 4.5, 0.1));
    assert_eq!(
        p.offer_bytes(&captured, t + 5.01),
        Err(PlanRejection::OutOfOrder)
    );
    assert_eq!(p.current().unwrap().seq, 1);
    assert_eq!(
        PlanRejection::Signature.reason(),
        "joint_plan/signature",
        "the stable name"
    );
}

/// The longest plan the player takes, every field filled and every name long: `max_points`
/// knots from `stamp`, 1 ms apart.
fn longest_plan(cfg: &PlanConfig, stamp: f64) -> JointPlan {
    let echo = Some(proto::v1::ClockEcho {
        origin_stamp_s: stamp - 0.01,
        received_s: stamp - 0.005,
        origin_seq: u64::MAX,
    });
    JointPlan {
        header: Some(Header {
            stamp_s: stamp,
            seq: 1,
            sender: "s".repeat(256),
        }),
        mode: proto::v1::Mode::Shared as i32,
        points: (0..cfg.max_points)
            .map(|k| JointPoint {
                t_s: stamp + 1e-3 * k as f64,
                q: vec![0.1; 7],
                qd: vec![-0.2; 7],
                board: Some(proto::v1::Vec2 { x: 0.1, y: -0.1 }),
            })
            .collect(),
        robot_clock_offset_s: 1e-3,
        skill: "k".repeat(256),
        lead_exceeds_horizon: true,
        joint_state_echo: echo,
        operator_echo: echo,
        signature: Vec::new(),
    }
}

#[test]
fn a_payload_longer_than_any_plan_is_refused_on_its_length_alone() {
    let cfg = PlanConfig::default();
    let (service, _) = PlanSigner::generate().unwrap();
    let mut p = player(&service);
    let t = 1000.0;
    // The longest genuine plan fits the bound, signed, and is accepted.
    let longest = service.sign(ROBOT, longest_plan(&cfg, t).encode_to_vec());
    assert!(
        longest.len() <= cfg.max_bytes(),
        "{} > {}",
        longest.len(),
        cfg.max_bytes()
    );
    p.offer_bytes(&longest, t).unwrap();
    let echo = p.echo();
    // One byte longer than the bound: refused as too long, not as a bad signature (it is not
    // hashed), and nothing else changes; so also a genuinely signed one.
    let mut forged = service.sign(ROBOT, plan("service", 2, t + 0.01, 0.1));
    forged.resize(cfg.max_bytes() + 1, 0);
    let mut signed_long = longest_plan(&cfg, t + 0.01);
    signed_long.header.as_mut().unwrap().seq = 2;
    signed_long
        .points
        .push(signed_long.points.last().unwrap().clone());
    signed_long.skill = "k".repeat(cfg.max_bytes());
    let signed_long = service.sign(ROBOT, signed_long.encode_to_vec());
    for bytes in [forged, signed_long] {
        assert_eq!(p.offer_bytes(&bytes, t), Err(PlanRejection::Length));
    }
    assert_eq!(p.counters().rejected(PlanRejection::Length), 2);
    assert_eq!(p.counters().rejected(PlanRejection::Signature), 0);
    assert_eq!(p.counters().accepted, 1);
    assert_eq!(p.echo(), echo);
}

#[test]
fn the_gate_refuses_junk_and_replays_unverified_and_forgeries_move_nothing() {
    let [service, attacker] = [(); 2].map(|_| PlanSigner::generate().unwrap().0);
    let mut g = gate(&service);
    let t = 3000.0;
    let first = service.sign(ROBOT, plan("service", 1, t, 0.1));
    let verified = g.admit(&first, t).unwrap();
    assert_eq!(verified.bytes(), &first[..]);
    assert_eq!(g.verifications(), 1);

    // Junk ending in a trailer's shape, a plan without a header, a non-finite stamp, the
    // genuine plan again, an unsigned one: all refused without a verification.
    let mut junk = vec![0x07; 200];
    junk.extend_from_slice(&first[first.len() - 66..]);
    let headerless = service.sign(ROBOT, JointPlan::default().encode_to_vec());
    let nan = service.sign(ROBOT, plan("service", 2, f64::NAN, 0.1));
    let cases = [
        (&junk, PlanRejection::Decode),
        (&headerless, PlanRejection::Header),
        (&nan, PlanRejection::Header),
        (&first, PlanRejection::OutOfOrder),
        (&plan("service", 9, t + 0.1, 0.1), PlanRejection::Signature),
    ];
    for (bytes, why) in cases {
        assert_eq!(g.admit(bytes, t), Err(why));
    }
    assert_eq!(
        g.verifications(),
        1,
        "none of them was worth a verification"
    );

    // Forgeries far ahead in seq and stamp cost a verification each, and move nothing: the
    // genuine plan that follows them is admitted, and so is a restarted service.
    for seq in [2, 1_000_000] {
        let forged = attacker.sign(ROBOT, plan("service", seq, t + 10.0, 1.0));
        assert_eq!(g.admit(&forged, t), Err(PlanRejection::Signature));
    }
    assert_eq!(g.verifications(), 3);
    let second = service.sign(ROBOT, plan("service", 2, t + 0.02, 0.1));
    g.admit(&second, t + 0.02).unwrap();
    let restarted = service.sign(ROBOT, plan("service", 1, t + 5.0, 0.1));
    g.admit(&restarted, t + 5.0).unwrap();
    assert_eq!(g.admit(&second, t + 5.0), Err(PlanRejection::OutOfOrder));

    // What the gate admits, the player takes without verifying it again (a player that
    // trusts another key refuses the same bytes offered as bytes).
    let mut p = player(&attacker);
    let third = g
        .admit(
            &service.sign(ROBOT, plan("service", 2, t + 5.02, 0.1)),
            t + 5.02,
        )
        .unwrap();
    assert_eq!(
        p.offer_bytes(third.bytes(), t + 5.02),
        Err(PlanRejection::Signature)
    );
    p.offer_inbound(&Inbound::Verified(third), t + 5.02)
        .unwrap();
    assert_eq!(p.current().unwrap().seq, 2);
}

#[test]
fn a_flood_of_forgeries_off_the_sequence_spends_its_own_budget_not_the_genuine_plans() {
    let [service, attacker] = [(); 2].map(|_| PlanSigner::generate().unwrap().0);
    let mut g = gate(&service);
    let t = 4000.0;
    g.admit(&service.sign(ROBOT, plan("service", 1, t, 0.1)), t)
        .unwrap();
    // In one instant, many more forgeries off the sequence than the burst: the burst (less the
    // sender's first plan, itself off any sequence) is verified, the rest refused unverified.
    let forged: Vec<_> = (0..200)
        .map(|k| attacker.sign(ROBOT, plan("service", 1_000_000 + k, t + 3600.0, 1.0)))
        .collect();
    let refused: Vec<_> = forged.iter().map(|f| g.admit(f, t).unwrap_err()).collect();
    let unverified = refused
        .iter()
        .filter(|&&r| r == PlanRejection::Unverified)
        .count();
    assert_eq!(g.verifications() as usize, FAR_BURST as usize);
    assert_eq!(unverified, 200 - (FAR_BURST as usize - 1));
    assert_eq!(PlanRejection::Unverified.reason(), "joint_plan/unverified");
    // The genuine plans that follow the sequence are verified all the same, gaps included.
    for seq in [2, 3, 3 + NEAR_SEQS] {
        let genuine = service.sign(ROBOT, plan("service", seq, t + 0.02 * seq as f64, 0.1));
        g.admit(&genuine, t).unwrap();
    }
    // A plan far from it waits for the budget, which refills with time.
    let far = service.sign(ROBOT, plan("service", 10 * NEAR_SEQS, t + 2.0, 0.1));
    assert_eq!(g.admit(&far, t), Err(PlanRejection::Unverified));
    g.admit(&far, t + 2.0 / FAR_RATE_HZ).unwrap();
}
