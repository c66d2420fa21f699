"""A small Python client of the skill-based shared-control service, over `eclipse-zenoh`.

What it gives:

- the key expressions (`RobotKeys`, `STREAMS`), spelled as `proto/src/keys.rs` spells them —
  that file is the source; `test_keys.py` checks this copy against it and against the schema;
- the protobuf schema (`schema()`, the module `skillctl.skillctl_pb2`): `proto/proto/skillctl.proto`
  compiled when the package is built (`pip install proto/python`; grpcio-tools' protoc, no
  system protoc), with type stubs;
- `Client`: one zenoh session that publishes joystick samples (each echoing the newest
  `ControllerStatus` it received, for the service's clock estimate), obstacle updates and raw
  payloads, keeps what the service and the bridge publish, waits for nodes and messages, and
  asks the service's queryable;
- `Streamer`: a background thread that publishes a joystick command function at a fixed rate
  (absolute deadlines, no drift) and repeats the obstacle set, which the service holds on once
  it is older than `limits.tracker_timeout_s`;
- `wave()`, the paper's wave as a stick velocity, and `status_line()`, one status as text.

    import skillctl
    with skillctl.Client("tcp/127.0.0.1:7447") as c:
        c.wait_for_nodes(["service"])
        with skillctl.Streamer(c, lambda t: skillctl.wave(t)):
            time.sleep(5)
        print(skillctl.status_line(c.latest("status")))

Stamps are `time.time()` (UNIX seconds, as `proto::net::now_s()`); `seq` is +1 per message and
stream; the sender id is the operator id.
"""

from __future__ import annotations

import collections
import json
import math
import re
import threading
import time
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Callable, Iterable, Sequence

import zenoh

from skillctl import skillctl_pb2

__all__ = [
    "KEY_ROOT",
    "PACKAGE",
    "STREAMS",
    "Client",
    "Received",
    "RobotKeys",
    "Streamer",
    "bounds",
    "circle",
    "half_plane",
    "message_class",
    "mode_name",
    "polygon",
    "rejections",
    "schema",
    "segment",
    "skillctl_pb2",
    "status_line",
    "wave",
    "zenoh_config",
]

# --- Key expressions: a copy of proto/src/keys.rs (the source), checked by test_keys.py. ---

#: First chunk of every key (`keys::ROOT`).
KEY_ROOT = "skillctl"

#: The data streams of one robot in `Stream::ALL` order: key chunk -> message carried
#: (`Stream::chunk`, `Stream::message_name` without the package).
STREAMS: dict[str, str] = {
    "joystick": "JoystickSample",
    "obstacles": "ObstacleUpdate",
    "board_pose": "BoardPose",
    "joint_plan": "JointPlan",
    "joint_state": "JointState",
    "status": "ControllerStatus",
    "bridge_status": "BridgeStatus",
    "rejected": "RejectedInput",
}

#: The protobuf package of the schema.
PACKAGE = "skillctl.v1"

_ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


class RobotKeys:
    """Every key of one robot (`keys::RobotKeys`): `skillctl/<robot>/<stream>` and friends."""

    def __init__(self, robot_id: str) -> None:
        if not _ROBOT_ID.fullmatch(robot_id):
            raise ValueError(f"robot id `{robot_id}` must be 1-64 characters of [A-Za-z0-9_-]")
        self.robot_id = robot_id

    def stream(self, stream: str) -> str:
        if stream not in STREAMS:
            raise ValueError(f"unknown stream {stream!r} (streams: {', '.join(STREAMS)})")
        return f"{KEY_ROOT}/{self.robot_id}/{stream}"

    def journal(self) -> str:
        """The controller journal's topic in recordings (`ControllerJournal`; never published):
        what `service replay` feeds back besides the inputs."""
        return f"{KEY_ROOT}/{self.robot_id}/journal"

    def viz(self, view: str) -> str:
        """A viewer channel's topic (`tf`, `scene`, `plan`, `paths`, `robot_description`; Foxglove
        schemas): in recordings and on the live Foxglove view (`--foxglove`), never on zenoh."""
        return f"{KEY_ROOT}/{self.robot_id}/viz/{view}"

    def query(self) -> str:
        """The service's queryable (active config and status, JSON)."""
        return f"{KEY_ROOT}/{self.robot_id}/query"

    def alive(self, role: str) -> str:
        """Liveliness token of a node: `service`, `bridge`, `operator-<id>`."""
        return f"{KEY_ROOT}/{self.robot_id}/alive/{role}"

    def alive_any(self) -> str:
        return f"{KEY_ROOT}/{self.robot_id}/alive/**"


