"""A flooder for the flood test (`test_flood.py`), run as its own process so that its loop does
not starve the test's operator of the interpreter: publishes random junk (a pool of distinct
payloads, none of them a valid message) on one key as fast as zenoh takes it, for `--seconds`.

    python junk.py ENDPOINT KEY --bytes N --seconds S

The last line of its output is a JSON summary: how many payloads it published.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import zenoh  # noqa: E402

import skillctl  # noqa: E402

#: Distinct payloads cycled through.
POOL = 256


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("endpoint")
    ap.add_argument("key")
    ap.add_argument("--bytes", type=int, default=8000)
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    # A first byte 0x07 is field 0 with wire type 7, both invalid: no payload here decodes.
    pool = [b"\x07" + os.urandom(args.bytes - 1) for _ in range(POOL)]
    sent = 0
    with zenoh.open(skillctl.zenoh_config(connect=[args.endpoint])) as session:
        pub = session.declare_publisher(args.key)
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            for _ in range(POOL):
                pub.put(pool[sent % POOL])
                sent += 1
    print(json.dumps({"sent": sent}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
