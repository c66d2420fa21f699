"""`service bench-latency` as a user runs it: the end-to-end matching must be sound.

Every plan echoes the newest operator sample it took in, so each sample's latency is the wall
time from its publication to the bridge's receipt of the first plan that used it. That path
contains the plan's own zenoh hop, so no latency may be shorter than the shortest plan hop: a
shorter one (or a negative one, as the old matching gave at 500 Hz) means samples were matched
to plans that never saw them. Timing figures are reported, never asserted here.
"""

from __future__ import annotations

import json
import subprocess

from nodes import binary


def test_bench_latency_matches_every_sample_to_a_plan_that_used_it():
    out = subprocess.run(
        [
            str(binary("service")),
            "bench-latency",
            "--json",
            "--rates",
            "50,500",
            "--seconds",
            "3",
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    figures = json.loads(out.stdout.strip().splitlines()[-1])["end_to_end_latency"]
    modes = {(f["rate_hz"], f["trigger"]) for f in figures}
    assert modes == {(r, t) for r in (50.0, 500.0) for t in ("samples", "timer")}, modes
    for f in figures:
        label = f"{f['rate_hz']:.0f} Hz {f['trigger']}"
        assert f["samples_sent"] > 0.5 * f["rate_hz"] * f["seconds"], (label, f)
        # The last samples may outlive the run's last plan; all the others are matched.
        assert f["samples_matched"] >= f["samples_sent"] - 0.1 * f["rate_hz"], (label, f)
        assert f["transport_ms_min"] > 0, (label, f)
        assert f["e2e_ms_min"] >= f["transport_ms_min"], (label, f)
        assert f["e2e_ms_min"] <= f["e2e_ms_p50"] <= f["e2e_ms_p99"] <= f["e2e_ms_max"], (label, f)