# --- The schema. ---


def schema() -> ModuleType:
    """The generated protobuf module of `skillctl.proto` (`skillctl.skillctl_pb2`)."""
    return skillctl_pb2


def message_class(stream: str) -> Any:
    """The generated class of the message a stream carries."""
    return getattr(schema(), STREAMS[stream])


# --- Sessions. ---


def zenoh_config(
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    mode: str = "client",
) -> zenoh.Config:
    """Explicit endpoints, multicast scouting off.

    `client` by default: the service (a peer) routes for its clients, so a client connected to
    it alone also hears the bridge. A `peer` that listens on nothing would not: since zenoh 1.9
    peers do not relay for other peers, and the bridge has no listener to connect to.
    """
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if mode != "client":
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


@dataclass
class Received:
    """A message as received: the client's clock at receipt and the decoded message."""

    t: float
    msg: Any


class Client:
    """One operator's session with the service.

    Subscribes to `subscribe` (by default the service's plans and status and the bridge's joint
    state) and keeps the newest `keep` messages of each, decoded; payloads that do not decode are
    counted in `undecodable`. Publishes joystick samples with the control QoS (express, real-time,
    drop) and obstacles. Declares the liveliness token `alive/operator-<sender>`.
    """

    def __init__(
        self,
        endpoint: str,
        robot: str = "lwr",
        sender: str = "python",
        subscribe: Iterable[str] = ("status", "joint_plan", "joint_state"),
        keep: int = 4096,
        mode: str = "client",
    ):
        self.pb = schema()
        self.keys = RobotKeys(robot)
        self.sender = sender
        self.session = zenoh.open(zenoh_config(connect=[endpoint], mode=mode))
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._received: dict[str, collections.deque[Received]] = {}
        self.undecodable: collections.Counter[str] = collections.Counter()
        self._seq: collections.Counter[str] = collections.Counter()
        self._subs = []
        try:
            for stream in subscribe:
                self._received[stream] = collections.deque(maxlen=keep)
                self._subs.append(
                    self.session.declare_subscriber(
                        self.keys.stream(stream), self._on_sample(stream, message_class(stream))
                    )
                )
            self._joystick = self.session.declare_publisher(
                self.keys.stream("joystick"),
                express=True,
                priority=zenoh.Priority.REAL_TIME,
                congestion_control=zenoh.CongestionControl.DROP,
            )
            self._obstacles = self.session.declare_publisher(self.keys.stream("obstacles"))
            self._token = self.session.liveliness().declare_token(
                self.keys.alive(f"operator-{sender}")
            )
        except BaseException:
            self.session.close()
            raise

    # Zenoh calls this on its own threads: decode, store, notify; nothing that blocks.
    def _on_sample(self, stream: str, cls):
        def on_sample(sample: zenoh.Sample):
            t = time.time()
            msg = cls()
            try:
                msg.ParseFromString(sample.payload.to_bytes())
            except Exception:  # noqa: BLE001 - a garbled sample is counted, not kept
                with self._lock:
                    self.undecodable[stream] += 1
                return
            with self._cond:
                self._received[stream].append(Received(t, msg))
                self._cond.notify_all()

        return on_sample

    # --- What arrived. ---

    def latest(self, stream: str) -> Any:
        """The newest message of `stream`, or None."""
        with self._lock:
            q = self._received[stream]
            return q[-1].msg if q else None

    def received(self, stream: str, since: float = -math.inf) -> list[Received]:
        """The kept messages of `stream` received at or after `since` (client clock), oldest
        first."""
        with self._lock:
            return [r for r in self._received[stream] if r.t >= since]

    def wait_for(
        self,
        stream: str,
        predicate: Callable[[object], bool] = lambda m: True,
        timeout: float = 10.0,
        since: float = -math.inf,
    ) -> Any:
        """The first message of `stream` received at or after `since` that satisfies
        `predicate`; TimeoutError after `timeout` seconds."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for r in self._received[stream]:
                    if r.t >= since and predicate(r.msg):
                        return r.msg
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no matching {stream} message within {timeout} s")
                self._cond.wait(min(left, 0.1))

    def alive(self, timeout: float = 2.0) -> set[str]:
        """Roles of the nodes of this robot whose liveliness tokens are present."""
        prefix = f"{KEY_ROOT}/{self.keys.robot_id}/alive/"
        roles = set()
        for reply in self.session.liveliness().get(self.keys.alive_any(), timeout=timeout):
            if reply.ok is not None:
                roles.add(str(reply.ok.key_expr).removeprefix(prefix))
        return roles

    def wait_for_nodes(self, roles: Iterable[str] = ("service",), timeout: float = 20.0) -> None:
        """Waits until every role has a liveliness token and the streams this client subscribes
        to are flowing for the publishing nodes among them, and until the service has seen the
        joystick publisher (so that no sample is lost at the start)."""
        roles = set(roles)
        deadline = time.monotonic() + timeout

        def left():
            return max(0.0, deadline - time.monotonic())

        while not roles <= (seen := self.alive(timeout=min(2.0, left() + 0.1))):
            if left() <= 0:
                raise TimeoutError(f"nodes {sorted(roles - seen)} not alive within {timeout} s")
            time.sleep(0.1)
        flows = {"service": ("status", "joint_plan"), "bridge": ("joint_state",)}
        for role in roles:
            for stream in flows.get(role, ()):
                if stream in self._received:
                    self.wait_for(stream, timeout=left())
        if "service" in roles:
            while not self._joystick.matching_status:
                if left() <= 0:
                    raise TimeoutError("the service did not subscribe to the joystick stream")
                time.sleep(0.02)

    def query(self, timeout: float = 5.0) -> dict:
        """The service's answer on `.../query`: `{"config": ..., "status": ...}`."""
        for reply in self.session.get(self.keys.query(), timeout=timeout):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
            err = reply.err
            raise RuntimeError(f"query refused: {err.payload.to_string() if err else 'no reason'}")
        raise TimeoutError(f"no answer on {self.keys.query()} within {timeout} s")

    # --- What to send. ---

    def header(self, stream: str) -> skillctl_pb2.Header:
        """The next header of one of this client's streams (stamp now, seq + 1)."""
        with self._lock:
            self._seq[stream] += 1
            seq = self._seq[stream]
        return self.pb.Header(stamp_s=time.time(), seq=seq, sender=self.sender)

    def joystick_sample(
        self,
        vx: float,
        vy: float,
        deadman: bool = True,
        axes: Sequence[float] = (),
        buttons: int = 0,
    ) -> skillctl_pb2.JoystickSample:
        """A joystick sample with the next header, echoing the newest status received."""
        msg = self.pb.JoystickSample(deadman=deadman, axes=list(axes), buttons=buttons)
        msg.velocity.x, msg.velocity.y = vx, vy
        with self._lock:
            q = self._received.get("status")
            newest = q[-1] if q else None
        if newest is not None:
            echo = msg.status_echo
            echo.origin_stamp_s = newest.msg.header.stamp_s
            echo.origin_seq = newest.msg.header.seq
            echo.received_s = newest.t
        msg.header.CopyFrom(self.header("joystick"))
        return msg

    def send_joystick(
        self, vx: float, vy: float, deadman: bool = True, **kw: Any
    ) -> skillctl_pb2.JoystickSample:
        """Publishes `joystick_sample(...)` with the control QoS and returns it."""
        msg = self.joystick_sample(vx, vy, deadman, **kw)
        self._joystick.put(msg.SerializeToString())
        return msg

    def publish(self, stream: str, msg_or_bytes: Any) -> None:
        """Publishes a message (or raw bytes, e.g. garbage) on one of the robot's streams, with
        the control QoS for the joystick."""
        if isinstance(msg_or_bytes, bytes):
            payload = msg_or_bytes
        else:
            payload = msg_or_bytes.SerializeToString()
        if stream == "joystick":
            self._joystick.put(payload)
        elif stream == "obstacles":
            self._obstacles.put(payload)
        else:
            self.session.put(self.keys.stream(stream), payload)

    def obstacle_update(
        self, obstacles: Sequence[skillctl_pb2.Obstacle]
    ) -> skillctl_pb2.ObstacleUpdate:
        """An ObstacleUpdate with the next header; each obstacle is an `Obstacle` (see
        `half_plane`, `circle`, `segment`, `bounds`), numbered from 1 where it has no id."""
        msg = self.pb.ObstacleUpdate()
        for i, ob in enumerate(obstacles):
            o = msg.obstacles.add()
            o.CopyFrom(ob)
            if o.id == 0:
                o.id = i + 1
        msg.header.CopyFrom(self.header("obstacles"))
        return msg

    def send_obstacles(
        self, obstacles: Sequence[skillctl_pb2.Obstacle]
    ) -> skillctl_pb2.ObstacleUpdate:
        """Publishes `obstacle_update(obstacles)` and returns it."""
        msg = self.obstacle_update(obstacles)
        self._obstacles.put(msg.SerializeToString())
        return msg

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self._token.undeclare()
        self._joystick.undeclare()
        self._obstacles.undeclare()
        self.session.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- Obstacle shapes (board coordinates, metres). ---


