"""A flooder for the flood test (`test_flood.py`), run as its own process so that its loop does
not starve the test's operator of the interpreter: publishes a pool of distinct payloads on one
key as fast as zenoh takes them, for `--seconds`, with the control streams' QoS.

    python junk.py ENDPOINT KEY --bytes N --seconds S [--kind KIND]
    python junk.py --udp HOST:PORT --bytes N --seconds S

With `--udp`, random datagrams go to HOST:PORT from one UDP socket instead (the FRI flood).

`--kind`:
- `junk` (default): random bytes, none of them a valid message;
- `trailer`: random bytes ending in a signature trailer's shape (tag, length 64, 64 random
  bytes), as a signed plan ends;
- `forged`: well-formed joint plans claiming to be the service's, far ahead in seq and stamped
  an hour ahead, each with a made-up signature that costs a whole verification
  (attacker.forged_plan; `--bytes` is ignored);
- `follow`: forged like `forged`, but with the seqs that follow the newest genuine plan seen on
  KEY, as a forger who watches the plans would send them;
- `replay`: the first genuine plan seen on KEY, published again and again;
- `spoof`: well-formed joystick samples claiming `--sender`'s id, seqs far ahead of any
  genuine client's, freshly stamped, pushing diagonally (for the joystick key).

The last line of its output is a JSON summary: how many payloads it published.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import zenoh  # noqa: E402

import skillctl  # noqa: E402
from attacker import FORGED_SEQ, forged_plan, joystick  # noqa: E402

#: Distinct payloads cycled through.
POOL = 256
#: A signed plan's last bytes: `JointPlan.signature`'s tag (field 15, length-delimited), its
#: length, then the signature (proto::signing).
SIGNATURE_TAG = b"\x7a\x40"
SIGNATURE_LEN = 64
TRAILER_LEN = len(SIGNATURE_TAG) + SIGNATURE_LEN
#: How far ahead of now `forged` plans are stamped (s).
FORGED_LEAD_S = 3600.0
#: How often `spoof` makes new samples, freshly stamped and with new seqs (s).
SPOOF_RESTAMP_S = 0.01
#: How long `replay` waits for a genuine plan to capture (s).
CAPTURE_TIMEOUT_S = 5.0


def pool_of(kind: str, size: int) -> list[bytes]:
    """The payloads for `junk`, `trailer` and `forged`."""
    if kind == "forged":
        # Stamped an hour ahead, so that no forgery looks older than the genuine plans.
        pb = skillctl.schema()
        pool = []
        for k in range(POOL):
            plan = pb.JointPlan.FromString(forged_plan(pb, FORGED_SEQ + k, signed=True))
            plan.header.stamp_s += FORGED_LEAD_S
            # S below the group order (RFC 8032 refuses a larger one before any arithmetic), so
            # that each forgery costs the bridge a whole verification.
            sig = bytearray(plan.signature)
            sig[63] &= 0x0F
            plan.signature = bytes(sig)
            pool.append(plan.SerializeToString())
        return pool
    # A first byte 0x07 is field 0 with wire type 7, both invalid: no payload here decodes.
    if kind == "trailer":
        return [b"\x07" + os.urandom(size - 1 - TRAILER_LEN) + SIGNATURE_TAG
                + os.urandom(SIGNATURE_LEN) for _ in range(POOL)]
    return [b"\x07" + os.urandom(size - 1) for _ in range(POOL)]


def capture(session, key: str) -> bytes:
    """The first plan published on `key` by another session."""
    got: list[bytes] = []
    ready = threading.Event()

    def on_plan(sample):
        if not ready.is_set():
            got.append(bytes(sample.payload.to_bytes()))
            ready.set()
    sub = session.declare_subscriber(key, on_plan)
    try:
        if not ready.wait(CAPTURE_TIMEOUT_S):
            raise SystemExit(f"no plan on {key} to replay within {CAPTURE_TIMEOUT_S} s")
    finally:
        sub.undeclare()
    return got[0]


class Follower:
    """Forgeries whose seqs follow the newest genuine plan seen on the key (`follow`)."""

    #: How many seqs ahead of the newest genuine one the forgeries claim.
    AHEAD = 8

    def __init__(self, session, key: str):
        self.pb = skillctl.schema()
        self.template = self.pb.JointPlan.FromString(pool_of("forged", 0)[0])
        self.newest = None
        self.pool: list[bytes] = []
        self.pool_seq = None
        self.sub = session.declare_subscriber(key, self.on_plan)

    def on_plan(self, sample):
        header = self.pb.JointPlan.FromString(bytes(sample.payload.to_bytes())).header
        # The genuine plans only: the forgeries are stamped an hour ahead.
        if header.stamp_s < time.time() + FORGED_LEAD_S / 2:
            self.newest = max(self.newest or 0, header.seq)

    def payloads(self) -> list[bytes]:
        """Forgeries for the seqs after the newest genuine plan (re-made when it moves)."""
        newest = self.newest
        if newest is None:
            return [bytes(self.template.SerializeToString())]
        if self.pool_seq != newest:
            self.pool_seq = newest
            self.pool = []
            for k in range(1, self.AHEAD + 1):
                self.template.header.seq = newest + k
                self.pool.append(self.template.SerializeToString())
        return self.pool


def flood_udp(address: str, size: int, seconds: float) -> int:
    """Random datagrams of `size` bytes to `address` (HOST:PORT) for `seconds`."""
    host, port = address.rsplit(":", 1)
    pool = [os.urandom(size) for _ in range(POOL)]
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for payload in pool:
                try:
                    s.sendto(payload, (host, int(port)))
                    sent += 1
                except OSError:  # a full socket buffer: the flood goes on
                    pass
    return sent


class Spoofer:
    """Joystick samples under another client's id (`spoof`), re-stamped every SPOOF_RESTAMP_S."""

    def __init__(self, sender: str):
        self.pb = skillctl.schema()
        self.sender = sender
        self.seq = FORGED_SEQ
        self.made = 0.0
        self.pool: list[bytes] = []

    def payloads(self) -> list[bytes]:
        if time.monotonic() - self.made > SPOOF_RESTAMP_S:
            self.made = time.monotonic()
            self.pool = []
            for _ in range(POOL // 4):
                self.seq += 1
                self.pool.append(joystick(self.pb, self.seq, self.sender))
        return self.pool


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("endpoint", nargs="?")
    ap.add_argument("key", nargs="?")
    ap.add_argument("--udp", metavar="HOST:PORT")
    ap.add_argument("--bytes", type=int, default=8000)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--kind", choices=["junk", "trailer", "forged", "follow", "replay", "spoof"],
                    default="junk")
    ap.add_argument("--sender", default="py-op", help="the id `spoof` claims")
    args = ap.parse_args()
    if args.udp:
        print(json.dumps({"sent": flood_udp(args.udp, args.bytes, args.seconds)}))
        return 0
    if not (args.endpoint and args.key):
        ap.error("ENDPOINT and KEY are needed without --udp")
    sent = 0
    with zenoh.open(skillctl.zenoh_config(connect=[args.endpoint])) as session:
        making = (Follower(session, args.key) if args.kind == "follow"
                  else Spoofer(args.sender) if args.kind == "spoof" else None)
        pool = ([capture(session, args.key)] if args.kind == "replay"
                else [] if making else pool_of(args.kind, args.bytes))
        # The control streams' own QoS (proto::net::CONTROL_QOS), so that the flood shares the
        # genuine plans' queues rather than waiting behind them.
        pub = session.declare_publisher(
            args.key, priority=zenoh.Priority.REAL_TIME, express=True,
            congestion_control=zenoh.CongestionControl.DROP)
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            for payload in making.payloads() if making else pool:
                pub.put(payload)
                sent += 1
    print(json.dumps({"sent": sent}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
