"""Does a connected Foxglove viewer disturb the control loop? One run, pairs of demos of
the same script, alternating: `service demo` alone, then `service demo --foxglove PORT` with a
viewer subscribed to every channel for the whole session. Prints each run's cycle-time
distribution (the service's stage times), overruns and plan latency, then the medians of each
kind with their range (the noise) and the ratios.

    SKILLCTL_BIN_DIR=target/release .venv/bin/python tests/python/bench_viewer.py \
        [--duration 30] [--pairs 3]

Not a test (timing on a shared machine is noisy): the README quotes its output.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import views  # noqa: E402
from nodes import Node, binary, free_endpoint, wait_listening  # noqa: E402


def run_demo(out: Path, duration: float, viewer: bool) -> tuple[dict, dict]:
    args = [binary("service"), "demo", "--duration", str(duration), "--out", out, "--quiet"]
    port = None
    if viewer:
        _, port = free_endpoint()
        args += ["--foxglove", str(port)]
    node = Node("demo", args, out.with_suffix(".log"))
    received: dict = {}
    if viewer:
        assert wait_listening(node, port, 60.0), node.tail()

        def watch():
            # A real viewer runs on another machine: this one yields the shared cores (the
            # server's work, in the service, keeps its priority). Niceness is per thread on
            # Linux and inherited by the client's own receiving thread, made after it.
            os.nice(19)
            started = (time.monotonic(), time.process_time())
            # Counts without decoding: the viewer shares this machine's two cores with the loop.
            view = views.LiveView(f"ws://127.0.0.1:{port}", decode=False)
            subscribed: set[str] = set()
            try:
                while node.running():
                    view.collect(0.5)
                    new = sorted(set(view.channels) - subscribed)
                    if new:
                        view.subscribe(new)
                        subscribed.update(new)
            except Exception as e:  # the server closes at the demo's end
                received["error"] = repr(e)
            wall, cpu = time.monotonic() - started[0], time.process_time() - started[1]
            received["cpu_share"] = cpu / wall
            received.update({t: len(m) for t, m in view.received.items()})

        watcher = threading.Thread(target=watch)
        watcher.start()
    while node.running():
        time.sleep(0.2)
    if viewer:
        watcher.join(10.0)
    assert node.stop() == 0, node.tail()
    return json.loads((out / "metrics.json").read_text()), received


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--pairs", type=int, default=3,
                        help="demos without and with a viewer, alternating (the spread between "
                             "runs of the same kind is the noise)")
    args = parser.parse_args()
    rows: dict[bool, list[dict]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.pairs):
            for viewer in (False, True):
                m, received = run_demo(Path(tmp) / f"demo-{k}-{int(viewer)}", args.duration, viewer)
                rows[viewer].append(m)
                name = "with a viewer" if viewer else "without viewer"
                print(f"{name:15} cycles {m['cycles']:5d} overruns {m['overruns']:3d}  cycle p50 "
                      f"{m['cycle_us_p50']:7.1f} us p99 {m['cycle_us_p99']:7.1f} us max "
                      f"{m['cycle_us_max']:7.1f} us  plan latency p50 "
                      f"{m['plan_latency']['p50_ms']:.2f} ms p99 "
                      f"{m['plan_latency']['p99_ms']:.2f} ms", flush=True)
                if viewer:
                    counts = [v for k2, v in received.items() if k2 not in ("error", "cpu_share")]
                    print(f"{'':15} the viewer received {sum(counts)} messages on "
                          f"{len(counts)} channels; this process used "
                          f"{received['cpu_share']:.0%} of a core",
                          flush=True)

    def spread(key, viewer, sub=None):
        vals = sorted(r[key][sub] if sub else r[key] for r in rows[viewer])
        return vals[len(vals) // 2], vals[0], vals[-1]

    for label, key, sub in (("cycle p50 (us)", "cycle_us_p50", None),
                            ("cycle p99 (us)", "cycle_us_p99", None),
                            ("plan latency p99 (ms)", "plan_latency", "p99_ms")):
        (a, a0, a1), (b, b0, b1) = spread(key, False, sub), spread(key, True, sub)
        print(f"{label:22} median without {a:8.2f} [{a0:.2f}-{a1:.2f}]  with {b:8.2f} "
              f"[{b0:.2f}-{b1:.2f}]  ratio {b / a:.2f}")


if __name__ == "__main__":
    main()
