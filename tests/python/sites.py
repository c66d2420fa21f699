"""Deployment topologies of the real binaries for the fault tests: sites, routers, bad links.

A *site* is one place with its own zenoh router (`service router`) and the nodes of that place
(service, bridge, operator, tracker) attached to it locally as zenoh clients. Routers are linked
site to site; nodes never connect across sites themselves.

- `Site(..., netns=None)`: a site on this machine's loopback (a router on a free 127.0.0.1
  port). One such site is the quick topology of the fault tests that need no bad link: every
  node can be killed or frozen without taking anyone else's connection with it, since they all
  hang off the router.
- `MultiSite`: three sites, `operator`, `control` and `robot`, each in its own network namespace
  (created per test with a unique name, deleted at teardown), each with a veth link to a fourth
  namespace, the `wan`. The links between sites are TCP relays (`service relay`) running in the
  wan, one per remote site, so the routing is a star with the control site in the middle:

      operator router --veth--> [wan: relay "operator"] --veth--> control router
      robot router    --veth--> [wan: relay "robot"]    --veth--> control router

  The operator's and robot's routers connect to their relay's wan address; each relay connects
  on to the control router. The inter-site links are mutual TLS (`tls=True`, the default):
  certificates from `deploy/make-certs.sh` (the control site's naming the relays' addresses,
  which is where the other routers connect), the control router listening on the wan only with
  TLS and client certificates required; the relays pass the TLS bytes through unread.
  `SKILLCTL_SITES_TLS=0` runs them as plain TCP instead (to compare). Local nodes attach to
  their router over plain TCP on the site's loopback. (Access control, with the deploy/
  templates, is shown in `service/tests/security.rs`.) A relay can delay, jitter and "lose"
  (see `service relay --help`), and cut (SIGUSR1) and restore (SIGUSR2) its link; `Relay.restart` changes its profile. There
  is no netem in this kernel, so loss on these TCP links is what TCP makes of it: the lost
  chunk and everything behind it arrive one retransmission timeout late (head-of-line stalls),
  not missing messages.
- The test process itself observes the robot site: a veth from this (the root) namespace into
  the robot namespace, on which the robot router also listens (`MultiSite.observer_endpoint`).

Everything needs root and iproute2 (`ip netns`, veth); `netns_unavailable()` says why not.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

from nodes import START_TIMEOUT_S, Node, binary, free_endpoint, wait_listening

#: The repository's deploy/ directory (certificate script, zenoh templates).
DEPLOY = Path(__file__).resolve().parents[2] / "deploy"

#: The router port inside a site's namespace (each namespace has its own ports; never 7447).
SITE_PORT = 7600
#: The relays' ports in the wan namespace.
RELAY_PORT = 7601
#: Prefix of every namespace these tests create (then `<pid>-<n>-<site>`).
NETNS_PREFIX = "skc"

#: FRI cycle of the simulated controller (ms) and joint states per cycles: 4 ms (the LWR
#: allows 1-100 ms) rather than the bridge's default 2 ms, so that the simulated controller
#: misses fewer answers on a loaded 2-core machine; a joint state every 2 cycles (125 Hz).
BRIDGE_CYCLE_MS = 4
BRIDGE_STATE_EVERY = 2
#: SCHED_FIFO priority of the bridge's FRI thread and simulated controller, as root.
BRIDGE_RT_PRIORITY = 20


#: A tolerant simulated controller (`robot-bridge --config`, `[sim]`): ten missed answers in a
#: row bridged and quality "bad" kept, as robot-bridge/tests/udp_sim.rs runs it for tests about
#: other things than timing. Even under SCHED_FIFO a virtual machine's hypervisor stalls both
#: real-time threads now and then (measured: 4 misses and one forced fallback in a 4.4 s test),
#: which the strict default turns into ~0.7 s out of command mode. The fault tests keep the
#: strict controller.
TOLERANT_SIM_TOML = '[sim]\nmax_consecutive_misses = 10\nkeep_command_quality = "bad"\n'


def bridge_timing_args() -> list[str]:
    """The simulated controller's timing for every bridge these tests start: BRIDGE_CYCLE_MS,
    BRIDGE_STATE_EVERY and, as root, `--rt-priority` BRIDGE_RT_PRIORITY. Without them a loaded
    2-core machine (CI) makes the simulated controller miss answers now and then; it falls back
    to monitor mode, the arm stops and the service reads `hold` for a while, which tests that
    expect shared control would rightly count as failure."""
    return ["--cycle-ms", str(BRIDGE_CYCLE_MS), "--state-every", str(BRIDGE_STATE_EVERY),
            *rt_priority_args()]


def rt_priority_args() -> list[str]:
    """`--rt-priority` BRIDGE_RT_PRIORITY as root (the bridge's and `service demo`'s), else
    nothing: without it a loaded or just-woken virtual machine delays the 2 ms FRI answers
    enough that the simulated controller never enters command mode (seen in CI: an 8 s demo
    wholly in hold)."""
    return ["--rt-priority", str(BRIDGE_RT_PRIORITY)] if os.geteuid() == 0 else []

_counter = itertools.count(1)


def write_service_config(path: Path, mode: str, listen=(), connect=()) -> Path:
    """A `service run --config` file: the default configuration with these session settings
    (multicast scouting off)."""

    def toml_list(xs):
        return "[" + ", ".join(f'"{x}"' for x in xs) + "]"

    path.write_text(
        "[net]\n"
        f'mode = "{mode}"\n'
        f"listen = {toml_list(listen)}\n"
        f"connect = {toml_list(connect)}\n"
        "multicast_scouting = false\n"
    )
    return path


class Site:
    """A site: its router and the nodes attached to it, on loopback or in network namespace
    `netns` (whose loopback the local nodes then use)."""

    def __init__(self, name: str, tmp: Path, netns: str | None = None):
        self.name = name
        self.tmp = tmp
        self.netns = netns
        self.nodes: list[Node] = []
        self.router: Node | None = None
        self.endpoint: str | None = None  # where local nodes attach

    def run(self, role: str, args: list) -> Node:
        """Starts a binary at this site; its log is `<site>-<role>[-n].log` in the test's tmp."""
        n = sum(node.name.startswith(f"{self.name}-{role}") for node in self.nodes)
        suffix = f"-{n}" if n else ""
        node = Node(f"{self.name}-{role}{suffix}", args,
                    self.tmp / f"{self.name}-{role}{suffix}.log", netns=self.netns)
        self.nodes.append(node)
        return node

    def start_router(self, addresses=(), connect=(), zenoh_config: Path | None = None,
                     scheme: str = "tcp") -> str:
        """The site's router on its loopback (a free port outside a namespace, SITE_PORT in
        one) and on `addresses` (other interfaces of the site, same port, over `scheme`),
        linked to `connect`, with an optional zenoh JSON5 file (TLS); waits until it listens.
        Returns the local endpoint."""
        for _ in range(3):
            if self.netns:
                port = SITE_PORT
                local = f"tcp/127.0.0.1:{port}"
            else:
                local, port = free_endpoint()
            listen = [local] + [f"{scheme}/{a}:{port}" for a in addresses]
            args = [binary("service"), "router"]
            if zenoh_config is not None:
                args += ["--zenoh-config", zenoh_config]
            args += [x for ep in listen for x in ("--listen", ep)]
            args += [x for ep in connect for x in ("--connect", ep)]
            router = self.run("router", args)
            if wait_listening(router, port, START_TIMEOUT_S):
                self.router, self.endpoint = router, local
                return local
            router.stop()
            print(f"router of {self.name} did not come up on {local}:\n{router.tail()}")
        raise RuntimeError(f"the router of site {self.name} did not start")

    def start_service(self) -> Node:
        """`service run` in client mode attached to this site's router, default configuration
        otherwise."""
        n = sum(node.name.startswith(f"{self.name}-service") for node in self.nodes)
        config = write_service_config(self.tmp / f"{self.name}-service-{n}.toml", "client",
                                      connect=[self.endpoint])
        return self.run("service", [binary("service"), "run", "--config", config])

    def start_bridge(self, *extra) -> Node:
        """`robot-bridge --sim` (the simulated LWR over loopback UDP) attached as a client; as
        root with its FRI thread and the simulated controller under SCHED_FIFO
        (bridge_timing_args): on a loaded 2-core machine the simulated controller otherwise
        misses answers now and then, forces monitor mode (stopping the arm where it is) and the
        bridge, re-armed, moves the arm back onto the held plan — motion the fault tests would
        rightly count as not holding."""
        return self.run("bridge", [binary("robot-bridge"), "--sim", "--mode", "client",
                                   "--connect", self.endpoint, *bridge_timing_args(), *extra])

    def start_operator(self, skills: str = "wave", *extra) -> Node:
        """A simulated operator (`operator-client script`), streaming until stopped."""
        return self.run("operator", [
            binary("operator-client"), "--connect", self.endpoint, "--mode", "client",
            "--headless", "--id", f"{self.name}-op", "script", "--skills", skills,
            "--duration-s", "0", *extra,
        ])

    def start_tracker(self, *extra) -> Node:
        """The stand-in tracker (`operator-client obstacle`): board pose and the moving edge."""
        return self.run("tracker", [
            binary("operator-client"), "--connect", self.endpoint, "--mode", "client",
            "--headless", "--id", f"{self.name}-tracker", "obstacle", *extra,
        ])

    def stop(self) -> dict[str, int]:
        """Stops the nodes, the router last; their exit codes."""
        order = [n for n in reversed(self.nodes) if n is not self.router]
        if self.router is not None:
            order.append(self.router)
        return {n.name: n.stop() for n in order}

    def report(self, codes: dict[str, int]):
        for node in self.nodes:
            print(f"--- {node.name} (exit {codes.get(node.name)}), last lines of {node.log}:")
            print(node.tail(15))


