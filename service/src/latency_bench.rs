//! `service bench-latency`: end-to-end latency on loopback, from an operator's publication of a
//! sample to the bridge's receipt of the first plan that used it.
//!
//! One process runs the service (real zenoh session, listening on a free loopback port), a
//! simulated operator (the standard wave-then-cycloid session, practised profile: no pauses, so
//! the service never holds) streaming at the loop rate, and a simulated bridge; all clocks are
//! the machine's. Every plan echoes the newest operator sample it took in
//! (`JointPlan.operator_echo`), so sample `k` was first used by the first plan received whose
//! echo is `k` or later (samples taken in together share that plan):
//!
//! ```text
//! e2e_k = wall time the bridge received that plan − wall time sample k was published
//! ```
//!
//! It includes the wait for the cycle (up to one period with the timer trigger; the wake-up of
//! the loop with the input trigger), the cycle's computation and two zenoh hops, so it can never
//! be shorter than the plan's own hop: `e2e_ms_min ≥ transport_ms_min` checks the matching.
//! [`Stages`] splits it where the plan's stamps allow: the sample's hop, the service, the plan's
//! hop. Wall-clock figures, reported, never asserted.

use std::time::Duration;

use proto::keys::RobotKeys;
use proto::net::{free_tcp_endpoint, NetConfig};
use proto::v1;
use serde::Serialize;
use simulation::operator_model::{NoviceProfile, SimOperator};
use simulation::scenario::Scenario;

use crate::bench::Percentiles;
use crate::config::{CycleConfig, ServiceConfig, Trigger};
use crate::node::ServiceNode;
use crate::peers::{
    BridgePeer, BridgeSettings, OperatorPeer, OperatorSettings, PlanReceipt, Sent, Stick,
};

/// Figures at one loop rate and trigger (latencies in ms).
#[derive(Clone, Debug, Serialize)]
pub struct RateFigures {
    pub rate_hz: f64,
    /// What started the cycles (`samples`, `timer`).
    pub trigger: Trigger,
    pub seconds: f64,
    pub samples_sent: usize,
    /// Samples matched to a plan that used them.
    pub samples_matched: usize,
    pub plans_received: usize,
    pub e2e_ms_p50: f64,
    pub e2e_ms_p99: f64,
    pub e2e_ms_max: f64,
    pub e2e_ms_min: f64,
    /// The shortest plan hop: bridge receipt − the plan's stamp.
    pub transport_ms_min: f64,
    /// Service cycle time p50 / p99 (ms), from the plans' statuses.
    pub cycle_p50_ms: f64,
    pub cycle_p99_ms: f64,
    pub overruns: u64,
    /// Fraction of the statuses in shared control (the rest warm-up, holds).
    pub shared_fraction: f64,
    /// Where the end-to-end time goes, for the samples whose first plan echoes them.
    pub stages: Stages,
}

/// The end-to-end chain in three stages (ms), each `[p50, p99]`, from the stamps one plan
/// carries for the sample it echoes (every clock is the machine's):
///
/// ```text
/// sample hop = service receipt (echo.received_s) − operator publication
/// service    = plan stamp − service receipt          (waking the loop, the cycle's computation)
/// plan hop   = bridge receipt − plan stamp           (signing, encoding, the zenoh hop)
/// ```
#[derive(Clone, Debug, Default, Serialize)]
pub struct Stages {
    /// Samples measured (those whose first plan echoes exactly them).
    pub n: usize,
    pub sample_hop_ms: [f64; 2],
    pub service_ms: [f64; 2],
    pub plan_hop_ms: [f64; 2],
}

impl Stages {
    /// The stages of each sample whose first plan received echoes it (not a later one).
    pub fn of(sent: &[Sent], plans: &[PlanReceipt]) -> Self {
        let mut first: std::collections::BTreeMap<u64, &PlanReceipt> = Default::default();
        for r in plans {
            if let Some(e) = &r.plan.operator_echo {
                first.entry(e.origin_seq).or_insert(r);
            }
        }
        let (mut hop_in, mut service, mut hop_out) = (Vec::new(), Vec::new(), Vec::new());
        for s in sent {
            let Some(r) = first.get(&s.seq) else {
                continue;
            };
            let (Some(echo), Some(header)) = (&r.plan.operator_echo, &r.plan.header) else {
                continue;
            };
            hop_in.push(1e3 * (echo.received_s - s.wall_s));
            service.push(1e3 * (header.stamp_s - echo.received_s));
            hop_out.push(1e3 * (r.wall_s - header.stamp_s));
        }
        let pair = |v: &mut Vec<f64>| {
            let p = Percentiles::of(v);
            [p.p50, p.p99]
        };
        Self {
            n: hop_in.len(),
            sample_hop_ms: pair(&mut hop_in),
            service_ms: pair(&mut service),
            plan_hop_ms: pair(&mut hop_out),
        }
    }
}

