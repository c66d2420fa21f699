"""What every fault test does around its fault: wait for the robot to move under shared
control, inject the fault, then judge the stop (time to rest against a stated bound, holding,
limits) and, where the fault heals, the recovery; each test prints its figures on one
`FIGURE <test> ...` line (motion.figure).

Bounds are the configured times plus `SLACK_S` for what they leave out (transport, the cycle
in flight, process scheduling on a loaded 2-core machine): they are generous on purpose; the
figures printed are the measurements.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import motion
import skillctl

pb = skillctl.schema()

#: Added to every stop bound: transport, the cycle in flight, scheduling on a loaded machine.
SLACK_S = 1.0
#: How long the robot is watched holding after the bound.
HOLD_OBSERVE_S = 1.5
#: Joint-state history taken into the limit check before a fault (s).
HISTORY_S = 3.0


def wait_moving(client: skillctl.Client, timeout: float = 20.0) -> float:
    """Waits until the measured joints move (over MOVING_TOL_RAD in the last REST_WINDOW_S) in
    command mode; the time then."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        now = time.time()
        series = motion.states(client.received("joint_state", since=now - 0.3))
        if series and series[-1].fri_state == 2 and \
                motion.first_moving(series, now - 0.3) is not None:
            return time.time()
        time.sleep(0.05)
    raise AssertionError(f"the robot did not move within {timeout} s: "
                         f"{skillctl.status_line(client.latest('status'))}")


def wait_shared_and_moving(client: skillctl.Client, since: float, timeout: float = 30.0):
    """Shared control by the operator, and the robot moving; the time to shared (s)."""
    client.wait_for("status", lambda s: s.mode == pb.MODE_SHARED and s.operator_in_control,
                    timeout=timeout, since=since)
    shared = time.time() - since
    wait_moving(client, timeout)
    # Some motion history for the speed at the fault and the limit check.
    time.sleep(1.0)
    wait_moving(client, timeout)
    return shared


def hold_braking_s(speed: float, config: dict) -> float:
    """The service's hold brakes the board point at `max(hold_deceleration, speed / horizon)`
    (mpc.rs `hold_plan`): its braking time from `speed` (m/s)."""
    mpc = config["mpc"]
    decel = max(mpc["hold_deceleration"], speed / mpc["optimization"]["horizon"])
    return speed / decel


def bridge_braking_s(plan) -> float:
    """The bridge's stop after a plan ends: from the last knot's joint velocities at
    `stop_fraction` of the acceleration limits (safety.rs)."""
    lim = motion.lwr_limits()
    last = plan.points[-1]
    f = motion.bridge_stop_fraction()
    return max(abs(v) / (f * a) for v, a in zip(last.qd, lim.acc))


@dataclass
class Stop:
    t_fault: float
    rest: motion.State
    stop_s: float
    drift: float
    limits: motion.LimitCheck
    speed: float


def judge_stop(client: skillctl.Client, t_fault: float, bound_s: float, speed: float,
               hold_s: float = HOLD_OBSERVE_S) -> Stop:
    """Watches until `t_fault + bound_s + hold_s`, then asserts: the robot came to rest within
    `bound_s` of the fault, held there (within HOLD_TOL_RAD) to the end, and never exceeded a
    joint limit (from HISTORY_S before the fault)."""
    time.sleep(max(0.0, t_fault + bound_s + hold_s - time.time()))
    end = time.time()
    series = motion.states(client.received("joint_state", since=t_fault - HISTORY_S))
    assert series and series[-1].t > end - 0.5, "joint states stopped arriving"
    rest = motion.first_rest(series, t_fault)
    trace = trace_after(client, series, t_fault)
    drops = motion.fri_drops(series, t_fault)
    if drops:
        trace = f"the controller left command mode {drops} times (timing on a loaded machine?); " \
            + trace
    assert rest is not None, \
        f"the robot did not come to rest within {end - t_fault:.2f} s; {trace}"
    stop_s = rest.t - t_fault
    assert stop_s <= bound_s, \
        f"stopped after {stop_s:.3f} s, beyond the bound {bound_s:.3f} s; {trace}"
    drift = motion.drift_after(series, rest)
    assert drift <= motion.HOLD_TOL_RAD, f"moved {drift:.5f} rad after coming to rest; {trace}"
    held = series[-1].t - rest.t
    assert held >= hold_s * 0.8, f"watched holding for {held:.2f} s only"
    limits = motion.check_limits(series)
    assert limits.violations == 0, limits.figures()
    return Stop(t_fault, rest, stop_s, drift, limits, speed)


