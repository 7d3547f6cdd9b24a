"""The live system across hosts, on one machine: network namespaces joined by a bridge stand for the
machines, and each node is started by hand on its host, as a user would on separate machines.

Every host is a namespace with one veth interface (10.<net>.0.<k>/24, plus a route for multicast);
the bridge joining them lives in a namespace of its own, so that no traffic reaches the root
namespace or leaves the machine (SUBNET discovery multicasts only on these links). Needs root and
iproute2 (HostsUnavailable otherwise). Used by tests/test_cross_host.py and `jam report reliability`.
"""
from __future__ import annotations

import contextlib
import json
import os
import random
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from .launcher import System, stop_group, system_plan, write_params_file

READY_PROBE = ("import sys; from jam_training.live.launcher import wait_for_recorder_ready as w; "
               "sys.exit(0 if w(sys.argv[1:], 60) else 1)")


class HostsUnavailable(RuntimeError):
    """No network namespaces here (not root, or no iproute2)."""


@dataclass
class Host:
    name: str  # the namespace
    address: str
    link: str  # its veth end on the bridge side: set down to cut the host off
    bridge: str  # the bridge's namespace

    def command(self, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.name, *argv]

    def cut(self, down: bool) -> None:
        """Cut (or restore) this host's link at the bridge."""
        _ip("-n", self.bridge, "link", "set", self.link, "down" if down else "up")


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@contextlib.contextmanager
def hosts(names: list[str], net: int = 203):
    """{name: Host}; every namespace (and with it every veth) is deleted on exit."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        raise HostsUnavailable("network namespaces need root and iproute2")
    tag = f"jam{os.getpid() % 100000}n{net}"
    bridge = f"{tag}_br"
    made: list[str] = []
    try:
        _ip("netns", "add", bridge)
        made.append(bridge)
        _ip("-n", bridge, "link", "add", "br0", "type", "bridge", "mcast_snooping", "0")
        _ip("-n", bridge, "link", "set", "br0", "up")
        out = {}
        for k, name in enumerate(names, start=1):
            ns, port, address = f"{tag}_{name}", f"p{k}", f"10.{net}.0.{k}"
            _ip("netns", "add", ns)
            made.append(ns)
            _ip("-n", ns, "link", "add", "eth0", "type", "veth", "peer", "name", port, "netns", bridge)
            _ip("-n", bridge, "link", "set", port, "master", "br0")
            _ip("-n", bridge, "link", "set", port, "up")
            _ip("-n", ns, "addr", "add", f"{address}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", "eth0")
            out[name] = Host(ns, address, port, bridge)
        yield out
    finally:
        for ns in reversed(made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def host_env(discovery: dict) -> dict:
    """This process's environment on a fresh domain, UDP only (machines share no memory), with the
    discovery settings given (e.g. ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, or a ROS_DOMAIN_ID)."""
    env = dict(os.environ)
    env.pop("ROS_STATIC_PEERS", None)
    env.update(ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 100)), PYTHONUNBUFFERED="1",
               FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    env.update(discovery)  # ROS_DOMAIN_ID too, where given
    return env


def one_host_each(net: dict) -> Callable[[str], Optional[Host]]:
    """The simulator and the recorder on host "sim", agent w on host "a<w>" (by node key)."""
    def host_of(key: str) -> Optional[Host]:
        return net[f"a{key.split('.')[0].rsplit('_', 1)[1]}"] if key.startswith("jammer_") else net["sim"]
    return host_of


class HostRun:
    """One recorded lockstep run of the launcher's plan, each node started by hand on its host (None:
    this one): the recorder and the agents (which configure and activate themselves), a probe on the
    simulator's host until the recorder hears every agent, then the simulator."""

    def __init__(self, out: Path, env: dict, host_of=lambda key: None, scenario: str = "paper_2v2",
                 seed: int = 5, steps: int = 80):
        from jam_sim.config import load_scenario, parse_overrides

        overrides = [f"world.episode_steps={steps}"]
        self.cfg = load_scenario(scenario, parse_overrides(overrides))
        self.out, self.env, self.host_of = Path(out), env, host_of
        self.plan = system_plan(self.cfg, scenario, overrides, seed, 1, record=str(self.out / "bag"),
                                run_dir=str(self.out))
        self.params = write_params_file(self.plan, self.out / "params.yaml")
        self.procs: dict[str, subprocess.Popen] = {}

    def _start(self, argv: list[str], key: str) -> subprocess.Popen:
        host = self.host_of(key)
        with open(self.out / f"{key}.log", "wb") as log:
            p = subprocess.Popen(host.command(argv) if host else argv, env=self.env, start_new_session=True,
                                 stdout=log, stderr=subprocess.STDOUT)
        self.procs[key] = p
        return p

    def start(self) -> None:
        from jam_contract import topics

        for spec in self.plan:
            if spec.executable != "simulator":
                self._start(spec.command(self.params, {"autostart": True} if spec.executable == "agent" else None),
                            System.key(spec))
        decisions = [topics.jammer_topic(w, topics.DECISION) for w in range(self.cfg.num_jammers)]
        if self._start([sys.executable, "-c", READY_PROBE, *decisions], "root.ready_probe").wait(90) != 0:
            raise RuntimeError("the recorder did not hear every agent:\n" + self.log("root.recorder"))
        self._start(next(s for s in self.plan if s.executable == "simulator").command(self.params), "root.simulator")

    def finish(self, timeout: float = 180.0) -> dict:
        """Wait for the simulator, stop the rest; the simulator's summary."""
        if self.procs["root.simulator"].wait(timeout) != 0:
            raise RuntimeError("the simulator failed:\n" + self.log("root.simulator"))
        self.stop()
        return json.loads((self.out / "simulator.json").read_text())

    def with_cut(self, host: Host, seconds: float, timeout: float = 300.0) -> dict:
        """The whole run, with ``host``'s link cut for ``seconds`` once recording is under way (the
        recorder flushes every second); the simulator's summary."""
        from jam_bag import messages_recorded

        try:
            self.start()
            deadline = time.monotonic() + 60.0
            while messages_recorded(self.out / "bag") <= 300:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"the run in {self.out} recorded no 300 messages within 60 s")
                time.sleep(0.2)
            host.cut(down=True)
            time.sleep(seconds)
            host.cut(down=False)
            return self.finish(timeout)
        finally:
            self.stop()

    def stop(self) -> None:
        for key in sorted(self.procs, key=lambda k: (0 if "simulator" in k else 2 if "recorder" in k else 1)):
            stop_group(self.procs[key], timeout=10.0)

    def log(self, key: str) -> str:
        p = self.out / f"{key}.log"
        return p.read_text(errors="replace")[-3000:] if p.exists() else ""

    def agent_decisions(self) -> list[int]:
        return [json.loads((self.out / f"agent_{w}.json").read_text())["decisions"]
                for w in range(self.cfg.num_jammers)]
