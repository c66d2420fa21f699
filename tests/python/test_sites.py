"""The multi-site deployment (sites.MultiSite): operator, control and robot sites in their own
network namespaces, a router per site, the routers linked through TCP relays that play the WAN;
the operator (`operator-client script`) at the operator site, the service at the control site,
the bridge (simulated LWR) and the stand-in tracker at the robot site, each attached to its own
site's router; this test observes from the robot site.

Each inter-site link has a one-way delay of LINK_DELAY_MS and is mutual TLS (sites.MultiSite). The faults: a link cut and restored
(each of the two links), and 10% loss with 200 ms jitter on the robot's link. Loss on these TCP
links shows up as retransmission stalls: a "lost" chunk and everything behind it arrive one
retransmission timeout (200 ms) late, in order (the kernel has no netem; `service relay`).
Each test prints a `FIGURE ...` line.
"""

from __future__ import annotations

import math
import time

import pytest

import faults
import motion
import sites
import skillctl
from nodes import START_TIMEOUT_S, binary

pb = skillctl.schema()

#: One-way delay of each inter-site link (ms): a few hundred km of fibre and routers.
LINK_DELAY_MS = 10.0
#: The bad link of the loss test.
LOSSY = dict(delay_ms=LINK_DELAY_MS, jitter_ms=200.0, loss=0.1)


def bring_up(topo, robot_link=None, subscribe=("status", "joint_plan", "joint_state")):
    """Starts the topology and the nodes; returns the observer client (entered, subscribed to
    `subscribe`) once the operator is in shared control and the robot moves."""
    link = dict(delay_ms=LINK_DELAY_MS)
    topo.start(operator_link=link, robot_link=robot_link or link)
    topo.control.start_service()
    topo.robot.start_bridge()
    topo.robot.start_tracker()
    topo.operator.start_operator()
    start = time.time()
    client = skillctl.Client(topo.observer_endpoint, sender="observer", subscribe=subscribe)
    try:
        client.wait_for_nodes(["service", "bridge"], timeout=START_TIMEOUT_S)
        shared_s = faults.wait_shared_and_moving(client, start, timeout=40)
    except BaseException:
        client.close()
        raise
    return client, shared_s


def lead_s() -> float:
    return motion.bridge_lead_s(sites.BRIDGE_CYCLE_MS)


def all_running(topo) -> list[str]:
    return [n.name for n in topo.all_nodes() if not n.running()]


def test_three_sites_drive_the_robot_across_routers(multisite):
    """Operator → control → robot over two delayed router links: shared control is reached,
    the robot follows the plans, no joint limit is exceeded, and the service's clock estimates
    see the links' delays."""
    client, shared_s = bring_up(multisite)
    with client:
        t0 = time.time()
        time.sleep(4.0)
        status = client.latest("status")
        assert status.mode == pb.MODE_SHARED, skillctl.status_line(status)
        assert status.operator_in_control == "operator-op"
        roles = client.alive()
        assert {"service", "bridge", "operator-operator-op"} <= roles, roles
        series = motion.states(client.received("joint_state", since=t0))
        limits = motion.check_limits(series)
        assert limits.violations == 0, limits.figures()
        following = motion.plan_following(series, client.received("joint_plan", since=t0 - 2),
                                          lead_s())
        assert following.covered >= 0.99, following
        # One-way delays over one link each (operator → control, control → robot), as the
        # service estimates them from the echoes: at least the relay's delay.
        op_delay, robot_delay = status.operator.delay_s, status.robot.delay_s
        assert op_delay >= 0.8 * LINK_DELAY_MS / 1e3, skillctl.status_line(status)
        assert robot_delay >= 0.8 * LINK_DELAY_MS / 1e3, skillctl.status_line(status)
        assert all_running(multisite) == []
        motion.figure("three_sites", shared_s=shared_s, operator_delay_ms=op_delay * 1e3,
                      robot_delay_ms=robot_delay * 1e3, lead_ms=status.lead_s * 1e3,
                      on_plan=following.covered, plan_dev_p95_rad=following.p95,
                      violations=limits.violations, peak_cmd_vel=limits.cmd_vel,
                      peak_msr_acc=limits.msr_acc)


