"""`jam swap`: hot-swap a policy into running agents through rclpy's AsyncParameterClient
(rcl_interfaces/SetParameters: exactly what `ros2 param set /jammer_0/agent policy_path ...` does).

All or nothing, as far as the parameter interface allows: it waits for every expected agent (the
scenario's jammer count, or the ones named) and touches none if one is missing; when an agent refuses
the policy, the agents that had accepted it get their previous policy_path back. Each agent takes a
new policy over at its own next step (the two may differ by the step in flight)."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Optional


def _agent_names(node) -> list[str]:
    return sorted(f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()
                  if name == "agent" and ns.startswith("/jammer_"))


def find_agents(node, expected: int = 0, timeout: float = 3.0) -> list[str]:
    """Fully qualified names of the running agent nodes (e.g. /jammer_0/agent): once ``expected``
    are seen, or whatever is seen when ``timeout`` runs out (expected 0: the first ones, settled)."""
    deadline = time.monotonic() + timeout
    found: list[str] = []
    while time.monotonic() < deadline:
        found = _agent_names(node)
        if expected and len(found) >= expected:
            return found
        if found and not expected:
            time.sleep(0.2)  # let discovery of the rest settle
            return _agent_names(node)
        time.sleep(0.1)
    return found


def swap_checked(policy: str, agents: Optional[list[str]] = None, expected: int = 0) -> dict[str, dict]:
    """`jam swap`: ConfigError for an unreadable policy file before any agent is touched, else swap_policy."""
    from jam_agent.checkpoint import CheckpointError, read_metadata
    from jam_sim.config import ConfigError

    try:
        read_metadata(policy)
    except CheckpointError as err:
        raise ConfigError(str(err)) from None
    return swap_policy(policy, agents, expected=expected)


def all_swapped(results: dict[str, dict]) -> bool:
    return bool(results) and all(r["success"] for r in results.values())


def swap_policy(policy: str, agents: Optional[list[str]] = None, timeout: float = 10.0,
                expected: int = 0) -> dict[str, dict]:
    """Set policy_path on every agent, or on none: {agent: {"success": bool, "reason": str}}. Named
    ``agents`` are all expected; otherwise ``expected`` agents are waited for (0: whatever is found)."""
    from jam_contract.executors import private_node

    path = str(Path(policy).resolve())
    with private_node("jam_swap") as (node, executor):
        targets = [a if a.startswith("/") else (f"/{a}/agent" if "/" not in a else f"/{a}") for a in agents or []]
        if not targets:
            targets = find_agents(node, expected, timeout=timeout if expected else 3.0)
            if len(targets) < max(expected, 1):  # none at all, or fewer than expected: nothing is touched
                return {**{t: {"success": False, "reason": "not swapped: an expected agent is missing"}
                           for t in targets},
                        **{f"(agent {k + 1} of {max(expected, 1)})": {"success": False, "reason":
                           "not found (no node named 'agent' in /jammer_<w>)"}
                           for k in range(len(targets), max(expected, 1))}}
        return _swap_all_or_none(node, executor, targets, path, timeout)


def _swap_all_or_none(node, executor, targets: list[str], path: str, timeout: float) -> dict[str, dict]:
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    def wait(future):
        executor.spin_until_future_complete(future, timeout_sec=timeout)
        return future.result() if future.done() else None

    clients = {t: AsyncParameterClient(node, t) for t in targets}
    missing = [t for t, c in clients.items() if not c.wait_for_services(timeout_sec=timeout)]
    if missing:  # nothing is touched
        return {t: {"success": False, "reason": "parameter services not available" if t in missing
                    else "not swapped: another agent is unreachable"} for t in targets}
    from jam_agent.policies import default_policy_path

    shipped = str(default_policy_path() or "")  # what an agent with an empty policy_path runs
    previous = {}
    for t, c in clients.items():
        got = wait(c.get_parameters(["policy_path"]))
        previous[t] = (got.values[0].string_value if got is not None and got.values else "") or shipped
    results: dict[str, dict] = {}
    for t, c in clients.items():
        res = wait(c.set_parameters([Parameter("policy_path", Parameter.Type.STRING, path)]))
        results[t] = ({"success": False, "reason": "no answer"} if res is None else
                      {"success": bool(res.results[0].successful), "reason": res.results[0].reason})
    if all(r["success"] for r in results.values()):
        return results
    for t, r in results.items():  # roll back: the agents that took the new policy get the old one again
        if r["success"]:
            back = wait(clients[t].set_parameters([Parameter("policy_path", Parameter.Type.STRING, previous[t])]))
            ok = back is not None and back.results[0].successful
            results[t] = {"success": False, "reason": "rolled back to its previous policy (another agent refused)"
                          if ok else f"accepted, and the roll-back to {previous[t] or 'its previous policy'} failed"}
    return results
