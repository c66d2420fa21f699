"""Reading the Foxglove views: recordings with the official `mcap` reader, the live view with a
small client of Foxglove's WebSocket protocol, and the LWR's forward kinematics from the
checked-in URDF (an implementation independent of the service's, for comparison).

Frames and topics are the service's (`service/src/viz.rs`): the arm's links from
`lwr_base_link` to `lwr_flange`, then `tool`; `board` under the base.
"""

from __future__ import annotations

import base64
import json
import math
import struct
import time
import xml.etree.ElementTree as ET
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from websockets.sync.client import connect

import paths
import skillctl

URDF = paths.REPO / "service" / "control-core" / "urdf" / "lwr4plus.urdf"
ROBOT = "lwr"
VIEWS = ("tf", "scene", "plan", "paths", "scene_points", "plan_points", "paths_points",
         "robot_description")
# The drawings that also go out as point clouds (`viz/<name>_points`), for Rerun.
DRAWINGS = ("scene", "plan", "paths")
ROOT = "lwr_base_link"
CHAIN = [ROOT] + [f"lwr_link_{i}" for i in range(1, 8)] + ["lwr_flange", "tool"]


def view_topic(view: str) -> str:
    return skillctl.RobotKeys(ROBOT).viz(view)


# --- rigid transforms as 4x4 nested lists ------------------------------------------------------

Mat = list[list[float]]


