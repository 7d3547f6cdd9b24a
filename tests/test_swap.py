"""`jam swap` is all or nothing: it waits for every expected agent and touches none when one is
missing; when one refuses, the policy staged on the others is cancelled; with every agent it takes
over at one step. Real agent
processes; the refusing agent is a real node in the test process whose reload service declines."""
from __future__ import annotations

import contextlib
import json
import shutil

import pytest

from livesystem import Probe
from rosutil import executable, policy_of_another_version, processes, ros_env, start, wait_for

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
    """The shipped default (a), and a valid policy of another version (b)."""
    from jam_agent.policies import default_policy_path

    a = tmp_path / "a.safetensors"
    shutil.copy(default_policy_path(), a)
    return a, policy_of_another_version(tmp_path / "b.safetensors")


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
            assert any("not found" in r["reason"] and f"on ROS_DOMAIN_ID {env['ROS_DOMAIN_ID']}: is the system running"
                       in r["reason"] for r in results.values()), results
            # an agent named that is not there: said so, naming the ones that are, and nothing is touched
            from jam_training.live.swap import swap_policy
            named = swap_policy(str(b), ["jammer_0", "jammer_5"], timeout=5.0)
            assert named["/jammer_5/agent"]["reason"].startswith("reload service not available: no such agent on "
                                                                 f"ROS_DOMAIN_ID {env['ROS_DOMAIN_ID']}"), named
            assert "(agents found: /jammer_0/agent)" in named["/jammer_5/agent"]["reason"], named
            assert named["/jammer_0/agent"] == {"success": False, "reason": "not swapped: another agent is unreachable"}
            assert _policy_path(probe, "/jammer_0/agent") == str(a)  # untouched
        finally:
            probe.close()


@contextlib.contextmanager
def _a_real_agent_and_a_test_node(tmp_path, policy, reload_callback):
    """A real agent of jammer 0 (with ``policy``), and jammer 1's agent a node in the test process
    whose reload service is ``reload_callback`` (in a reentrant group: it may wait forever). Yields
    the probe once the real agent is up."""
    import rclpy
    from rclpy.callback_groups import ReentrantCallbackGroup

    from jam_interfaces.srv import Reload

    env = ros_env()
    with processes() as procs:
        procs.append(_agent(env, tmp_path, 0, policy))
        probe = Probe(env)
        fake = rclpy.create_node("agent", namespace="/jammer_1", context=probe.ctx)
        fake.create_service(Reload, "/jammer_1/reload", reload_callback, callback_group=ReentrantCallbackGroup())
        probe.executor.add_node(fake)
        try:
            probe.wait_for_node("agent", "/jammer_0")
            yield probe
        finally:
            probe.executor.remove_node(fake)
            fake.destroy_node()
            probe.close()


def test_a_refusal_rolls_back_the_agents_that_accepted(tmp_path, policies, capsys):
    def refuse(request, response):
        response.success, response.message = False, "refused by the test"
        return response

    a, b = policies
    with _a_real_agent_and_a_test_node(tmp_path, a, refuse) as probe:
        code, results = _swap(capsys, "--policy", str(b))
        assert code == 1, results
        assert results["/jammer_1/agent"] == {"success": False, "reason": "refused by the test"}
        assert not results["/jammer_0/agent"]["success"]
        assert "rolled back" in results["/jammer_0/agent"]["reason"]
        assert _policy_path(probe, "/jammer_0/agent") == str(a)  # untouched: staged, then cancelled


def test_an_agent_that_never_answers_is_cancelled_too_and_nothing_is_swapped(tmp_path, policies):
    """An agent whose STAGE gets no answer (even resent) may have staged all the same: the swap fails,
    and it is sent CANCEL as the agents that accepted are."""
    from rclpy.task import Future

    from jam_interfaces.srv import Reload
    from jam_training.live.swap import swap_policy

    received = []

    async def stage_unanswered(request, response):
        received.append(request.action)
        if request.action == Reload.Request.STAGE:
            await Future()  # never answered
        response.success, response.message = True, "cancelled"
        return response

    a, b = policies
    with _a_real_agent_and_a_test_node(tmp_path, a, stage_unanswered) as probe:
        ready = probe.node.create_client(Reload, "/jammer_0/reload")  # configured: the 5 s are the swap's
        wait_for(ready.service_is_ready, 30, what="the agent's reload service")
        # named (no wait for the graph to list them); STAGE sent every 2 s, given up after 5
        results = swap_policy(str(b), agents=["jammer_0", "jammer_1"], timeout=5.0)
        assert results["/jammer_1/agent"] == {"success": False, "reason": "no answer"}, results
        assert "rolled back" in results["/jammer_0/agent"]["reason"], results
        assert received.count(Reload.Request.STAGE) >= 2 and received[-1] == Reload.Request.CANCEL, received
        assert _policy_path(probe, "/jammer_0/agent") == str(a)  # untouched: staged, then cancelled


