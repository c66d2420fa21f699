"""Re-entry after an FRI fallback forced at the moving edge's closest approach (issue 14): the
loopback site of the fault tests (conftest `lab`) with the stand-in tracker's sweeping edge, the
operator driving in shared control. When the edge turns at the end of its sweep towards the
robot (its velocity reverses), SIGUSR1 makes `robot-bridge --sim`'s controller ignore the
answers for 300 ms, so it falls back to monitor mode and stops the arm. Asserted, from the
joint states the bridge publishes: the bridge stops commanding and then commands again; its
first commanded joints after re-entry are the measured ones (f32 datagram rounding); the
commanded and measured motion stays inside the position, velocity and acceleration limits
(motion.check_limits, as every fault test); and the robot moves on the plans again
(faults.judge_recovery). The largest commanded step between joint states after re-entry is
reported in the FIGURE line."""

from __future__ import annotations

import signal
import time

import faults
import motion
import skillctl

pb = skillctl.schema()

#: The first commanded joints after re-entry are the measured ones to within this (rad): the
#: measurement the bridge resynchronises to is f32 in the datagram (3.4e-4 rad seen in the core
#: tests), plus one cycle of motion towards the held position at most.
FIRST_TARGET_TOL = 2e-3


def _edge_x_velocity(msg) -> float | None:
    for ob in msg.obstacles:
        if ob.WhichOneof("shape") == "segment":
            return ob.segment.velocity.x
    return None


def wait_for_closest_approach(client: skillctl.Client, timeout: float = 30.0) -> float:
    """The time the edge's sweep reverses at its far end (its x velocity turns from + to −):
    its closest approach to the robot, which keeps to its right."""
    deadline = time.time() + timeout
    last = None
    while time.time() < deadline:
        msg = client.latest("obstacles")
        vx = _edge_x_velocity(msg) if msg is not None else None
        if vx is not None:
            if last is not None and last > 0.0 >= vx:
                return time.time()
            last = vx
        time.sleep(0.005)
    raise TimeoutError("the edge did not turn within the timeout")


def test_a_fallback_at_the_edges_closest_approach_reenters_at_the_measured_joints(lab):
    tracker = lab.site.start_tracker()
    lab.client.wait_for("obstacles", lambda m: _edge_x_velocity(m) is not None, timeout=20)
    faults.wait_shared_and_moving(lab.client, time.time() - 1.0)
    t_fault = wait_for_closest_approach(lab.client)
    lab.bridge.signal(signal.SIGUSR1)

    # wait_for raises if the bridge does not stop, or does not command again, in time.
    lab.client.wait_for("joint_state", lambda s: not s.commanding, since=t_fault, timeout=5)
    t_left = time.time()
    first = lab.client.wait_for("joint_state", lambda s: s.commanding, since=t_left, timeout=20)
    t_back = time.time()
    recovery = faults.judge_recovery(lab.client, t_back)
    time.sleep(2.0)

    first_gap = max(abs(c - m) for c, m in zip(first.q_commanded, first.q_measured))
    assert first_gap <= FIRST_TARGET_TOL, (list(first.q_commanded), list(first.q_measured))

    series = motion.states(lab.client.received("joint_state", since=t_fault - 2.0))
    check = motion.check_limits(series)
    print(check.figures())
    assert check.violations == 0, check.figures()
    after = [s for s in series if s.t >= t_back - 0.05 and len(s.q_cmd) == 7]
    step = max((max(abs(x - y) for x, y in zip(a.q_cmd, b.q_cmd))
                for a, b in zip(after, after[1:])), default=0.0)
    assert lab.service.running() and lab.bridge.running() and tracker.running()
    motion.figure("reentry_closest_approach", first_target_gap_rad=f"{first_gap:.2e}",
                  largest_step_rad=f"{step:.2e}", reentry_s=t_back - t_fault,
                  recovery_plan_s=recovery[0], recovery_moving_s=recovery[1],
                  violations=check.violations, peak_cmd_vel=check.cmd_vel,
                  peak_cmd_acc=check.cmd_acc)
