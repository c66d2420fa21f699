"""Fault tests on one loopback site (conftest `lab`: a router with the service, the simulated
robot's bridge and a simulated operator attached; this test observes the robot): each fault is
injected while the operator drives the robot in shared control, and the expected outcome is
asserted: the robot comes to rest within a bound computed from the configuration and the speed
at the fault (faults.py), holds, and never exceeds a joint limit (motion.py); where the fault
heals, the robot follows the plans again. Each test prints a `FIGURE ...` line with its
measurements.

The faults that need a bad link (a cut, loss, jitter) are in test_sites.py, across sites in
network namespaces.
"""

from __future__ import annotations

import signal
import time

import pytest

import faults
import motion
import skillctl

pb = skillctl.schema()


@pytest.mark.parametrize("fault", ["killed", "frozen"])
def test_operator_lost_the_robot_stops_within_the_deadman_time_then_holds(lab, fault):
    """The operator's process is killed (SIGKILL) or frozen (SIGSTOP: its session stays open,
    no sample comes). Bound: no sample for `mpc.stale_after` makes the service hold, which
    brakes the board point from the speed at the fault at `hold_deceleration` (or faster, to
    stop within the horizon), plus one control cycle, the rest window and SLACK_S."""
    cfg = lab.config
    faults.wait_moving(lab.client)
    speed = faults.board_speed_now(lab.client)
    t_fault = time.time()
    lab.operator.signal(signal.SIGKILL if fault == "killed" else signal.SIGSTOP)
    bound = (cfg["mpc"]["stale_after"] + 1.0 / cfg["rate_hz"]
             + faults.hold_braking_s(speed, cfg) + motion.REST_WINDOW_S + faults.SLACK_S)
    stop = faults.judge_stop(lab.client, t_fault, bound, speed)
    held = lab.client.wait_for("status", lambda s: s.mode == pb.MODE_HOLD, since=t_fault + 0.5,
                               timeout=5)
    # Frozen: the samples stop, the session stays ("input stale"). Killed: the operator's
    # liveliness token goes with its session, which ends its lease at once ("no input") — or the
    # samples went stale first.
    reasons = ("input stale", "no input") if fault == "killed" else ("input stale",)
    assert held.hold_reason in reasons, skillctl.status_line(held)
    assert lab.service.running() and lab.bridge.running()
    motion.figure(f"operator_{fault}", **faults.stop_figures(stop, bound),
                  hold_reason=f'"{held.hold_reason}"')


def test_tracker_stream_lost_the_robot_holds(lab):
    """The stand-in tracker (board pose and a moving edge) is killed while the operator drives.
    Bound: tracker data older than `limits.tracker_timeout_s` makes the service hold, braking as
    for a lost operator; the operator streams on throughout."""
    tracker = lab.site.start_tracker()
    cfg = lab.config
    since = time.time()
    # The tracker's streams flowing (it waits for the service's subscription first), and the
    # service planning with them.
    for stream in ("board_pose", "obstacles"):
        lab.client.wait_for(stream, since=since, timeout=20)
    time.sleep(0.5)
    lab.client.wait_for("status", lambda s: s.mode == pb.MODE_SHARED, since=time.time(),
                        timeout=10)
    faults.wait_moving(lab.client)
    speed = faults.board_speed_now(lab.client)
    t_fault = time.time()
    tracker.kill()
    bound = (cfg["limits"]["tracker_timeout_s"] + 1.0 / cfg["rate_hz"]
             + faults.hold_braking_s(speed, cfg) + motion.REST_WINDOW_S + faults.SLACK_S)
    stop = faults.judge_stop(lab.client, t_fault, bound, speed)
    held = lab.client.latest("status")
    assert held.mode == pb.MODE_HOLD, skillctl.status_line(held)
    assert held.operator_in_control, "the operator should still be streaming"
    assert lab.operator.running() and lab.service.running() and lab.bridge.running()
    motion.figure("tracker_lost", **faults.stop_figures(stop, bound),
                  hold_reason=f'"{held.hold_reason}"')


def test_service_killed_mid_plan_the_bridge_finishes_or_brakes_holds_and_resumes(lab):
    """The service is killed (SIGKILL) while the robot follows its plan. The bridge plays the
    plan it has to its end, then brakes at `stop_fraction` of the acceleration limits and holds.
    Bound: the rest of the newest plan after the fault, plus that braking from the plan's last
    knot, the rest window and SLACK_S. Then a new service starts on the same site: the bridge
    takes its plans (a restarted sender) and the robot moves again, with no limit exceeded."""
    faults.wait_moving(lab.client)
    speed = faults.board_speed_now(lab.client)
    plan = faults.newest_plan(lab.client)
    t_fault = time.time()
    lab.service.kill()
    # The newest plan may still be on its way to us; the bridge gets at most the next one.
    time.sleep(0.1)
    last = [r.msg for r in lab.client.received("joint_plan", since=t_fault - 1.0)]
    plan = max(last, key=lambda p: p.points[-1].t_s, default=plan)
    plan_left = plan.points[-1].t_s - t_fault
    horizon = lab.config["mpc"]["optimization"]["horizon"]
    assert plan_left <= horizon + 0.1, f"a plan reaching {plan_left:.2f} s ahead"
    bound = max(plan_left, 0.0) + faults.bridge_braking_s(plan) + motion.REST_WINDOW_S \
        + faults.SLACK_S
    stop = faults.judge_stop(lab.client, t_fault, bound, speed)
    assert lab.bridge.running() and lab.operator.running()

    t_new = time.time()
    lab.site.start_service()
    plan_s, moving_s = faults.judge_recovery(lab.client, t_new)
    time.sleep(1.0)
    series = motion.states(lab.client.received("joint_state", since=t_fault - faults.HISTORY_S))
    limits = motion.check_limits(series)
    assert limits.violations == 0, limits.figures()
    assert lab.bridge.running()
    motion.figure("service_killed", **faults.stop_figures(stop, bound), plan_left_s=plan_left,
                  new_service_plan_s=plan_s, new_service_moving_s=moving_s,
                  violations_total=limits.violations)
