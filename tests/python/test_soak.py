"""The soak: the whole three-site system (sites.MultiSite: service, bridge with the simulated
LWR, scripted operator, tracker, routers and TLS) for SOAK_S (600 s) through the lossy,
jittery robot link of test_sites (10% loss as 200 ms retransmission stalls, 200 ms jitter),
with three forced FRI fallbacks and one cut of the robot link:

- a fallback: SIGUSR1 to `robot-bridge --sim`, whose simulated controller then ignores the
  bridge's answers for 300 ms (`--sim-blackout-ms`) and forces monitor mode, stopping the arm;
- the cut: the robot link's relay drops everything for CUT_S, then is restored.

It asserts, over the whole run: 0 joint-limit violations (motion.check_limits on every
CHUNK_S); 0 plans lost on the way to the bridge outside the fault windows (the bridge's count
of gaps in the service's seq, `PlanCounters.missing`), and no plan the bridge refused for a reason other than re-entry (`joint_plan/before_resync`) or a plan that
ended while the link was cut (`stale`); recovery after each fault within faults.judge_recovery's
bound (30 s), as in the fault tests; and the service's and the bridge's RSS flat, growing by at
most RSS_GROWTH_MB after the first minute. The figures are printed as a FIGURE line and written
to `soak.json` in the test's directory.

Not in the default run: `scripts/soak` runs it (SKILLCTL_SOAK=1; SKILLCTL_SOAK_S shortens it).
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

import faults
import motion
import skillctl
from nodes import START_TIMEOUT_S
from test_sites import LINK_DELAY_MS, LOSSY

pb = skillctl.schema()

#: Length of the soak (s).
SOAK_S = float(os.environ.get("SKILLCTL_SOAK_S", "600"))
#: Faults, as shares of SOAK_S: the three fallbacks, then the cut.
FALLBACKS_AT = (0.2, 0.4, 0.6)
CUT_AT = 0.8
#: How long the robot link is cut (s).
CUT_S = 5.0
#: A fault's window: from the fault until this long after it healed (s); plans missing in it
#: are the fault's.
FAULT_WINDOW_S = 3.0
#: A bridge status reports what happened up to a status period (0.5 s) before it.
STATUS_SLACK_S = 1.0
#: Joint states and plans are taken and judged in chunks this long (s); the observer keeps
#: KEEP messages of each stream (at 100 Hz of joint states: 80 s).
CHUNK_S = 10.0
KEEP = 8192
#: RSS growth allowed after the first minute (MB).
RSS_GROWTH_MB = 1.0
RSS_AFTER_S = 60.0
#: Refusals expected of a fault: plans made before the bridge re-entered command mode, and
#: plans that ended while the link was cut.
FAULT_REFUSALS = {"joint_plan/before_resync", "joint_plan/stale"}

pytestmark = [
    pytest.mark.skipif(os.environ.get("SKILLCTL_SOAK") != "1",
                       reason="the soak is not in the default run: scripts/soak"),
    pytest.mark.timeout(SOAK_S + 600),
]


def rss_mb(pid: int) -> float:
    """Resident set size (MB) of `pid` (its /proc status; `ip netns exec` execs the node)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for {pid}")


def bridge_counts(status) -> dict[str, int]:
    plans = status.plans
    return {r.reason: r.count for r in plans.rejections} | {"accepted": plans.accepted}


class Soak:
    """What the soak gathers while it runs."""

    def __init__(self, client, nodes: dict):
        self.client = client
        self.nodes = nodes
        self.t0 = time.time()
        self.seen_to = self.t0
        self.stamps: dict[int, float] = {}
        #: (time, the bridge's count of missing plans), per bridge status.
        self.missing: dict[int, tuple[float, int]] = {}
        self.violations = 0
        self.samples = 0
        self.peaks = dict(cmd_vel=0.0, cmd_acc=0.0, msr_vel=0.0, msr_acc=0.0, pos=0.0)
        self.fri_drops = 0
        self.rss: dict[str, list[tuple[float, float]]] = {name: [] for name in nodes}
        self.next_rss = self.t0

    def chunk(self):
        """Judges the joint states and takes the plans since the last chunk (a second of
        overlap for the differences); samples the RSS every CHUNK_S."""
        now = time.time()
        since = self.seen_to - 1.0
        series = motion.states(self.client.received("joint_state", since=since))
        if len(series) > 2:
            lim = motion.check_limits(series)
            self.violations += lim.violations
            self.samples += lim.samples
            for k in self.peaks:
                self.peaks[k] = max(self.peaks[k], getattr(lim, k))
            self.fri_drops += motion.fri_drops(series, self.seen_to)
        for r in self.client.received("joint_plan", since=since):
            self.stamps[r.msg.header.seq] = r.msg.header.stamp_s
        for r in self.client.received("bridge_status", since=since):
            self.missing[r.msg.header.seq] = (r.t, r.msg.plans.missing)
        if now >= self.next_rss:
            for name, node in self.nodes.items():
                self.rss[name].append((now - self.t0, rss_mb(node.pid)))
            self.next_rss = now + CHUNK_S
        self.seen_to = now

    def wait_until(self, t: float):
        """Runs chunks until `t` (wall clock)."""
        while (left := t - time.time()) > 0:
            time.sleep(min(left, CHUNK_S))
            self.chunk()

    def missing_plans(self, windows: list[tuple[float, float]]) -> tuple[int, list[int]]:
        """Plans the bridge never received (its `PlanCounters.missing`, gaps in the service's
        seq): outside the fault windows, and in each, by when each bridge status reported
        them."""
        points = [self.missing[k] for k in sorted(self.missing)]
        outside, inside = 0, [0] * len(windows)
        for (_, a), (t, b) in zip(points, points[1:]):
            k = next((i for i, (w0, w1) in enumerate(windows)
                      if w0 <= t <= w1 + STATUS_SLACK_S), None)
            if k is None:
                outside += b - a
            else:
                inside[k] += b - a
        return outside, inside

    def observer_gaps(self) -> int:
        """Plans this observer missed (its own subscription, not the bridge's)."""
        seqs = sorted(self.stamps)
        return sum(b - a - 1 for a, b in zip(seqs, seqs[1:]))

    def rss_growth(self) -> dict[str, float]:
        growth = {}
        for name, points in self.rss.items():
            base = [mb for t, mb in points if t >= RSS_AFTER_S]
            growth[name] = max(base) - base[0] if base else float("nan")
        return growth


