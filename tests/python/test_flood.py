"""Floods of junk, with the real service (`service run --record`, the `system` fixture) and
bridge, a genuine operator streaming a wave in shared control, and a separate process (junk.py)
publishing payloads on one key as fast as zenoh takes them, for FLOOD_S.

At the service, 8 kB payloads on the joystick key:

Each junk payload is refused (undecodable, or the queue full) and counted. Before the
recording's queue was bounded, each was also queued whole for the recording: the service's
memory grew by about 100 MB a second of flood (2.2 GB after 20 s) and it could no longer stop
in time. Now the recording keeps what a replay needs and at most a megabyte a second of junk
(outlet::RecordSender); what it leaves out is counted.

It asserts: the service's RSS stays within RSS_GROWTH_MB of what it was before the flood; the
recording grows by at most RECORDING_GROWTH_MB; the operator is in shared control again soon
after; both binaries stop cleanly; every junk payload the service took is counted under a
refusal reason; and `service replay` finds the recording identical.

At the bridge, floods on the plan key at the control streams' QoS (junk.py's kinds): 300 B
junk; junk ending in a signature trailer's shape; well-formed forgeries far ahead in seq with
signatures that cost a whole verification; forgeries that follow the genuine seqs; and a
captured genuine plan replayed. Before the bridge's plan gate (robot_bridge::plan::PlanGate)
refused them in its callback, all but the first filled the FRI thread's inbox and crowded the
genuine plans out: 33-68 of 325 reached the bridge, 258-293 were missing. It asserts that each
flood is refused for its reason and the genuine plans keep arriving: at least GENUINE_SHARE of
the flood's plans accepted and no more than MISSING_SHARE missing, and for the forger who
follows the seqs, whose every forgery costs a verification, FOLLOW_GENUINE_SHARE and
FOLLOW_MISSING_SHARE.

At the bridge's FRI port, random datagrams from another address (junk.py --udp): dropped for
their source, and shared control is back after the flood.

At the service, a stranger's well-formed samples claiming the operator's id (junk.py --kind
spoof): the robot holds for the conflict instead of assisting the stranger, and the operator
is heard again after the flood.
"""

from __future__ import annotations

import collections
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

import paths
import skillctl
from nodes import RECORDING, START_TIMEOUT_S
from test_soak import rss_mb
from test_system import replay

pb = skillctl.schema()

#: How long the junk flows (s), and each payload's size (bytes; the service takes up to 16 kB).
FLOOD_S = 6.0
JUNK_BYTES = 8000
#: The service's RSS may grow this much over the flood (MB): the recording's backlog budget
#: (64 MiB) and room for the allocator. Unbounded, it grew about 100 MB a second.
RSS_GROWTH_MB = 100.0
#: The recording may grow this much over the flood (MB): the junk's burst (8 MiB) and rate
#: (1 MiB/s), and the session's own records.
RECORDING_GROWTH_MB = 40.0
#: The plan flood's payload size (bytes), and what must still get through: the share of the
#: service's plans (50 Hz) over the flood accepted by the bridge, and missing at most.
PLAN_JUNK_BYTES = 300
GENUINE_SHARE = 0.8
MISSING_SHARE = 0.05


def flood(endpoint: str, stream: str, size: int, kind: str = "junk") -> subprocess.Popen:
    """junk.py flooding `stream` with `size`-byte payloads of `kind` for FLOOD_S."""
    return subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("junk.py")), endpoint,
         skillctl.RobotKeys("lwr").stream(stream), "--bytes", str(size),
         "--seconds", str(FLOOD_S), "--kind", kind],
        stdout=subprocess.PIPE, text=True, cwd=paths.REPO)


def sent_by(flooder: subprocess.Popen) -> int:
    """How many payloads the flooder published (its last line)."""
    out, _ = flooder.communicate(timeout=FLOOD_S + 30)
    return json.loads(out.strip().splitlines()[-1])["sent"]


