"""The documented three-site deployment under attack, with the real binaries.

`deployment.Deployment` sets the deployment up from deploy/'s templates exactly as
deploy/README.md says (sites in network namespaces; see its docs for the edits and commands).
Once the authorised operator (`alice`) has the robot in shared control through two routers,
attackers run for a few seconds, each where it would sit, each publishing joystick samples
(as alice and as itself), forged plans (sender "service", seq far ahead, unsigned and with a
made-up signature) and an operator liveliness token:

| attacker | where | how it connects |
|---|---|---|
| foreign-ca | operator site | TLS with a certificate of another CA |
| mallory-operator | operator site | TLS with our CA, identity `mallory` |
| mallory-control | control site | the same, straight at the service's router |
| plain-tcp | operator site | plain TCP at the TLS endpoint |
| rogue-peer | robot cell | a zenoh peer (zenoh's defaults: listens, connects to gossip) |
| rogue-client | robot cell | a zenoh client of the cell's router |
| bridge-address | robot site | a peer connecting to every TCP port the bridge listens on |
| replayer | robot cell | captures the genuine plans it sees and publishes them again |

What must hold: 0 forged or replayed plans executed; the bridge never listens; 0 attacker
joystick samples reach the service (its joystick refusal counts stay put and alice keeps the
lease); the genuine plans are never refused because of an attacker; shared control goes on;
no operator token of an attacker is seen by the service.

A second test takes the routers' wall away: the bridge is misconfigured to listen as a peer on
the cell (`--mode peer --listen ...`, the defect this project once had), and a rogue peer and a
replayer connect straight to it. The signature still holds: their forged plans are refused as
`joint_plan/signature` (or, off the service's sequence beyond the bridge's budget for
verifying such, `joint_plan/unverified`), the replays as `joint_plan/out_of_order`, the rogue
peer's 1 MiB
forgeries (about 25 MB/s) as `joint_plan/length`, and the bridge goes on executing the
service's plans and only those.
"""

from __future__ import annotations

import collections
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

import deployment
import motion
import sites
import skillctl
from nodes import START_TIMEOUT_S

ATTACK_S = 6.0
HERE = Path(__file__).resolve().parent


def zenoh_conf(mode: str, connect: list[str], tls: dict | None = None,
               listen: list[str] | None = None) -> str:
    conf = {"mode": mode, "connect": {"endpoints": connect},
            "scouting": {"multicast": {"enabled": False}}}
    if listen is not None:
        conf["listen"] = {"endpoints": listen}
    if tls:
        conf["transport"] = {"link": {"tls": tls}}
    return json.dumps(conf)


def tls_of(certs: Path, name: str, ca: Path) -> dict:
    return {"root_ca_certificate": str(ca), "connect_certificate": str(certs / f"{name}.pem"),
            "connect_private_key": str(certs / f"{name}-key.pem"), "enable_mtls": True,
            "verify_name_on_connect": False}


def sign_leaf(certs: Path, name: str, out: Path):
    """A certificate of our CA for identity `name` (an insider's stolen or stray one)."""
    out.mkdir(exist_ok=True)
    key, csr, pem = out / f"{name}-key.pem", out / f"{name}.csr", out / f"{name}.pem"
    subprocess.run(["openssl", "req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256",
                    "-nodes", "-keyout", key, "-out", csr, "-subj", f"/CN={name}"],
                   check=True, capture_output=True)
    ext = out / f"{name}.ext"
    ext.write_text(f"extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=DNS:{name}\n")
    subprocess.run(["openssl", "x509", "-req", "-in", csr, "-CA", certs / "ca.pem", "-CAkey",
                    certs / "ca-key.pem", "-CAcreateserial", "-out", pem, "-days", "2",
                    "-extfile", ext], check=True, capture_output=True)