def matmul(a: Mat, b: Mat) -> Mat:
    return [[sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def from_quaternion(t: tuple[float, float, float], q: tuple[float, float, float, float]) -> Mat:
    """Translation t and unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w), t[0]],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w), t[1]],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y), t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]


def from_rpy(xyz: list[float], rpy: list[float]) -> Mat:
    """URDF origin: Rz(yaw) Ry(pitch) Rx(roll), then the translation."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, xyz[0]],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, xyz[1]],
        [-sp, cp * sr, cp * cr, xyz[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]


def about_axis(axis: list[float], angle: float) -> Mat:
    n = math.sqrt(sum(a * a for a in axis))
    x, y, z = (a / n for a in axis)
    s = math.sin(angle / 2)
    return from_quaternion((0.0, 0.0, 0.0), (x * s, y * s, z * s, math.cos(angle / 2)))


def position(m: Mat) -> tuple[float, float, float]:
    return (m[0][3], m[1][3], m[2][3])


def inverse(m: Mat) -> Mat:
    r = [[m[j][i] for j in range(3)] for i in range(3)]
    t = [-sum(r[i][k] * m[k][3] for k in range(3)) for i in range(3)]
    return [r[0] + [t[0]], r[1] + [t[1]], r[2] + [t[2]], [0.0, 0.0, 0.0, 1.0]]


def distance(a: Mat, b: Mat) -> float:
    """Largest entry difference (positions in m, rotations dimensionless)."""
    return max(abs(a[i][j] - b[i][j]) for i in range(3) for j in range(4))


def urdf_fk(q: list[float], tip: str = "lwr_flange") -> Mat:
    """Forward kinematics of the checked-in URDF from its root to `tip`."""
    robot = ET.parse(URDF).getroot()
    joints = {j.find("child").get("link"): j for j in robot.findall("joint")}
    chain = []
    link = tip
    while link in joints:
        chain.append(joints[link])
        link = joints[link].find("parent").get("link")
    assert link == ROOT, link
    t = [[float(i == j) for j in range(4)] for i in range(4)]
    for joint in reversed(chain):
        origin = joint.find("origin")
        t = matmul(t, from_rpy([float(v) for v in origin.get("xyz").split()],
                               [float(v) for v in origin.get("rpy").split()]))
        if joint.get("type") == "revolute":
            index = int(joint.get("name").rsplit("_", 1)[1]) - 1
            axis = [float(v) for v in joint.find("axis").get("xyz").split()]
            t = matmul(t, about_axis(axis, q[index]))
    return t


def transform_matrix(tf) -> Mat:
    """A decoded foxglove.FrameTransform as a matrix."""
    t, r = tf.translation, tf.rotation
    return from_quaternion((t.x, t.y, t.z), (r.x, r.y, r.z, r.w))


# --- recordings ---------------------------------------------------------------------------------

@dataclass
class Recording:
    """Every message of an MCAP file, decoded: (log time ns, message) per topic."""
    messages: dict[str, list] = field(default_factory=lambda: defaultdict(list))
    schemas: dict[str, str] = field(default_factory=dict)

    def of(self, view: str) -> list:
        return self.messages.get(view_topic(view), [])


def read_recording(path: Path) -> Recording:
    """Decodes every channel: protobuf with its embedded schema, JSON as JSON (raises on any
    failure)."""
    rec = Recording()
    factory = DecoderFactory()
    decoders = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                decoded = decoders[channel.id](message.data)
            rec.schemas[channel.topic] = schema.name
            rec.messages[channel.topic].append((message.log_time, decoded))
    return rec


def cloud_points(cloud) -> list[tuple[float, float, float, tuple[int, int, int, int]]]:
    """A decoded foxglove.PointCloud's points: x, y, z (f32) and the colour (u8), as the service
    packs them (the fields are checked, not assumed)."""
    fields = {f.name: f.offset for f in cloud.fields}
    assert fields == {"x": 0, "y": 4, "z": 8, "red": 12, "green": 13, "blue": 14, "alpha": 15}, fields
    assert cloud.point_stride == 16 and len(cloud.data) % 16 == 0
    return [(x, y, z, (r, g, b, a)) for x, y, z, r, g, b, a in struct.iter_unpack("<fffBBBB", cloud.data)]


# --- the live view ------------------------------------------------------------------------------

class LiveView:
    """A client of the Foxglove WebSocket protocol (`foxglove.sdk.v1`): advertised channels,
    subscriptions, and each message's receive time and decoded payload."""

    def __init__(self, url: str, timeout: float = 10.0, decode: bool = True):
        self.ws = connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=timeout,
                          max_size=None, legacy=True)
        self.channels: dict[str, dict] = {}
        self.received: dict[str, list] = defaultdict(list)
        self._subscriptions: dict[int, str] = {}
        self._classes: dict[str, type] = {}
        self._decode = decode

    def close(self):
        self.ws.close()

    def wait_for_channels(self, topics: list[str], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not all(t in self.channels for t in topics):
            left = deadline - time.monotonic()
            assert left > 0, f"not advertised within {timeout} s: " \
                f"{[t for t in topics if t not in self.channels]}; have {sorted(self.channels)}"
            self._take(self.ws.recv(timeout=left))

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self._subscriptions) + 1
            self._subscriptions[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def collect(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                break
            self._take(frame)

    def _take(self, frame) -> None:
        now = time.monotonic()
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == "advertise":
                for c in msg["channels"]:
                    self.channels[c["topic"]] = c
            return
        if frame[0] != 0x01:  # MessageData
            return
        sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
        topic = self._subscriptions.get(sub_id)
        if topic is not None:
            data = frame[13:]
            self.received[topic].append(
                (now, log_time, self.decode(topic, data) if self._decode else data))

    def decode(self, topic: str, data: bytes):
        """Decodes with the schema the server advertised: JSON as JSON, protobuf with the
        advertised FileDescriptorSet (base64)."""
        if self.channels[topic]["encoding"] == "json":
            return json.loads(data)
        name = self.channels[topic]["schemaName"]
        if name not in self._classes:
            fds = descriptor_pb2.FileDescriptorSet.FromString(
                base64.b64decode(self.channels[topic]["schema"]))
            pool = descriptor_pool.DescriptorPool()
            for f in fds.file:
                pool.Add(f)
            self._classes[name] = message_factory.GetMessageClass(
                pool.FindMessageTypeByName(name))
        return self._classes[name].FromString(data)
