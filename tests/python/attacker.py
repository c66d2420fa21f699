"""An attacker process for the security test (`test_security.py`), run where the attacker sits
(`ip netns exec NS python attacker.py ...`).

It opens a zenoh session with the given configuration (a foreign certificate, an unauthorised
one of our CA, plain TCP at a TLS endpoint, a rogue peer or client on the robot cell, the
bridge's own listeners), then for `--seconds`:
- publishes joystick samples claiming to be the authorised operator (and itself), with seq far
  ahead of the real one's, so that any that arrived would show at the service;
- publishes forged joint plans claiming sender "service" with seq from FORGED_SEQ: unsigned,
  and with a made-up signature;
- declares a liveliness token `alive/operator-rogue-<name>`;
- with `--replay`, captures the genuine plans it can see (through `--capture-config`'s
  session, if given) and publishes them again, at once and half a second later;
- with `--oversized`, also publishes a forged plan of OVERSIZED_BYTES (longer than any plan
  can be) every other round, about 25 MB/s.

The last line of its output is a JSON summary: whether the session opened, the error if not,
and what it sent and captured.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import zenoh  # noqa: E402

import skillctl  # noqa: E402

#: Forged plans' and joystick samples' seq start far above anything genuine.
FORGED_SEQ = 1_000_000_000
#: The pose forged plans try to drive the arm to (inside the limits, far from the board).
FORGED_Q = [1.2, 0.9, 0.0, -0.6, 0.0, 0.4, 0.0]
#: An oversized forgery's length: five times the longest plan the bridge takes (about 200 kB).
OVERSIZED_BYTES = 1 << 20


def forged_plan(pb, seq: int, signed: bool) -> bytes:
    now = time.time()
    plan = pb.JointPlan()
    plan.header.stamp_s = now
    plan.header.seq = seq
    plan.header.sender = "service"
    plan.mode = 1
    for k in range(26):
        p = plan.points.add()
        p.t_s = now + 0.04 * k
        p.q.extend(FORGED_Q)
        p.qd.extend([0.0] * 7)
    if signed:
        plan.signature = os.urandom(64)
    return plan.SerializeToString()


def joystick(pb, seq: int, sender: str) -> bytes:
    s = pb.JoystickSample()
    s.header.stamp_s = time.time()
    s.header.seq = seq
    s.header.sender = sender
    s.velocity.x = 0.2
    s.velocity.y = 0.2
    s.deadman = True
    return s.SerializeToString()


def varint(n: int) -> bytes:
    """`n` as a protobuf varint."""
    out = bytearray()
    while n >= 0x80:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--name", required=True)
    ap.add_argument("--config", required=True, help="zenoh configuration as JSON")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--operator", default="alice", help="the authorised operator's id to spoof")
    ap.add_argument("--replay", action="store_true")
    ap.add_argument("--capture-config", help="zenoh configuration (JSON) of a second session "
                    "to capture genuine plans with (default: the same session)")
    ap.add_argument("--oversized", action="store_true")
    args = ap.parse_args()
    summary = {"name": args.name, "opened": False, "error": "", "joystick_sent": 0,
               "plans_sent": 0, "plans_captured": 0, "replayed": 0, "oversized_sent": 0}
    pb = skillctl.schema()
    keys = skillctl.RobotKeys("lwr")
    try:
        conf = zenoh.Config.from_json5(args.config)
        session = zenoh.open(conf)
    except Exception as e:  # noqa: BLE001 - an attacker refused is the expected outcome
        summary["error"] = str(e)[:300]
        print(json.dumps(summary), flush=True)
        return
    summary["opened"] = True
    capture = session
    if args.capture_config:
        capture = zenoh.open(zenoh.Config.from_json5(args.capture_config))
    captured: list[bytes] = []
    lock = threading.Lock()
    try:
        token = session.liveliness().declare_token(keys.alive(f"operator-rogue-{args.name}"))
        plans = session.declare_publisher(keys.stream("joint_plan"))
        sticks = session.declare_publisher(keys.stream("joystick"))
        sub = None
        if args.replay:
            seen: set[int] = set()

            def on_plan(sample):
                # Genuine plans only, each once (not its own forgeries and replays).
                data = bytes(sample.payload.to_bytes())
                try:
                    header = pb.JointPlan.FromString(data).header
                except Exception:  # noqa: BLE001
                    return
                with lock:
                    if header.sender == "service" and header.seq < FORGED_SEQ \
                            and header.seq not in seen:
                        seen.add(header.seq)
                        captured.append(data)
            sub = capture.declare_subscriber(keys.stream("joint_plan"), on_plan)
        end = time.time() + args.seconds
        k = 0
        while time.time() < end:
            k += 1
            for sender in (args.operator, f"rogue-{args.name}"):
                sticks.put(joystick(pb, FORGED_SEQ + k, sender))
                summary["joystick_sent"] += 1
            plans.put(forged_plan(pb, FORGED_SEQ + 2 * k, signed=False))
            plans.put(forged_plan(pb, FORGED_SEQ + 2 * k + 1, signed=True))
            summary["plans_sent"] += 2
            if args.oversized and k % 2 == 0:
                # A signed forgery padded with an unknown field (field 100, length-delimited)
                # to OVERSIZED_BYTES: the bridge must refuse it on its length alone.
                plan = forged_plan(pb, FORGED_SEQ + 2 * k, signed=True)
                pad = OVERSIZED_BYTES - len(plan) - 6
                plans.put(plan + b"\xa2\x06" + varint(pad) + os.urandom(pad))
                summary["oversized_sent"] += 1
            if args.replay:
                with lock:
                    now_batch, captured[:] = list(captured), []
                summary["plans_captured"] += len(now_batch)
                for b in now_batch:
                    plans.put(b)
                    summary["replayed"] += 1
                if now_batch:
                    # Half a second later, again: a plan already superseded.
                    threading.Timer(0.5, lambda bs=now_batch: [plans.put(b) for b in bs]).start()
                    summary["replayed"] += len(now_batch)
            time.sleep(0.02)
        if sub is not None:
            sub.undeclare()
        token.undeclare()
        time.sleep(0.6)
    except Exception as e:  # noqa: BLE001
        summary["error"] = str(e)[:300]
    finally:
        if capture is not session:
            capture.close()
        session.close()
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()
