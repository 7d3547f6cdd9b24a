"""The agent as a lifecycle node: the standard lifecycle services, autostart, and transitions
driven from outside (as `jam up` does)."""
from __future__ import annotations

import time

import pytest

from livesystem import Probe
from rosutil import executable, policy_of_another_version, processes, ros_env, start, stop, wait_for

pytestmark = pytest.mark.ros


def _call(probe: Probe, srv_type, name: str, request, timeout=20.0):
    client = probe.node.create_client(srv_type, name)
    wait_for(client.service_is_ready, timeout, what=f"service {name}")
    future = client.call_async(request)
    wait_for(future.done, timeout, what=f"answer of {name}")
    return future.result()


def _state(probe, ns):
    from lifecycle_msgs.srv import GetState

    return _call(probe, GetState, f"{ns}/agent/get_state", GetState.Request()).current_state.label


def _go(probe, ns: str, *steps) -> None:
    """Each (transition id, state label it leads to) through the agent's change_state, checked by get_state."""
    from lifecycle_msgs.srv import ChangeState

    for transition, label in steps:
        req = ChangeState.Request()
        req.transition.id = transition
        assert _call(probe, ChangeState, f"{ns}/agent/change_state", req).success
        assert _state(probe, ns) == label


def test_agent_started_by_hand_configures_and_activates_itself_and_refuses_what_active_does_not_offer(tmp_path):
    """A transition its state does not offer (configure by id, as a second jam up on the domain
    sends to a running agent; cleanup by label) is answered success=false: rclpy's own handler
    raises there, which ended the agent's spin."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    log = tmp_path / "agent.log"
    env = ros_env()
    with processes() as procs:
        agent = start([executable("jam_agent", "agent"), "--ros-args", "-r", "__ns:=/jammer_0"], env, log)
        procs.append(agent)
        probe = Probe(env)
        try:
            assert _state(probe, "/jammer_0") == "active", log.read_text()
            wait_for(lambda: probe.node.count_subscribers("/jammer_0/bearings") > 0, 20, what="bearings subscription")
            for transition in (Transition(id=Transition.TRANSITION_CONFIGURE), Transition(label="cleanup")):
                answer = _call(probe, ChangeState, "/jammer_0/agent/change_state", ChangeState.Request(transition=transition))
                assert not answer.success
            assert _state(probe, "/jammer_0") == "active" and agent.poll() is None, log.read_text()
            assert "change_state refused: transition 1 is not available in state 'active'" in log.read_text()
        finally:
            probe.close()


@pytest.mark.parametrize("active", [True, False], ids=["from-active", "from-unconfigured"])
def test_a_shutdown_transition_finalizes_the_agent_and_its_process_exits(tmp_path, active):
    """`ros2 lifecycle set /jammer_0/agent shutdown`: the answer is success, the counters are written
    (from active: after unsubscribing), and the process exits with status 0 instead of spinning on
    as a finalized node that can do nothing more."""
    import json

    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    log, stats = tmp_path / "agent.log", tmp_path / "stats.json"
    env = ros_env()
    with processes() as procs:
        agent = start([executable("jam_agent", "agent"), "--ros-args", "-r", "__ns:=/jammer_0", "-p",
                       f"autostart:={str(active).lower()}", "-p", f"stats_path:={stats}"], env, log)
        procs.append(agent)
        probe = Probe(env)
        try:
            assert _state(probe, "/jammer_0") == ("active" if active else "unconfigured"), log.read_text()
            answer = _call(probe, ChangeState, "/jammer_0/agent/change_state",  # by label, as ros2 lifecycle set
                           ChangeState.Request(transition=Transition(label="shutdown")))
            assert answer.success, log.read_text()
            wait_for(lambda: agent.poll() is not None, 15, what="the agent's process to exit")
        finally:
            probe.close()
        assert agent.returncode == 0, log.read_text()
        assert "finalized: exiting" in log.read_text()
        assert stats.exists() == active  # only a configured agent has counters
        if active:
            assert json.loads(stats.read_text())["decisions"] == 0


def test_agent_without_autostart_waits_unconfigured_and_follows_the_transitions(tmp_path):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    log = tmp_path / "agent.log"
    env = ros_env()
    with processes() as procs:
        agent = start([executable("jam_agent", "agent"), "--ros-args", "-r", "__ns:=/jammer_1", "-p", "autostart:=false"],
                      env, log)
        procs.append(agent)
        probe = Probe(env)
        try:
            assert _state(probe, "/jammer_1") == "unconfigured"
            assert probe.node.count_subscribers("/jammer_1/bearings") == 0
            _go(probe, "/jammer_1", (Transition.TRANSITION_CONFIGURE, "inactive"), (Transition.TRANSITION_ACTIVATE, "active"))
            wait_for(lambda: probe.node.count_subscribers("/jammer_1/bearings") > 0, 20, what="subscribed once active")
            req = ChangeState.Request()
            req.transition.id = Transition.TRANSITION_DEACTIVATE
            assert _call(probe, ChangeState, "/jammer_1/agent/change_state", req).success
            wait_for(lambda: probe.node.count_subscribers("/jammer_1/bearings") == 0, 20, what="unsubscribed")
            time.sleep(0.2)
            assert agent.poll() is None, log.read_text()
            # a policy set while inactive, then cleanup and configure: it acts with the policy_path set
            # now (it went back to the one it was started with, while policy_path said the new one)
            from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
            from rcl_interfaces.srv import SetParameters

            from jam_agent.checkpoint import read_metadata
            other = policy_of_another_version(tmp_path / "other.safetensors")
            set_policy = SetParameters.Request(parameters=[Parameter(name="policy_path", value=ParameterValue(
                type=ParameterType.PARAMETER_STRING, string_value=str(other)))])
            assert _call(probe, SetParameters, "/jammer_1/agent/set_parameters", set_policy).results[0].successful
            _go(probe, "/jammer_1", (Transition.TRANSITION_CLEANUP, "unconfigured"),
                (Transition.TRANSITION_CONFIGURE, "inactive"))
            configured = [line for line in log.read_text().splitlines() if "jammer_1 configured" in line]
            assert len(configured) == 2 and configured[-1].endswith(f"policy {read_metadata(other)['version']}"), configured
        finally:
            probe.close()
        assert stop(agent) == 0, log.read_text()


def test_while_the_system_runs_every_agent_offers_the_lifecycle_services_and_is_active(tmp_path):
    """jam up's start-up: agents with autostart false, taken to active by the launcher through
    change_state; their parameters come from one params file."""
    from livesystem import live_system, start_simulator

    with live_system(tmp_path, episodes=0) as (system, env, plan):
        params = (tmp_path / "logs" / "params.yaml").read_text()
        assert "/jammer_0/agent:" in params and "autostart: false" in params
        sim = start_simulator(system, plan)
        probe = Probe(env)
        try:
            wait_for(lambda: probe.node.count_publishers("/jammer_0/beam_command") > 0, 20, what="agents publish")
            for w in range(2):
                assert _state(probe, f"/jammer_{w}") == "active"
            assert sim.poll() is None
        finally:
            probe.close()


def test_an_agent_that_cannot_configure_stops_the_start_up_at_once_naming_it(tmp_path):
    from livesystem import live_system

    bad = tmp_path / "broken.safetensors"
    bad.write_bytes(b"not a checkpoint")
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match=r"/jammer_0/agent.*(refused to configure|exited)"):
        with live_system(tmp_path, policy=str(bad)):
            pass
    assert time.monotonic() - t0 < 45  # not the 60 s start-up timeout


def test_a_transition_whose_answer_is_lost_is_seen_done_through_get_state_and_never_sent_twice():
    """jam up's start-up (activate_lifecycle_nodes) against real services that make each transition
    but never answer it (as when the answer is dropped before discovery has matched jam up's client):
    the agent is still brought up, each transition sent once (a second configure would be refused).
    A refused transition fails, naming the node, whether its answer comes or not."""
    import rclpy
    from lifecycle_msgs.msg import State, Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.task import Future

    from jam_training.live.lifecycle import activate_lifecycle_nodes

    goal = {Transition.TRANSITION_CONFIGURE: State.PRIMARY_STATE_INACTIVE,
            Transition.TRANSITION_ACTIVATE: State.PRIMARY_STATE_ACTIVE}
    state, sent = {"id": State.PRIMARY_STATE_UNCONFIGURED}, []

    async def change_unanswered(request, response):
        sent.append(request.transition.id)
        state["id"] = goal[request.transition.id]
        await Future()  # made, never answered

    def get_state(request, response):
        response.current_state = State(id=state["id"], label="whatever")
        return response

    def refuse(request, response):
        response.success = False
        return response

    async def refuse_unanswered(request, response):
        sent.append(request.transition.id)
        await Future()  # refused (the state stays), never answered

    def unconfigured(request, response):
        response.current_state = State(id=State.PRIMARY_STATE_UNCONFIGURED, label="unconfigured")
        return response

    probe = Probe(ros_env())
    nodes = [rclpy.create_node("agent", namespace=ns, context=probe.ctx) for ns in ("/silent", "/refusing", "/mute")]
    nodes[0].create_service(ChangeState, "/silent/agent/change_state", change_unanswered,
                            callback_group=ReentrantCallbackGroup())
    nodes[0].create_service(GetState, "/silent/agent/get_state", get_state)
    nodes[1].create_service(ChangeState, "/refusing/agent/change_state", refuse)
    nodes[1].create_service(GetState, "/refusing/agent/get_state", unconfigured)
    nodes[2].create_service(ChangeState, "/mute/agent/change_state", refuse_unanswered,
                            callback_group=ReentrantCallbackGroup())
    nodes[2].create_service(GetState, "/mute/agent/get_state", unconfigured)
    for node in nodes:
        probe.executor.add_node(node)
    try:
        t0 = time.monotonic()
        activate_lifecycle_nodes(["/silent/agent"], timeout=30)
        assert sent == [Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE]
        assert time.monotonic() - t0 < 20
        with pytest.raises(RuntimeError, match="/refusing/agent refused to configure"):
            activate_lifecycle_nodes(["/refusing/agent"], timeout=30)
        t0, sent[:] = time.monotonic(), []
        with pytest.raises(RuntimeError, match="/mute/agent refused to configure"):  # its answer lost: get_state
            activate_lifecycle_nodes(["/mute/agent"], timeout=30)
        assert sent == [Transition.TRANSITION_CONFIGURE] and time.monotonic() - t0 < 20
    finally:
        for node in nodes:
            probe.executor.remove_node(node)
            node.destroy_node()
        probe.close()


def test_a_second_system_on_the_same_domain_stops_at_start_up_and_leaves_the_running_one_active(tmp_path):
    """A second jam up on the domain of a running system: its lifecycle requests would reach the
    running agents too (one service name, two servers), so it stops at start-up, and the running
    system's agents stay active."""
    from jam_sim.config import load_scenario
    from livesystem import live_system
    from jam_training.live.launcher import System, on_domain, system_plan
    from jam_training.live.supervisor import StartupError

    with live_system(tmp_path / "first", episodes=0) as (first, env, _):
        cfg = load_scenario("paper_2v2")
        plan = system_plan(cfg, "paper_2v2", [], 1, 1, "", "", "lockstep", 10.0, run_dir=str(tmp_path / "second"))
        second = System(plan, tmp_path / "second" / "logs", env)
        with on_domain(env["ROS_DOMAIN_ID"]):
            try:
                with pytest.raises(StartupError, match=r"(/jammer_0/agent on ROS_DOMAIN_ID \d+ is active before this "
                                                       r"start-up configured it|2 nodes named /jammer_0/agent on "
                                                       r"ROS_DOMAIN_ID \d+): another system runs on this domain"):
                    second.start_before_simulator(cfg.num_jammers)
            finally:
                second.stop_all()
        probe = Probe(env)
        try:
            for w in range(2):
                assert _state(probe, f"/jammer_{w}") == "active"
        finally:
            probe.close()
        assert not first.dead(), [first.failure(k) for k in first.dead()]
        # A request may still reach the running agents, when the second system's own agents (quick to
        # start since they import no torch) answer before discovery has shown the first's: those refuse
        # it (AgentNode._guard_change_state) and stay active, as asserted above.


def test_a_signal_while_an_agent_configures_itself_is_a_shutdown_not_a_traceback(monkeypatch):
    """Ctrl-C during autostart's configure (seconds, with a fresh numba cache) shut the context down
    under the transition, whose publish then raised RCLError out of the constructor: a traceback. It
    is the signal's shutdown, as a spin raises it."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from jam_agent import agent_node

    configure = agent_node.AgentNode.on_configure

    def configure_then_signal(self, state):
        result = configure(self, state)
        rclpy.shutdown(context=self.context)  # what rclpy's SIGINT handler does
        return result

    monkeypatch.setattr(agent_node.AgentNode, "on_configure", configure_then_signal)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env()["ROS_DOMAIN_ID"]))
    try:
        with pytest.raises(ExternalShutdownException):
            agent_node.AgentNode(context=context, namespace="/jammer_0")
    finally:
        rclpy.try_shutdown(context=context)


def test_policy_path_follows_reloads_and_a_cancelled_commit_restores_it(tmp_path):
    """A re-configure loads policy_path, so it must say what runs: a NEXT_STEP reload sets it, a
    commit sets it to the staged file, and a cancel of that commit (jam swap's roll-back) restores
    the one before (it kept the rolled-back file, which a re-configure would then load)."""
    import rclpy

    from jam_agent.agent_node import AgentNode
    from jam_interfaces.srv import Reload

    other = str(policy_of_another_version(tmp_path / "other.safetensors"))
    third = str(policy_of_another_version(tmp_path / "third.safetensors"))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env()["ROS_DOMAIN_ID"]))
    try:
        node = AgentNode(context=context, namespace="/jammer_0")
        reload = lambda **f: node._on_reload(Reload.Request(**f), Reload.Response())  # noqa: E731
        path = lambda: node.get_parameter("policy_path").value  # noqa: E731
        assert path() == "" and reload(action=Reload.Request.NEXT_STEP, policy_path=other).success
        assert path() == other
        assert reload(action=Reload.Request.STAGE, policy_path=third).success and path() == other
        assert reload(action=Reload.Request.COMMIT, run_id=7, episode=3, step=0).success and path() == third
        assert reload(action=Reload.Request.CANCEL).success and path() == other
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_an_empty_policy_path_set_at_run_time_goes_back_to_the_shipped_default(tmp_path):
    """'' means the shipped default at start-up; set while the agent runs it was refused ('must not be
    empty'), so the way back to the default was to find and name its file."""
    import rclpy
    from rclpy.parameter import Parameter

    from jam_agent.agent_node import AgentNode
    from jam_agent.checkpoint import read_metadata
    from jam_agent.policies import default_policy_path

    shipped = read_metadata(default_policy_path())["version"]
    other = policy_of_another_version(tmp_path / "other.safetensors")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env()["ROS_DOMAIN_ID"]))
    try:
        node = AgentNode(context=context, namespace="/jammer_0")
        assert node.core.version == shipped
        assert node.set_parameters([Parameter("policy_path", value=str(other))])[0].successful
        assert node.core.pending is not None  # takes over at the next step
        node.core.decide(_observation())
        assert node.core.version != shipped
        assert node.set_parameters([Parameter("policy_path", value="")])[0].successful
        node.core.decide(_observation(step=1))
        assert node.core.version == shipped
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def _observation(step: int = 0):
    import numpy as np

    from jam_contract.records import Observation
    return Observation(0, step, step, 0.0, np.array([0.3, -0.2]), 0.1, 5)
