"""Helpers for tests that start real ROS 2 processes (nodes found through the ament index)."""
from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


# Domains are handed out without replacement within a test session: a participant an earlier test
# left in the pytest process (an in-process node) cannot then share a later test's domain, which made
# a simulator refuse to start on seeing "another publisher of /world/episode".
_UNUSED_DOMAINS: list[int] = []


TEST_DOMAINS = "JAM_TEST_DOMAINS"  # e.g. 80-99: the ROS domains the tests may use (default 1-100)


def _test_domains() -> range:
    text = os.environ.get(TEST_DOMAINS, "1-100")
    try:
        low, high = (int(x) for x in text.split("-"))
    except ValueError:
        raise pytest.UsageError(f"{TEST_DOMAINS}={text!r}: give LOW-HIGH, e.g. 80-99") from None
    if not 0 <= low <= high <= 101:  # above 101, a domain's ports collide with Linux's ephemeral ones
        raise pytest.UsageError(f"{TEST_DOMAINS}={text!r}: domains are 0-101 here")
    return range(low, high + 1)


def _worker_domains() -> list[int]:
    """The test domains; under pytest-xdist each worker takes its own share, so that two tests
    running at once never meet on one domain (a worker that replaces a crashed one, gw2 for gw1,
    shares gw0's: the run has failed by then anyway)."""
    worker, workers = os.environ.get("PYTEST_XDIST_WORKER", "gw0"), int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    mine = [d for d in _test_domains() if d % workers == int(worker.removeprefix("gw")) % workers]
    if not mine:
        raise pytest.UsageError(f"{TEST_DOMAINS}: too few domains for {workers} workers")
    return mine


def ros_env(**extra) -> dict:
    """The current environment with a fresh ROS_DOMAIN_ID and localhost-only discovery."""
    if not _UNUSED_DOMAINS:
        mine = _worker_domains()
        _UNUSED_DOMAINS.extend(random.SystemRandom().sample(mine, len(mine)))
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(_UNUSED_DOMAINS.pop())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env.update({k: str(v) for k, v in extra.items()})
    return env


def executable(package: str, name: str) -> str:
    """<prefix>/lib/<package>/<name>: exactly what `ros2 run package name` executes."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    except ImportError:
        pytest.skip("ament_index_python not importable (source env.sh)")
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError:
        pytest.skip(f"package {package} is not in the ament index: run scripts/setup.sh and source env.sh")
    path = Path(prefix) / "lib" / package / name
    assert path.exists(), f"{path} missing from the install space"
    return str(path)


@contextlib.contextmanager
def processes():
    """Yields a list to append Popen objects to; on exit every process group is stopped."""
    procs: list[subprocess.Popen] = []
    try:
        yield procs
    finally:
        for p in procs:
            stop(p)


def start(cmd: list[str], env: dict, log: Path | None = None, **kw) -> subprocess.Popen:
    out = open(log, "wb") if log else subprocess.DEVNULL
    return subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True, **kw)


def stop(p: subprocess.Popen, sig=signal.SIGINT, timeout: float = 10.0) -> int:
    """Signal the process group, wait, then SIGKILL whatever is left (the launcher's own routine)."""
    from jam_training.live.launcher import stop_group

    return stop_group(p, sig, timeout)


def wait_for(predicate, timeout: float, interval: float = 0.05, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


PYTHON = sys.executable


def policy_of_another_version(path: Path) -> Path:
    """A valid copy of the shipped default policy with its weights nudged: another version, the same
    input format (what a `jam swap` to a newly trained policy looks like)."""
    from safetensors import safe_open
    from safetensors.torch import save_file

    from jam_agent.checkpoint import read_metadata, weights_version
    from jam_agent.policies import default_policy_path

    with safe_open(str(default_policy_path()), framework="pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    first = sorted(k for k in tensors if k.startswith("actor."))[0]
    tensors[first] = tensors[first] + 0.01
    meta = read_metadata(default_policy_path()) | {"version": weights_version(
        {k[len("actor."):]: v for k, v in tensors.items() if k.startswith("actor.")})}
    save_file(tensors, str(path), metadata=meta)
    assert read_metadata(path)["version"] != read_metadata(default_policy_path())["version"]
    return Path(path)
