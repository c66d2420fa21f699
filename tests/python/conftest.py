"""Fixtures: the real binaries (`service run`, `robot-bridge --sim`, `service router`,
`operator-client`) on free loopback ports or in network namespaces.

- `system`: its own service (a peer listening on a free `tcp/127.0.0.1` port, multicast
  scouting off, otherwise the default configuration) and a bridge driving the built-in
  simulated LWR, connected to it (a tolerant simulated controller: sites.TOLERANT_SIM_TOML);
  `client`: an operator client connected to it.
- `lab`: one loopback site (sites.Site): a router with the service, the bridge and a simulated
  operator attached as clients, the operator in shared control and the robot moving; the fault
  tests kill or freeze its nodes.
- `multisite`: the three-site topology in network namespaces (sites.MultiSite), for the test to
  start; skipped, with the reason, without root or iproute2.

Every node is stopped with SIGTERM (SIGKILL after a grace period) when the test ends, passed or
failed; namespaces are deleted; logs are in the test's tmp_path and their last lines are printed
at teardown (pytest shows them for a failed test). The binaries: nodes.BIN_DIR.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import skillctl  # noqa: E402

import faults  # noqa: E402
import motion  # noqa: E402
import sites  # noqa: E402
from nodes import (  # noqa: E402
    RECORDING, START_TIMEOUT_S, Node, binary, free_endpoint, wait_listening,
)


def pytest_terminal_summary(terminalreporter):
    """The fault tests' figures (motion.figure), one line each, at the end of the run."""
    if motion.FIGURES:
        terminalreporter.section("figures")
        for line in motion.FIGURES:
            terminalreporter.write_line(line)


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
        node = Node("service", [binary("service"), "run", "--config", config,
                                "--record", tmp / RECORDING],
                    tmp / f"service-{attempt}.log")
        if wait_listening(node, port, START_TIMEOUT_S):
            return endpoint, node
        node.stop()
        print(f"service did not come up on {endpoint}:\n{node.tail()}")
    pytest.fail("the service did not start (see its log above)")


@pytest.fixture
def system(tmp_path):
    endpoint, service = start_service(tmp_path)
    bridge_toml = tmp_path / "bridge.toml"
    bridge_toml.write_text(sites.TOLERANT_SIM_TOML)
    bridge = Node("bridge", [binary("robot-bridge"), "--sim", "--connect", endpoint,
                             "--config", bridge_toml, *sites.bridge_timing_args()],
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


@dataclass
class Lab:
    """One site on loopback (sites.Site): a router, the service, the bridge (simulated LWR) and
    a simulated operator attached to it as clients, and `client`, this test's observer."""

    site: sites.Site
    service: Node
    bridge: Node
    operator: Node
    client: skillctl.Client
    config: dict


@pytest.fixture
def lab(tmp_path):
    """A loopback site with every node up, the operator in shared control and the robot moving
    (see faults.wait_shared_and_moving). Everything is stopped at teardown, logs printed."""
    site = sites.Site("lab", tmp_path)
    try:
        site.start_router()
        service = site.start_service()
        bridge = site.start_bridge()
        operator = site.start_operator()
        start = time.time()
        watched = ("status", "joint_plan", "joint_state", "board_pose", "obstacles")
        with skillctl.Client(site.endpoint, sender="observer", subscribe=watched) as client:
            client.wait_for_nodes(["service", "bridge"], timeout=START_TIMEOUT_S)
            lab_ = Lab(site, service, bridge, operator, client,
                       motion.service_config(binary("service")))
            shared_s = faults.wait_shared_and_moving(client, start)
            print(f"shared control and moving {shared_s:.2f} s after the nodes started")
            yield lab_
    finally:
        codes = site.stop()
        site.report(codes)


@pytest.fixture
def multisite(tmp_path):
    """Three sites in network namespaces (sites.MultiSite), started by the test; stopped and
    deleted at teardown, logs printed. Skipped, saying why, without root or iproute2."""
    why = sites.netns_unavailable()
    if why:
        pytest.skip(why)
    topo = sites.MultiSite(tmp_path)
    try:
        yield topo
    finally:
        codes = topo.stop()
        topo.report(codes)
