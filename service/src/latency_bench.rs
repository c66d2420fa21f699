//! `service bench-latency`: end-to-end latency on loopback, from an operator's publication of a
//! sample to the bridge's receipt of the first plan that used it.
//!
//! One process runs the service (real zenoh session, listening on a free loopback port), a
//! simulated operator (the standard wave-then-cycloid session, practised profile: no pauses, so
//! the service never holds) streaming at the loop rate, and a simulated bridge; all clocks are
//! the machine's. A plan starts at its newest sample's time, `t_c = τ_k − ô` (the operator
//! offset estimate, ~0 here), so sample `k` was used by the first active (non-hold) plan with
//! `t_c ≥ τ_k − ε` (`ε` a quarter of the sample period absorbs the offset estimate's error):
//!
//! ```text
//! latency_k = wall time the bridge received that plan − wall time sample k was published
//! ```
//!
//! It includes the wait for the next cycle (up to one period), the cycle's computation and two
//! zenoh hops. Wall-clock figures, reported, never asserted.

use std::time::Duration;

use proto::keys::RobotKeys;
use proto::net::{free_tcp_endpoint, NetConfig};
use proto::v1;
use serde::Serialize;
use simulation::operator_model::{NoviceProfile, SimOperator};
use simulation::scenario::Scenario;

use crate::bench::Percentiles;
use crate::config::ServiceConfig;
use crate::node::ServiceNode;
use crate::peers::{BridgePeer, BridgeSettings, OperatorPeer, OperatorSettings, Stick};

/// Figures at one loop rate (latencies in ms).
#[derive(Clone, Debug, Serialize)]
pub struct RateFigures {
    pub rate_hz: f64,
    pub seconds: f64,
    pub samples_sent: usize,
    /// Samples matched to a plan that used them.
    pub samples_matched: usize,
    pub plans_received: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    /// Service cycle time p50 / p99 (ms), from the plans' statuses.
    pub cycle_p50_ms: f64,
    pub cycle_p99_ms: f64,
    pub overruns: u64,
    /// Fraction of the statuses in shared control (the rest warm-up, holds).
    pub shared_fraction: f64,
}

/// Runs the service at `rate_hz` for `seconds` and measures.
pub async fn measure(rate_hz: f64, seconds: f64) -> Result<RateFigures, String> {
    let endpoint = free_tcp_endpoint().map_err(|e| e.to_string())?;
    let cfg = ServiceConfig {
        rate_hz,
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

    let eps = 0.25 / rate_hz;
    let active: Vec<(f64, f64)> = plans
        .iter()
        .filter(|r| r.plan.mode != v1::Mode::Hold as i32)
        .filter_map(|r| r.plan.points.first().map(|p| (p.t_s, r.wall_s)))
        .collect();
    let mut latencies = Vec::new();
    let mut j = 0;
    for s in &sent {
        while j < active.len() && active[j].0 < s.stamp_s - eps {
            j += 1;
        }
        if let Some(&(t_c, received)) = active.get(j) {
            // A plan whose start is far past the sample used a later one (the sample was lost).
            if t_c - s.stamp_s < 2.0 / rate_hz + eps {
                latencies.push(1e3 * (received - s.wall_s));
            }
        }
    }
    let lat = Percentiles::of(&mut latencies);
    let mut cycles: Vec<f64> = all_status
        .iter()
        .filter_map(|(_, s)| s.times.map(|t| t.cycle_us / 1e3))
        .collect();
    let cyc = Percentiles::of(&mut cycles);
    let shared = all_status
        .iter()
        .filter(|(_, s)| s.mode == v1::Mode::Shared as i32)
        .count();
    Ok(RateFigures {
        rate_hz,
        seconds,
        samples_sent: sent.len(),
        samples_matched: lat.n,
        plans_received: plans.len(),
        p50_ms: lat.p50,
        p99_ms: lat.p99,
        max_ms: lat.max,
        cycle_p50_ms: cyc.p50,
        cycle_p99_ms: cyc.p99,
        overruns: summary.overruns,
        shared_fraction: shared as f64 / all_status.len().max(1) as f64,
    })
}
