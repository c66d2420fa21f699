"""The robot's motion as the bridge reports it (`joint_state`), and what the fault tests judge it
by: joint limits, rest, stop times, staying on the plan.

One definition of each number:

- the joint limits are the bridge's, from `robot-bridge print-config` (the configuration
  `--sim` runs): the commanded joints are held to `safety.limits` (by default the LWR's
  `JointLimits::conservative()`; the bridge's safety layer and plan check use it), the measured
  joints to `sim.limits` (the controller's own rows, which the simulated controller enforces on
  the arm: its servo lags the command and catches up faster than the conservative row allows,
  up to ~1.1 of it when the bridge joins the first plan);
- the bridge's braking fraction (`safety.stop_fraction`) and lead, from the same;
- the service's timing (`mpc.stale_after`, `mpc.hold_deceleration`, the horizon, the rate, the
  tracker timeout) from `service print-config`, the configuration it runs with.

Times are the joint states' header stamps (`proto::net::now_s()` at publication, UNIX seconds,
the same clock as this process's `time.time()` on one machine). They are publication times, not
the controller's cycle clock: a late publishing thread adds milliseconds, which `dejitter` takes
out (the lower envelope over the steady publication period); velocities and accelerations are
then taken as differences over samples at least `DIFF_SPACING_S` apart. Such differences are
averages of the true values, so a figure above a limit means the limit was exceeded; brief
excursions shorter than the spacing may be missed (the safety layer bounds every 2 ms cycle,
its own unit tests check that).

Rest: the robot is *at rest at t* when no joint moves more than `REST_TOL_RAD` over the
`REST_WINDOW_S` after t (|Δq| over 100 ms below 1e-4 rad, i.e. under 1e-3 rad/s on average).
It *holds* from t when every later joint position stays within `HOLD_TOL_RAD` of q(t).
"""

from __future__ import annotations

import bisect
import math
import subprocess
import tomllib
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Sequence

import nodes
import skillctl

#: Rest: every joint moves less than this over REST_WINDOW_S (rad).
REST_TOL_RAD = 1e-4
REST_WINDOW_S = 0.1
#: Holding: every later joint position stays this close to where the robot came to rest (rad).
HOLD_TOL_RAD = 1e-3
#: Moving again (after a recovery): some joint moves more than this over REST_WINDOW_S (rad).
MOVING_TOL_RAD = 1e-3
#: Least spacing of the samples that velocities and accelerations are differenced over (s).
DIFF_SPACING_S = 0.05


@dataclass(frozen=True)
class Limits:
    """Symmetric joint limits (rad, rad/s, rad/s²)."""

    pos: tuple[float, ...]
    vel: tuple[float, ...]
    acc: tuple[float, ...]


@cache
def bridge_config() -> dict:
    """The bridge's default configuration (`robot-bridge print-config`), what `--sim` runs."""
    out = subprocess.run([str(nodes.binary("robot-bridge")), "print-config"],
                         capture_output=True, text=True, check=True, timeout=30).stdout
    return tomllib.loads(out)


@cache
def lwr_limits(row: str = "conservative") -> Limits:
    """The limits the bridge holds the commands to (`conservative`: its `safety.limits`, by
    default `JointLimits::conservative()`) or the simulated controller enforces on the arm
    (`controller`: its `sim.limits`, `JointLimits::controller()`), from `print-config`."""
    section = {"conservative": "safety", "controller": "sim"}[row]
    rows = bridge_config()[section]["limits"]
    return Limits(**{k: tuple(rows[k]) for k in ("pos", "vel", "acc")})


@cache
def bridge_stop_fraction() -> float:
    """The share of the acceleration limits the bridge brakes with (`safety.stop_fraction`)."""
    return float(bridge_config()["safety"]["stop_fraction"])


@cache
def service_config(service_binary: Path) -> dict:
    """The service's default configuration (`service print-config`)."""
    out = subprocess.run([str(service_binary), "print-config"], capture_output=True, text=True,
                         check=True, timeout=30).stdout
    return tomllib.loads(out)


def bridge_lead_s(cycle_ms: float | None = None) -> float:
    """How far ahead of a measurement the bridge commands (s): `fri.lead_cycles` × `fri.cycle_ms`
    (`cycle_ms` if given, as `--cycle-ms` sets it), from `print-config`."""
    fri = bridge_config()["fri"]
    return fri["lead_cycles"] * (cycle_ms or fri["cycle_ms"]) / 1e3


@dataclass(frozen=True)
class State:
    t: float
    q: tuple[float, ...]
    q_cmd: tuple[float, ...]
    fri_state: int
    board: tuple[float, float]
    echo_seq: int
    echo_stamp: float
    #: The controller's timestamp of the measurement (`controller_time_s`; 0: unknown).
    tc: float = 0.0


