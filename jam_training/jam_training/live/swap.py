"""`jam swap`: hot-swap a policy into running agents through rclpy's AsyncParameterClient
(rcl_interfaces/SetParameters: exactly what `ros2 param set /jammer_0/agent policy_path ...` does)."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Optional


def find_agents(node, timeout: float = 3.0) -> list[str]:
    """Fully qualified names of the running agent nodes, e.g. /jammer_0/agent."""
    deadline = time.monotonic() + timeout
    found: list[str] = []
    while time.monotonic() < deadline:
        found = sorted(f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()
                       if name == "agent" and ns.startswith("/jammer_"))
        if found:
            time.sleep(0.2)  # let discovery of the rest settle
            found = sorted(f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()
                           if name == "agent" and ns.startswith("/jammer_"))
            break
        time.sleep(0.1)
    return found


def swap_checked(policy: str, agents: Optional[list[str]] = None) -> dict[str, dict]:
    """`jam swap`: ConfigError for an unreadable policy file before any agent is touched, else swap_policy."""
    from jam_agent.checkpoint import CheckpointError, read_metadata
    from jam_sim.config import ConfigError

    try:
        read_metadata(policy)
    except CheckpointError as err:
        raise ConfigError(str(err)) from None
    return swap_policy(policy, agents)


def all_swapped(results: dict[str, dict]) -> bool:
    return bool(results) and all(r["success"] for r in results.values())


def swap_policy(policy: str, agents: Optional[list[str]] = None, timeout: float = 10.0) -> dict[str, dict]:
    """Set policy_path on each agent; returns {agent: {"success": bool, "reason": str}}."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    path = str(Path(policy).resolve())
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("jam_swap", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)  # own context: never rclpy's global one
    executor.add_node(node)
    results: dict[str, dict] = {}
    try:
        targets = [a if a.startswith("/") else (f"/{a}/agent" if "/" not in a else f"/{a}") for a in agents or []]
        targets = targets or find_agents(node)
        if not targets:
            raise RuntimeError("no running agent found (nodes named 'agent' in /jammer_<w>)")
        for target in targets:
            client = AsyncParameterClient(node, target)
            if not client.wait_for_services(timeout_sec=timeout):
                results[target] = {"success": False, "reason": "parameter services not available"}
                continue
            future = client.set_parameters([Parameter("policy_path", Parameter.Type.STRING, path)])
            executor.spin_until_future_complete(future, timeout_sec=timeout)
            if not future.done() or future.result() is None:
                results[target] = {"success": False, "reason": "no answer"}
            else:
                res = future.result().results[0]
                results[target] = {"success": bool(res.successful), "reason": res.reason}
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return results