def test_a_flood_of_junk_neither_swells_the_service_nor_its_recording(system, client):
    recording = system.tmp / RECORDING
    start = time.time()
    with skillctl.Streamer(client, skillctl.wave):
        client.wait_for("status", lambda s: s.mode == pb.MODE_SHARED, timeout=20, since=start)
        rss_before = rss_mb(system.service.pid)
        size_before = recording.stat().st_size
        flooder = flood(system.endpoint, "joystick", JUNK_BYTES)
        peak = rss_before
        while flooder.poll() is None:
            peak = max(peak, rss_mb(system.service.pid))
            time.sleep(0.2)
        sent = sent_by(flooder)
        flood_end = time.time()
        size_after = recording.stat().st_size
        # The genuine operator is heard again once the junk stops.
        back = client.wait_for("status", lambda s: s.mode == pb.MODE_SHARED, timeout=15,
                               since=flood_end + 0.5)
        assert system.service.running() and system.bridge.running()
    counts = skillctl.rejections(back)
    junk = counts.get("joystick/decode", 0) + counts.get("joystick/queue_full", 0)
    grew = (size_after - size_before) / 1e6
    print(f"FIGURE flood: {sent} junk payloads of {JUNK_BYTES} B in {FLOOD_S} s; "
          f"{junk} counted; service RSS {rss_before:.1f} -> peak {peak:.1f} MB; "
          f"recording +{grew:.1f} MB")
    assert sent > 10_000, "the flooder hardly sent anything: no flood to judge"
    assert peak - rss_before <= RSS_GROWTH_MB, (rss_before, peak)
    assert grew <= RECORDING_GROWTH_MB, grew
    # The junk reached the service, and every payload that did was refused and counted (zenoh
    # drops some on the way under such a flood, so at most what was sent).
    assert 10_000 <= junk <= sent, (sent, counts)
    assert system.stop() == {"bridge": 0, "service": 0}
    log = system.service.log.read_text()
    assert "left out of the recording" in log, system.service.tail()
    report = replay(recording)
    assert report["identical"], report["divergence"]


#: A forger who follows the genuine plans' seqs costs the gate a verification per forgery
#: (robot_bridge::plan::PlanGate); what must still get through then (measured in two runs:
#: 202 and 149 of 325 plans accepted, 124 and 179 missing; 33 and 293 before the gate).
FOLLOW_GENUINE_SHARE = 0.25
FOLLOW_MISSING_SHARE = 0.75
#: What each kind of plan flood is refused as, at the bridge's gate.
PLAN_FLOODS = {"junk": "joint_plan/signature", "trailer": "joint_plan/decode",
               "forged": "joint_plan/unverified", "follow": "joint_plan/signature",
               "replay": "joint_plan/out_of_order"}


class Flooded:
    """What the bridge said before and after a flood, and the service's statuses during it."""

    def __init__(self, system, flooder, recover=False):
        """Streams a wave in shared control, then runs `flooder()` (a junk.py process) to its
        end; with `recover`, waits for shared control again (`self.back`, the status)."""
        watched = ("status", "bridge_status", "joint_state")
        with skillctl.Client(system.endpoint, sender="py-op", subscribe=watched) as client:
            client.wait_for_nodes(["service", "bridge"], timeout=START_TIMEOUT_S)
            start = time.time()
            with skillctl.Streamer(client, skillctl.wave):
                client.wait_for("status", lambda s: s.mode == pb.MODE_SHARED, timeout=20,
                                since=start)
                self.before = client.wait_for("bridge_status", timeout=5, since=time.time())
                self.t0 = time.time()
                self.sent = sent_by(flooder())
                self.t1 = time.time()
                self.after = client.wait_for("bridge_status", timeout=5, since=time.time())
                self.statuses = [r for r in client.received("status", since=self.t0)
                                 if r.msg.header.stamp_s <= self.t1]
                self.back = recover and client.wait_for(
                    "status", lambda s: s.mode == pb.MODE_SHARED, timeout=15, since=self.t1)
                assert system.service.running() and system.bridge.running()


@pytest.mark.parametrize("kind", list(PLAN_FLOODS))
def test_a_flood_of_junk_plans_does_not_crowd_out_the_genuine_ones(system, kind):
    run = Flooded(system, lambda: flood(system.endpoint, "joint_plan", PLAN_JUNK_BYTES, kind))
    sent, flood_s, first, last = run.sent, run.t1 - run.t0, run.before, run.after
    before, after = first.plans, last.plans
    # The plans the service published (50 Hz) between the two statuses.
    expected = 50 * (last.header.stamp_s - first.header.stamp_s)
    refused = skillctl.rejections(after)
    refused_before = skillctl.rejections(before)
    reason = PLAN_FLOODS[kind]
    junk = refused.get(reason, 0) - refused_before.get(reason, 0)
    accepted = after.accepted - before.accepted
    missing = after.missing - before.missing
    print(f"FIGURE plan flood ({kind}): {sent} payloads in {flood_s:.1f} s; "
          f"{junk} refused as {reason}; genuine plans accepted {accepted} "
          f"of {expected:.0f} published, missing {missing}")
    assert sent > 10_000, "the flooder hardly sent anything: no flood to judge"
    assert 10_000 <= junk <= sent, (sent, refused)
    share, missing_share = ((FOLLOW_GENUINE_SHARE, FOLLOW_MISSING_SHARE) if kind == "follow"
                            else (GENUINE_SHARE, MISSING_SHARE))
    assert accepted >= share * expected, (accepted, expected, missing)
    assert missing <= missing_share * expected, (missing, expected)
    assert system.stop() == {"bridge": 0, "service": 0}


