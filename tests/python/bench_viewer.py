"""Does a connected Foxglove viewer disturb the control loop? One run, two demos of the same
script: `service demo` alone, then `service demo --foxglove PORT` with a viewer subscribed to
every channel for the whole session. Prints both cycle-time distributions (the service's
stage times), overruns and plan latency, and their ratios.

    SKILLCTL_BIN_DIR=target/release .venv/bin/python tests/python/bench_viewer.py [--duration 30]

Not a test (timing on a shared machine is noisy): the README quotes its output.
"""

from __future__ import annotations

import argparse
import json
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
        view = views.LiveView(f"ws://127.0.0.1:{port}")

        def watch():
            try:
                view.wait_for_channels([views.view_topic("tf")], timeout=15.0)
                view.collect(0.5)  # every channel advertised by now
                view.subscribe(sorted(view.channels))
                while node.running():
                    view.collect(0.5)
            except Exception as e:  # the server closes at the demo's end
                received["error"] = repr(e)

        watcher = threading.Thread(target=watch)
        watcher.start()
    while node.running():
        time.sleep(0.2)
    if viewer:
        watcher.join(10.0)
        received.update({t: len(m) for t, m in view.received.items()})
    assert node.stop() == 0, node.tail()
    return json.loads((out / "metrics.json").read_text()), received


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0)
    duration = parser.parse_args().duration
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for viewer in (False, True):
            m, received = run_demo(Path(tmp) / f"demo-{int(viewer)}", duration, viewer)
            rows.append(m)
            name = "with a viewer" if viewer else "without viewer"
            print(f"{name:15} cycles {m['cycles']:5d} overruns {m['overruns']:3d}  cycle p50 "
                  f"{m['cycle_us_p50']:7.1f} us p99 {m['cycle_us_p99']:7.1f} us max "
                  f"{m['cycle_us_max']:7.1f} us  plan latency p50 "
                  f"{m['plan_latency']['p50_ms']:.2f} ms p99 {m['plan_latency']['p99_ms']:.2f} ms")
            if viewer:
                total = sum(v for k, v in received.items() if k != "error")
                print(f"{'':15} the viewer received {total} messages on {len(received)} channels"
                      + (f" ({received['error']})" if "error" in received else ""))
        a, b = rows
        print(f"ratio (with / without): cycle p50 {b['cycle_us_p50'] / a['cycle_us_p50']:.2f}, "
              f"p99 {b['cycle_us_p99'] / a['cycle_us_p99']:.2f}; plan latency p99 "
              f"{b['plan_latency']['p99_ms'] / a['plan_latency']['p99_ms']:.2f}")


if __name__ == "__main__":
    main()