@pytest.mark.parametrize("link", ["operator", "robot"])
def test_an_inter_site_link_cut_stops_the_robot_and_it_recovers_when_restored(multisite, link):
    """The link between the control site and the operator's (or the robot's) site is cut while
    the robot moves, and restored after the robot has held. Cut from the operator: the service
    sees no sample for `mpc.stale_after` and holds (braking as in test_faults). Cut from the
    robot: the bridge plays its newest plan to the end and brakes. Restored: the routers
    reconnect by themselves (zenoh's connect retry), the plans flow again and the robot moves;
    no process is restarted."""
    client, _ = bring_up(multisite)
    cfg = motion.service_config(binary("service"))
    relay = multisite.relays[link]
    with client:
        faults.wait_moving(client)
        speed = faults.board_speed_now(client)
        t_cut = time.time()
        relay.cut()
        if link == "operator":
            bound = (cfg["mpc"]["stale_after"] + 1.0 / cfg["rate_hz"] + LINK_DELAY_MS / 1e3
                     + faults.hold_braking_s(speed, cfg) + motion.REST_WINDOW_S + faults.SLACK_S)
        else:
            time.sleep(0.1)
            plans = [r.msg for r in client.received("joint_plan", since=t_cut - 1.0)]
            plan = max(plans, key=lambda p: p.points[-1].t_s)
            bound = max(0.0, plan.points[-1].t_s - t_cut) + faults.bridge_braking_s(plan) \
                + motion.REST_WINDOW_S + faults.SLACK_S
        stop = faults.judge_stop(client, t_cut, bound, speed)
        held = client.latest("status")
        if link == "operator":
            assert held.mode == pb.MODE_HOLD, skillctl.status_line(held)

        t_restore = time.time()
        relay.restore()
        plan_s, moving_s = faults.judge_recovery(client, t_restore, timeout=30)
        shared = client.wait_for("status", lambda s: s.mode == pb.MODE_SHARED, since=t_restore,
                                 timeout=30)
        shared_s = next(r.t for r in client.received("status", since=t_restore)
                        if r.msg.mode == pb.MODE_SHARED) - t_restore
        time.sleep(1.0)
        series = motion.states(client.received("joint_state", since=t_cut - faults.HISTORY_S))
        limits = motion.check_limits(series)
        assert limits.violations == 0, limits.figures()
        assert shared.operator_in_control == "operator-op"
        assert all_running(multisite) == [], "a node exited"
        motion.figure(f"link_cut_{link}", **faults.stop_figures(stop, bound),
                      recovery_shared_s=shared_s, recovery_plan_s=plan_s,
                      recovery_moving_s=moving_s,
                      violations_total=limits.violations)


#: Time after a return to command mode in which the arm rejoins the plan (s), as the demo's
#: measures count it (`service/src/demo/analysis.rs`, `RECOVERY_S`).
RECOVERY_S = 1.0
#: An answer that left the bridge this long after its measurement arrived (ms) shows that the
#: robot site's machine held the FRI thread up: half a cycle, several times the usual worst.
LOCAL_STALL_MS = 0.5 * sites.BRIDGE_CYCLE_MS


def fallback_windows(series: list) -> list[tuple[float, float]]:
    """Each FRI fallback in `series`: from its first sample out of command mode to RECOVERY_S
    after the return to command mode (or to the end)."""
    windows, start = [], None
    for s in series:
        if s.fri_state != 2 and start is None:
            start = s.t
        elif s.fri_state == 2 and start is not None:
            windows.append((start, s.t + RECOVERY_S))
            start = None
    if start is not None:
        windows.append((start, math.inf))
    return windows


