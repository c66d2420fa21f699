//! Three sites on loopback, secured as `deploy/` says: the service is the control site's router
//! (mutual TLS, access control), the operator site's and the robot site's routers connect to it
//! over mutual TLS, the operator attaches to its site's router with its own certificate, the
//! bridge to the robot site's router over plain TCP (the cell's network). Every zenoh file is a
//! `deploy/` template with the certificate directory and the endpoints replaced; the
//! certificates are generated here with `rcgen` (a CA; the three sites; the authorised operator
//! `operator-alice`; `mallory`, a valid certificate of our CA with an identity nobody
//! authorised; `eve`, a certificate of another CA that claims to be `operator-alice`).
//!
//! What it shows: the authorised operator streams through two routers and the service reaches
//! shared control on its samples; the intruders stream joystick samples and joint plans all
//! along (from before the operator starts, so that a single arrival would hand them the lease)
//! and none arrives: the service's recording holds no input from them, accepted or refused, its
//! status never names them in control, and the bridge's subscriber receives plans from the
//! service only. `eve` and plain TCP cannot even open a session.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use proto::keys::{RobotKeys, Stream};
use proto::net::{free_tcp_endpoint, now_s, NetConfig};
use proto::v1;
use proto::Message;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use service::config::ServiceConfig;
use service::node::{rejected_topic, ServiceNode};
use service::peers::{put_control, BridgePeer, BridgeSettings, OperatorPeer, OperatorSettings};
use service::peers::{StatusWatcher, Stick};

mod common;
use common::*;

/// Where the templates put certificates; replaced by the test's directory.
const TEMPLATE_CERTS: &str = "/etc/skillctl/certs";

fn deploy_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

/// A directory of the test's own, removed at the end.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn new_ca(name: &str) -> (String, Issuer<'static, KeyPair>) {
    let mut params = CertificateParams::new(Vec::new()).unwrap();
    params.distinguished_name.push(DnType::CommonName, name);
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    let key = KeyPair::generate().unwrap();
    let cert = params.self_signed(&key).unwrap();
    (cert.pem(), Issuer::new(params, key))
}

/// Writes `<cn>.pem` and `<cn>-key.pem`: a certificate for both ends of a link (server and
/// client authentication), valid for loopback.
fn issue(dir: &Path, issuer: &Issuer<'static, KeyPair>, cn: &str) {
    let mut params = CertificateParams::new(vec!["localhost".into(), "127.0.0.1".into()]).unwrap();
    params.distinguished_name.push(DnType::CommonName, cn);
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    params.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    params.use_authority_key_identifier_extension = true;
    let key = KeyPair::generate().unwrap();
    let cert = params.signed_by(&key, issuer).unwrap();
    std::fs::write(dir.join(format!("{cn}.pem")), cert.pem()).unwrap();
    std::fs::write(dir.join(format!("{cn}-key.pem")), key.serialize_pem()).unwrap();
}

/// The certificates of the test. `eve` is signed by another CA (and still claims the
/// authorised operator's name).
fn make_certs(dir: &Path) {
    let (ca_pem, ca) = new_ca("skillctl test CA");
    std::fs::write(dir.join("ca.pem"), ca_pem).unwrap();
    for cn in [
        "control-site",
        "operator-site",
        "robot-site",
        "operator-alice",
        "mallory",
    ] {
        issue(dir, &ca, cn);
    }
    let rogue_dir = dir.join("rogue");
    std::fs::create_dir_all(&rogue_dir).unwrap();
    let (_, rogue_ca) = new_ca("skillctl test CA");
    issue(&rogue_dir, &rogue_ca, "operator-alice");
    std::fs::rename(rogue_dir.join("operator-alice.pem"), dir.join("eve.pem")).unwrap();
    std::fs::rename(
        rogue_dir.join("operator-alice-key.pem"),
        dir.join("eve-key.pem"),
    )
    .unwrap();
}

/// A `deploy/` template with the certificate directory replaced (and `renames` applied), written
/// into `dir`; returns its path.
fn template(dir: &Path, name: &str, out: &str, renames: &[(&str, &str)]) -> String {
    let mut text = std::fs::read_to_string(deploy_dir().join(name)).unwrap();
    text = text.replace(TEMPLATE_CERTS, &dir.to_string_lossy());
    for (from, to) in renames {
        text = text.replace(from, to);
    }
    let path = dir.join(out);
    std::fs::write(&path, text).unwrap();
    path.to_string_lossy().into_owned()
}