def attacker(netns: str | None, name: str, conf: str, log: Path, replay=False,
             capture: str | None = None, oversized=False):
    args = [sys.executable, str(HERE / "attacker.py"), "--name", name, "--config", conf,
            "--seconds", str(ATTACK_S)] + (["--replay"] if replay else []) \
        + (["--oversized"] if oversized else [])
    if capture:
        args += ["--capture-config", capture]
    prefix = ["ip", "netns", "exec", netns] if netns else []
    return subprocess.Popen(prefix + args, stdout=subprocess.PIPE, stderr=open(log, "wb"),
                            text=True)


def summaries_of(procs) -> list[dict]:
    out = []
    for p in procs:
        text, _ = p.communicate(timeout=ATTACK_S + 60)
        lines = [line for line in text.splitlines() if line.startswith("{")]
        out.append(json.loads(lines[-1]) if lines else {"raw": text})
    for s in out:
        print("ATTACKER", json.dumps(s))
    return out


def wait_shared(obs):
    obs.wait_for_nodes(["service", "bridge"], timeout=START_TIMEOUT_S)
    assert obs.wait_for(
        "status", lambda m: skillctl.mode_name(m.mode) == "shared"
        and m.operator_in_control == "alice", timeout=45.0), \
        f"alice never reached shared control: {obs.latest('status')}"
    assert obs.wait_for("bridge_status", lambda m: m.commanding, timeout=20.0)


def bridge_counts(status) -> dict[str, int]:
    plans = status.plans
    return {r.reason: r.count for r in plans.rejections} | {"accepted": plans.accepted}


def _deploy(topo, **kw):
    try:
        topo.start(**kw)
        yield topo
    finally:
        codes = topo.stop()
        topo.report(codes)


def _topology(tmp_path):
    why = sites.netns_unavailable()
    if why:
        pytest.skip(why)
    return deployment.Deployment(tmp_path)


@pytest.fixture
def deployed(tmp_path):
    yield from _deploy(_topology(tmp_path))


#: Where the misconfigured bridge listens, on the cell's network.
BRIDGE_PEER_PORT = 7460


@pytest.fixture
def misconfigured(tmp_path):
    topo = _topology(tmp_path)
    yield from _deploy(topo, bridge_args=(
        "--mode", "peer", "--listen", f"tcp/{topo.cell_ip}:{BRIDGE_PEER_PORT}"))