# --- Network namespaces. ---


def netns_unavailable() -> str | None:
    """Why the namespace topology cannot run here (None: it can)."""
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs as root)"
    if shutil.which("ip") is None:
        return "`ip` (iproute2) is missing: scripts/setup installs it"
    return None


def _ip(*args: str):
    run = subprocess.run(["ip", *args], capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {run.stderr.strip()}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_namespaces():
    """Deletes namespaces of earlier runs whose test process is gone (a killed run)."""
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    for line in out.splitlines():
        name = line.split()[0] if line.split() else ""
        parts = name.split("-")
        if len(parts) >= 3 and parts[0] == NETNS_PREFIX and parts[1].isdigit():
            if not _alive(int(parts[1])):
                subprocess.run(["ip", "netns", "del", name], capture_output=True)


class Relay:
    """A `service relay` in the wan namespace: one site's link to the control site."""

    def __init__(self, wan: Site, name: str, listen: str, upstream: str):
        self.wan, self.name, self.listen, self.upstream = wan, name, listen, upstream
        self.node: Node | None = None
        self.profile: dict = {}

    def start(self, delay_ms=0.0, jitter_ms=0.0, loss=0.0, seed=1):
        self.profile = dict(delay_ms=delay_ms, jitter_ms=jitter_ms, loss=loss)
        args = [binary("service"), "relay", "--listen", self.listen, "--connect", self.upstream,
                "--delay-ms", delay_ms, "--jitter-ms", jitter_ms, "--loss", loss,
                "--seed", seed]
        self.node = self.wan.run(f"relay-{self.name}", args)
        host, port = self.listen.removeprefix("tcp/").rsplit(":", 1)
        if not wait_listening(self.node, int(port), START_TIMEOUT_S, host=host):
            raise RuntimeError(f"relay {self.name} did not listen:\n{self.node.tail()}")

    def restart(self, **profile):
        """A new relay process with another profile (the link drops while it restarts)."""
        self.node.stop()
        self.start(**profile)

    def cut(self):
        self.node.signal(signal.SIGUSR1)

    def restore(self):
        self.node.signal(signal.SIGUSR2)


#: How a router with a zenoh file retries its links (a file replaces the project's default
#: retry, `proto::net::RECONNECT_RETRY`, so it says the same).
RECONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}


