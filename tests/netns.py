"""Test hosts on one machine: network namespaces joined by a bridge, made and removed by the test.

Every host is a namespace with one veth interface (10.<net>.0.<k>/24, plus a route for multicast);
the bridge joining them lives in a namespace of its own, so that no traffic of the test reaches the
root namespace or leaves the machine (SUBNET discovery multicasts only on these links)."""
from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from dataclasses import dataclass

import pytest


@dataclass
class Host:
    name: str  # the namespace
    address: str
    link: str  # its veth end on the bridge side: set down to cut the host off

    def command(self, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.name, *argv]


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


def need_namespaces() -> None:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")


@contextlib.contextmanager
def hosts(names: list[str], net: int = 203):
    """{name: Host}; every namespace (and with it every veth) is deleted on exit."""
    need_namespaces()
    tag = f"jam{os.getpid() % 100000}"
    bridge_ns = f"{tag}_br"
    made: list[str] = []
    try:
        _ip("netns", "add", bridge_ns)
        made.append(bridge_ns)
        _ip("-n", bridge_ns, "link", "add", "br0", "type", "bridge", "mcast_snooping", "0")
        _ip("-n", bridge_ns, "link", "set", "br0", "up")
        out = {}
        for k, name in enumerate(names, start=1):
            ns, port = f"{tag}_{name}", f"p{k}"
            _ip("netns", "add", ns)
            made.append(ns)
            _ip("-n", ns, "link", "add", "eth0", "type", "veth", "peer", "name", port, "netns", bridge_ns)
            _ip("-n", bridge_ns, "link", "set", port, "master", "br0")
            _ip("-n", bridge_ns, "link", "set", port, "up")
            address = f"10.{net}.0.{k}"
            _ip("-n", ns, "addr", "add", f"{address}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", "eth0")
            out[name] = Host(ns, address, port)
        yield out
    finally:
        for ns in reversed(made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def cut(bridge_host: Host, down: bool) -> None:
    """Cut (or restore) one host's link at the bridge."""
    bridge_ns = bridge_host.name.rsplit("_", 1)[0] + "_br"
    _ip("-n", bridge_ns, "link", "set", bridge_host.link, "down" if down else "up")