def half_plane(normal: tuple[float, float], offset: float) -> skillctl_pb2.Obstacle:
    """Keep-in half-plane `normal . x <= offset` (unit normal)."""
    pb = schema()
    normal = pb.Vec2(x=normal[0], y=normal[1])
    return pb.Obstacle(half_plane=pb.HalfPlane(normal=normal, offset=offset))


def circle(
    center: tuple[float, float],
    radius: float,
    velocity: tuple[float, float] = (0.0, 0.0),
) -> skillctl_pb2.Obstacle:
    """Keep-out disc."""
    pb = schema()
    return pb.Obstacle(
        circle=pb.Circle(
            center=pb.Vec2(x=center[0], y=center[1]),
            radius=radius,
            velocity=pb.Vec2(x=velocity[0], y=velocity[1]),
        )
    )


def polygon(
    vertices: list[tuple[float, float]],
    margin: float = 0.01,
    velocity: tuple[float, float] = (0.0, 0.0),
) -> skillctl_pb2.Obstacle:
    """Keep-out polygon (3 to 64 vertices in order, edges not crossing); keep `margin` away."""
    pb = schema()
    return pb.Obstacle(
        polygon=pb.Polygon(
            vertices=[pb.Vec2(x=x, y=y) for x, y in vertices],
            velocity=pb.Vec2(x=velocity[0], y=velocity[1]),
            margin=margin,
        )
    )


