"""`jam swap`: hot-swap a policy into running agents, all or nothing, at one step for all.

It waits for every expected agent (the scenario's jammer count, or the ones named) and touches none
if one is missing. Then two phases through each agent's ~/reload service (jam_interfaces/Reload):
STAGE loads, validates and holds the policy, and the answer says where the agent is (run, episode,
step); COMMIT names one step ahead of the furthest agent (SWAP_LEAD_S at their step rate), at which every agent takes the
policy over (or at the first step of the next run, when none is running). When an agent refuses in
either phase, the staged policy is cancelled on all of them. (Setting the policy_path parameter,
as `ros2 param set` does, swaps one agent at its own next step; the parameter interface cannot name
a step shared by several nodes. A committed swap updates policy_path too: jam swap reads it back
on every agent with rclpy's AsyncParameterClient, as `ros2 param get` shows it and as an agent that
jam up restarts loads it, and a swap whose parameter does not say the new file is no success.)"""
from __future__ import annotations

import os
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
    """Stage the policy on every agent, then commit it for one step on all, or cancel it on all
    (no agent switches alone): {agent: {"success": bool, "reason": str}}. Named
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
                           f"not found (no node named 'agent' in /jammer_<w> on ROS_DOMAIN_ID "
                           f"{os.environ.get('ROS_DOMAIN_ID', '0')}: is the system running, e.g. jam up, on this domain?)"}
                           for k in range(len(targets), max(expected, 1))}}
        return _swap_all_or_none(node, executor, targets, path, timeout)


SWAP_MARGIN_STEPS = 25  # the least the common step is set ahead of the furthest agent
SWAP_LEAD_S = 1.0  # and at least this much time ahead, at the rate the agents are stepping
NO_ANSWER = "no answer"
SWAP_RESEND_S = 2.0  # a request unanswered this long is sent again (an answer can be lost at start-up)
SWAP_IDLE_S = 2.0  # agents whose position does not change this long are not stepping (no simulator)


def _margin(before, after, elapsed: float) -> int:
    """Steps ahead for the commit: SWAP_LEAD_S at the step rate seen between two answers of one agent
    (lockstep at full speed: a few hundred steps/s; an idle system: SWAP_MARGIN_STEPS)."""
    if after.run_id != before.run_id or after.episode != before.episode or elapsed <= 0:
        return 10 * SWAP_MARGIN_STEPS  # an episode ended meanwhile: stepping fast, the rate unknown
    return max(SWAP_MARGIN_STEPS, int((after.step - before.step) / elapsed * SWAP_LEAD_S) + 1)


def _outcome(answer) -> dict:
    return {"success": answer is not None and answer.success, "reason": NO_ANSWER if answer is None else answer.message}


def _cancel_all(call, targets: list[str], why: str, results: dict) -> dict:
    """Cancel the staged (or committed) policy wherever it was accepted, and wherever no answer came:
    the request may have been done all the same."""
    from jam_interfaces.srv import Reload

    for t in targets:
        if results[t]["success"] or results[t]["reason"] == NO_ANSWER:
            back = call(t, action=Reload.Request.CANCEL)
            failed = None if back is not None and back.success else NO_ANSWER if back is None else back.message
            if results[t]["success"]:
                results[t] = {"success": False, "reason": why if failed is None else
                              f"staged, and cancelling failed ({failed})"}
            elif failed is not None:
                results[t]["reason"] += f", and cancelling failed ({failed})"
    return results


def _stage_all(call, targets: list[str], path: str) -> tuple[dict, int]:
    """STAGE on every agent: ({agent: answer or None}, steps ahead for the commit). The first agent
    is staged once more: how fast the steps go decides how far ahead the common step is (measured
    within one episode: the answers do not say how long an episode is)."""
    from jam_interfaces.srv import Reload

    answers = {targets[0]: call(targets[0], policy_path=path, action=Reload.Request.STAGE)}
    t_first = time.monotonic()  # its position was read just before this answer (resent copies or not)
    answers.update({t: call(t, policy_path=path, action=Reload.Request.STAGE) for t in targets[1:]})
    first = answers[targets[0]]
    if not all(a is not None and a.success for a in answers.values()):
        return answers, 0
    for _ in range(3):
        again, elapsed = call(targets[0], policy_path=path, action=Reload.Request.STAGE), time.monotonic() - t_first
        if again is None or not again.success:
            break
        answers[targets[0]] = again
        if (again.run_id, again.episode) == (first.run_id, first.episode):
            break
        first, t_first = again, time.monotonic()
    return answers, _margin(first, answers[targets[0]], elapsed)


def _swap_all_or_none(node, executor, targets: list[str], path: str, timeout: float) -> dict[str, dict]:
    """Stage the policy on every agent (loaded, validated, held), then commit it at one step ahead of
    them all: every agent takes it over at that same step (or at the first step of the next run). A
    refusal in either phase cancels the staged policy everywhere."""
    from jam_contract import codecs
    from jam_contract.executors import call_service
    from jam_interfaces.srv import Reload

    def call(t: str, **fields) -> Optional[object]:  # every action jam swap sends may be resent
        return call_service(clients[t], executor, Reload.Request(**fields), timeout, resend_s=SWAP_RESEND_S)

    clients = {t: node.create_client(Reload, t.rsplit("/", 1)[0] + "/reload") for t in targets}
    deadline = time.monotonic() + timeout  # one wait for all: an absent agent costs it once, not per agent
    missing = [t for t, c in clients.items() if not c.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic()))]
    if missing:  # nothing is touched
        running = _agent_names(node)
        absent = (f"reload service not available: no such agent on ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}"
                  f" (agents found: {', '.join(running) or 'none'})")
        return {t: {"success": False, "reason": ("reload service not available" if t in running else absent)
                    if t in missing else "not swapped: another agent is unreachable"} for t in targets}
    answers, margin = _stage_all(call, targets, path)
    staged = {t: _outcome(a) for t, a in answers.items()}
    if not all(r["success"] for r in staged.values()):
        return _cancel_all(call, targets, "rolled back: its staged policy was cancelled (another agent refused)", staged)
    if len({a.policy_version for a in answers.values()}) > 1:  # the file changed while it was being staged
        return _cancel_all(call, targets, "not swapped: the agents staged different versions (was the policy file "
                           "rewritten?)", staged)
    runs = {a.run_id for a in answers.values()}
    if len(runs) > 1:  # a new run is just starting: no common step yet
        return _cancel_all(call, targets, "not swapped: the agents are not in one run yet (one is starting); try again",
                           staged)
    episode, step = max((a.episode, a.step) for a in answers.values())
    at = dict(run_id=runs.pop(), episode=episode, step=max(0, step + margin))
    committed = {t: _outcome(call(t, action=Reload.Request.COMMIT, **at)) for t in targets}
    if not all(r["success"] for r in committed.values()):
        return _cancel_all(call, targets, f"not swapped: another agent could not commit at episode {episode} step "
                           f"{at['step']}", committed)
    # as the agents count it, within their own episode length (the common step is set ahead without knowing it)
    where = codecs.takes_over_at(committed[targets[0]]["reason"]) or f"episode {episode} step {at['step']}"
    results = _until_taken_over(call, targets, answers[targets[0]].policy_version, where, timeout)
    if all_swapped(results) and (wrong := _policy_path_mismatches(node, executor, targets, path, timeout)):
        return {t: {"success": False, "reason": f"{r['reason']}, but its policy_path parameter reads {wrong[t]}, not "
                    "the new file (an agent jam up restarts would load that)"} if t in wrong else r
                for t, r in results.items()}
    return results


def read_policy_path(client, executor, timeout: float) -> Optional[str]:
    """An agent's policy_path parameter through its rclpy AsyncParameterClient (what `ros2 param get`
    shows), spinning ``executor``; None without an answer within ``timeout`` (per call)."""
    if not client.wait_for_services(timeout_sec=timeout):
        return None
    future = client.get_parameters(["policy_path"])
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    answer = future.result() if future.done() else None
    return answer.values[0].string_value if answer is not None and answer.values else None


def _policy_path_mismatches(node, executor, targets: list[str], path: str, timeout: float) -> dict[str, str]:
    """The agents whose policy_path parameter is not ``path``, with what it reads (or 'no answer')."""
    from rclpy.parameter_client import AsyncParameterClient

    values = {t: read_policy_path(AsyncParameterClient(node, t), executor, timeout) for t in targets}
    return {t: "no answer" if v is None else repr(v) for t, v in values.items() if v != path}


def _until_taken_over(call, targets: list[str], version: str, where: str, timeout: float) -> dict[str, dict]:
    """Return once every agent acts with the new policy (so that a success is a swap that happened,
    and a next swap cannot overtake it), or once the agents stop stepping (no simulator running: the
    first step of the next run is the common step)."""
    from jam_interfaces.srv import Reload

    deadline, last, still_since = time.monotonic() + timeout, None, time.monotonic()
    while time.monotonic() < deadline:
        status = {t: call(t, action=Reload.Request.STATUS) for t in targets}
        if gone := [t for t, s in status.items() if s is None]:  # e.g. jam up's last episode ended: it stops them
            return {t: {"success": False, "reason": f"committed at {where}, but {', '.join(gone)} stopped answering "
                        "before taking over (has the system stopped? a stopped agent keeps no swap)"} for t in targets}
        if all(s.policy_version == version for s in status.values()):
            return {t: {"success": True, "reason": f"took over at {where} with every agent"} for t in targets}
        positions = [(s.run_id, s.episode, s.step) for s in status.values()]
        if positions != last:
            last, still_since = positions, time.monotonic()
        elif time.monotonic() - still_since > SWAP_IDLE_S:
            return {t: {"success": True, "reason": "committed: takes over at the next run's first step, with every "
                        "agent"} for t in targets}
        time.sleep(0.02)
    return {t: {"success": False, "reason": f"committed at {where}, but not seen taking over within {timeout:.0f} s"}
            for t in targets}