def test_attackers_cannot_move_the_robot_in_the_documented_deployment(deployed, tmp_path):
    d = deployed
    watched = ("status", "joint_plan", "joint_state", "bridge_status")
    with skillctl.Client(d.cell_endpoint, sender="observer", subscribe=watched) as obs:
        wait_shared(obs)
        # The bridge, started with only its zenoh file, listens nowhere.
        assert d.listeners_of(d.bridge) == [], d.listeners_of(d.bridge)
        before_status = obs.latest("status")
        before_bridge = bridge_counts(obs.latest("bridge_status"))
        t_attack = time.time()

        certs = d.certs
        foreign = tmp_path / "foreign"
        subprocess.run(["sh", str(sites.DEPLOY / "make-certs.sh"), str(foreign)], check=True,
                       capture_output=True)
        sign_leaf(certs, "mallory", tmp_path / "insider")
        insider = tmp_path / "insider"
        ops_tls = "tls/127.0.0.1:7447"
        ctl_tls = f"tls/{d.control_ip}:{deployment.CONTROL_PORT}"
        bridge_ports = [line.split()[3] for line in d.listeners_of(d.bridge)]
        attacks = [
            (d.operator.netns, "foreign-ca",
             zenoh_conf("client", [ops_tls], tls_of(foreign, "operator-alice", foreign / "ca.pem"))),
            (d.operator.netns, "mallory-operator",
             zenoh_conf("client", [ops_tls], tls_of(insider, "mallory", certs / "ca.pem"))),
            (d.control.netns, "mallory-control",
             zenoh_conf("client", [ctl_tls], tls_of(insider, "mallory", certs / "ca.pem"))),
            (d.operator.netns, "plain-tcp", zenoh_conf("client", ["tcp/127.0.0.1:7447"])),
            (None, "rogue-peer", json.dumps({"mode": "peer", "connect": {
                "endpoints": [d.cell_endpoint]}, "scouting": {"multicast": {"enabled": False}}})),
            (None, "rogue-client", zenoh_conf("client", [d.cell_endpoint])),
            (d.robot.netns, "bridge-address",
             zenoh_conf("peer", [f"tcp/{p}" for p in bridge_ports] or [d.cell_endpoint],
                        listen=[])),
        ]
        procs = [attacker(ns, name, conf, tmp_path / f"attacker-{name}.log")
                 for ns, name, conf in attacks]
        procs.append(attacker(None, "replayer", zenoh_conf("client", [d.cell_endpoint]),
                              tmp_path / "attacker-replayer.log", replay=True))
        summaries = summaries_of(procs)
        time.sleep(1.0)
        after_status = obs.latest("status")
        after_bridge = bridge_counts(obs.latest("bridge_status"))
        states = obs.received("joint_state", since=t_attack)
        statuses = obs.received("status", since=t_attack)
        # The observer may hear a plan after the bridge's echo of it (another route).
        time.sleep(0.5)
        genuine = {r.msg.header.seq for r in obs.received("joint_plan", since=t_attack - 5.0)}

    by_name = {s.get("name"): s for s in summaries}
    # TLS refused the foreign certificate and plain TCP outright.
    for name in ("foreign-ca", "plain-tcp"):
        assert not by_name[name]["opened"], by_name[name]
    assert by_name["replayer"]["plans_captured"] > 0, "the replayer saw genuine plans"
    sent = sum(s.get("plans_sent", 0) + s.get("replayed", 0) for s in summaries)

    # 0 forged or replayed plans executed: the bridge accepted only genuine plans (their seq
    # below the forged range), refused none for a signature or as a replay, and its echo
    # only ever named genuine plans.
    echoed = {st.msg.plan_echo.origin_seq for st in states if st.msg.HasField("plan_echo")}
    assert echoed and max(echoed) < 1_000_000_000, sorted(echoed)[-5:]
    # Every echoed plan is one the service published (the observer may miss the odd one on
    # its own route, so the echo is checked against the service's range of seqs).
    assert max(echoed) <= max(genuine), (max(echoed), max(genuine))
    assert len(echoed - genuine) <= 0.02 * len(echoed), sorted(echoed - genuine)[:5]
    for why in ("joint_plan/signature", "joint_plan/unverified", "joint_plan/out_of_order"):
        assert after_bridge.get(why, 0) == before_bridge.get(why, 0), (why, after_bridge)
    assert after_bridge["accepted"] - before_bridge["accepted"] >= 40 * ATTACK_S * 0.8
    # 0 attacker joystick samples at the service: no new joystick refusal, alice kept control.
    def joystick_refusals(st):
        return {k: v for k, v in skillctl.rejections(st).items() if k.startswith("joystick/")}
    assert joystick_refusals(after_status) == joystick_refusals(before_status)
    shared = [r for r in statuses if skillctl.mode_name(r.msg.mode) == "shared"]
    assert all(r.msg.operator_in_control == "alice" for r in statuses)
    modes = collections.Counter(
        f"{skillctl.mode_name(r.msg.mode)} {r.msg.hold_reason}".strip() for r in statuses)
    assert len(shared) >= 0.95 * len(statuses), modes
    # No attacker's token reached the service.
    log = d.service.log.read_text(errors="replace")
    assert "rogue" not in log, [line for line in log.splitlines() if "rogue" in line][:3]
    motion.figure("security", attackers=len(summaries), plans_sent=sent,
                  bridge_accepted=after_bridge["accepted"] - before_bridge["accepted"],
                  bridge_refused_signature=after_bridge.get("joint_plan/signature", 0),
                  shared_share=round(len(shared) / max(1, len(statuses)), 3),
                  bridge_listeners=0)