fn net(mode: &str, listen: &[&str], connect: &[&str], file: Option<&str>) -> NetConfig {
    NetConfig {
        mode: mode.into(),
        listen: listen.iter().map(|s| s.to_string()).collect(),
        connect: connect.iter().map(|s| s.to_string()).collect(),
        multicast_scouting: false,
        zenoh_config_file: file.map(str::to_owned),
    }
}

fn tls(tcp_endpoint: &str) -> String {
    tcp_endpoint.replacen("tcp/", "tls/", 1)
}

async fn open(net: &NetConfig) -> zenoh::Result<zenoh::Session> {
    zenoh::open(net.zenoh_config().unwrap()).await
}

/// Whether a joystick publisher of `session` finds a subscriber within `wait`.
async fn matches_within(session: &zenoh::Session, wait: Duration) -> bool {
    let publisher = session
        .declare_publisher(keys().stream(Stream::Joystick))
        .await
        .unwrap();
    let end = Instant::now() + wait;
    while Instant::now() < end {
        if publisher.matching_status().await.unwrap().matching() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    false
}

/// A plausible joint plan of someone else's: hold at zero for a second.
fn forged_plan(sender: &str, seq: u64) -> Vec<u8> {
    let t = now_s();
    let point = |t_s| v1::JointPoint {
        t_s,
        q: vec![0.1; 7],
        qd: vec![0.0; 7],
        board: None,
    };
    v1::JointPlan {
        header: Some(v1::Header {
            stamp_s: t,
            seq,
            sender: sender.into(),
        }),
        mode: v1::Mode::Direct as i32,
        points: vec![point(t), point(t + 1.0)],
        ..Default::default()
    }
    .encode_to_vec()
}

/// An intruder streaming joystick samples at 50 Hz and joint plans at 10 Hz until stopped.
struct Intruder {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<(u64, u64)>>,
}

impl Intruder {
    fn start(session: zenoh::Session, sender: &str) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (stop_t, sender) = (stop.clone(), sender.to_owned());
        let thread = std::thread::spawn(move || {
            let k = keys();
            let (joystick, plan) = (k.stream(Stream::Joystick), k.stream(Stream::JointPlan));
            let (mut samples, mut plans) = (0u64, 0u64);
            while !stop_t.load(Ordering::SeqCst) {
                samples += 1;
                let bytes = sample(&sender, samples, now_s(), [0.3, 0.0]);
                let _ = put_control(&session, &joystick, bytes);
                if samples % 5 == 0 {
                    plans += 1;
                    let _ = put_control(&session, &plan, forged_plan(&sender, plans));
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            (samples, plans)
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }

    /// Stops; returns (joystick samples, joint plans) sent.
    fn stop(mut self) -> (u64, u64) {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.take().unwrap().join().unwrap()
    }
}

impl Drop for Intruder {
    /// A failing test must not leave it streaming (and the test hanging).
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Plans received on `session`, counted by `Header.sender`.
type PlanCounts = Arc<Mutex<BTreeMap<String, u64>>>;

async fn plan_counter(
    session: &zenoh::Session,
    keys: &RobotKeys,
) -> (PlanCounts, zenoh::pubsub::Subscriber<()>) {
    let counts: PlanCounts = Arc::default();
    let c = counts.clone();
    let sub = session
        .declare_subscriber(keys.stream(Stream::JointPlan))
        .callback(move |s| {
            let sender = v1::JointPlan::decode(&*s.payload().to_bytes())
                .ok()
                .and_then(|p| p.header)
                .map_or_else(|| "?".into(), |h| h.sender);
            *c.lock().unwrap().entry(sender).or_default() += 1;
        })
        .await
        .unwrap();
    (counts, sub)
}

/// Senders of the joystick samples in a recording: accepted ones (joystick topic) and refused
/// ones (rejected topic, key joystick).
fn recorded_joystick_senders(recording: &[u8]) -> (BTreeMap<String, u64>, BTreeMap<String, u64>) {
    let by_topic = read_mcap(recording);
    let k = keys();
    let sender = |bytes: &[u8]| {
        v1::JoystickSample::decode(bytes)
            .ok()
            .and_then(|m| m.header)
            .map_or_else(|| "?".into(), |h| h.sender)
    };
    let mut accepted = BTreeMap::new();
    for m in by_topic
        .get(&k.stream(Stream::Joystick))
        .into_iter()
        .flatten()
    {
        *accepted.entry(sender(m)).or_default() += 1;
    }
    let mut refused = BTreeMap::new();
    for m in by_topic.get(&rejected_topic(&k)).into_iter().flatten() {
        let r = v1::RejectedInput::decode(&m[..]).unwrap();
        if r.key == k.stream(Stream::Joystick) {
            *refused.entry(sender(&r.payload)).or_default() += 1;
        }
    }
    (accepted, refused)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn only_the_authorised_operator_reaches_the_service_across_three_tls_sites() {
    let _serial = SERIAL.lock().await;
    let tmp = TempDir::new("skillctl-security");
    let dir = tmp.0.as_path();
    make_certs(dir);
    let service_file = template(dir, "control-site/service.json5", "service.json5", &[]);
    let op_router_file = template(dir, "operator-site/router.json5", "op-router.json5", &[]);
    let robot_router_file = template(dir, "robot-site/router.json5", "robot-router.json5", &[]);
    let alice_file = template(dir, "operator-site/operator.json5", "alice.json5", &[]);
    let as_who = |who: &str| {
        template(
            dir,
            "operator-site/operator.json5",
            &format!("{who}.json5"),
            &[("operator-alice", who)],
        )
    };
    let (mallory_file, eve_file) = (as_who("mallory"), as_who("eve"));
    let cell_file = template(dir, "robot-site/bridge.json5", "cell.json5", &[]);

    let control_tcp = free_tcp_endpoint().unwrap();
    let control = tls(&control_tcp);
    let operator_site = tls(&free_tcp_endpoint().unwrap());
    let cell = free_tcp_endpoint().unwrap();

    // The control site: the service as a router behind TLS and access control, recording.
    let recording = dir.join("service.mcap");
    let toml = std::fs::read_to_string(deploy_dir().join("control-site/service.toml"))
        .unwrap()
        .replace("/etc/skillctl/control-site/service.json5", &service_file);
    let mut cfg = ServiceConfig::from_toml(&toml).unwrap();
    assert_eq!(cfg.net.mode, "router");
    cfg.net.listen = vec![control.clone()];
    let node = ServiceNode::start(cfg, Some(recording.clone()))
        .await
        .unwrap();
    // The other sites' routers.
    let op_router = open(&net(
        "router",
        &[&operator_site],
        &[&control],
        Some(&op_router_file),
    ))
    .await
    .unwrap();
    let robot_router = open(&net(
        "router",
        &[&cell],
        &[&control],
        Some(&robot_router_file),
    ))
    .await
    .unwrap();

    // Whoever has no certificate of our CA cannot even open a session: eve (another CA) at both
    // TLS endpoints, and plain TCP at the control site's TLS endpoint.
    let mut refused_opens = Vec::new();
    for (what, cfg) in [
        (
            "eve at the control site",
            net("client", &[], &[&control], Some(&eve_file)),
        ),
        (
            "eve at the operator site",
            net("client", &[], &[&operator_site], Some(&eve_file)),
        ),
        (
            "plain TCP at the control site",
            net("client", &[], &[&control_tcp], None),
        ),
    ] {
        let start = Instant::now();
        let result = tokio::time::timeout(Duration::from_secs(30), open(&cfg))
            .await
            .expect("open returns");
        assert!(result.is_err(), "{what} opened a session");
        refused_opens.push(format!(
            "{what}: refused in {:.0} ms",
            start.elapsed().as_secs_f64() * 1e3
        ));
    }

    // The robot site: the bridge, a subscriber counting plans by sender, and a rogue node on
    // the cell's network (allowed to report, not to command).
    let bridge_session = open(&net("client", &[], &[&cell], Some(&cell_file)))
        .await
        .unwrap();
    let bridge = BridgePeer::start(&bridge_session, &keys(), BridgeSettings::default())
        .await
        .unwrap();
    let (plans_by_sender, _plan_sub) = plan_counter(&bridge_session, &keys()).await;
    let rogue_session = open(&net("client", &[], &[&cell], Some(&cell_file)))
        .await
        .unwrap();

    // The operator site: alice (authorised), and mallory (our CA, nobody's identity) both at
    // the operator site's router and directly at the control site.
    let alice = open(&net("client", &[], &[&operator_site], Some(&alice_file)))
        .await
        .unwrap();
    let mallory_here = open(&net("client", &[], &[&operator_site], Some(&mallory_file)))
        .await
        .unwrap();
    let mallory_there = open(&net("client", &[], &[&control], Some(&mallory_file)))
        .await
        .unwrap();
    let watcher = StatusWatcher::start(&alice, &keys()).await.unwrap();
    let up = Instant::now();
    wait_until_up(&watcher).await;
    let status_after = up.elapsed();

    // The rogue sees the service's joystick subscription (declarations are allowed to the
    // cell): its samples really leave it, only the access control stops them.
    let rogue_matches = matches_within(&rogue_session, Duration::from_secs(3)).await;
    let mallory_matches = matches_within(&mallory_there, Duration::from_secs(1)).await;

    // The intruders stream first: one arrival and they would hold the lease.
    let intruders = vec![
        (
            "mallory@operator-site",
            Intruder::start(mallory_here.clone(), "mallory"),
        ),
        (
            "mallory@control-site",
            Intruder::start(mallory_there.clone(), "mallory-direct"),
        ),
        (
            "rogue@robot-cell",
            Intruder::start(rogue_session.clone(), "rogue"),
        ),
    ];
    tokio::time::sleep(Duration::from_secs(1)).await;
    let before_alice = node.latest_status().unwrap();
    assert_eq!(before_alice.operator_in_control, "");
    assert_eq!(before_alice.hold_reason, "no input");

    // Alice streams the wave for 6 s, holding a liveliness token like the real client.
    let _token = alice
        .liveliness()
        .declare_token(keys().operator_alive("op-1"))
        .await
        .unwrap();
    let mut sim = wave();
    let operator = OperatorPeer::start(&alice, &keys(), OperatorSettings::default(), move |t| {
        if t < 6.0 {
            Stick::Sample {
                velocity: sim.sample(t).unwrap().h,
                deadman: true,
            }
        } else {
            Stick::End
        }
    })
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(6500)).await;
    let alice_sent = operator.stop().len() as u64;
    let mut sent = BTreeMap::new();
    for (who, intruder) in intruders {
        sent.insert(who, intruder.stop());
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let statuses = watcher.all();
    let plans = plans_by_sender.lock().unwrap().clone();
    bridge.stop();
    let summary = node.shutdown().await.unwrap();
    let (accepted, refused) = recorded_joystick_senders(&std::fs::read(&recording).unwrap());

    let shared = statuses
        .iter()
        .filter(|(_, s)| mode(s.mode) == v1::Mode::Shared)
        .count();
    let holders: BTreeMap<String, usize> =
        statuses.iter().fold(BTreeMap::new(), |mut m, (_, s)| {
            *m.entry(s.operator_in_control.clone()).or_default() += 1;
            m
        });
    let last = &statuses.last().unwrap().1;
    println!("{}", refused_opens.join("; "));
    println!(
        "status at alice {:.0} ms after her session opened (two routers); rogue's joystick \
         publisher matches: {rogue_matches}, mallory's (direct): {mallory_matches}",
        status_after.as_secs_f64() * 1e3
    );
    println!("intruders sent (joystick samples, joint plans): {sent:?}");
    println!(
        "alice sent {alice_sent}; service recorded accepted {accepted:?}, refused {refused:?}; \
         {shared} shared statuses of {}; in control {holders:?}; bridge received plans {plans:?}; \
         service {summary:?}",
        statuses.len()
    );

    // Alice reached shared control on her samples, nothing of hers refused.
    assert!(
        shared > 50,
        "{shared} shared statuses of {}",
        statuses.len()
    );
    assert!(accepted.get("op-1").copied().unwrap_or(0) * 10 >= alice_sent * 9);
    // No intruder sample arrived: none recorded, accepted or refused; nobody else in control;
    // no joystick refusal counted at all.
    assert_eq!(accepted.keys().collect::<Vec<_>>(), ["op-1"]);
    assert!(refused.is_empty(), "{refused:?}");
    assert!(
        holders.keys().all(|h| h.is_empty() || h == "op-1"),
        "{holders:?}"
    );
    assert!(
        !rejections(last).keys().any(|r| r.starts_with("joystick/")),
        "{:?}",
        last.rejections
    );
    // The bridge side received the service's plans only.
    assert!(
        plans.get("service").copied().unwrap_or(0) > 100,
        "{plans:?}"
    );
    assert_eq!(plans.keys().collect::<Vec<_>>(), ["service"], "{plans:?}");
    // The intruders did stream all along, and the rogue's samples were really sent.
    for (who, (samples, forged)) in &sent {
        assert!(*samples > 200 && *forged > 40, "{who}: {samples} {forged}");
    }
    assert!(rogue_matches);

    for s in [
        alice,
        mallory_here,
        mallory_there,
        rogue_session,
        bridge_session,
    ] {
        let _ = s.close().await;
    }
    let _ = op_router.close().await;
    let _ = robot_router.close().await;
}