def trace_after(client: skillctl.Client, series: list[motion.State], t_fault: float) -> str:
    """What happened after the fault, for a failure message: the joint motion over each
    quarter second (max |dq|, FRI state) and the service's mode changes."""
    parts = []
    k = 0
    while k < len(series):
        s = series[k]
        later = [x for x in series[k:] if x.t <= s.t + 0.25]
        dq = max(max(abs(a - b) for a, b in zip(s.q, x.q)) for x in later)
        parts.append(f"{s.t - t_fault:+.2f}s dq={dq:.4f} fri={s.fri_state}")
        k += max(1, len(later))
    modes, last = [], None
    for r in client.received("status", since=t_fault - 0.5):
        line = skillctl.status_line(r.msg).split(" | ")[0]
        if line != last:
            modes.append(f"{r.t - t_fault:+.2f}s {line}")
            last = line
    return "motion: " + ", ".join(parts) + "; service: " + ", ".join(modes)


def stop_figures(stop: Stop, bound_s: float) -> dict:
    lim = stop.limits
    return dict(stop_s=stop.stop_s, bound_s=bound_s, speed_at_fault=stop.speed,
                hold_drift_rad=stop.drift, violations=lim.violations,
                peak_cmd_vel=lim.cmd_vel, peak_cmd_acc=lim.cmd_acc, peak_msr_vel=lim.msr_vel,
                peak_msr_acc=lim.msr_acc)


def judge_recovery(client: skillctl.Client, t_heal: float, timeout: float = 30.0):
    """After the fault heals at `t_heal`: the time (s) until the bridge echoes a plan published
    after it in command mode, and until the robot moves again; asserts both happen within
    `timeout`."""
    def first_new_plan():
        return next((s for s in motion.states(client.received("joint_state", since=t_heal))
                     if s.fri_state == 2 and s.echo_stamp >= t_heal), None)

    deadline = time.monotonic() + timeout
    while (plan := first_new_plan()) is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert plan is not None, f"no new plan reached the robot within {timeout} s"
    moving = None
    while time.monotonic() < deadline:
        series = motion.states(client.received("joint_state", since=t_heal))
        if (moving := motion.first_moving(series, plan.t)) is not None:
            break
        time.sleep(0.1)
    assert moving is not None, f"the robot did not move again within {timeout} s"
    return plan.t - t_heal, moving.t - t_heal


def newest_plan(client: skillctl.Client):
    plan = client.latest("joint_plan")
    assert plan is not None and plan.points, "no plan received"
    return plan


def board_speed_now(client: skillctl.Client, window: float = 0.1) -> float:
    """The speed (m/s) of the plans' board point over the last `window`, from the statuses'
    `board_position` (joint states carry no board point from this bridge): what the service's
    hold brakes from."""
    now = time.time()
    recent = [r.msg for r in client.received("status", since=now - window - 0.05)]
    if len(recent) < 2:
        return 0.0
    a, b = recent[0], recent[-1]
    dist = math.dist((a.board_position.x, a.board_position.y),
                     (b.board_position.x, b.board_position.y))
    return dist / max(b.header.stamp_s - a.header.stamp_s, 1e-9)


def finite(x: float) -> float:
    return x if math.isfinite(x) else -1.0