#: The FRI flood: random datagrams of FRI_JUNK_BYTES from another address, as fast as one
#: socket sends them, for FLOOD_S. Of eight runs with figures on 2026-12-25, five kept every
#: status in shared control; three had one or two fallbacks to monitor mode (36 answers missed
#: at worst) and re-entered, with 99.7 %, 69 % and 40 % of the statuses shared. The flooder and
#: the simulated controller share this VM's two cores, and fallbacks come without floods too
#: (README, "FRI timing on this VM"), so the share is reported, not asserted.
FRI_JUNK_BYTES = 100


def fri_port(bridge) -> int:
    """The bridge's FRI socket, from its start-up line (`bridge running fri=127.0.0.1:PORT`)."""
    deadline = time.time() + START_TIMEOUT_S
    while time.time() < deadline:
        m = re.search(r"bridge running fri=127\.0\.0\.1:(\d+)",
                      bridge.log.read_text(errors="replace"))
        if m:
            return int(m.group(1))
        time.sleep(0.1)
    raise AssertionError(f"no FRI address in the bridge's log: {bridge.tail()}")


def flood_udp(port: int) -> subprocess.Popen:
    """junk.py sending random datagrams of FRI_JUNK_BYTES to 127.0.0.1:`port` for FLOOD_S."""
    return subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("junk.py")), "--udp",
         f"127.0.0.1:{port}", "--bytes", str(FRI_JUNK_BYTES), "--seconds", str(FLOOD_S)],
        stdout=subprocess.PIPE, text=True, cwd=paths.REPO)


def fri_dropped(status, reason: str) -> int:
    return {r.reason: r.count for r in status.fri.dropped}.get(reason, 0)


def test_a_flood_of_foreign_datagrams_on_the_fri_port_is_dropped_and_control_comes_back(system):
    """A process on the robot's network floods the bridge's FRI port: every datagram that
    reaches the socket is dropped for its source before it is decoded (`fri/foreign_source`),
    both binaries live through it, and shared control is back after it (see FRI_JUNK_BYTES for
    the figures during the flood)."""
    port = fri_port(system.bridge)
    run = Flooded(system, lambda: flood_udp(port), recover=True)
    sent, before, after, statuses = run.sent, run.before, run.after, run.statuses
    t0, t1 = run.t0, run.t1
    dropped = (fri_dropped(after, "fri/foreign_source")
               - fri_dropped(before, "fri/foreign_source"))
    modes = collections.Counter(
        f"{skillctl.mode_name(r.msg.mode)} {r.msg.hold_reason}".strip() for r in statuses)
    shared = modes.get("shared", 0)
    print(f"FIGURE FRI flood: {sent} datagrams of {FRI_JUNK_BYTES} B in {t1 - t0:.1f} s; "
          f"{dropped} dropped as foreign; {shared} of {len(statuses)} statuses shared; "
          f"fallbacks {after.fri.fallbacks - before.fri.fallbacks}, answers the controller "
          f"missed {after.sim.answers_missed - before.sim.answers_missed}")
    assert sent > 10_000, "the flooder hardly sent anything: no flood to judge"
    # Every datagram that reached the socket was dropped for its source (the kernel drops
    # some when its buffer is full).
    assert 10_000 <= dropped <= sent, (dropped, sent)
    assert run.back, "shared control is back after the flood"
    assert system.stop() == {"bridge": 0, "service": 0}


#: How long a conflict takes to be seen, from the flood's start (s): the stranger's first
#: samples are taken before the genuine ones are refused (controller::operator, CONFLICT_*).
CONFLICT_ONSET_S = 0.5


def test_a_stranger_claiming_the_operators_id_is_not_assisted(system):
    """Where the routers let a stranger publish on the joystick key, it can claim the
    operator's id with seqs ahead of the operator's own: its samples are taken and the genuine
    ones refused as out of order. Before, the service then assisted the stranger's velocity for
    the whole flood (132 606 samples in 6 s; minimal intervention). Now two streams under one
    id are a conflict: the robot holds (`operator conflict`) until the stranger stops, then the
    genuine operator is heard again."""
    run = Flooded(system, lambda: flood(system.endpoint, "joystick", 0, "spoof"), recover=True)
    settled = [r for r in run.statuses if r.msg.header.stamp_s >= run.t0 + CONFLICT_ONSET_S]
    modes = collections.Counter(
        f"{skillctl.mode_name(r.msg.mode)} {r.msg.hold_reason}".strip() for r in settled)
    print(f"FIGURE spoofed operator: {run.sent} samples in {run.t1 - run.t0:.1f} s; statuses "
          f"after {CONFLICT_ONSET_S} s: {dict(modes)}; shared again "
          f"{run.back.header.stamp_s - run.t1:.1f} s after the flood")
    assert run.sent > 10_000, "the flooder hardly sent anything: no flood to judge"
    assert settled and modes.get("hold operator conflict", 0) == len(settled), modes
    assert system.stop() == {"bridge": 0, "service": 0}
