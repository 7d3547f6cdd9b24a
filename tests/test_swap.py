"""`jam swap` is all or nothing: it waits for every expected agent and touches none when one is
missing; when one refuses, the agents that accepted get their previous policy back. Real agent
processes; the refusing agent is a real node in the test process that declines the parameter."""
from __future__ import annotations

import json
import shutil

import pytest

from livesystem import Probe
from rosutil import executable, processes, ros_env, start, wait_for

pytestmark = pytest.mark.ros


def _policy_path(probe: Probe, node: str) -> str:
    from rcl_interfaces.srv import GetParameters

    client = probe.node.create_client(GetParameters, f"{node}/get_parameters")
    wait_for(client.service_is_ready, 20, what=f"{node} parameters")
    future = client.call_async(GetParameters.Request(names=["policy_path"]))
    wait_for(future.done, 20, what="get_parameters")
    return future.result().values[0].string_value


def _swap(capsys, *args) -> tuple[int, dict]:
    from jam_training.cli import main

    capsys.readouterr()
    code = main(["swap", "--json", *args])
    return code, json.loads(capsys.readouterr().out)


@pytest.fixture
def policies(tmp_path):
    from jam_agent.policies import default_policy_path

    a, b = tmp_path / "a.safetensors", tmp_path / "b.safetensors"
    shutil.copy(default_policy_path(), a)
    shutil.copy(default_policy_path(), b)
    return a, b


def _agent(env, tmp_path, w: int, policy):
    return start([executable("jam_agent", "agent"), "--ros-args", "-r", f"__ns:=/jammer_{w}", "-p",
                  f"policy_path:={policy}"], env, tmp_path / f"agent{w}.log")


def test_a_missing_agent_means_no_agent_is_swapped(tmp_path, policies, capsys):
    a, b = policies
    env = ros_env()
    with processes() as procs:
        procs.append(_agent(env, tmp_path, 0, a))  # the scenario has two jammers; only one agent runs
        probe = Probe(env)
        try:
            probe.wait_for_node("agent", "/jammer_0")
            code, results = _swap(capsys, "--policy", str(b))
            assert code == 1
            assert not any(r["success"] for r in results.values())
            assert any("not found" in r["reason"] for r in results.values()), results
            assert _policy_path(probe, "/jammer_0/agent") == str(a)  # untouched
        finally:
            probe.close()


def test_a_refusal_rolls_back_the_agents_that_accepted(tmp_path, policies, capsys):
    import rclpy
    from rcl_interfaces.msg import SetParametersResult

    a, b = policies
    env = ros_env()
    with processes() as procs:
        procs.append(_agent(env, tmp_path, 0, a))
        probe = Probe(env)
        refusing = rclpy.create_node("agent", namespace="/jammer_1", context=probe.ctx)
        refusing.declare_parameter("policy_path", "")
        refusing.add_on_set_parameters_callback(
            lambda params: SetParametersResult(successful=False, reason="refused by the test"))
        probe.executor.add_node(refusing)
        try:
            probe.wait_for_node("agent", "/jammer_0")
            code, results = _swap(capsys, "--policy", str(b))
            assert code == 1, results
            assert results["/jammer_1/agent"] == {"success": False, "reason": "refused by the test"}
            assert not results["/jammer_0/agent"]["success"]
            assert "rolled back" in results["/jammer_0/agent"]["reason"]
            assert _policy_path(probe, "/jammer_0/agent") == str(a.resolve())
        finally:
            probe.executor.remove_node(refusing)
            refusing.destroy_node()
            probe.close()


def test_every_expected_agent_accepting_is_a_swap(tmp_path, policies, capsys):
    a, b = policies
    env = ros_env()
    with processes() as procs:
        procs += [_agent(env, tmp_path, w, a) for w in range(2)]
        probe = Probe(env)
        try:
            for w in range(2):
                probe.wait_for_node("agent", f"/jammer_{w}")
            code, results = _swap(capsys, "--policy", str(b))
            assert code == 0 and all(r["success"] for r in results.values()) and len(results) == 2
            assert all(_policy_path(probe, f"/jammer_{w}/agent") == str(b.resolve()) for w in range(2))
        finally:
            probe.close()
