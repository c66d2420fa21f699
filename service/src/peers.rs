//! Simulated peers of the service on zenoh, for tests, the latency benchmark and demos: an
//! operator client streaming joystick samples, a robot bridge executing plans, a status watcher.
//!
//! They behave as the system conventions ask of real clients: each message stamped with the
//! sender's clock (here the machine's clock plus a configurable offset, to play a remote site),
//! `seq` +1 per message, the operator echoing the newest status, the bridge echoing the newest
//! plan and executing, as the real bridge does, the newest plan whose first knot is due, at its
//! own time mapped into the plan's clock (`t_r − offset`, Hermite between points, holding after
//! the last point). Streams run on their own threads at absolute
//! deadlines. Callbacks only store what arrived.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use control_core::lwr::N_JOINTS;
use control_core::trajectory::sample_hermite;
use proto::keys::{RobotKeys, Stream};
use proto::net::{now_s, CONTROL_QOS};
use proto::v1;
use proto::Message;
use zenoh::Wait;

/// Publishes `bytes` on `key` with the control-stream QoS.
pub fn put_control(session: &zenoh::Session, key: &str, bytes: Vec<u8>) -> zenoh::Result<()> {
    session
        .put(key, bytes)
        .express(CONTROL_QOS.express)
        .priority(CONTROL_QOS.priority)
        .congestion_control(CONTROL_QOS.congestion_control)
        .wait()
}

/// Runs `tick(k)` at `start + k / rate_hz` on a thread until `stop` is set or `tick` says so.
fn periodic(
    name: &str,
    rate_hz: f64,
    stop: Arc<AtomicBool>,
    mut tick: impl FnMut(u64) -> bool + Send + 'static,
) -> JoinHandle<()> {
    let period_ns = (1e9 / rate_hz) as u64;
    std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            let start = Instant::now();
            let mut k = 0u64;
            while !stop.load(Ordering::SeqCst) {
                let due = start + Duration::from_nanos(period_ns * k);
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
                if !tick(k) {
                    break;
                }
                k += 1;
            }
        })
        .expect("spawn a peer thread")
}

/// What the operator client sends at one tick.
#[derive(Clone, Debug, PartialEq)]
pub enum Stick {
    /// A sample: board velocity (m/s) and the deadman button.
    Sample { velocity: [f64; 2], deadman: bool },
    /// Nothing this tick (the stream pauses).
    Silent,
    /// Stop streaming.
    End,
}

/// Settings of a simulated operator client.
#[derive(Clone, Debug)]
pub struct OperatorSettings {
    pub id: String,
    pub rate_hz: f64,
    /// This client's clock minus the machine's (s).
    pub clock_offset_s: f64,
    /// Echo the newest status in every sample.
    pub echo: bool,
}

impl Default for OperatorSettings {
    fn default() -> Self {
        Self {
            id: "op-1".into(),
            rate_hz: 50.0,
            clock_offset_s: 0.0,
            echo: true,
        }
    }
}

/// One sample as sent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sent {
    pub seq: u64,
    /// Header stamp (the operator's clock).
    pub stamp_s: f64,
    /// The machine's clock at publication.
    pub wall_s: f64,
}

/// A simulated operator client.
pub struct OperatorPeer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    sent: Arc<Mutex<Vec<Sent>>>,
    _status: zenoh::pubsub::Subscriber<()>,
}

impl OperatorPeer {
    /// Starts streaming: `stick(t)` gives the tick's content at `t` s since the start.
    pub async fn start(
        session: &zenoh::Session,
        keys: &RobotKeys,
        settings: OperatorSettings,
        mut stick: impl FnMut(f64) -> Stick + Send + 'static,
    ) -> zenoh::Result<Self> {
        let echo: Arc<Mutex<Option<v1::ClockEcho>>> = Arc::default();
        let echo_cb = echo.clone();
        let offset = settings.clock_offset_s;
        let status = session
            .declare_subscriber(keys.stream(Stream::Status))
            .callback(move |sample| {
                let received_s = now_s() + offset;
                if let Ok(s) = v1::ControllerStatus::decode(&*sample.payload().to_bytes()) {
                    if let (Some(h), Ok(mut e)) = (s.header, echo_cb.lock()) {
                        *e = Some(v1::ClockEcho {
                            origin_stamp_s: h.stamp_s,
                            received_s,
                            origin_seq: h.seq,
                        });
                    }
                }
            })
            .await?;
        let stop = Arc::new(AtomicBool::new(false));
        let sent: Arc<Mutex<Vec<Sent>>> = Arc::default();
        let (session, key, sent_t) = (session.clone(), keys.stream(Stream::Joystick), sent.clone());
        let mut seq = 0u64;
        let dt = 1.0 / settings.rate_hz;
        let thread = periodic("operator", settings.rate_hz, stop.clone(), move |k| {
            let (velocity, deadman) = match stick(k as f64 * dt) {
                Stick::Sample { velocity, deadman } => (velocity, deadman),
                Stick::Silent => return true,
                Stick::End => return false,
            };
            seq += 1;
            let wall_s = now_s();
            let stamp_s = wall_s + offset;
            let msg = v1::JoystickSample {
                header: Some(v1::Header {
                    stamp_s,
                    seq,
                    sender: settings.id.clone(),
                }),
                velocity: Some(v1::Vec2 {
                    x: velocity[0],
                    y: velocity[1],
                }),
                axes: vec![(velocity[0] / 0.6) as f32, (velocity[1] / 0.6) as f32],
                buttons: u32::from(deadman),
                deadman,
                status_echo: if settings.echo {
                    echo.lock().ok().and_then(|e| *e)
                } else {
                    None
                },
            };
            let _ = put_control(&session, &key, msg.encode_to_vec());
            if let Ok(mut s) = sent_t.lock() {
                s.push(Sent {
                    seq,
                    stamp_s,
                    wall_s,
                });
            }
            true
        });
        Ok(Self {
            stop,
            thread: Some(thread),
            sent,
            _status: status,
        })
    }

