"""A small Python client of the skill-based shared-control service.

It uses the `eclipse-zenoh` package and the service's own protobuf schema
(`proto/proto/skillctl.proto`, compiled on first use with grpcio-tools into a cache folder), and
spells the key expressions the way `proto::keys` does: `skillctl/<robot>/<stream>`.

    import skillctl
    pb = skillctl.schema()
    with skillctl.Client("tcp/127.0.0.1:7447", robot="lwr") as c:
        c.send_joystick(0.1, 0.0)
        status = c.latest("status")
"""

from __future__ import annotations

import importlib
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

ROOT = Path(__file__).resolve().parents[2]
PROTO_DIR = ROOT / "proto" / "proto"
PROTO_FILE = PROTO_DIR / "skillctl.proto"

# The data streams and the message each one carries (mirrors proto::keys::Stream).
STREAMS = {
    "joystick": "JoystickSample",
    "obstacles": "ObstacleUpdate",
    "board_pose": "BoardPose",
    "joint_plan": "JointPlan",
    "joint_state": "JointState",
    "status": "ControllerStatus",
    "bridge_status": "JointState",
}

_schema = None


def schema():
    """The generated protobuf module (`skillctl_pb2`), compiled from the repository's schema."""
    global _schema
    if _schema is not None:
        return _schema
    out = Path(os.environ.get("SKILLCTL_PYGEN", Path(tempfile.gettempdir()) / "skillctl-pygen"))
    out.mkdir(parents=True, exist_ok=True)
    target = out / "skillctl_pb2.py"
    if not target.exists() or target.stat().st_mtime < PROTO_FILE.stat().st_mtime:
        subprocess.run(
            [sys.executable, "-m", "grpc_tools.protoc", f"-I{PROTO_DIR}", f"--python_out={out}",
             str(PROTO_FILE)],
            check=True,
        )
    sys.path.insert(0, str(out))
    _schema = importlib.import_module("skillctl_pb2")
    return _schema


def key(robot: str, stream: str) -> str:
    """Key expression of a stream (`skillctl/<robot>/<stream>`)."""
    if stream not in STREAMS and stream not in ("query",):
        raise ValueError(f"unknown stream {stream!r}")
    return f"skillctl/{robot}/{stream}"


def zenoh_config(connect: list[str] | None = None, listen: list[str] | None = None) -> zenoh.Config:
    """A peer with multicast scouting off and explicit endpoints."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("connect/endpoints", json.dumps(connect or []))
    conf.insert_json5("listen/endpoints", json.dumps(listen or []))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


class Client:
    """Publishes joystick samples and keeps the newest (and a log of) every other stream."""

    def __init__(self, endpoint: str, robot: str = "lwr", sender: str = "python"):
        self.pb = schema()
        self.robot = robot
        self.sender = sender
        self.session = zenoh.open(zenoh_config(connect=[endpoint]))
        self._lock = threading.Lock()
        self._latest: dict[str, object] = {}
        self.received: dict[str, list] = {s: [] for s in STREAMS}
        self._seq = {"joystick": 0, "obstacles": 0, "board_pose": 0}
        self._subs = []
        for stream, msg in STREAMS.items():
            if stream == "joystick":
                continue
            cls = getattr(self.pb, msg)
            self._subs.append(
                self.session.declare_subscriber(key(robot, stream), self._handler(stream, cls))
            )
        self._joystick = self.session.declare_publisher(
            key(robot, "joystick"), express=True, priority=zenoh.Priority.REAL_TIME,
            congestion_control=zenoh.CongestionControl.DROP,
        )

    def _handler(self, stream, cls):
        def on_sample(sample):
            msg = cls()
            try:
                msg.ParseFromString(bytes(sample.payload.to_bytes()))
            except Exception:  # noqa: BLE001 - a garbled sample is simply not kept
                return
            with self._lock:
                self._latest[stream] = msg
                self.received[stream].append((time.time(), msg))
        return on_sample

    def latest(self, stream: str):
        with self._lock:
            return self._latest.get(stream)

    def wait_for(self, stream: str, predicate=lambda m: True, timeout: float = 10.0):
        """The first received message of `stream` (newest first) satisfying `predicate`."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            with self._lock:
                for _, m in reversed(self.received[stream]):
                    if predicate(m):
                        return m
            time.sleep(0.02)
        raise TimeoutError(f"no matching {stream} message within {timeout} s")

    def _header(self, stream: str):
        self._seq[stream] += 1
        return self.pb.Header(stamp_s=time.time(), seq=self._seq[stream], sender=self.sender)

    def send_joystick(self, vx: float, vy: float, deadman: bool = True):
        msg = self.pb.JoystickSample(header=self._header("joystick"), deadman=deadman)
        msg.velocity.x, msg.velocity.y = vx, vy
        status = self.latest("status")
        if status is not None:
            msg.status_echo.origin_stamp_s = status.header.stamp_s
            msg.status_echo.origin_seq = status.header.seq
            msg.status_echo.received_s = time.time()
        self._joystick.put(msg.SerializeToString())

    def put_raw(self, stream: str, payload: bytes):
        self.session.put(key(self.robot, stream), payload)

    def send_obstacles(self, segments: list[tuple]):
        """Obstacles as segments ((ax, ay), (bx, by), (vx, vy), side, margin)."""
        msg = self.pb.ObstacleUpdate(header=self._header("obstacles"))
        for i, (a, b, v, side, margin) in enumerate(segments):
            ob = msg.obstacles.add(id=i + 1)
            seg = ob.segment
            seg.a.x, seg.a.y = a
            seg.b.x, seg.b.y = b
            seg.velocity.x, seg.velocity.y = v
            seg.side, seg.margin = side, margin
        self.session.put(key(self.robot, "obstacles"), msg.SerializeToString())

    def close(self):
        for s in self._subs:
            s.undeclare()
        self._joystick.undeclare()
        self.session.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def wave(t: float, v0: float = 0.12, amplitude: float = 0.05, f: float = 5.0):
    """The paper's wave along +x as a joystick velocity: u = v0 (1, 2π f A cos(2π f v0 t))."""
    k = 2 * math.pi * f
    return v0, v0 * k * amplitude * math.cos(k * v0 * t)
