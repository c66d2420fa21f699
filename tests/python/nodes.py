"""The real binaries as processes: where they are, free ports, a running node with its log.

A `Node` may run in a network namespace (`ip netns exec NS binary ...`: `ip` execs the binary,
so the process id is the binary's own and signals — SIGKILL, SIGSTOP — reach it directly).

The binaries come from `target/release` (`cargo build --release --bins`), or from
`$SKILLCTL_BIN_DIR`.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

import paths
import skillctl

BIN_DIR = Path(os.environ.get("SKILLCTL_BIN_DIR", paths.REPO / "target" / "release"))
#: How long a node may take to come up on a loaded machine.
START_TIMEOUT_S = 20.0
#: The `system` fixture's service records its session here, in the test's tmp directory.
RECORDING = "session.mcap"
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
    """A running binary with its output in a log file; in network namespace `netns` if given."""

    def __init__(self, name: str, args: list, log: Path, netns: str | None = None):
        self.name = name
        self.log = log
        self.netns = netns
        self.returncode: int | None = None
        self.started_at = time.time()
        env = dict(os.environ, NO_COLOR="1")
        env.setdefault("RUST_LOG", "info")
        prefix = ["ip", "netns", "exec", netns] if netns else []
        with open(log, "wb") as out:
            self.proc = subprocess.Popen(
                prefix + [str(a) for a in args], stdout=out, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL, env=env,
            )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def running(self) -> bool:
        return self.proc.poll() is None

    def signal(self, sig: int):
        """Sends `sig` (e.g. SIGKILL, SIGSTOP, SIGCONT, SIGUSR1) if the node still runs."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)

    def kill(self) -> int:
        """SIGKILL, no grace: the node vanishes as in a crash or a power cut."""
        self.signal(signal.SIGKILL)
        self.proc.wait()
        self.returncode = self.proc.returncode
        return self.returncode

    def stop(self) -> int:
        """SIGTERM (after SIGCONT, in case it was frozen), then SIGKILL after STOP_TIMEOUT_S; the
        exit code (negative: the signal)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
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


def wait_listening(node: Node, port: int, timeout: float, host: str = "127.0.0.1") -> bool:
    """Whether the node accepts TCP connections on `port` before it exits or time runs out (in
    its namespace: asks `ss` there, since this process cannot connect into it)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and node.running():
        if node.netns:
            out = subprocess.run(
                ["ip", "netns", "exec", node.netns, "ss", "-Hltn", f"sport = :{port}"],
                capture_output=True, text=True,
            ).stdout
            if f"{host}:{port}" in out:
                return True
        else:
            try:
                with socket.create_connection((host, port), timeout=0.5):
                    return True
            except OSError:
                pass
        time.sleep(0.05)
    return False