    /// Samples sent so far.
    pub fn sent(&self) -> Vec<Sent> {
        self.sent.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Stops streaming and returns every sample sent.
    pub fn stop(mut self) -> Vec<Sent> {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.sent()
    }
}

/// A plan as the bridge received it.
#[derive(Clone, Debug)]
pub struct PlanReceipt {
    /// The bridge's clock at receipt.
    pub received_s: f64,
    /// The machine's clock at receipt.
    pub wall_s: f64,
    pub plan: v1::JointPlan,
}

/// One control tick of the bridge: where it was, on which plan.
#[derive(Clone, Debug)]
pub struct Execution {
    /// The bridge's clock.
    pub robot_s: f64,
    /// That time in the plan's clock (`robot_s − robot_clock_offset_s`).
    pub plan_s: f64,
    /// The plan's sequence number and time span.
    pub plan_seq: u64,
    pub plan_first_s: f64,
    pub plan_last_s: f64,
    /// The commanded (and, here, measured) joints.
    pub q: [f64; N_JOINTS],
    /// The plan's board point at that time (linear between points).
    pub board: [f64; 2],
}

/// Settings of a simulated bridge.
#[derive(Clone, Debug)]
pub struct BridgeSettings {
    pub id: String,
    /// Joint state rate (Hz); each tick also executes the newest plan.
    pub rate_hz: f64,
    /// This bridge's clock minus the machine's (s).
    pub clock_offset_s: f64,
}

impl Default for BridgeSettings {
    fn default() -> Self {
        Self {
            id: "lwr-bridge".into(),
            rate_hz: 100.0,
            clock_offset_s: 0.0,
        }
    }
}

/// Most recent plans the simulated bridge looks through for the one that is due.
const MAX_WAITING_PLANS: usize = 256;

/// A simulated robot bridge: perfect tracking, at its own time, of the newest plan that is due.
pub struct BridgePeer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    plans: Arc<Mutex<Vec<PlanReceipt>>>,
    executions: Arc<Mutex<Vec<Execution>>>,
    _plans_sub: zenoh::pubsub::Subscriber<()>,
}

/// A plan's joints at plan time `t` (Hermite; holds at the ends).
pub fn plan_joints(plan: &v1::JointPlan, t: f64) -> Option<[f64; N_JOINTS]> {
    let times: Vec<f64> = plan.points.iter().map(|p| p.t_s).collect();
    let to7 = |v: &[f64]| {
        let mut a = [0.0; N_JOINTS];
        for (x, y) in a.iter_mut().zip(v) {
            *x = *y;
        }
        a
    };
    let q: Vec<[f64; N_JOINTS]> = plan.points.iter().map(|p| to7(&p.q)).collect();
    let qd: Vec<[f64; N_JOINTS]> = plan.points.iter().map(|p| to7(&p.qd)).collect();
    let (mut qo, mut qdo) = ([0.0; N_JOINTS], [0.0; N_JOINTS]);
    sample_hermite(&times, &q, &qd, t, &mut qo, &mut qdo).then_some(qo)
}

/// A plan's board point at plan time `t` (linear between points; holds at the ends).
pub fn plan_board(plan: &v1::JointPlan, t: f64) -> [f64; 2] {
    let b = |p: &v1::JointPoint| p.board.map_or([0.0; 2], |v| [v.x, v.y]);
    let pts = &plan.points;
    match pts.iter().position(|p| p.t_s > t) {
        None => pts.last().map_or([0.0; 2], b),
        Some(0) => b(&pts[0]),
        Some(j) => {
            let (p0, p1) = (&pts[j - 1], &pts[j]);
            let s = (t - p0.t_s) / (p1.t_s - p0.t_s);
            let (a, c) = (b(p0), b(p1));
            [a[0] + s * (c[0] - a[0]), a[1] + s * (c[1] - a[1])]
        }
    }
}