def states(received: Sequence) -> list[State]:
    """Joint states (skillctl.Received) as a time series in publication order, their times
    de-jittered (see `dejitter`)."""
    msgs = sorted((r.msg for r in received if len(r.msg.q_measured) == 7),
                  key=lambda m: m.header.seq)
    times = dejitter([m.header.stamp_s for m in msgs], [m.header.seq for m in msgs])
    return [
        State(t, tuple(m.q_measured), tuple(m.q_commanded), m.fri_state,
              (m.board.x, m.board.y), m.plan_echo.origin_seq, m.plan_echo.origin_stamp_s,
              m.controller_time_s)
        for t, m in zip(times, msgs)
    ]


#: Neighbours on each side that `dejitter` looks at.
DEJITTER_SPAN = 12


def dejitter(stamps: Sequence[float], seqs: Sequence[int]) -> list[float]:
    """The stamps with publication delays taken out. The bridge publishes every few controller
    cycles (a steady period P, the controller's clock), and a stamp is the measurement time plus
    a delay that is never negative (the publishing thread scheduled late), so the lower
    envelope `t_i = min_j (stamp_j - (seq_j - seq_i) P)` over DEJITTER_SPAN neighbours is the
    measurement time; P is the median stamp step per seq."""
    n = len(stamps)
    steps = sorted((stamps[i + 1] - stamps[i]) / (seqs[i + 1] - seqs[i])
                   for i in range(n - 1) if seqs[i + 1] > seqs[i])
    if not steps:
        return list(stamps)
    period = steps[len(steps) // 2]
    out = []
    for i in range(n):
        lo, hi = max(0, i - DEJITTER_SPAN), min(n, i + DEJITTER_SPAN + 1)
        out.append(min(stamps[j] - (seqs[j] - seqs[i]) * period for j in range(lo, hi)))
    return out


def _decimate(series: list[State], spacing: float) -> list[State]:
    out: list[State] = []
    for s in series:
        if not out or s.t - out[-1].t >= spacing:
            out.append(s)
    return out


@dataclass
class LimitCheck:
    """Peaks of the motion against the limits, as shares of them (largest over the joints):
    `cmd_*` the commanded joints against `JointLimits::conservative()` (what the bridge's safety
    layer guarantees), `msr_*` the measured joints against `JointLimits::controller()` (what the
    controller, here the simulated one, enforces on the arm). A violation is a sample above
    `1 + JITTER_TOL` of its limit, or a position beyond its limit."""

    cmd_vel: float
    cmd_acc: float
    msr_vel: float
    msr_acc: float
    pos: float
    violations: int
    samples: int

    def figures(self) -> str:
        return (f"violations={self.violations} of {self.samples} samples; peaks (share of the "
                f"limits): pos {self.pos:.2f}, commanded vel {self.cmd_vel:.2f} acc "
                f"{self.cmd_acc:.2f}, measured vel {self.msr_vel:.2f} acc {self.msr_acc:.2f}")


#: Tolerance on velocity and acceleration figures for the jitter left in the times: the robot is
#: driven at its limits at times (joining the first plan), where differences read up to a few
#: per cent high.
JITTER_TOL = 0.05


def _derivative_peaks(series: list[State], field: str, lim: Limits) -> tuple[float, float, int]:
    """Peak velocity and acceleration shares of `lim`, and how many differences exceed
    `1 + JITTER_TOL` of them."""
    d = _decimate(series, DIFF_SPACING_S)
    # The controller's own times where every sample has one: the arm moves in them, and they
    # are free of the bridge's scheduling (a stalled VM otherwise compresses a cycle's motion
    # into less publication time); else the de-jittered publication times.
    own = len(d) > 1 and all(a.tc > 0 and b.tc > a.tc for a, b in zip(d, d[1:]))
    at = (lambda s: s.tc) if own else (lambda s: s.t)
    vel_ratio = acc_ratio = 0.0
    over = 0
    vels = []
    for a, b in zip(d, d[1:]):
        qa, qb = getattr(a, field), getattr(b, field)
        v = [(y - x) / (at(b) - at(a)) for x, y in zip(qa, qb)]
        vels.append(((at(a) + at(b)) / 2, v))
        r = max(abs(x) / m for x, m in zip(v, lim.vel))
        vel_ratio, over = max(vel_ratio, r), over + (r > 1.0 + JITTER_TOL)
    for (ta, va), (tb, vb) in zip(vels, vels[1:]):
        r = max(abs((y - x) / (tb - ta)) / m for x, y, m in zip(va, vb, lim.acc))
        acc_ratio, over = max(acc_ratio, r), over + (r > 1.0 + JITTER_TOL)
    return vel_ratio, acc_ratio, over


def check_limits(series: list[State]) -> LimitCheck:
    """Positions (commanded and measured, against the position limits), velocities and
    accelerations differenced over DIFF_SPACING_S (see LimitCheck)."""
    series = [s for s in series if len(s.q_cmd) == len(s.q)]
    cons, ctl = lwr_limits(), lwr_limits("controller")
    pos = max((abs(q) / p for s in series for q, p in zip(s.q + s.q_cmd, cons.pos + cons.pos)),
              default=0.0)
    cmd_vel, cmd_acc, cmd_over = _derivative_peaks(series, "q_cmd", cons)
    msr_vel, msr_acc, msr_over = _derivative_peaks(series, "q", ctl)
    violations = sum(abs(q) >= p for s in series for q, p in zip(s.q + s.q_cmd, cons.pos * 2))
    violations += cmd_over + msr_over
    return LimitCheck(cmd_vel, cmd_acc, msr_vel, msr_acc, pos, violations, len(series))


def _max_dq(a: State, b: State) -> float:
    return max(abs(x - y) for x, y in zip(a.q, b.q))


def _window_motion(series: list[State], i: int) -> float | None:
    """Largest joint motion from sample i over the REST_WINDOW_S after it (None: window not
    covered by the series)."""
    end = series[i].t + REST_WINDOW_S
    if series[-1].t < end:
        return None
    moved = 0.0
    for s in series[i + 1:]:
        moved = max(moved, _max_dq(series[i], s))
        if s.t >= end:
            break
    return moved


def first_rest(series: list[State], after: float) -> State | None:
    """The first sample at or after `after` at which the robot is at rest (see module docs)."""
    for i, s in enumerate(series):
        if s.t >= after:
            moved = _window_motion(series, i)
            if moved is None:
                return None
            if moved < REST_TOL_RAD:
                return s
    return None


def first_moving(series: list[State], after: float) -> State | None:
    """The first sample at or after `after` from which some joint moves more than
    MOVING_TOL_RAD over the next REST_WINDOW_S."""
    for i, s in enumerate(series):
        if s.t >= after:
            moved = _window_motion(series, i)
            if moved is None:
                return None
            if moved > MOVING_TOL_RAD:
                return s
    return None


def fri_drops(series: list[State], after: float) -> int:
    """How often the controller left command mode (FRI state 2 → 1) after `after`."""
    return sum(a.fri_state == 2 and b.fri_state != 2
               for a, b in zip(series, series[1:]) if b.t >= after)


def drift_after(series: list[State], rest: State, until: float = math.inf) -> float:
    """Largest joint distance from the rest position of the samples after it (up to `until`)."""
    return max((_max_dq(rest, s) for s in series if rest.t < s.t <= until), default=0.0)


#: Every figure line of this run, in order (conftest prints them in pytest's summary).
FIGURES: list[str] = []


def figure(name: str, **values) -> str:
    """One line of figures, `FIGURE <name> key=value ...` (floats to 3 decimals); printed, and
    kept for the run's summary."""
    parts = [f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in values.items()]
    line = f"FIGURE {name} " + " ".join(parts)
    print(line)
    FIGURES.append(line)
    return line


@dataclass
class PlanFollowing:
    """How the commanded joints kept to the plans: `covered` is the share of command-mode
    samples at which the plan in force (below) had not ended; `p95`/`worst` the commanded
    joints' distance from it (rad, largest joint)."""

    covered: float
    p95: float
    worst: float
    samples: int


def plan_following(series: list[State], plans: Sequence, lead_s: float = 0.0) -> PlanFollowing:
    """Compares `q_commanded` with the plan in force at each command-mode sample: the newest plan
    received (by this observer, next to the bridge) by the sample's time whose first knot is due
    at the sample's plan time `t - robot_clock_offset_s` — the bridge's rule (plan.rs). The plan
    is sampled by linear interpolation between its knots: a coarse cross-check (knots are
    1/25 s apart), not the bridge's Hermite playback, at the commanded time (`lead_s` ahead,
    `bridge_lead_s`)."""
    plans = sorted(plans, key=lambda r: r.t)
    times = [r.t for r in plans]
    covered = 0
    deviations = []
    for s in series:
        if s.fri_state != 2:
            continue
        k = bisect.bisect_right(times, s.t)
        in_force = None
        for r in reversed(plans[max(0, k - 200):k]):
            tau = s.t - r.msg.robot_clock_offset_s
            if r.msg.points and r.msg.points[0].t_s <= tau:
                in_force = (r.msg, tau)
                break
        if in_force is None:
            deviations.append(math.inf)
            continue
        plan, tau = in_force
        tau += lead_s
        pts = plan.points
        if tau > pts[-1].t_s:
            deviations.append(math.inf)
            continue
        covered += 1
        j = bisect.bisect_right([p.t_s for p in pts], tau) - 1
        a, b = pts[j], pts[min(j + 1, len(pts) - 1)]
        w = 0.0 if b.t_s == a.t_s else (tau - a.t_s) / (b.t_s - a.t_s)
        q = [x + w * (y - x) for x, y in zip(a.q, b.q)]
        deviations.append(max(abs(x - y) for x, y in zip(q, s.q_cmd)))
    n = len(deviations)
    if n == 0:
        return PlanFollowing(0.0, math.inf, math.inf, 0)
    ordered = sorted(deviations)
    return PlanFollowing(covered / n, ordered[min(n - 1, int(0.95 * n))], ordered[-1], n)
