"""The real service and robot bridge (simulated LWR) driven from Python over zenoh.

Each test starts both binaries (conftest.py), streams a joystick wave at 50 Hz with the deadman
held and the newest status echoed, and checks what the service and the bridge publish. Waits
are generous (a loaded 2-core machine); the assertions are on behaviour, not on timing.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import paths
import skillctl
from nodes import RECORDING, binary

pb = skillctl.schema()

#: The keep-in wall of the first test: x <= WALL_X on the board (the board is +-0.3 m in x; the
#: wave starts at the board's centre heading +x at 0.12 m/s, so it meets the wall after ~1.2 s).
WALL_X = 0.15
#: Tolerance on the plan points against the wall (the optimiser's constraint tolerance is
#: far below this).
WALL_TOL = 1e-3
#: The coarse bound on best-effort (infeasible) plans.
BEST_EFFORT_TOL = 0.02
#: The demo board of the default configuration.
BOARD = ((-0.3, -0.2), (0.3, 0.2))


def active(mode: int) -> bool:
    return mode in (pb.MODE_DIRECT, pb.MODE_SHARED, pb.MODE_MINIMAL_INTERVENTION)


def plan_problems(plan) -> list[str]:
    """What is wrong with a plan's form: seven finite joints per point, increasing times."""
    problems = []
    if not plan.points:
        problems.append("no points")
    for i, pt in enumerate(plan.points):
        values = list(pt.q) + list(pt.qd) + [pt.t_s, pt.board.x, pt.board.y]
        if len(pt.q) != 7 or len(pt.qd) != 7:
            problems.append(f"point {i}: {len(pt.q)} q, {len(pt.qd)} qd")
        elif not all(math.isfinite(v) for v in values):
            problems.append(f"point {i}: non-finite value")
    times = [pt.t_s for pt in plan.points]
    if any(b <= a for a, b in zip(times, times[1:])):
        problems.append("times not increasing")
    return problems


def max_joint_change(a, b) -> float:
    return max(abs(x - y) for x, y in zip(a.q_measured, b.q_measured))