impl BridgePeer {
    pub async fn start(
        session: &zenoh::Session,
        keys: &RobotKeys,
        settings: BridgeSettings,
    ) -> zenoh::Result<Self> {
        let offset = settings.clock_offset_s;
        let plans: Arc<Mutex<Vec<PlanReceipt>>> = Arc::default();
        let plans_cb = plans.clone();
        let plans_sub = session
            .declare_subscriber(keys.stream(Stream::JointPlan))
            .callback(move |sample| {
                let wall_s = now_s();
                if let Ok(plan) = v1::JointPlan::decode(&*sample.payload().to_bytes()) {
                    if let Ok(mut p) = plans_cb.lock() {
                        p.push(PlanReceipt {
                            received_s: wall_s + offset,
                            wall_s,
                            plan,
                        });
                    }
                }
            })
            .await?;
        let stop = Arc::new(AtomicBool::new(false));
        let executions: Arc<Mutex<Vec<Execution>>> = Arc::default();
        let (session, key) = (session.clone(), keys.stream(Stream::JointState));
        let (plans_t, exec_t) = (plans.clone(), executions.clone());
        let mut seq = 0u64;
        let thread = periodic("bridge", settings.rate_hz, stop.clone(), move |_| {
            let robot_s = now_s() + offset;
            // The bridge's rule (robot-bridge plan.rs): execute the newest plan whose first
            // knot is due; echo the newest received.
            let (newest, due) = plans_t.lock().ok().map_or((None, None), |p| {
                let due = p.iter().rev().take(MAX_WAITING_PLANS).find(|r| {
                    r.plan
                        .points
                        .first()
                        .is_some_and(|f| f.t_s <= robot_s - r.plan.robot_clock_offset_s)
                });
                (p.last().cloned(), due.cloned())
            });
            let mut msg = v1::JointState {
                fri_state: 2,
                fri_quality: 3,
                ..Default::default()
            };
            if let Some(r) = &due {
                let plan = &r.plan;
                let plan_s = robot_s - plan.robot_clock_offset_s;
                if let (Some(q), Some(first), Some(last)) = (
                    plan_joints(plan, plan_s),
                    plan.points.first(),
                    plan.points.last(),
                ) {
                    msg.q_measured = q.to_vec();
                    msg.q_commanded = q.to_vec();
                    if let Ok(mut e) = exec_t.lock() {
                        e.push(Execution {
                            robot_s,
                            plan_s,
                            plan_seq: plan.header.as_ref().map_or(0, |h| h.seq),
                            plan_first_s: first.t_s,
                            plan_last_s: last.t_s,
                            q,
                            board: plan_board(plan, plan_s),
                        });
                    }
                }
            }
            if let Some(r) = &newest {
                msg.plan_echo = r.plan.header.as_ref().map(|h| v1::ClockEcho {
                    origin_stamp_s: h.stamp_s,
                    received_s: r.received_s,
                    origin_seq: h.seq,
                });
            }
            seq += 1;
            msg.header = Some(v1::Header {
                stamp_s: now_s() + offset,
                seq,
                sender: settings.id.clone(),
            });
            let _ = put_control(&session, &key, msg.encode_to_vec());
            true
        });
        Ok(Self {
            stop,
            thread: Some(thread),
            plans,
            executions,
            _plans_sub: plans_sub,
        })
    }

    /// Plans received so far.
    pub fn plans(&self) -> Vec<PlanReceipt> {
        self.plans.lock().map(|p| p.clone()).unwrap_or_default()
    }

    /// Control ticks so far.
    pub fn executions(&self) -> Vec<Execution> {
        self.executions
            .lock()
            .map(|e| e.clone())
            .unwrap_or_default()
    }

    /// Stops the bridge; returns what it received and executed.
    pub fn stop(mut self) -> (Vec<PlanReceipt>, Vec<Execution>) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        (self.plans(), self.executions())
    }
}

/// Collects every status the service publishes.
pub struct StatusWatcher {
    received: Arc<Mutex<Vec<(f64, v1::ControllerStatus)>>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl StatusWatcher {
    pub async fn start(session: &zenoh::Session, keys: &RobotKeys) -> zenoh::Result<Self> {
        let received: Arc<Mutex<Vec<(f64, v1::ControllerStatus)>>> = Arc::default();
        let r = received.clone();
        let sub = session
            .declare_subscriber(keys.stream(Stream::Status))
            .callback(move |sample| {
                let t = now_s();
                if let Ok(s) = v1::ControllerStatus::decode(&*sample.payload().to_bytes()) {
                    if let Ok(mut r) = r.lock() {
                        r.push((t, s));
                    }
                }
            })
            .await?;
        Ok(Self {
            received,
            _sub: sub,
        })
    }

    /// Every status so far with its receipt time (machine clock).
    pub fn all(&self) -> Vec<(f64, v1::ControllerStatus)> {
        self.received.lock().map(|r| r.clone()).unwrap_or_default()
    }

    /// The newest status.
    pub fn latest(&self) -> Option<v1::ControllerStatus> {
        self.received
            .lock()
            .ok()
            .and_then(|r| r.last().map(|s| s.1.clone()))
    }

    /// Waits (up to `timeout`) for a status that satisfies `pred`.
    pub async fn wait_for(
        &self,
        timeout: Duration,
        pred: impl Fn(&v1::ControllerStatus) -> bool,
    ) -> Option<v1::ControllerStatus> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Some(s) = self.latest().filter(|s| pred(s)) {
                return Some(s);
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        None
    }
}
