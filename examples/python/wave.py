#!/usr/bin/env python3
"""Stream the paper's wave to a running service for a few seconds and print its status.

    .venv/bin/python examples/python/wave.py --connect tcp/127.0.0.1:7447 --seconds 10

Connects to the service (as a zenoh client, multicast scouting off), waits until the service
is alive and listening, streams a wave at 50 Hz with the deadman held (each sample echoing the
newest status, for the service's clock estimate), prints one status line every half second,
then stops the stream and prints the status once the service holds. With `--wall X` it also
publishes a keep-in half-plane `x <= X` (board coordinates, metres) ten times a second.
"""

from __future__ import annotations

import argparse
import sys
import time

# The client package: `pip install proto/python` (scripts/setup puts it into .venv).
import skillctl


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the service's endpoint")
    ap.add_argument("--robot", default="lwr", help="robot id (second chunk of every key)")
    ap.add_argument("--operator", default="python-wave", help="operator id (header sender)")
    ap.add_argument("--seconds", type=float, default=10.0, help="how long to stream")
    ap.add_argument("--rate", type=float, default=50.0, help="samples per second")
    ap.add_argument("--speed", type=float, default=0.12, help="wave speed v0 (m/s)")
    ap.add_argument("--heading", type=float, default=0.0, help="wave direction (rad, board x = 0)")
    ap.add_argument("--wall", type=float, default=None, metavar="X",
                    help="also publish a keep-in half-plane x <= X (m)")
    args = ap.parse_args()

    obstacles = None if args.wall is None else [skillctl.half_plane((1.0, 0.0), args.wall)]
    with skillctl.Client(args.connect, robot=args.robot, sender=args.operator) as client:
        try:
            client.wait_for_nodes(["service"], timeout=10)
        except TimeoutError as e:
            print(f"no service at {args.connect}: {e}", file=sys.stderr)
            return 1
        print(f"service alive at {args.connect}; streaming a wave for {args.seconds:g} s")

        def command(t):
            return skillctl.wave(t, v0=args.speed, heading=args.heading)

        start = time.monotonic()
        with skillctl.Streamer(client, command, rate_hz=args.rate, obstacles=obstacles) as s:
            while (left := args.seconds - (time.monotonic() - start)) > 0:
                time.sleep(min(0.5, left))
                line = skillctl.status_line(client.latest("status"))
                print(f"{time.monotonic() - start:5.1f} s  {line}")
        stopped = time.time()
        print(f"stopped after {s.sent} samples")
        try:
            held = client.wait_for("status", lambda m: m.mode == client.pb.MODE_HOLD,
                                   timeout=5, since=stopped)
        except TimeoutError:
            print("the service did not hold after the stream stopped", file=sys.stderr)
            return 1
        print(f"final  {skillctl.status_line(held)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
