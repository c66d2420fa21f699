"""The Foxglove views, from what a user runs: `service demo` (its recording, read with the
official `mcap` reader and the protobuf decoder) and `service demo --foxglove PORT` (the live
view, read over Foxglove's WebSocket protocol while the session runs).

Rates are checked loosely (a loaded 2-core machine): the views are capped at about 50 Hz
(transforms, plans), 10 Hz (scene) and 5 Hz (paths), and the scene is sent again every second.
The cycle times of the demos with and without a viewer are printed as figures, not asserted.
"""

from __future__ import annotations

import json
import subprocess
import time

import motion
import paths
import sites
import skillctl
import views
from nodes import Node, binary, free_endpoint, wait_listening

pb = skillctl.schema()

DEMO_TIMEOUT_S = 180.0


def demo(tmp, duration: float, *extra) -> Node:
    """`service demo`, with real-time priority as root (see `sites.rt_priority_args`)."""
    return Node("demo", [binary("service"), "demo", "--duration", str(duration), "--out",
                         tmp / "demo", "--quiet", *sites.rt_priority_args(), *extra],
                tmp / "demo.log")


def wait_done(node: Node) -> dict:
    deadline = time.monotonic() + DEMO_TIMEOUT_S
    while node.running() and time.monotonic() < deadline:
        time.sleep(0.2)
    code = node.stop()
    assert code == 0, f"the demo exited {code}:\n{node.tail()}"
    return json.loads((node.log.parent / "demo" / "metrics.json").read_text())


