"""The documented three-site deployment (`deploy/README.md`), built from deploy/'s templates
with only the edits that README asks for, each site in its own network namespace.

The edits, as a user makes them:
- certificates and the plan key pair from `deploy/make-certs.sh` (the control router named by
  the addresses the other sites reach it at: `CONTROL_SAN`), in a directory of the test's
  instead of /etc/skillctl/certs;
- `control.example.net` → the address each site reaches the control site at (here the wan
  relay of that site: the links go through `service relay`, which passes the TLS bytes
  through), `operator-router.example.net` → the operator router's address (its loopback);
- the robot cell's network: the robot router's plain-TCP listener and the cell nodes'
  `connect` on the cell's own address (a veth into the robot namespace, where the test's
  observer and the cell's attackers also sit).

The commands are the README's:

    control   service run --config service.toml
    operator  service router --zenoh-config router.json5
              operator-client --zenoh-config operator.json5 --id alice script ...
    robot     service router --zenoh-config router.json5
              robot-bridge --sim --zenoh-config bridge.json5 --plan-key plan-signing.pub.pem
              operator-client --zenoh-config bridge.json5 obstacle

(the simulated bridge with the fault tests' timing flags: a 4 ms FRI cycle under SCHED_FIFO).
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import sites
from nodes import START_TIMEOUT_S, Node, binary, wait_listening

CONTROL_PORT = 7448
SITE_PORT = 7447


class Deployment(sites.MultiSite):
    """The namespaces and relays of sites.MultiSite, with the deploy/ templates on them."""

    @property
    def control_ip(self) -> str:
        return f"{self.SUBNETS['control']}.2"

    def relay_ip(self, site: str) -> str:
        return f"{self.SUBNETS[site]}.1"

    @property
    def cell_ip(self) -> str:
        """The robot cell's network: the robot router listens here, the cell's nodes connect."""
        return f"{self.observer_net}.2"

    @property
    def cell_endpoint(self) -> str:
        return f"tcp/{self.cell_ip}:{SITE_PORT}"

    def _template(self, rel: str, out: str, replace: dict[str, str]) -> Path:
        text = (sites.DEPLOY / rel).read_text()
        text = text.replace("/etc/skillctl/certs", str(self.certs))
        for old, new in replace.items():
            assert old in text, f"{rel} has no {old!r} to edit"
            text = text.replace(old, new)
        path = self.tmp / out
        path.write_text(text)
        return path

    def make_certificates(self):
        self.certs = self.tmp / "certs"
        sans = [self.relay_ip("operator"), self.relay_ip("robot"), self.control_ip]
        env = dict(os.environ, CONTROL_SAN=",".join(f"IP:{a}" for a in sans),
                   OPERATOR_ROUTER_HOST="127.0.0.1", DAYS="2")
        run = subprocess.run(["sh", str(sites.DEPLOY / "make-certs.sh"), str(self.certs)],
                             env=env, capture_output=True, text=True, timeout=60)
        assert run.returncode == 0, run.stderr

    def start(self, operator_id: str = "alice", bridge_args: tuple = ()):
        """Everything of the module docs; `bridge_args` are extra flags of the bridge (the
        misconfiguration test)."""
        self._namespaces()
        self.make_certificates()
        files = {
            "service.json5": self._template("control-site/service.json5",
                                            "control-service.json5", {}),
            "operator-router": self._template(
                "operator-site/router.json5", "operator-router.json5",
                {"tls/control.example.net:7448":
                 f"tls/{self.relay_ip('operator')}:{CONTROL_PORT}"}),
            "operator": self._template(
                "operator-site/operator.json5", "operator.json5",
                {"operator-router.example.net": "127.0.0.1"}),
            "robot-router": self._template(
                "robot-site/router.json5", "robot-router.json5",
                {"tls/control.example.net:7448": f"tls/{self.relay_ip('robot')}:{CONTROL_PORT}",
                 "tcp/127.0.0.1:7447": self.cell_endpoint}),
            "bridge": self._template("robot-site/bridge.json5", "bridge.json5",
                                     {"tcp/127.0.0.1:7447": self.cell_endpoint}),
        }
        self.files = files
        service_toml = self._template(
            "control-site/service.toml", "control-service.toml",
            {"/etc/skillctl/control-site/service.json5": str(files["service.json5"])})
        # Control site: the service is its router.
        self.service = self.control.run("service", [binary("service"), "run", "--config",
                                                    service_toml])
        assert wait_listening(self.service, CONTROL_PORT, START_TIMEOUT_S, host="0.0.0.0"), \
            self.service.tail()
        for name in ("operator", "robot"):
            relay = sites.Relay(self.wan, name, f"tcp/{self.relay_ip(name)}:{CONTROL_PORT}",
                                f"tcp/{self.control_ip}:{CONTROL_PORT}")
            relay.start()
            self.relays[name] = relay
        self.operator_router = self.operator.run(
            "router", [binary("service"), "router", "--zenoh-config", files["operator-router"]])
        self.robot_router = self.robot.run(
            "router", [binary("service"), "router", "--zenoh-config", files["robot-router"]])
        assert wait_listening(self.operator_router, SITE_PORT, START_TIMEOUT_S,
                              host="0.0.0.0"), self.operator_router.tail()
        assert wait_listening(self.robot_router, SITE_PORT, START_TIMEOUT_S,
                              host=self.cell_ip), self.robot_router.tail()
        self.bridge = self.robot.run("bridge", [
            binary("robot-bridge"), "--sim", "--zenoh-config", files["bridge"],
            "--plan-key", self.certs / "plan-signing.pub.pem",
            *sites.bridge_timing_args(), *bridge_args])
        self.tracker = self.robot.run("tracker", [
            binary("operator-client"), "--zenoh-config", files["bridge"], "--headless",
            "obstacle"])
        self.operator_client = self.operator.run("operator", [
            binary("operator-client"), "--zenoh-config", files["operator"], "--headless",
            "--id", operator_id, "script", "--skills", "wave", "--duration-s", "0"])
        return self

    def listeners_of(self, node: Node) -> list[str]:
        """The TCP sockets `node`'s process listens on, in its namespace (`ss -ltnp`)."""
        out = subprocess.run(["ip", "netns", "exec", node.netns, "ss", "-Hltnp"],
                             capture_output=True, text=True).stdout
        return [line for line in out.splitlines() if f"pid={node.pid}," in line]
