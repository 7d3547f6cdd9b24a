"""A live system (simulator + agents [+ recorder]) in separate processes for tests, plus a probe
node in the test process that listens on the system's topics."""
from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path

import pytest

from rosutil import ros_env, wait_for


@contextlib.contextmanager
def live_system(tmp_path: Path, scenario="paper_2v2", overrides=(), seed=0, episodes=1, record="", policy="",
                mode="lockstep", rate=10.0, command_timeout=1.0):
    """Yields (system, env); every process is stopped on exit."""
    pytest.importorskip("rclpy")
    from jam_sim.config import load_scenario
    from jam_sim.config import parse_overrides
    from jam_training.live.launcher import System, on_domain, system_plan

    cfg = load_scenario(scenario, parse_overrides(list(overrides)))
    plan = system_plan(cfg, scenario, list(overrides), seed, episodes, policy, record, mode, rate,
                       command_timeout=command_timeout, run_dir=str(tmp_path))
    env = ros_env()
    system = System(plan, tmp_path / "logs", env)
    with on_domain(env["ROS_DOMAIN_ID"]):  # the launcher's graph probes use the test's domain
        try:
            system.start_before_simulator(cfg.num_jammers)  # exactly what jam up does
            yield system, env, plan
        finally:
            system.stop_all()


def start_simulator(system, plan):
    return system.start(next(s for s in plan if s.executable == "simulator"))


class Probe:
    """An rclpy node in the test process on the test's domain, spun in a thread."""

    def __init__(self, env: dict):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
        os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env["ROS_AUTOMATIC_DISCOVERY_RANGE"]
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("test_probe", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop:
            self.executor.spin_once(timeout_sec=0.05)

    def collect(self, msg_type, topic: str, qos=None) -> list:
        from jam_contract import topics

        out: list = []
        self.node.create_subscription(msg_type, topic, out.append, qos or topics.qos(topic))
        return out

    def wait_for_node(self, name: str, namespace: str, timeout=20.0):
        wait_for(lambda: (name, namespace) in self.node.get_node_names_and_namespaces(), timeout,
                 what=f"node {namespace}/{name}")

    def close(self):
        import rclpy
        self._stop = True
        self._thread.join(5)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