def test_a_demo_recording_holds_consistent_foxglove_views(tmp_path):
    metrics = wait_done(demo(tmp_path, 8.0))
    rec = views.read_recording(tmp_path / "demo" / "session.mcap")

    # Every Foxglove-schema channel decoded (read_recording raises otherwise); all five are there.
    foxglove = {t: s for t, s in rec.schemas.items() if s.startswith("foxglove.")}
    assert set(foxglove) == {views.view_topic(v) for v in views.VIEWS[:-1]}, foxglove
    assert rec.schemas[views.view_topic("robot_description")] == "std_msgs/msg/String"
    assert foxglove[views.view_topic("tf")] == "foxglove.FrameTransforms"
    assert all(foxglove[views.view_topic(v)] == "foxglove.SceneUpdate" for v in views.DRAWINGS)
    assert all(foxglove[views.view_topic(f"{v}_points")] == "foxglove.PointCloud"
               for v in views.DRAWINGS)

    # The transforms make one tree: each child has one parent, base -> ... -> tool, board on base.
    # Every message holds the whole tree once the arm is known (a viewer that seeks keeps only a
    # topic's newest message).
    states = {t: msg for t, msg in rec.messages[f"skillctl/{views.ROBOT}/joint_state"]}
    parent: dict[str, str] = {}
    arm = []
    for t_ns, msg in rec.of("tf"):
        for tf in msg.transforms:
            assert parent.setdefault(tf.child_frame_id, tf.parent_frame_id) == tf.parent_frame_id
        children = {tf.child_frame_id for tf in msg.transforms}
        if arm:
            assert children == set(views.CHAIN[1:]) | {"board"}, children
        if "tool" in children and t_ns in states:
            arm.append((t_ns, msg))
    frame, path = "tool", ["tool"]
    while frame in parent:
        frame = parent[frame]
        path.append(frame)
    assert path[::-1] == views.CHAIN, path
    assert parent["board"] == views.ROOT
    assert set(parent) == set(views.CHAIN[1:]) | {"board"}, parent

    # At the bridge's joint states, about 50 Hz.
    span_s = (arm[-1][0] - arm[0][0]) * 1e-9
    rate = (len(arm) - 1) / span_s
    assert 35.0 < rate < 56.0, rate

    # FK of the recorded joints (from the URDF, in Python) against the composed transforms, and
    # the tool's board point against the bridge's.
    worst_fk, worst_board = 0.0, 0.0
    for t_ns, msg in arm:
        js = states[t_ns]
        chain = {tf.child_frame_id: views.transform_matrix(tf) for tf in msg.transforms}
        to_board = views.inverse(chain["board"])
        pose = [[float(i == j) for j in range(4)] for i in range(4)]
        for link in views.CHAIN[1:]:
            pose = views.matmul(pose, chain[link])
        worst_fk = max(worst_fk, views.distance(pose, views.urdf_fk(list(js.q_measured))))
        x, y, _ = views.position(views.matmul(to_board, pose))
        worst_board = max(worst_board, abs(x - js.board.x), abs(y - js.board.y))
    motion.figure("recorded_views", arm_transforms=len(arm), rate_hz=rate,
                  fk_max_diff=f"{worst_fk:.1e}", board_point_max_diff_m=f"{worst_board:.1e}")
    assert worst_fk < 1e-9, worst_fk
    assert worst_board < 1e-6, worst_board

    # The scene at most at 10 Hz and at least every second, the paths at 5 Hz.
    for view, low, high in (("scene", 0.8, 11.2), ("paths", 3.5, 5.6)):
        times = [t for t, _ in rec.of(view)]
        got = (len(times) - 1) / ((times[-1] - times[0]) * 1e-9)
        assert low <= got <= high, (view, got)

    # The scene: the board, the demo's obstacles; the plan and both paths drawn.
    last_scene = rec.of("scene")[-1][1]
    ids = {e.id for e in last_scene.entities}
    assert "board" in ids and any(i.startswith("obstacle/") for i in ids), ids
    plans = [msg for _, msg in rec.of("plan") if msg.entities]
    assert len(plans) > 0.5 * metrics["cycles"], (len(plans), metrics["cycles"])
    assert all(len(m.entities[0].lines[0].points) >= 2 for m in plans)
    last_paths = {e.id: e for e in rec.of("paths")[-1][1].entities}
    assert set(last_paths) == {"executed", "direct"}, set(last_paths)
    # Each drawing again as points in the board frame, for Rerun: one cloud per drawing, at the
    # same time, its points on the drawing's lines (the plan's: from its first knot to its last,
    # at most 2 mm apart).
    for v in views.DRAWINGS:
        assert [t for t, _ in rec.of(f"{v}_points")] == [t for t, _ in rec.of(v)], v
        assert all(c.frame_id == "board" for _, c in rec.of(f"{v}_points")), v
    worst = 0.0
    for (_, drawing), (_, cloud) in zip(rec.of("plan"), rec.of("plan_points")):
        pts = views.cloud_points(cloud)
        knots = drawing.entities[0].lines[0].points if drawing.entities else []
        if len(knots) < 2:
            assert not pts
            continue
        worst = max(worst, abs(pts[0][0] - knots[0].x), abs(pts[0][1] - knots[0].y))
        gaps = [((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5 for a, b in zip(pts, pts[1:])]
        assert max(gaps, default=0.0) < 0.002 + 1e-5, max(gaps)
        assert ((pts[-1][0] - knots[-1].x) ** 2 + (pts[-1][1] - knots[-1].y) ** 2) ** 0.5 < 0.002 + 1e-5
    assert worst < 1e-6, worst
    scene_pts = views.cloud_points(rec.of("scene_points")[-1][1])
    board = next(e for e in last_scene.entities if e.id == "board").lines[0].points
    xs, ys = [p.x for p in board], [p.y for p in board]
    assert min(p[0] for p in scene_pts) <= min(xs) + 1e-6 and max(p[0] for p in scene_pts) >= max(xs) - 0.005
    assert min(p[1] for p in scene_pts) <= min(ys) + 1e-6 and max(p[1] for p in scene_pts) >= max(ys) - 0.005

    urdf = rec.of("robot_description")[0][1]["data"]
    assert urdf == views.URDF.read_text(), "the recorded URDF is the checked-in one"

    # The posterior and the mode plot as they are: numbers on every status.
    status = rec.messages[f"skillctl/{views.ROBOT}/status"]
    shared = [s for _, s in status if s.mode == pb.MODE_SHARED]
    assert shared and all(abs(sum(p.probability for p in s.skills) - 1.0) < 1e-6 for s in shared)
    motion.figure("demo_without_viewer", cycle_us_p50=metrics["cycle_us_p50"],
                  cycle_us_p99=metrics["cycle_us_p99"])

    # Rerun's own MCAP importer loads it without a warning: the transforms become Transform3D,
    # every channel gives rows (scripts/rerun-check; it installs rerun-sdk on first use).
    check = subprocess.run([paths.REPO / "scripts" / "rerun-check", tmp_path / "demo" / "session.mcap"],
                           capture_output=True, text=True, timeout=600)
    print(check.stdout[-3000:], check.stderr[-2000:])
    assert check.returncode == 0, check.stdout[-3000:] + check.stderr[-2000:]
    assert "Transform3D" in check.stdout
    # and the drawings' clouds became Points3D, which the viewer draws in 3-D.
    for v in views.DRAWINGS:
        line = next(l for l in check.stdout.splitlines() if f"viz/{v}_points " in l)
        assert "Points3D x" in line, line


def test_the_live_view_serves_scenes_and_transforms_while_the_demo_runs(tmp_path):
    _, port = free_endpoint()
    node = demo(tmp_path, 14.0, "--foxglove", str(port))
    assert wait_listening(node, port, 60.0), node.tail()
    view = views.LiveView(f"ws://127.0.0.1:{port}")
    topics = [views.view_topic(v) for v in ("tf", "scene", "plan", "paths")]
    status = f"skillctl/{views.ROBOT}/status"
    try:
        # The drawings' point clouds (for Rerun) are served too.
        clouds = [views.view_topic(f"{v}_points") for v in views.DRAWINGS]
        view.wait_for_channels(topics + clouds + [status], timeout=15.0)
        view.subscribe(topics + [status])
        view.collect(1.0)  # let the session settle into shared control
        view.received.clear()
        window = 5.0
        view.collect(window)
    finally:
        view.close()
    metrics = wait_done(node)

    def rate(topic):
        return len(view.received[topic]) / window

    rates = {
        "tf": rate(topics[0]),
        "scene": rate(topics[1]),
        "plan": rate(topics[2]),
        "paths": rate(topics[3]),
        "status": rate(status),
    }
    motion.figure("live_view_rates_hz", **rates)
    motion.figure("demo_with_viewer", cycle_us_p50=metrics["cycle_us_p50"],
                  cycle_us_p99=metrics["cycle_us_p99"], overruns=metrics.get("overruns", -1))
    assert 35.0 < rates["tf"] < 56.0, rates
    assert 35.0 < rates["plan"] < 56.0, rates
    assert 35.0 < rates["status"] < 56.0, rates
    assert 0.8 <= rates["scene"] <= 11.5, rates
    assert 3.5 < rates["paths"] < 6.0, rates
    # The messages are the views, decoded with the advertised schemas.
    tf = view.received[topics[0]][-1][2]
    assert [t.child_frame_id for t in tf.transforms] == views.CHAIN[1:] + ["board"]
    scene = view.received[topics[1]][-1][2]
    assert "board" in {e.id for e in scene.entities}


def test_service_run_serves_the_live_view_with_the_configured_board(tmp_path):
    """`service run --foxglove PORT`, as a user starts it, with no bridge or tracker yet: the
    configured board is in the tree and the scene at once, the statuses flow, and a bad address
    is refused with a clear error."""
    endpoint, zport = free_endpoint()
    _, port = free_endpoint()
    config = tmp_path / "service.toml"
    config.write_text("[net]\nmode = \"peer\"\n"
                      f"listen = [\"{endpoint}\"]\nconnect = []\nmulticast_scouting = false\n")
    node = Node("service", [binary("service"), "run", "--config", config, "--foxglove", str(port)],
                tmp_path / "service.log")
    try:
        assert wait_listening(node, port, 30.0), node.tail()
        view = views.LiveView(f"ws://127.0.0.1:{port}")
        topics = [views.view_topic("tf"), views.view_topic("scene"),
                  f"skillctl/{views.ROBOT}/status"]
        try:
            view.wait_for_channels(topics, timeout=15.0)
            view.subscribe(topics)
            view.collect(2.5)
        finally:
            view.close()
    finally:
        assert node.stop() == 0, node.tail()
    tf = view.received[topics[0]]
    scenes = view.received[topics[1]]
    # No joint states, no tracker: the configured board's tree and scene come every second.
    assert len(scenes) >= 2 and len(tf) >= 2, (len(scenes), len(tf))
    assert {e.id for e in scenes[-1][2].entities} == {"board"}
    assert [t.child_frame_id for t in tf[-1][2].transforms] == ["board"]
    assert len(view.received[topics[2]]) > 50

    bad = subprocess.run([binary("service"), "run", "--config", config, "--foxglove", "nowhere:x"],
                         capture_output=True, text=True, timeout=30)
    assert bad.returncode != 0
    assert "HOST:PORT" in bad.stderr, bad.stderr