def segment(
    a: tuple[float, float],
    b: tuple[float, float],
    side: int,
    margin: float,
    velocity: tuple[float, float] = (0.0, 0.0),
    angular_velocity: float = 0.0,
) -> skillctl_pb2.Obstacle:
    """A (moving) straight edge; keep `margin` on `side` (+1 left of a->b, -1 right)."""
    pb = schema()
    return pb.Obstacle(
        segment=pb.Segment(
            a=pb.Vec2(x=a[0], y=a[1]),
            b=pb.Vec2(x=b[0], y=b[1]),
            velocity=pb.Vec2(x=velocity[0], y=velocity[1]),
            angular_velocity=angular_velocity,
            side=side,
            margin=margin,
        )
    )


def bounds(lo: tuple[float, float], hi: tuple[float, float]) -> skillctl_pb2.Obstacle:
    """Board bounds (intersected with the board's own)."""
    pb = schema()
    box = pb.BoardBounds(min=pb.Vec2(x=lo[0], y=lo[1]), max=pb.Vec2(x=hi[0], y=hi[1]))
    return pb.Obstacle(bounds=box)


# --- Streaming. ---

#: A stick command at stream time t (s since the start): (vx, vy) or (vx, vy, deadman).
Command = Callable[[float], tuple]


class Streamer:
    """Publishes `command(t)` at `rate_hz` on a background thread, at absolute deadlines
    `t0 + k / rate_hz` (a late tick is not made up for: the next deadline is the next one in the
    future), and the obstacle set every `1 / obstacle_rate_hz` (set `obstacles` to change it).
    `after_sample(k, t, sample)`, if given, runs on the thread after the k-th sample (e.g. to
    slip in other payloads at a known place in the stream). `stop()` ends the stream (the
    service then holds on stale input); an exception on the thread is raised by `stop()`."""

    def __init__(
        self,
        client: Client,
        command: Command,
        rate_hz: float = 50.0,
        obstacles: Sequence | None = None,
        obstacle_rate_hz: float = 10.0,
        duration_s: float | None = None,
        after_sample: Callable[[int, float, object], None] | None = None,
    ):
        self.client = client
        self.after_sample = after_sample
        self.command = command
        self.period = 1.0 / rate_hz
        self.obstacles = obstacles
        self.obstacle_period = 1.0 / obstacle_rate_hz
        self.duration_s = duration_s
        self.sent = 0
        self.started_at: float | None = None
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="skillctl-stream", daemon=True)

    def start(self) -> "Streamer":
        self._thread.start()
        return self

    def _run(self):
        try:
            t0 = time.monotonic()
            self.started_at = time.time()
            next_obstacles = t0
            k = 0
            while not self._stop.is_set():
                now = time.monotonic()
                t = now - t0
                if self.duration_s is not None and t >= self.duration_s:
                    break
                if self.obstacles is not None and now >= next_obstacles:
                    self.client.send_obstacles(self.obstacles)
                    next_obstacles += self.obstacle_period * max(
                        1, math.ceil((now - next_obstacles) / self.obstacle_period)
                    )
                vx, vy, *rest = self.command(t)
                sample = self.client.send_joystick(vx, vy, deadman=rest[0] if rest else True)
                if self.after_sample is not None:
                    self.after_sample(self.sent, t, sample)
                self.sent += 1
                k = max(k + 1, math.floor((time.monotonic() - t0) / self.period) + 1)
                self._stop.wait(max(0.0, t0 + k * self.period - time.monotonic()))
        except BaseException as e:  # noqa: BLE001 - reported by stop()/join()
            self.error = e

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)
        if self.error is not None:
            raise self.error

    def stop(self) -> None:
        self._stop.set()
        self.join(timeout=5.0)

    def __enter__(self) -> "Streamer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def wave(
    t: float,
    v0: float = 0.12,
    amplitude: float = 0.05,
    f: float = 5.0,
    heading: float = 0.0,
) -> tuple[float, float]:
    """The paper's wave as a stick velocity at time t: the velocity of
    `x(s) = s e + A sin(2 pi f s) n` at `s = v0 t` along the heading `e` (n is `e` turned by
    +90 deg): `u = v0 (e + 2 pi f A cos(2 pi f v0 t) n)`. Defaults: the standard wave of the
    core's operator model (0.12 m/s, A = 0.05 m, f = 5 /m)."""
    k = 2 * math.pi * f
    lateral = k * amplitude * math.cos(k * v0 * t)
    c, s = math.cos(heading), math.sin(heading)
    return v0 * (c - lateral * s), v0 * (s + lateral * c)


