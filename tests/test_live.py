"""The live system with real nodes in separate processes: decentralization and hot swap."""
import json
import time

import pytest

from livesystem import Probe, live_system, start_simulator
from rosutil import wait_for

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_no_agent_listens_to_another_agent_or_the_world(tmp_path):
    with live_system(tmp_path, episodes=0) as (system, env, plan):
        sim = start_simulator(system, plan)
        probe = Probe(env)
        try:
            for w in (0, 1):
                probe.wait_for_node("agent", f"/jammer_{w}")
            wait_for(lambda: probe.node.count_subscribers("/jammer_1/bearings") > 0, 20, what="agent 1 subscribed")
            time.sleep(1.0)  # the system is stepping now
            assert sim.poll() is None
            for w in (0, 1):
                ns = f"/jammer_{w}"
                subs = [t for t, _ in probe.node.get_subscriber_names_and_types_by_node("agent", ns)]
                pubs = [t for t, _ in probe.node.get_publisher_names_and_types_by_node("agent", ns)]
                assert f"{ns}/bearings" in subs
                for t in subs + pubs:
                    assert not t.startswith("/world/"), t
                    assert not (t.startswith("/jammer_") and not t.startswith(ns + "/")), t
                # beyond its own namespace an agent only has the standard ROS plumbing
                assert {t for t in subs + pubs if not t.startswith(ns + "/")} <= {"/parameter_events", "/rosout"}
        finally:
            probe.close()


def _set_policy(probe, agent: str, path: str):
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = probe.node.create_client(SetParameters, f"{agent}/set_parameters")
    assert client.wait_for_service(timeout_sec=10)
    req = SetParameters.Request()
    req.parameters = [Parameter(name="policy_path", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                                         string_value=str(path)))]
    fut = client.call_async(req)
    wait_for(fut.done, 10, what="set_parameters answer")
    del rclpy
    return fut.result().results[0]


def test_hot_swap_mid_episode(tmp_path):
    from jam_agent.checkpoint import save_policy
    from jam_agent.team import make_actor
    from jam_interfaces.msg import DecisionRecord
    from jam_interfaces.srv import Reload
    from jam_sim.config import load_scenario

    cfg = load_scenario("paper_2v2")
    good = tmp_path / "good.safetensors"
    version = save_policy(good, make_actor(cfg, 42), cfg, training_episodes=1)
    wrong = tmp_path / "wrong.safetensors"
    save_policy(wrong, make_actor(load_scenario("paper_2v3"), 1), load_scenario("paper_2v3"))
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(good.read_bytes()[:200])

    steps = 2500
    with live_system(tmp_path, overrides=[f"world.episode_steps={steps}"], episodes=1) as (system, env, plan):
        probe = Probe(env)
        try:
            records = {w: probe.collect(DecisionRecord, f"/jammer_{w}/decision") for w in (0, 1)}
            for w in (0, 1):
                probe.wait_for_node("agent", f"/jammer_{w}")
            wait_for(lambda: all(probe.node.count_publishers(f"/jammer_{w}/decision") for w in (0, 1)), 20,
                     what="decision publishers")
            time.sleep(0.5)
            sim = start_simulator(system, plan)
            wait_for(lambda: len(records[0]) > 200, 30, what="the episode to run")
            # a refused checkpoint leaves the running policy in place
            bad = _set_policy(probe, "/jammer_0/agent", wrong)
            assert not bad.successful and "adversaries" in bad.reason
            bad = _set_policy(probe, "/jammer_0/agent", corrupt)
            assert not bad.successful and "safetensors" in bad.reason
            ok = _set_policy(probe, "/jammer_0/agent", good)
            assert ok.successful, ok.reason
            # the reload service does the same for jammer 1
            client = probe.node.create_client(Reload, "/jammer_1/reload")
            assert client.wait_for_service(timeout_sec=10)
            fut = client.call_async(Reload.Request(policy_path=str(good)))
            wait_for(fut.done, 10, what="reload answer")
            assert fut.result().success and fut.result().policy_version == version
            n_at_swap = len(records[0])
            assert n_at_swap < steps - 100, "the swap must happen mid-episode"
            sim.wait(60)
            assert sim.returncode == 0
            wait_for(lambda: all(len(records[w]) == steps for w in (0, 1)), 10, what="every decision record")
        finally:
            probe.close()
    summary = json.loads((tmp_path / "simulator.json").read_text())
    assert summary["missed_commands"] == [0, 0] and summary["steps"] == steps
    for w in (0, 1):
        recs = records[w]
        assert [r.step for r in recs] == list(range(steps))
        versions = [r.policy_version for r in recs]
        first_new = versions.index(version)
        assert versions[0] != version and set(versions[:first_new]) == {versions[0]}
        assert set(versions[first_new:]) == {version}  # atomic: one switch, from one step on
        assert 0 < first_new < steps
    stats = json.loads((tmp_path / "agent_0.json").read_text())
    assert stats["swaps"] == 1 and stats["policy_version"] == version


@pytest.mark.slow
@pytest.mark.alone  # what is in flight settles in 0.3 s, then nothing may come
def test_simulator_pause_holds_the_run_before_the_next_step_and_resume_goes_on(tmp_path):
    """~/pause true (what jam up does while it restarts a dead recorder): no step is published
    until ~/pause false; then the run goes on from the step it held, none skipped, no miss counted."""
    from jam_interfaces.msg import GroundTruth
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import SetBool

    from jam_contract import topics
    from jam_sim.config import load_scenario

    with live_system(tmp_path, episodes=0) as (system, env, plan):
        probe = Probe(env)
        try:
            clocks = probe.collect(Clock, "/clock")
            truths = probe.collect(GroundTruth, topics.GROUND_TRUTH)  # lockstep data: depth 1000, lossless
            client = probe.node.create_client(SetBool, "/simulator/pause")
            start_simulator(system, plan)
            wait_for(lambda: len(clocks) > 200, 60, what="the run under way")

            def call(paused: bool):
                future = client.call_async(SetBool.Request(data=paused))
                wait_for(future.done, 10, what="the pause service")
                return future.result()
            wait_for(client.service_is_ready, 10, what="the pause service")
            assert call(True).message == "paused"
            time.sleep(0.3)  # what was on its way arrives
            held = len(clocks)
            time.sleep(1.5)  # longer than the command timeout: a held run must not count misses
            assert len(clocks) == held
            assert call(False).message == "running"
            wait_for(lambda: len(clocks) > held + 100, 30, what="the run going on")
        finally:
            probe.close()
    # nothing skipped, across the pause: every step's ground truth, in one run of consecutive steps (the
    # /clock topic, depth 100, can drop samples for a subscriber that falls behind: not the contract)
    per_episode = load_scenario("paper_2v2").world.episode_steps
    steps = sorted({m.episode * per_episode + m.step for m in truths})
    assert steps == list(range(steps[0], steps[-1] + 1))
    summary = json.loads((tmp_path / "simulator.json").read_text())
    assert summary["missed_commands"] == [0, 0], summary