def wait_until_at_rest(client, timeout: float, window: float = 0.5) -> bool:
    """Whether the measured joints stay put (< 1e-4 rad) over `window` seconds in command mode
    before `timeout`. On this shared machine the simulated controller now and then drops to
    monitor mode over late answers; the bridge re-arms and moves the robot back onto the
    (held) plan, so one window at rest is looked for rather than the first one."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        a = client.wait_for("joint_state", timeout=5, since=time.time())
        time.sleep(window)
        b = client.wait_for("joint_state", timeout=5, since=time.time())
        if a.fri_state == 2 and b.fri_state == 2 and max_joint_change(a, b) < 1e-4:
            return True
    return False


def plan_is_stopped(plan) -> bool:
    q0 = plan.points[0].q
    return all(
        all(abs(v) < 1e-9 for v in pt.qd) and all(abs(a - b) < 1e-9 for a, b in zip(pt.q, q0))
        for pt in plan.points
    )


def test_a_wave_reaches_shared_control_keeps_off_a_wall_and_holds_when_the_stream_stops(
    system, client
):
    # Before any input the service holds, and its queryable answers with config and status.
    answer = client.query()
    assert answer["config"]["robot_id"] == "lwr"
    assert answer["status"]["mode"] == "hold"
    assert answer["status"]["hold_reason"] == "no input"

    wall = skillctl.half_plane((1.0, 0.0), WALL_X)
    start = time.time()
    with skillctl.Streamer(client, skillctl.wave, obstacles=[wall]) as streamer:
        shared = client.wait_for(
            "status", lambda s: s.mode == pb.MODE_SHARED, timeout=20, since=start
        )
        first_shared = time.time()
        wave = client.wait_for(
            "status",
            lambda s: s.mode == pb.MODE_SHARED and s.chosen_skill == "wave",
            timeout=20,
            since=start,
        )
        # Stream on for a few more seconds of shared control against the wall.
        while time.time() < first_shared + 5.0:
            assert system.service.running() and system.bridge.running()
            time.sleep(0.1)
    stopped = time.time()
    assert streamer.sent > 200

    statuses = [r for r in client.received("status", since=start) if r.t < stopped]
    plans = [r for r in client.received("joint_plan", since=start) if r.t < stopped]
    states = [r for r in client.received("joint_state", since=start) if r.t < stopped]
    assert shared.mode == pb.MODE_SHARED and wave.chosen_skill == "wave"

    # Our clean stream is never refused, and our status echoes feed the operator clock.
    last = statuses[-1].msg
    refused = {k: v for k, v in skillctl.rejections(last).items() if k.startswith("joystick/")}
    assert refused == {}, skillctl.status_line(last)
    assert last.operator_in_control == "py-op"
    assert last.operator.samples > 0, skillctl.status_line(last)

    # In shared control the wave is the skill chosen most.
    chosen = {}
    for r in statuses:
        if r.msg.mode == pb.MODE_SHARED:
            chosen[r.msg.chosen_skill] = chosen.get(r.msg.chosen_skill, 0) + 1
    assert max(chosen, key=chosen.get) == "wave", chosen
    print(f"shared-control statuses by chosen skill: {chosen}")

    # Plans: well formed, over absolute time reaching past their receipt.
    assert len(plans) > 100
    for r in plans:
        assert plan_problems(r.msg) == [], r.msg
        assert r.msg.points[-1].t_s > r.t, "plan ends before it arrived"
    active_plans = [r.msg for r in plans if active(r.msg.mode)]
    assert sum(p.mode == pb.MODE_SHARED for p in active_plans) > 50
    shared_plans = [p for p in active_plans if p.mode == pb.MODE_SHARED]
    assert all(p.skill in ("line", "wave", "cycloid") for p in shared_plans)
    # ... on the board and off the wall: every point of every active plan the optimiser found
    # feasible (plan and status of a cycle share their seq). A plan whose status says
    # `infeasible` is the optimiser's best effort (the elastic fallback): such plans were seen
    # crossing the wall by up to 6 mm on rare cycles (wave phase near +-pi); they are only held
    # to a coarse bound here, and the run is reported.
    infeasible = {r.msg.header.seq for r in statuses if r.msg.infeasible}
    feasible = [p for p in active_plans if p.header.seq not in infeasible]
    best_effort = [p for p in active_plans if p.header.seq in infeasible]
    crossing = [
        (p.header.seq, skillctl.mode_name(p.mode), round(max(pt.board.x for pt in p.points), 4))
        for p in feasible
        if max(pt.board.x for pt in p.points) > WALL_X + WALL_TOL
    ]
    assert crossing == [], "feasible plans cross the wall (seq, mode, max x)"
    if best_effort:
        worst = max(pt.board.x for p in best_effort for pt in p.points)
        print(f"{len(best_effort)} infeasible plans of {len(active_plans)}, x up to {worst:.4f}")
        assert worst <= WALL_X + BEST_EFFORT_TOL
    xs = [pt.board.x for p in active_plans for pt in p.points]
    ys = [pt.board.y for p in active_plans for pt in p.points]
    assert BOARD[0][0] - WALL_TOL <= min(xs) and BOARD[0][1] - WALL_TOL <= min(ys)
    assert max(ys) <= BOARD[1][1] + WALL_TOL
    # The wave did run into the wall and feasible shared plans ran along it: the constraint
    # mattered.
    along = [
        p for p in feasible
        if p.mode == pb.MODE_SHARED and max(pt.board.x for pt in p.points) > WALL_X - 0.02
    ]
    print(f"{len(along)} feasible shared plans of {len(feasible)} along the wall")
    assert len(along) > 25, f"{len(along)} feasible shared plans within 2 cm of the wall"
    assert any(
        c.kind == "half_plane" and c.active > 0 for r in statuses for c in r.msg.constraints
    ), "the wall was never an active constraint"

    # The bridge: command mode, following the plans (echoing them), joints moving.
    assert any(r.msg.fri_state == 2 for r in states), "FRI never reached command mode"
    assert states[-1].msg.plan_echo.origin_seq > 0
    moved = max(max_joint_change(states[0].msg, r.msg) for r in states)
    assert moved > 0.02, f"joints moved at most {moved:.4f} rad"

    # Stream stopped: the service holds on stale input and the robot comes to rest.
    client.wait_for(
        "status",
        lambda s: s.mode == pb.MODE_HOLD and s.hold_reason == "input stale",
        timeout=10,
        since=stopped,
    )
    # ... and, once no sample has arrived for `stale_after`, nobody is in control.
    client.wait_for(
        "status",
        lambda s: s.mode == pb.MODE_HOLD and s.operator_in_control == "",
        timeout=10,
        since=stopped,
    )
    held_at = time.time()
    assert wait_until_at_rest(client, timeout=15.0), "the robot did not come to rest"
    # Braking takes well under a second; the held plans after it stand still.
    time.sleep(max(0.0, held_at + 1.5 - time.time()))
    late_plans = [r.msg for r in client.received("joint_plan", since=held_at + 1.0)]
    assert late_plans and all(p.mode == pb.MODE_HOLD for p in late_plans)
    assert all(plan_is_stopped(p) for p in late_plans)

    assert system.service.running() and system.bridge.running()
    assert system.stop() == {"bridge": 0, "service": 0}


def test_malformed_nan_and_out_of_order_inputs_are_refused_counted_and_harmless(system, client):
    """Bad payloads slipped into a clean 50 Hz wave at known places: each is refused under its
    reason and counted in the status; the clean stream goes on in shared control, every plan
    stays finite, and both binaries keep running and exit cleanly."""
    expected = {
        "joystick/decode": 2,
        "joystick/missing_header": 1,
        "joystick/non_finite": 3,
        "joystick/too_fast": 1,
        "joystick/duplicate": 2,
        "joystick/out_of_order": 2,
        "joystick/stale": 1,
        "joystick/future": 1,
        "obstacles/decode": 1,
        "obstacles/non_unit_normal": 1,
    }
    wall = skillctl.half_plane((1.0, 0.0), WALL_X)
    injected_at: list[float] = []

    def inject(k: int, t: float, good):
        """After the 150th good sample (3 s in: shared control), publish the bad ones."""
        if k != 150:
            return
        injected_at.append(time.time())
        put = client.publish
        put("joystick", b"\x0a\x05ab")  # a truncated length-delimited field
        put("joystick", b"\xff\xff\xff\xff")  # not protobuf at all
        headerless = pb.JoystickSample(deadman=True)
        headerless.velocity.x = 0.1
        put("joystick", headerless)
        for vx, vy, axes in ((math.nan, 0.0, []), (0.0, math.inf, []), (0.1, 0.0, [math.nan])):
            put("joystick", client.joystick_sample(vx, vy, axes=axes))
        put("joystick", client.joystick_sample(5.0, 0.0))  # faster than limits.max_speed
        put("joystick", good)  # the sample just accepted, again
        put("joystick", good)
        older = pb.JoystickSample()
        older.CopyFrom(good)
        older.header.seq = good.header.seq - 1  # an older sequence number
        put("joystick", older)
        backwards = client.joystick_sample(0.1, 0.0)
        backwards.header.stamp_s = good.header.stamp_s - 0.01  # a newer seq, an older stamp
        put("joystick", backwards)
        stale = client.joystick_sample(0.1, 0.0)
        stale.header.stamp_s -= 5.0  # beyond limits.max_past_s
        put("joystick", stale)
        future = client.joystick_sample(0.1, 0.0)
        future.header.stamp_s += 5.0  # beyond limits.max_future_s
        put("joystick", future)
        put("obstacles", b"\x12\x07\x1a")
        tilted = client.obstacle_update([skillctl.half_plane((0.5, 0.5), 0.1)])
        put("obstacles", tilted)

    start = time.time()
    with skillctl.Streamer(client, skillctl.wave, obstacles=[wall], after_sample=inject):
        client.wait_for("status", lambda s: s.mode == pb.MODE_SHARED, timeout=20, since=start)
        deadline = time.monotonic() + 20
        while not injected_at and time.monotonic() < deadline:
            time.sleep(0.05)
        assert injected_at, "the stream never reached its 150th sample"
        counted = client.wait_for(
            "status",
            lambda s: all(skillctl.rejections(s).get(k, 0) >= n for k, n in expected.items()),
            timeout=10,
            since=injected_at[0],
        )
        # The clean stream goes on: shared control after the bad inputs.
        after = time.time()
        client.wait_for("status", lambda s: s.mode == pb.MODE_SHARED, timeout=10, since=after + 1)
        assert system.service.running() and system.bridge.running()
    last = client.latest("status")

    # Each bad input counted once under its reason, nothing else refused.
    assert skillctl.rejections(counted) == expected, skillctl.status_line(counted)
    assert skillctl.rejections(last) == expected, skillctl.status_line(last)
    for r in client.received("joint_plan", since=start):
        assert plan_problems(r.msg) == [], r.msg
    assert system.stop() == {"bridge": 0, "service": 0}

    # `service replay` feeds the session's recording, refusals and all, back through a fresh
    # controller: every plan, status and verdict as recorded.
    recording = system.tmp / RECORDING
    report = replay(recording)
    assert report["identical"], report["divergence"]
    assert report["cycles"] > 150 and report["inputs"] > 300, report
    assert report["recorded"]["modes"].get("shared", 0) > 50, report
    # A what-if: the same inputs under minimal intervention, and what changed.
    what_if = system.tmp / "mi.toml"
    what_if.write_text('assist = "minimal_intervention"\n')
    report = replay(recording, "--config", what_if)
    assert not report["identical"] and report["config_changes"] == ["assist", "mpc.assist"]
    # The first difference is the mode or, earlier, a warm-up cycle's posterior (minimal
    # intervention reports none): either way a divergence, and no shared cycle is replayed.
    assert report["divergence"]["what"], report
    assert report["replayed"]["modes"].get("shared", 0) == 0, report
    assert report["replayed"]["modes"]["minimal_intervention"] > 50, report


def replay(recording, *args) -> dict:
    """`service replay RECORDING --json ARGS`: its report (exit 0: identical, or a what-if)."""
    run = subprocess.run([binary("service"), "replay", recording, "--json", *args],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_the_wave_example_drives_the_service(system):
    """examples/python/wave.py against the running service: it streams, prints status lines
    that reach shared control, and ends with the service holding."""
    script = paths.REPO / "examples" / "python" / "wave.py"
    run = subprocess.run(
        [sys.executable, str(script), "--connect", system.endpoint, "--seconds", "6",
         "--wall", "0.2"],
        capture_output=True, text=True, timeout=60,
    )
    print(run.stdout, run.stderr)
    assert run.returncode == 0
    lines = run.stdout.splitlines()
    assert lines[0].startswith(f"service alive at {system.endpoint}")
    assert sum(" s  " in line for line in lines) >= 8
    assert any(" s  shared " in line for line in lines), "the status never read shared"
    assert lines[-1].startswith("final  hold")
    assert system.service.running() and system.bridge.running()