def run_lossy(topo) -> dict:
    """RUN_S of shared control with LOSSY on the robot's link; the measurements.

    The lossy link is between the sites; the FRI link is local to the robot site. A fallback of
    the simulated controller to monitor mode therefore has a local cause, a stall of the robot
    site's machine (the loaded 2-core test machine runs every site), and comes with its
    evidence, an answer held up for LOCAL_STALL_MS or more. Its window (`fallback_windows`) is
    left out of the plan-following and shared-control figures, which measure what the lossy
    link costs, and reported; the limits are checked over every sample."""
    client, shared_s = bring_up(
        topo, robot_link=LOSSY,
        subscribe=("status", "joint_plan", "joint_state", "bridge_status"))
    with client:
        t0 = time.time()
        first = client.latest("bridge_status")
        time.sleep(RUN_S)
        series = motion.states(client.received("joint_state", since=t0))
        plans = client.received("joint_plan", since=t0 - 3.0)
        statuses = client.received("status", since=t0)
        status = client.latest("status")
        bridge = client.latest("bridge_status")
    limits = motion.check_limits(series)
    windows = fallback_windows(series)
    outside = lambda t: not any(a <= t <= b for a, b in windows)  # noqa: E731
    following = motion.plan_following([s for s in series if outside(s.t)], plans, lead_s())
    counted = [r for r in statuses if outside(r.t)]
    shared = sum(r.msg.mode == pb.MODE_SHARED for r in counted) / max(1, len(counted))
    # How late plans reach the robot site: receipt after the plan's first knot (robot clock).
    late = sorted(r.t - (r.msg.points[0].t_s + r.msg.robot_clock_offset_s)
                  for r in plans if r.t >= t0)
    figures = dict(
        loss=LOSSY["loss"], jitter_ms=LOSSY["jitter_ms"], shared_share=shared,
        on_plan=following.covered, plan_dev_p95_rad=following.p95,
        plan_dev_max_rad=following.worst, plan_late_p50_ms=late[len(late) // 2] * 1e3,
        plans_late_share=sum(x > 0 for x in late) / len(late), lead_ms=status.lead_s * 1e3,
        plan_late_max_ms=late[-1] * 1e3, robot_delay_est_ms=status.robot.delay_s * 1e3,
        # The true offset is 0: every namespace shares this machine's clock.
        robot_offset_est_ms=plans[-1].msg.robot_clock_offset_s * 1e3,
        violations=limits.violations, peak_cmd_vel=limits.cmd_vel, peak_cmd_acc=limits.cmd_acc,
        peak_msr_vel=limits.msr_vel, peak_msr_acc=limits.msr_acc,
        # The FRI link at the robot site: the slowest answer from its measurement's arrival
        # (since the bridge started), and the simulated controller's fallbacks to monitor mode
        # and late answers over the run, with the time the fallbacks' windows left out.
        answer_max_from_arrival_ms=bridge.latency.max_from_arrival_s * 1e3,
        fri_fallbacks=bridge.sim.fallbacks - (first.sim.fallbacks if first else 0),
        fri_answers_late=bridge.sim.answers_late - (first.sim.answers_late if first else 0),
        fallback_window_s=sum(min(b, time.time()) - a for a, b in windows),
    )
    return dict(limits=limits, following=following, shared=shared, figures=figures,
                stopped=all_running(topo))


def check_fallbacks(run: dict) -> None:
    """A fallback of the simulated controller only with the evidence of a local stall
    (run_lossy), and the fallbacks' windows leave at least MEASURED_SHARE of the run measured.

    The number of fallbacks is not bounded by itself: each has a local cause, a stall of the
    loaded test machine's robot site, and a full suite once stalled it twice in one run (126 ms).
    What the lossy link costs is measured outside their windows, so the bound is on what is
    left to measure."""
    f = run["figures"]
    if f["fri_fallbacks"]:
        assert f["answer_max_from_arrival_ms"] >= LOCAL_STALL_MS, f
    assert f["fallback_window_s"] <= (1.0 - MEASURED_SHARE) * RUN_S, f


#: The share of the lossy run that the fallbacks' windows must leave to measure.
MEASURED_SHARE = 0.5


#: Length of the lossy run (s).
RUN_S = 8.0


def test_loss_and_jitter_on_the_robot_link_no_limit_exceeded_and_always_a_plan(multisite):
    """10% loss (as 200 ms retransmission stalls) and 200 ms uniform jitter on the link between
    the control and the robot site, for RUN_S of shared control: no joint limit is exceeded,
    the bridge always has a plan in force (the 1 s horizon covers the stalls: it never brakes
    for want of a plan) and the service stays in shared control (outside a fallback's window,
    see run_lossy)."""
    run = run_lossy(multisite)
    motion.figure("loss_jitter", **run["figures"])
    check_fallbacks(run)
    assert run["limits"].violations == 0, run["limits"].figures()
    assert run["following"].covered >= 0.99, run["following"]
    assert run["shared"] >= 0.9, f"shared control {run['shared']:.0%} of the cycles"
    assert run["stopped"] == []


def test_loss_and_jitter_on_the_robot_link_the_robot_keeps_to_the_plan(multisite):
    """As above; and the commanded joints stay within 0.02 rad of the plan in force (p95; 0.002
    rad on the clean three-site link): the service starts each plan only after the slowest
    arrival of the last seconds (controller.rs, `ArrivalWindow`), so plans reach the robot
    before they are due, and the bridge plays every one in turn (plan.rs); outside a fallback's
    window (run_lossy)."""
    run = run_lossy(multisite)
    motion.figure("loss_jitter_tracking", **run["figures"])
    check_fallbacks(run)
    assert run["following"].p95 < 0.02, run["following"]