def mode_name(mode: int) -> str:
    """`MODE_SHARED` -> `shared`."""
    return schema().Mode.Name(mode).removeprefix("MODE_").lower()


def rejections(status: Any) -> dict[str, int]:
    """A status's refusal counts by reason."""
    return {r.reason: r.count for r in status.rejections}


def status_line(status: Any) -> str:
    """One ControllerStatus as a line, like the service's own log line."""
    if status is None:
        return "no status yet"
    parts = [mode_name(status.mode)]
    if status.chosen_skill:
        parts[0] += f" {status.chosen_skill}"
    if status.hold_reason:
        parts[0] += f" ({status.hold_reason})"
    if status.misfit:
        parts[0] += " (skill lost)"
    if status.skills:
        parts.append(" ".join(f"{s.skill} {s.probability:.2f}" for s in status.skills))
    p = status.board_position
    parts.append(f"board ({p.x:+.3f}, {p.y:+.3f}) m")
    if status.HasField("operator"):
        parts.append(f"operator delay {status.operator.delay_s * 1e3:.1f} ms")
    parts.append(f"lead {status.lead_s * 1e3:.0f} ms")
    parts.append(f"cycle {status.times.cycle_us / 1e3:.2f} ms")
    refused = rejections(status)
    parts.append(f"rejected {sum(refused.values())}" + (f" {refused}" if refused else ""))
    return " | ".join(parts)