def make_certificates(out: Path, control_addresses: list[str]) -> Path:
    """A CA and the site certificates, by `deploy/make-certs.sh`; the control site's names the
    addresses the other routers connect to."""
    env = dict(os.environ, CONTROL_SAN=",".join(f"IP:{a}" for a in control_addresses),
               OPERATOR_ROUTER_SAN="IP:127.0.0.1", DAYS="2")
    run = subprocess.run(["sh", str(DEPLOY / "make-certs.sh"), str(out)], env=env,
                         capture_output=True, text=True, timeout=60)
    if run.returncode != 0:
        raise RuntimeError(f"make-certs.sh failed: {run.stderr.strip()}")
    return out


def tls_router_config(path: Path, certs: Path, identity: str, listen: bool) -> Path:
    """A router's zenoh JSON5 for mutual TLS as `identity` (its certificate): as the listening
    end (client certificates required) or the connecting end (the server's name verified)."""
    tls = {"root_ca_certificate": str(certs / "ca.pem"), "enable_mtls": True,
           "close_link_on_expiration": True}
    end = "listen" if listen else "connect"
    tls[f"{end}_certificate"] = str(certs / f"{identity}.pem")
    tls[f"{end}_private_key"] = str(certs / f"{identity}-key.pem")
    if not listen:
        tls["verify_name_on_connect"] = True
    config = {"transport": {"link": {"tls": tls}}, "connect": {"retry": RECONNECT_RETRY}}
    path.write_text(json.dumps(config, indent=2))  # JSON is JSON5
    return path


