//! A `JointPlan` (any bytes) put through the bridge node's plan gate (no panic; nothing it was
//! not signed for is admitted), then offered to the bridge core while it commands the simulated
//! arm: no panic, and for the next 25 cycles every target stays inside the position limits and
//! the controller refuses none (no position or velocity fault).
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use robot_bridge::bridge::{BridgeConfig, BridgeCore};
use proto::signing::{PlanSigner, PlanVerifier};
use robot_bridge::fri::{State, COMMAND_SIZE};
use robot_bridge::plan::{PlanConfig, PlanGate};
use robot_bridge::sim::{Answer, Fault, SimConfig, SimController, Transition};

const T: f64 = 0.002;

/// The controller and the bridge in lock step; robot time = the controller's time.
#[derive(Clone)]
struct Loop {
    sim: SimController,
    core: BridgeCore,
    k: u32,
    pending: Option<[u8; COMMAND_SIZE]>,
}

impl Loop {
    fn now(&self) -> f64 {
        f64::from(self.k) * T
    }

    fn cycle(&mut self) -> Option<Fault> {
        let now = self.now();
        let answers: Vec<Answer> = self
            .pending
            .iter()
            .map(|b| Answer {
                bytes: b,
                arrival: now - T + 0.0003,
            })
            .collect();
        let out = self.sim.cycle(now, &answers).expect("cycle");
        let reply = self.core.on_datagram(&out.datagram, now).expect("answer");
        if reply.commanding {
            let limits = self.core.config().safety.limits;
            for (j, q) in reply.command.cmd.jnt_pos.iter().enumerate() {
                assert!(f64::from(q.abs()) <= limits.pos[j], "target out of limits");
            }
        }
        self.pending = Some(reply.datagram);
        self.k += 1;
        match out.transition {
            Some(Transition::Fallback(f)) => Some(f),
            _ => None,
        }
    }
}

/// In command mode, holding (built once).
fn start() -> &'static Loop {
    static START: OnceLock<Loop> = OnceLock::new();
    START.get_or_init(|| {
        let mut l = Loop {
            sim: SimController::new(SimConfig::default()).expect("sim"),
            core: BridgeCore::new(BridgeConfig::default()).expect("core"),
            k: 1,
            pending: None,
        };
        while l.sim.state() != State::Command || !l.core.status().commanding {
            l.cycle();
        }
        l
    })
}

/// A gate that trusts a key made for this run, which no input is signed with.
fn gate() -> &'static PlanGate {
    static GATE: OnceLock<PlanGate> = OnceLock::new();
    GATE.get_or_init(|| {
        let (signer, _) = PlanSigner::generate().expect("key");
        let verifier = PlanVerifier::new(vec![signer.public_key()], "lwr");
        PlanGate::new(&PlanConfig::default(), verifier)
    })
}

fuzz_target!(|data: &[u8]| {
    let mut g = gate().clone();
    assert!(g.admit(data, 1.0).is_err(), "admitted unsigned bytes");
    let mut l = start().clone();
    let _ = l.core.offer_plan_bytes(data, l.now());
    for _ in 0..25 {
        if let Some(f) = l.cycle() {
            assert!(
                matches!(f, Fault::Timing { .. }),
                "controller refused: {f:?}"
            );
        }
    }
});