def test_an_unanswered_request_is_sent_again_and_the_first_answer_counts():
    """jam swap's calls (call_service): a server that never answers the first copy of a request (as
    when its answer is dropped before discovery has matched the client) is answered on a resend;
    without resending the call gives up at its timeout, and no unanswered copy stays pending."""
    import time
    from collections import Counter

    import rclpy
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.task import Future

    from jam_contract.executors import call_service, private_node
    from jam_interfaces.srv import Reload

    copies = Counter()  # by request, so that a late copy of one request cannot hang another

    async def first_copy_unanswered(request, response):
        copies[request.policy_path] += 1
        if copies[request.policy_path] == 1:
            await Future()  # never done: this copy gets no answer
        response.success, response.message = True, f"copy {copies[request.policy_path]}"
        return response

    probe = Probe(ros_env())
    server = rclpy.create_node("agent", namespace="/jammer_0", context=probe.ctx)
    # reentrant: the copy waiting forever must not hold the service's callback group
    server.create_service(Reload, "/jammer_0/reload", first_copy_unanswered, callback_group=ReentrantCallbackGroup())
    probe.executor.add_node(server)
    try:
        with private_node("jam_swap_test") as (node, executor):
            client = node.create_client(Reload, "/jammer_0/reload")
            assert client.wait_for_service(timeout_sec=20)
            t0 = time.monotonic()
            answer = call_service(client, executor, Reload.Request(policy_path="a"), 20, resend_s=0.5)
            assert answer is not None and answer.message != "copy 1" and copies["a"] >= 2
            assert time.monotonic() - t0 < 15
            assert call_service(client, executor, Reload.Request(policy_path="b"), 1.5) is None
            assert copies["b"] == 1 and not client._pending_requests
    finally:
        probe.executor.remove_node(server)
        server.destroy_node()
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
            assert code == 0 and all(r["success"] for r in results.values()) and len(results) == 2, results
            # no simulator steps them, so the new version (another one) is committed for the next run
            assert all("takes over at the next run's first step" in r["reason"] for r in results.values()), results
            assert all(_policy_path(probe, f"/jammer_{w}/agent") == str(b.resolve()) for w in range(2))
        finally:
            probe.close()


def _took_over_at(results: dict) -> tuple[int, int]:
    """(episode, step) of a successful swap, as every agent's reason names it."""
    import re

    points = {tuple(map(int, re.fullmatch(r"took over at episode (\d+) step (\d+) with every agent", r["reason"]).groups()))
              for r in results.values()}
    assert len(points) == 1, results
    return points.pop()