class MultiSite:
    """Three sites in network namespaces linked through relays in a wan namespace (module
    docs). `start()` brings up the wan, the routers and the relays; the nodes are then started
    on the sites (`self.operator`, `self.control`, `self.robot`)."""

    SITES = ("operator", "control", "robot")
    #: The remote sites and the /30 of their veth to the wan (wan .1, site .2).
    SUBNETS = {"operator": "10.77.1", "control": "10.77.2", "robot": "10.77.3"}

    def __init__(self, tmp: Path, tls: bool = os.environ.get("SKILLCTL_SITES_TLS", "1") != "0"):
        remove_stale_namespaces()
        self.tls = tls
        self.id = f"{NETNS_PREFIX}-{os.getpid()}-{next(_counter)}"
        self.tmp = tmp
        self.namespaces: list[str] = []
        self.wan = Site("wan", tmp, netns=f"{self.id}-wan")
        self.sites = {s: Site(s, tmp, netns=f"{self.id}-{s}") for s in self.SITES}
        self.operator, self.control, self.robot = (self.sites[s] for s in self.SITES)
        self.relays: dict[str, Relay] = {}
        # The observer's veth: a /30 in the root namespace, picked per run to avoid others.
        k = (os.getpid() * 7 + next(_counter)) % 250 + 1
        self.observer_net = f"10.231.{k}"
        self.observer_if = f"skc{os.getpid() % 100000}x{k}"

    def _netns(self, name: str):
        _ip("netns", "add", name)
        self.namespaces.append(name)
        _ip("-n", name, "link", "set", "lo", "up")

    def _veth(self, ns_a: str | None, if_a: str, addr_a: str, ns_b: str, if_b: str, addr_b: str):
        a = ["netns", ns_a] if ns_a else []
        _ip("link", "add", if_a, *a, "type", "veth", "peer", "name", if_b, "netns", ns_b)
        for ns, ifname, addr in ((ns_a, if_a, addr_a), (ns_b, if_b, addr_b)):
            n = ["-n", ns] if ns else []
            _ip(*n, "addr", "add", f"{addr}/30", "dev", ifname)
            _ip(*n, "link", "set", ifname, "up")

    def _namespaces(self):
        """The wan and the sites' namespaces, their veths, and the observer's veth."""
        self._netns(self.wan.netns)
        for name, site in self.sites.items():
            self._netns(site.netns)
            net = self.SUBNETS[name]
            self._veth(self.wan.netns, f"wan-{name[:3]}", f"{net}.1", site.netns, "wan",
                       f"{net}.2")
        self._veth(None, self.observer_if, f"{self.observer_net}.1", self.robot.netns,
                   "observer", f"{self.observer_net}.2")

    def start(self, operator_link: dict | None = None, robot_link: dict | None = None):
        """Namespaces, veths, routers and relays (each link's relay profile: delay_ms,
        jitter_ms, loss)."""
        self._namespaces()
        ctl_ip = f"{self.SUBNETS['control']}.2"
        relay_ips = {name: f"{self.SUBNETS[name]}.1" for name in ("operator", "robot")}
        scheme = "tls" if self.tls else "tcp"
        files = {}
        if self.tls:
            certs = make_certificates(self.tmp / "certs", list(relay_ips.values()))
            files = {name: tls_router_config(self.tmp / f"{name}-router.json5", certs,
                                             f"{name}-site", listen=name == "control")
                     for name in self.SITES}
        self.control.start_router(addresses=[ctl_ip], zenoh_config=files.get("control"),
                                  scheme=scheme)
        for name, profile in (("operator", operator_link), ("robot", robot_link)):
            relay = Relay(self.wan, name, f"tcp/{relay_ips[name]}:{RELAY_PORT}",
                          f"tcp/{ctl_ip}:{SITE_PORT}")
            relay.start(**(profile or {}))
            self.relays[name] = relay
        link = {name: f"{scheme}/{relay_ips[name]}:{RELAY_PORT}" for name in relay_ips}
        self.operator.start_router(addresses=[f"{self.SUBNETS['operator']}.2"],
                                   connect=[link["operator"]], zenoh_config=files.get("operator"))
        self.robot.start_router(
            addresses=[f"{self.SUBNETS['robot']}.2", f"{self.observer_net}.2"],
            connect=[link["robot"]], zenoh_config=files.get("robot"),
        )
        return self

    @property
    def observer_endpoint(self) -> str:
        """The robot router as seen from this process (through the observer veth)."""
        return f"tcp/{self.observer_net}.2:{SITE_PORT}"

    def all_nodes(self) -> list[Node]:
        return [n for s in (*self.sites.values(), self.wan) for n in s.nodes]

    def stop(self) -> dict[str, int]:
        """Stops every node (sites first, then the relays), then deletes the namespaces (which
        removes the veths)."""
        codes = {}
        try:
            for site in (self.operator, self.control, self.robot, self.wan):
                codes.update(site.stop())
        finally:
            for ns in reversed(self.namespaces):
                subprocess.run(["ip", "netns", "del", ns], capture_output=True)
            self.namespaces.clear()
        return codes

    def report(self, codes: dict[str, int]):
        for site in (*self.sites.values(), self.wan):
            site.report(codes)


def wait_until(predicate, timeout: float, period: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()
