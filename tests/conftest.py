import contextlib
import fcntl
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from jam_sim.config import load_scenario


@pytest.fixture
def cfg():
    return load_scenario("paper_2v2")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def interrupt_collection(monkeypatch):
    """interrupt_collection(n): the n-th rollout collection of train_run raises KeyboardInterrupt (as
    Ctrl-C would); returns a function that restores the real collection."""
    import jam_training.learning.train as train_mod

    real_collect, calls = train_mod.collect, []

    def arm(n: int):
        def interrupted_collect(*args, **kwargs):
            calls.append(1)
            if len(calls) == n:
                raise KeyboardInterrupt
            return real_collect(*args, **kwargs)

        monkeypatch.setattr(train_mod, "collect", interrupted_collect)
        return lambda: monkeypatch.setattr(train_mod, "collect", real_collect)

    return arm


# scripts/test.sh runs the suite on two pytest-xdist workers: alone, it kept one core of two busy
# (user + system time 0.75 of the wall time), waiting on discovery, timeouts and subprocesses.
# A test marked `alone` measures time (rates, latencies under a set load, lease expiry, the
# reliability page's own domain) and runs while the other worker waits; `ray` tests (one local
# Ray cluster at a time) share a worker; a module's tests that share a module fixture stay together.
SHARED_MODULE_FIXTURES = {"test_actor_sensitivity", "test_by_situation", "test_cluster", "test_cross_host",
                          "test_equivalence", "test_properties", "test_training"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.path.stem
        if item.get_closest_marker("ray"):
            item.add_marker(pytest.mark.xdist_group("ray"))
        elif module in SHARED_MODULE_FIXTURES:
            item.add_marker(pytest.mark.xdist_group(module))


@contextlib.contextmanager
def _turn(directory, alone: bool):
    """A readers-writer lock over the workers: every test holds `room` shared, an `alone` test holds
    it exclusive. Passing `gate` first gives a waiting `alone` test priority over the next shared ones."""
    with open(directory / "gate.lock", "a") as gate, open(directory / "room.lock", "a") as room:
        fcntl.flock(gate, fcntl.LOCK_EX)
        try:
            fcntl.flock(room, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        finally:
            fcntl.flock(gate, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(room, fcntl.LOCK_UN)


def pytest_configure(config):
    from rosutil import _worker_domains

    _worker_domains()  # a malformed JAM_TEST_DOMAINS, or too few for the workers, stops the run at once
    if not hasattr(config, "workerinput"):  # the controller, or a run without xdist
        config.jam_lock_dir = tempfile.mkdtemp(prefix="jam-test-locks-")


def pytest_unconfigure(config):
    if hasattr(config, "jam_lock_dir"):
        shutil.rmtree(config.jam_lock_dir, ignore_errors=True)


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """xdist, on the controller: each worker is told the lock directory."""
    node.workerinput["jam_lock_dir"] = node.config.jam_lock_dir


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Setup, call and teardown (a module fixture's too) inside the lock, under xdist only."""
    lock_dir = getattr(item.config, "workerinput", {}).get("jam_lock_dir")
    if lock_dir is None:
        yield
        return
    with _turn(Path(lock_dir), item.get_closest_marker("alone") is not None):
        yield