@pytest.mark.slow
@pytest.mark.alone  # its own load: one burner
def test_twenty_swaps_under_load_each_switch_every_agent_at_one_step(tmp_path, capfd):
    """A running lockstep system (recorded) and a busy CPU: 20 `jam swap` calls alternate two
    policies. Each call that succeeds must switch both agents at the same step, and one that fails
    must change nothing: in the bag, each agent's decision records change policy_version at exactly
    the same (episode, step) points, one per successful call."""
    import subprocess
    import sys

    from jam_agent.checkpoint import load_policy, save_policy
    from jam_agent.policies import default_policy_path
    from jam_agent.team import make_actor
    from jam_bag import iter_messages, messages_recorded
    from jam_contract import codecs, topics
    from jam_interfaces.msg import DecisionRecord
    from jam_sim.config import load_scenario
    from livesystem import live_system, start_simulator
    from rclpy.serialization import deserialize_message

    cfg = load_scenario("paper_2v2")
    shipped = tmp_path / "shipped.safetensors"
    other = tmp_path / "other.safetensors"
    shutil.copy(default_policy_path(), shipped)
    save_policy(other, make_actor(cfg, 7), cfg)
    versions = {load_policy(str(p), cfg).version for p in (shipped, other)}
    assert len(versions) == 2
    bag = tmp_path / "bag"
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])  # the load besides the system
    codes = []
    try:
        with live_system(tmp_path, episodes=0, record=str(bag), policy=str(shipped)) as (system, env, plan):
            start_simulator(system, plan)
            wait_for(lambda: messages_recorded(bag) > 2000, 90, interval=0.2, what="episodes under way")
            active, expected, told_at = shipped, 0, []
            for k in range(20):
                wanted = other if k % 2 == 0 else shipped
                code, results = _swap(capfd, "--policy", str(wanted))
                codes.append((code, results))
                if code == 0 and wanted != active:  # after a failed call the next may ask for what runs
                    active, expected = wanted, expected + 1
                    told_at.append(_took_over_at(results))
    finally:
        burner.kill()
        burner.wait()
    swapped = sum(c == 0 for c, _ in codes)
    assert swapped >= 15 and all(c in (0, 1) for c, _ in codes), [(k, r) for k, (c, r) in enumerate(codes) if c]
    changes = {}
    for w in range(cfg.num_jammers):
        rows = []
        for _, _, _, data in iter_messages(bag, [topics.jammer_topic(w, topics.DECISION)]):
            d = codecs.msg_to_decision(deserialize_message(data, DecisionRecord))
            rows.append((d.episode, d.step, d.policy_version))
        rows.sort()
        changes[w] = [(e, t) for (e, t, v), (_, _, before) in zip(rows[1:], rows) if v != before]
    told = "\n".join(f"swap {k}: exit {c}, {r}" for k, (c, r) in enumerate(codes))  # a string: pytest shows it all
    assert changes[0] == changes[1], f"{changes}\n{told}"  # every switch at one step for both agents
    assert len(changes[0]) == expected, f"{changes}\n{told}"
    # each success names the step it happened at, counted within its episode (it once said step 562 of 400)
    assert told_at == changes[0], f"{changes}\n{told}"


def test_agents_that_stop_answering_after_the_commit_are_no_swap_and_say_why():
    """The fourth walkthrough: a swap committed just before `jam up`'s last episode ended (it then
    stops the agents) waited out its timeout and blamed the agents: 'committed at ..., but not seen
    taking over within 10 s'. The agents did not refuse: they are gone, and the message says so."""
    from types import SimpleNamespace

    from jam_training.live.swap import _until_taken_over

    answers = {"/jammer_0/agent": SimpleNamespace(policy_version="old", run_id=1, episode=5, step=399),
               "/jammer_1/agent": None}  # the second has stopped: its STATUS goes unanswered
    results = _until_taken_over(lambda t, **fields: answers[t], list(answers), "new", "episode 6 step 24", 10.0)
    assert all(not r["success"] for r in results.values())
    assert all(r["reason"] == "committed at episode 6 step 24, but /jammer_1/agent stopped answering before taking "
               "over (has the system stopped? a stopped agent keeps no swap)" for r in results.values()), results


def test_a_swap_whose_policy_path_parameter_does_not_say_the_new_file_is_no_success(policies):
    """After the policy took over, jam swap reads every agent's policy_path back (AsyncParameterClient,
    what `ros2 param get` shows): jam up restarts a dead agent with that file, so an agent whose
    parameter still names the old one is reported, and the swap fails. The agent here is a node in
    the test process that takes every request and never updates its parameter."""
    import rclpy
    from rclpy.parameter import Parameter

    from jam_interfaces.srv import Reload
    from jam_training.live.swap import swap_policy

    def take_everything(request, response):
        response.success, response.policy_version = True, "v2"
        response.message = "ok" if request.action != Reload.Request.COMMIT else "takes over at episode 0 step 30"
        response.run_id, response.episode, response.step = 7, 0, 5
        return response

    _, b = policies
    probe = Probe(ros_env())
    fake = rclpy.create_node("agent", namespace="/jammer_1", context=probe.ctx)
    fake.declare_parameter("policy_path", "old.safetensors")
    fake.create_service(Reload, "/jammer_1/reload", take_everything)
    probe.executor.add_node(fake)
    try:
        results = swap_policy(str(b), agents=["jammer_1"], timeout=10.0)
        assert results == {"/jammer_1/agent": {"success": False, "reason": "took over at episode 0 step 30 with every "
                           "agent, but its policy_path parameter reads 'old.safetensors', not the new file (an agent "
                           "jam up restarts would load that)"}}, results
        fake.set_parameters([Parameter("policy_path", value=str(b.resolve()))])
        assert swap_policy(str(b), agents=["jammer_1"], timeout=10.0)["/jammer_1/agent"]["success"]
    finally:
        probe.executor.remove_node(fake)
        fake.destroy_node()
        probe.close()