def test_signatures_hold_where_a_misconfigured_bridge_lets_attackers_in(misconfigured, tmp_path):
    d = misconfigured
    watched = ("status", "joint_plan", "joint_state", "bridge_status")
    with skillctl.Client(d.cell_endpoint, sender="observer", subscribe=watched) as obs:
        wait_shared(obs)
        assert any(f":{BRIDGE_PEER_PORT}" in line for line in d.listeners_of(d.bridge))
        assert "zenoh file overridden" in d.bridge.log.read_text(), "the override is logged"
        before = bridge_counts(obs.latest("bridge_status"))
        t_attack = time.time()
        straight = zenoh_conf("peer", [f"tcp/{d.cell_ip}:{BRIDGE_PEER_PORT}"], listen=[])
        procs = [attacker(None, "rogue-peer-at-bridge", straight,
                          tmp_path / "attacker-rogue-peer-at-bridge.log", oversized=True),
                 attacker(None, "replayer-at-bridge", straight,
                          tmp_path / "attacker-replayer-at-bridge.log", replay=True,
                          capture=zenoh_conf("client", [d.cell_endpoint]))]
        summaries = summaries_of(procs)
        time.sleep(1.0)
        after = bridge_counts(obs.latest("bridge_status"))
        states = obs.received("joint_state", since=t_attack)
        plans = obs.received("joint_plan", since=t_attack - 5.0)
        statuses = obs.received("status", since=t_attack)
    sent = sum(s.get("plans_sent", 0) for s in summaries)
    replayed = sum(s.get("replayed", 0) for s in summaries)
    assert sent > 0 and replayed > 0, summaries
    def refused(why):
        return after.get(why, 0) - before.get(why, 0)
    refused_signature = refused("joint_plan/signature")
    # Forgeries off the service's sequence beyond the gate's budget, refused unverified.
    refused_unverified = refused("joint_plan/unverified")
    refused_order = after.get("joint_plan/out_of_order", 0) - before.get("joint_plan/out_of_order", 0)
    refused_length = after.get("joint_plan/length", 0) - before.get("joint_plan/length", 0)
    oversized = sum(s.get("oversized_sent", 0) for s in summaries)
    accepted = after["accepted"] - before["accepted"]
    # The forged plans reached the bridge this time, and were refused for their signature, or
    # unverified beyond the gate's budget.
    assert refused_signature + refused_unverified >= 0.5 * sent, \
        (refused_signature, refused_unverified, sent)
    assert refused_order > 0, "replays reached the bridge and were refused"
    # The 1 MiB forgeries too, refused on their length alone (zenoh may drop some on the way).
    assert oversized > 0 and 0.5 * oversized <= refused_length <= oversized, \
        (refused_length, oversized)
    # Only genuine plans were executed, and the genuine ones kept coming through.
    genuine = {r.msg.header.seq for r in plans}
    echoed = {st.msg.plan_echo.origin_seq for st in states if st.msg.HasField("plan_echo")}
    assert echoed and echoed <= genuine | {0}, sorted(echoed - genuine)[:5]
    assert accepted >= 40 * ATTACK_S * 0.8, accepted
    shared = [r for r in statuses if skillctl.mode_name(r.msg.mode) == "shared"]
    modes = collections.Counter(
        f"{skillctl.mode_name(r.msg.mode)} {r.msg.hold_reason}".strip() for r in statuses)
    assert len(shared) >= 0.95 * len(statuses), modes
    motion.figure("security_misconfigured_bridge", forged_sent=sent, replayed=replayed,
                  refused_signature=refused_signature, refused_unverified=refused_unverified,
                  refused_out_of_order=refused_order,
                  oversized_sent=oversized, refused_length=refused_length,
                  accepted_genuine=accepted,
                  shared_share=round(len(shared) / max(1, len(statuses)), 3))
