"""Fixtures: the real binaries (`service run`, `robot-bridge --sim`) on a free loopback port.

Each test that asks for `system` gets its own service (listening on a free `tcp/127.0.0.1`
port, multicast scouting off, otherwise the default configuration) and a bridge driving the
built-in simulated LWR, connected to it. Both are stopped with SIGTERM (SIGKILL after a grace
period) when the test ends, passed or failed; their logs are in the test's tmp_path and their
last lines are printed at teardown (pytest shows them for a failed test).

The binaries come from `target/release` (`cargo build --release --bins`), or from
`$SKILLCTL_BIN_DIR`.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import skillctl  # noqa: E402

BIN_DIR = Path(os.environ.get("SKILLCTL_BIN_DIR", skillctl.REPO / "target" / "release"))
#: How long a node may take to come up on a loaded machine.
START_TIMEOUT_S = 20.0
#: How long a node may take to stop after SIGTERM before it is killed.
STOP_TIMEOUT_S = 10.0


def binary(name: str) -> Path:
    path = BIN_DIR / name
    if not path.is_file():
        pytest.fail(f"{path} is missing: build it with `cargo build --release --bins`")
    return path


def free_endpoint() -> tuple[str, int]:
    """A loopback TCP port nobody listens on right now (the OS picks it; never 7447)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"tcp/127.0.0.1:{port}", port


class Node:
    """A running binary with its output in a log file."""

    def __init__(self, name: str, args: list, log: Path):
        self.name = name
        self.log = log
        self.returncode: int | None = None
        env = dict(os.environ, NO_COLOR="1")
        env.setdefault("RUST_LOG", "info")
        with open(log, "wb") as out:
            self.proc = subprocess.Popen(
                [str(a) for a in args], stdout=out, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL, env=env,
            )

    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> int:
        """SIGTERM, then SIGKILL after STOP_TIMEOUT_S; the exit code (negative: the signal)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.returncode = self.proc.returncode
        return self.returncode

    def tail(self, lines: int = 30) -> str:
        try:
            text = self.log.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


def wait_listening(node: Node, port: int, timeout: float) -> bool:
    """Whether the node accepts TCP connections on `port` before it exits or time runs out."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and node.running():
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.05)
    return False


@dataclass
class System:
    endpoint: str
    service: Node
    bridge: Node
    tmp: Path

    def nodes(self):
        return [self.bridge, self.service]

    def stop(self) -> dict[str, int]:
        """Stops the bridge, then the service; their exit codes."""
        return {n.name: n.stop() for n in self.nodes()}


def start_service(tmp: Path) -> tuple[str, Node]:
    # A port taken between our probe and the service's bind makes it exit: try another one.
    for attempt in range(3):
        endpoint, port = free_endpoint()
        config = tmp / "service.toml"
        config.write_text(
            "[net]\n"
            'mode = "peer"\n'
            f'listen = ["{endpoint}"]\n'
            "connect = []\n"
            "multicast_scouting = false\n"
        )
        node = Node("service", [binary("service"), "run", "--config", config],
                    tmp / f"service-{attempt}.log")
        if wait_listening(node, port, START_TIMEOUT_S):
            return endpoint, node
        node.stop()
        print(f"service did not come up on {endpoint}:\n{node.tail()}")
    pytest.fail("the service did not start (see its log above)")


@pytest.fixture
def system(tmp_path):
    endpoint, service = start_service(tmp_path)
    bridge = Node("bridge", [binary("robot-bridge"), "--sim", "--connect", endpoint],
                  tmp_path / "bridge.log")
    sys_ = System(endpoint, service, bridge, tmp_path)
    try:
        yield sys_
    finally:
        codes = sys_.stop()
        for node in sys_.nodes():
            print(f"--- {node.name} (exit {codes[node.name]}), last lines of {node.log}:")
            print(node.tail())


@pytest.fixture
def client(system):
    """An operator client connected to the system, with both nodes up and streams flowing."""
    with skillctl.Client(system.endpoint, sender="py-op") as c:
        c.wait_for_nodes(["service", "bridge"], timeout=START_TIMEOUT_S)
        yield c