/// For each sample sent, in order, the latency (ms) to the first plan received whose operator
/// echo is that sample or a later one; samples no plan echoed are left out.
pub fn match_latencies(sent: &[Sent], plans: &[PlanReceipt]) -> Vec<f64> {
    // The newest sample echoed so far, plan by plan in order of receipt.
    let mut newest = 0u64;
    let echoed: Vec<(u64, f64)> = plans
        .iter()
        .filter_map(|r| {
            let seq = r.plan.operator_echo.as_ref()?.origin_seq;
            newest = newest.max(seq);
            Some((newest, r.wall_s))
        })
        .collect();
    let mut j = 0;
    let mut latencies = Vec::with_capacity(sent.len());
    for s in sent {
        while j < echoed.len() && echoed[j].0 < s.seq {
            j += 1;
        }
        let Some(&(_, received)) = echoed.get(j) else {
            break;
        };
        latencies.push(1e3 * (received - s.wall_s));
    }
    latencies
}

/// What a run recorded: the samples sent, the plans and statuses received, the overruns.
struct RunRecords {
    sent: Vec<Sent>,
    plans: Vec<PlanReceipt>,
    all_status: Vec<(f64, v1::ControllerStatus)>,
    overruns: u64,
}

impl RunRecords {
    /// The figures of these records, for a run at `rate_hz` with `trigger` for `seconds`.
    fn figures(self, rate_hz: f64, trigger: Trigger, seconds: f64) -> RateFigures {
        let mut latencies = match_latencies(&self.sent, &self.plans);
        let stages = Stages::of(&self.sent, &self.plans);
        let e2e_min = latencies.iter().copied().fold(f64::INFINITY, f64::min);
        let transport_min = self
            .plans
            .iter()
            .filter_map(|r| r.plan.header.as_ref().map(|h| 1e3 * (r.wall_s - h.stamp_s)))
            .fold(f64::INFINITY, f64::min);
        let lat = Percentiles::of(&mut latencies);
        let mut cycles: Vec<f64> = self
            .all_status
            .iter()
            .filter_map(|(_, s)| s.times.map(|t| t.cycle_us / 1e3))
            .collect();
        let cyc = Percentiles::of(&mut cycles);
        let shared = self
            .all_status
            .iter()
            .filter(|(_, s)| s.mode == v1::Mode::Shared as i32)
            .count();
        RateFigures {
            rate_hz,
            trigger,
            seconds,
            samples_sent: self.sent.len(),
            samples_matched: lat.n,
            plans_received: self.plans.len(),
            e2e_ms_p50: lat.p50,
            e2e_ms_p99: lat.p99,
            e2e_ms_max: lat.max,
            e2e_ms_min: e2e_min,
            transport_ms_min: transport_min,
            cycle_p50_ms: cyc.p50,
            cycle_p99_ms: cyc.p99,
            overruns: self.overruns,
            shared_fraction: shared as f64 / self.all_status.len().max(1) as f64,
            stages,
        }
    }
}

/// Runs the service at `rate_hz` with `trigger` for `seconds` and measures.
pub async fn measure(rate_hz: f64, trigger: Trigger, seconds: f64) -> Result<RateFigures, String> {
    let endpoint = free_tcp_endpoint().map_err(|e| e.to_string())?;
    let cfg = ServiceConfig {
        rate_hz,
        cycle: CycleConfig {
            trigger,
            ..CycleConfig::default()
        },
        net: NetConfig::listening(&[&endpoint]),
        ..ServiceConfig::default()
    };
    let keys = RobotKeys::new(&cfg.robot_id).map_err(|e| e.to_string())?;
    let node = ServiceNode::start(cfg, None).await?;
    let client = || async {
        zenoh::open(
            NetConfig::connecting(&[&endpoint])
                .zenoh_config()
                .map_err(|e| e.to_string())?,
        )
        .await
        .map_err(|e| e.to_string())
    };
    let (op_session, bridge_session) = (client().await?, client().await?);
    let statuses = crate::peers::StatusWatcher::start(&bridge_session, &keys)
        .await
        .map_err(|e| e.to_string())?;
    let bridge = BridgePeer::start(&bridge_session, &keys, BridgeSettings::default())
        .await
        .map_err(|e| e.to_string())?;
    // Wait until plans flow (the links are up) before streaming.
    let _ = statuses.wait_for(Duration::from_secs(5), |_| true).await;
    tokio::time::sleep(Duration::from_millis(200)).await;

    let scenario = Scenario::default();
    let script = scenario.operator(11, NoviceProfile::expert());
    let mut sim = SimOperator::new(script).map_err(|e| e.to_string())?;
    let operator = OperatorPeer::start(
        &op_session,
        &keys,
        OperatorSettings {
            rate_hz,
            ..OperatorSettings::default()
        },
        move |t| {
            if t > seconds {
                return Stick::End;
            }
            match sim.sample(t) {
                Ok(s) => Stick::Sample {
                    velocity: s.h,
                    deadman: true,
                },
                Err(_) => Stick::End,
            }
        },
    )
    .await
    .map_err(|e| e.to_string())?;
    tokio::time::sleep(Duration::from_secs_f64(seconds + 0.3)).await;
    let sent = operator.stop();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let (plans, _) = bridge.stop();
    let all_status = statuses.all();
    let summary = node.shutdown().await?;
    let _ = op_session.close().await;
    let _ = bridge_session.close().await;

    let records = RunRecords {
        sent,
        plans,
        all_status,
        overruns: summary.overruns,
    };
    Ok(records.figures(rate_hz, trigger, seconds))
}