def test_ten_minutes_through_a_bad_link_with_fallbacks_and_a_cut(multisite, tmp_path):
    topo = multisite
    robot_link = dict(LOSSY, loss=float(os.environ.get("SKILLCTL_SOAK_LOSS", LOSSY["loss"])),
                      jitter_ms=float(os.environ.get("SKILLCTL_SOAK_JITTER_MS",
                                                     LOSSY["jitter_ms"])))
    topo.start(operator_link=dict(delay_ms=LINK_DELAY_MS), robot_link=robot_link)
    service = topo.control.start_service()
    bridge = topo.robot.start_bridge()
    topo.robot.start_tracker()
    topo.operator.start_operator()
    start = time.time()
    client = skillctl.Client(topo.observer_endpoint, sender="observer", keep=KEEP,
                             subscribe=("status", "joint_plan", "joint_state", "bridge_status"))
    with client:
        client.wait_for_nodes(["service", "bridge"], timeout=START_TIMEOUT_S)
        faults.wait_shared_and_moving(client, start, timeout=60)
        soak = Soak(client, {"service": service, "bridge": bridge})
        before_status = client.latest("bridge_status")
        before = bridge_counts(before_status)
        windows, recoveries = [], []
        for share in FALLBACKS_AT:
            soak.wait_until(soak.t0 + share * SOAK_S)
            t_fault = time.time()
            bridge.signal(signal.SIGUSR1)
            healed = t_fault + 0.3
            plan_s, moving_s = faults.judge_recovery(client, healed, timeout=30)
            recoveries.append(dict(fault="fallback", at_s=t_fault - soak.t0,
                                   plan_s=plan_s, moving_s=moving_s))
            windows.append((t_fault, healed + moving_s + FAULT_WINDOW_S))
            soak.chunk()
        soak.wait_until(soak.t0 + CUT_AT * SOAK_S)
        relay = topo.relays["robot"]
        t_cut = time.time()
        relay.cut()
        soak.wait_until(t_cut + CUT_S)
        t_restore = time.time()
        relay.restore()
        plan_s, moving_s = faults.judge_recovery(client, t_restore, timeout=30)
        recoveries.append(dict(fault="cut", at_s=t_cut - soak.t0, plan_s=plan_s,
                               moving_s=moving_s))
        windows.append((t_cut, t_restore + moving_s + FAULT_WINDOW_S))
        soak.wait_until(soak.t0 + SOAK_S)
        time.sleep(1.0)
        soak.chunk()
        after_status = client.latest("bridge_status")
        after = bridge_counts(after_status)
        statuses = client.received("status", since=windows[-1][1])

    stopped = [n.name for n in topo.all_nodes() if not n.running()]
    lost_outside, lost_in_faults = soak.missing_plans(windows)
    refused = {k: after.get(k, 0) - before.get(k, 0) for k in after if k != "accepted"}
    refused = {k: v for k, v in refused.items() if v}
    growth = soak.rss_growth()
    shared_after = sum(r.msg.mode == pb.MODE_SHARED for r in statuses) / max(1, len(statuses))
    figures = dict(
        duration_s=round(time.time() - soak.t0, 1), samples=soak.samples,
        violations=soak.violations, **{f"peak_{k}": round(v, 3) for k, v in soak.peaks.items()},
        fri_drops=soak.fri_drops, plans_seen_by_observer=len(soak.stamps),
        observer_missed=soak.observer_gaps(),
        plans_accepted=after["accepted"] - before["accepted"],
        plans_lost_outside_faults=lost_outside, plans_lost_in_faults=lost_in_faults,
        refused=refused, recoveries=recoveries,
        dropped_inbox_full=after_status.plans.dropped_inbox_full
        - before_status.plans.dropped_inbox_full,
        link=robot_link,
        rss_mb={k: [round(v[0][1], 1), round(v[-1][1], 1)] for k, v in soak.rss.items()},
        rss_growth_after_1min_mb={k: round(v, 2) for k, v in growth.items()},
        shared_share_after_faults=round(shared_after, 3),
    )
    (tmp_path / "soak.json").write_text(json.dumps(figures | {"rss": soak.rss}, indent=1))
    motion.figure("soak", **{k: json.dumps(v) if isinstance(v, (dict, list)) else v
                             for k, v in figures.items()})
    assert stopped == [], f"nodes exited: {stopped}"
    assert soak.violations == 0, figures
    assert lost_outside == 0, figures
    assert set(refused) <= FAULT_REFUSALS, figures
    # Three forced fallbacks; more would be the machine's (reported, and judged by the rest).
    assert soak.fri_drops >= len(FALLBACKS_AT), figures
    for name, g in growth.items():
        assert g <= RSS_GROWTH_MB, (name, figures)
    assert shared_after >= 0.9, figures
