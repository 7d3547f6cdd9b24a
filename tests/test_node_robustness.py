"""Robustness of the real nodes (separate processes): bad input, bad start-up configuration,
realtime mode that never blocks, lockstep with an agent missing."""
from __future__ import annotations

import contextlib
import json
import math
import signal
import time
from pathlib import Path

import pytest

from livesystem import Probe
from rosutil import executable, processes, ros_env, start, stop, wait_for

pytestmark = pytest.mark.ros


def _log(path: Path) -> str:
    return path.read_text(errors="replace") if path.exists() else "<no log>"


def _agent_cmd(ns: str, *params: str) -> list[str]:
    cmd = [executable("jam_agent", "agent"), "--ros-args", "-r", f"__ns:={ns}"]
    for prm in params:
        cmd += ["-p", prm]
    return cmd


def _sim_cmd(*params: str) -> list[str]:
    cmd = [executable("jam_sim", "simulator"), "--ros-args"]
    for prm in params:
        cmd += ["-p", prm]
    return cmd


def _wait_agents_up(probe: Probe, namespaces, timeout=30.0):
    """Each agent subscribed to its bearings and publishing its beam commands (as the probe sees it)."""
    for ns in namespaces:
        wait_for(lambda ns=ns: probe.node.count_subscribers(f"{ns}/bearings") > 0, timeout,
                 what=f"{ns} agent subscribed")
        wait_for(lambda ns=ns: probe.node.count_publishers(f"{ns}/beam_command") > 0, timeout,
                 what=f"{ns} agent publisher")


# -- 1. the agent drops bad input and keeps going --------------------------------------------------
def _bearings(episode: int, step: int, bearings, beam_angle: float = 0.1):
    from jam_interfaces.msg import Bearings

    from jam_contract import codecs

    m = Bearings()
    m.header.stamp = codecs.ns_to_stamp(step * 100_000_000)
    m.header.frame_id = "jammer_0/body"
    m.episode, m.step = episode, step
    m.beam_angle = float(beam_angle)
    m.bearings = [float(b) for b in bearings]
    m.noise_std = 0.05
    return m


@pytest.mark.slow
def test_agent_drops_bad_input_and_stays_alive(tmp_path):
    pytest.importorskip("rclpy")
    from jam_interfaces.msg import Bearings, BeamCommand

    from jam_contract import topics

    env = ros_env()
    stats_path = tmp_path / "a.json"
    log = tmp_path / "agent.log"
    nan, inf = float("nan"), float("inf")
    sequence = [  # (message, answered?)
        (_bearings(0, 0, [0.3, -0.2]), True),
        (_bearings(0, 1, [0.3, -0.2, 0.5]), False),  # 3 bearings, the scenario has 2 adversaries
        (_bearings(0, 1, [nan, -0.2]), True),  # missing bearing: the filter predicts only
        (_bearings(0, 2, [0.3, -0.2], beam_angle=inf), False),  # non-finite beam angle
        (_bearings(0, 2, [1e300, 0.2]), False),  # not a wrapped angle (it made the filter divide by zero)
        (_bearings(0, 2, [0.3, -0.2]), True),
        (_bearings(0, 2, [0.3, -0.2]), False),  # duplicate: stale
        (_bearings(0, 1, [0.3, -0.2]), False),  # out of order
        (_bearings(0, 3, [0.31, -0.21]), True),
        (_bearings(1, 0, [0.1, 0.4]), True),  # a new episode starts again at step 0
    ]
    expected = [(m.episode, m.step) for m, ok in sequence if ok]
    with processes() as procs:
        agent = start(_agent_cmd("/jammer_0", f"stats_path:={stats_path}"), env, log)
        procs.append(agent)
        probe = Probe(env)
        try:
            commands = probe.collect(BeamCommand, "/jammer_0/beam_command")
            pub = probe.node.create_publisher(Bearings, "/jammer_0/bearings", topics.qos("bearings"))
            # intruders: a second bearings publisher, and a command publisher that is not the agent
            probe.node.create_publisher(Bearings, "/jammer_0/bearings", topics.qos("bearings"))
            probe.node.create_publisher(BeamCommand, "/jammer_0/beam_command", topics.qos("beam_command"))
            _wait_agents_up(probe, ["/jammer_0"])
            wait_for(lambda: pub.get_subscription_count() > 0, 20, what="agent matched with the probe's publisher")
            time.sleep(0.5)  # the reverse direction (agent publisher -> probe subscription) settles
            assert agent.poll() is None, _log(log)
            for msg, _ in sequence:
                pub.publish(msg)
                time.sleep(0.05)
            wait_for(lambda: len(commands) >= len(expected), 20, what=f"{len(expected)} beam commands")
            time.sleep(1.0)  # nothing else may follow
            assert agent.poll() is None, "the agent died on bad input:\n" + _log(log)
            got = [(c.episode, c.step) for c in commands]
            assert got == expected, _log(log)
            for c in commands:
                assert math.isfinite(c.delta) and math.isfinite(c.beam_angle), c
                assert abs(c.beam_angle) <= math.pi / 2 + 1e-9, c
                assert c.header.frame_id == "jammer_0/body"
        finally:
            probe.close()
        rc = stop(agent)
    assert rc == 0, _log(log)
    assert stats_path.exists(), "the agent wrote no stats on SIGINT:\n" + _log(log)
    stats = json.loads(stats_path.read_text())
    rejected = stats["rejected"]
    # each bad message counted once, under its reason (the sequence above, delivered reliably)
    assert rejected == {"malformed bearings": 3, "stale or out-of-order step": 2}, stats
    assert stats["missing_bearings"] == 1, stats
    assert stats["decisions"] == len(commands) == len(expected), stats
    assert stats["agent"] == "jammer_0"
    assert stats["foreign_publishers"] == 2, stats  # one more on bearings, one on beam_command
    assert "counted: foreign_publishers" in _log(log)


# -- 2. bad start-up configuration ---------------------------------------------------------------
@pytest.mark.parametrize("param, message", [
    ("scenario:=no_such_preset", "presets: paper_2v2"),
    ("policy_path:=/nonexistent.safetensors", "no such checkpoint"),
    ("polcy_path:=/x.safetensors", "unknown parameter(s) 'polcy_path' (did you mean policy_path?)"),
])
def test_agent_refuses_bad_config(tmp_path, param, message):
    log = tmp_path / "agent.log"
    with processes() as procs:
        agent = start(_agent_cmd("/jammer_0", param), ros_env(), log)
        procs.append(agent)
        rc = agent.wait(30)
    text = _log(log)
    assert rc == 2, text
    assert message in text, text
    assert "Traceback" not in text, text


@pytest.mark.parametrize("param, messages", [
    ("mode:=sideways", ["sideways", "lockstep or realtime"]),
    # rclpy types -p 0 as an integer, which a double parameter refuses: the message says what to write
    ("wait_for_agents:=0", ["wait_for_agents", "a floating-point parameter: write e.g. 1.0, not 1"]),
    ("marker_evry:=5", ["unknown parameter(s) 'marker_evry' (did you mean marker_every?)", "simulator takes: "]),
    ("rate:=0.0", ["parameter 'rate'", "out of range"]),  # a float: no hint about writing one
])
def test_simulator_refuses_a_bad_or_unknown_parameter_naming_it(tmp_path, param, messages):
    log = tmp_path / "sim.log"
    t0 = time.monotonic()
    with processes() as procs:
        sim = start(_sim_cmd(param), ros_env(), log)
        procs.append(sim)
        rc = sim.wait(30)
    text = _log(log)
    assert rc == 2, text
    assert all(m in text for m in messages), text
    assert ("write e.g. 1.0" in text) == (param == "wait_for_agents:=0"), text
    assert time.monotonic() - t0 < 15, "the bad parameter must be refused at once"


# -- 3. realtime never blocks --------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.alone
def test_simulator_realtime_without_agents_never_blocks(tmp_path):
    pytest.importorskip("rclpy")
    # no agents at all: the simulator steps at its rate and counts every command as missed
    summary_path, log = tmp_path / "s.json", tmp_path / "sim.log"
    with processes() as procs:
        t0 = time.monotonic()
        sim = start(_sim_cmd("mode:=realtime", "rate:=100.0", "episodes:=1", 'overrides:=["world.episode_steps=60"]',
                             f"summary_path:={summary_path}"), ros_env(), log)
        procs.append(sim)
        rc = sim.wait(20)
        elapsed = time.monotonic() - t0
    assert rc == 0, _log(log)
    assert elapsed < 10, f"realtime run without agents took {elapsed:.1f} s"
    s = json.loads(summary_path.read_text())
    assert s["mode"] == "realtime" and s["steps"] == 60 and not s["aborted"], s
    assert s["wall_s"] < 3.0, s  # 60 ticks at 100 Hz: about 0.6 s
    assert s["missed_commands"] == [60, 60], s
    started, ended = s["stepping_monotonic_s"]  # on this process's clock too (jam bench ros's CPU window)
    assert t0 < started < ended < time.monotonic() and ended - started == pytest.approx(s["wall_s"]), s


@pytest.mark.slow
@pytest.mark.alone
def test_simulator_realtime_with_agents_keeps_rate(tmp_path):
    """Two agents up before the simulator: few missed commands, the rate still holds.

    wait_for_agents is passed explicitly: a realtime run may wait for discovery *before* its first
    tick (that is not blocking the stepping). Without such a wait every observation published
    before the simulator's publishers are matched is lost (on a loaded machine ~1 s of ticks).
    """
    pytest.importorskip("rclpy")
    env = ros_env()
    summary_path, log = tmp_path / "s.json", tmp_path / "sim.log"
    with processes() as procs:
        agents = [start(_agent_cmd(f"/jammer_{w}", f"stats_path:={tmp_path}/agent_{w}.json"), env,
                        tmp_path / f"agent_{w}.log") for w in (0, 1)]
        procs += agents
        probe = Probe(env)
        try:
            _wait_agents_up(probe, ["/jammer_0", "/jammer_1"])
        finally:
            probe.close()
        time.sleep(0.5)
        sim = start(_sim_cmd("mode:=realtime", "rate:=50.0", "episodes:=1", 'overrides:=["world.episode_steps=100"]',
                             "wait_for_agents:=10.0", f"summary_path:={summary_path}"), env, log)
        procs.append(sim)
        rc = sim.wait(30)
        for w, p in enumerate(agents):
            assert p.poll() is None, _log(tmp_path / f"agent_{w}.log")
            assert stop(p) == 0, _log(tmp_path / f"agent_{w}.log")
    assert rc == 0, _log(log)
    s = json.loads(summary_path.read_text())
    stats = [json.loads((tmp_path / f"agent_{w}.json").read_text()) for w in (0, 1)]
    assert s["steps"] == 100 and not s["aborted"], s
    assert s["rejected_commands"].get("non-finite delta", 0) == 0, s
    assert all(m < 20 for m in s["missed_commands"]), (
        f"missed commands {s['missed_commands']}; agent decisions {[a['decisions'] for a in stats]}, "
        f"agent rejections {[a['rejected'] for a in stats]}")
    assert 1.5 <= s["wall_s"] <= 4.0, s


# -- 4. lockstep with an agent missing -----------------------------------------------------------
@pytest.mark.slow
@pytest.mark.alone  # a 0.05 s command timeout: the other agent's answers must not be late
def test_simulator_lockstep_with_one_agent_missing(tmp_path):
    pytest.importorskip("rclpy")
    from jam_interfaces.msg import BeamCommand, BeamState

    env = ros_env()
    summary_path, log = tmp_path / "s.json", tmp_path / "sim.log"
    steps = 30
    with processes() as procs:
        agent = start(_agent_cmd("/jammer_0"), env, tmp_path / "agent_0.log")
        procs.append(agent)
        probe = Probe(env)
        try:
            beam1 = probe.collect(BeamState, "/jammer_1/beam_state")
            commands0 = probe.collect(BeamCommand, "/jammer_0/beam_command")
            _wait_agents_up(probe, ["/jammer_0"])
            # wait_for_agents: jammer 1 never appears, so the simulator waits all of it before starting.
            # 2 s is not always enough for the simulator to discover agent 0 on the loaded machine (DDS
            # re-announces every ~3 s when the initial burst is missed); then steps 0.. are lost.
            sim = start(_sim_cmd("command_timeout:=0.05", "wait_for_agents:=5.0", "episodes:=1",
                                 f'overrides:=["world.episode_steps={steps}"]', f"summary_path:={summary_path}"),
                        env, log)
            procs.append(sim)
            rc = sim.wait(30)
            with contextlib.suppress(AssertionError):
                wait_for(lambda: len(commands0) >= steps, 5, what="every command of jammer 0")
        finally:
            probe.close()
        assert agent.poll() is None, _log(tmp_path / "agent_0.log")
    assert rc == 0, _log(log)
    s = json.loads(summary_path.read_text())
    assert s["mode"] == "lockstep" and s["steps"] == steps and not s["aborted"], s
    # jammer 0 answered every step ...
    assert [(c.episode, c.step) for c in commands0] == [(0, t) for t in range(steps)], _log(log)
    missed0, missed1 = s["missed_commands"]
    assert missed1 == steps, s  # ... jammer 1 never did: each step's miss is counted
    # With the 50 ms timeout on a loaded 2-core machine an answer of jammer 0 occasionally arrives
    # after the timeout (counted as missed, then rejected as stale when it lands); the expected
    # result is [0, steps], a few late answers are tolerated, a lost one is not.
    assert missed0 == s["rejected_commands"].get("stale", 0) and missed0 <= 3, s
    # jammer 1's beam holds: the same angle at every step, its misses counted one by one
    assert beam1, "no beam state of jammer 1 received"
    assert len({round(b.beam_angle, 12) for b in beam1}) == 1, [b.beam_angle for b in beam1]
    assert [b.missed_commands for b in beam1] == [b.step for b in beam1]


# -- a second simulator on the domain ------------------------------------------------------------
def test_a_second_simulator_on_the_domain_refuses_to_start_naming_the_first(tmp_path):
    env = ros_env()
    with processes() as procs:
        first = start(_sim_cmd("mode:=realtime", "rate:=50.0", "episodes:=0", "wait_for_agents:=0.0"), env,
                      tmp_path / "first.log")
        procs.append(first)
        time.sleep(2.0)  # the first one runs its episodes
        second = start(_sim_cmd("wait_for_agents:=20.0"), env, tmp_path / "second.log")
        procs.append(second)
        t0 = time.monotonic()
        rc = second.wait(25)
        text = _log(tmp_path / "second.log")
        assert rc == 2 and time.monotonic() - t0 < 15, text
        assert "another publisher of /world/episode" in text and "/simulator" in text, text
        assert first.poll() is None, _log(tmp_path / "first.log")  # the first one goes on


def _node_with_timer(callback):
    """A node of its own context, spun by the system's executor, whose one timer runs ``callback``."""
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import String

    from jam_contract.executors import make_executor

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("spin_probe", context=context)
    publisher = node.create_publisher(String, "spin_probe", 10)
    node.create_timer(0.01, lambda: callback(context, publisher))
    executor = make_executor(context=context)
    executor.add_node(node)
    return context, node, executor


@pytest.mark.parametrize("kind", ["events", "single"])
def test_a_callback_that_meets_the_shutdown_ends_the_spin_as_a_signal_does(kind, monkeypatch):
    """rclpy shuts the context down from its signal thread, so a publish() under way fails with
    RCLError; spin must report that as the shutdown (the nodes then write their summaries), not as
    a crash - a SIGINT that landed mid-step once cost `jam up` the simulator's summary."""
    from std_msgs.msg import String
    from rclpy.executors import ExternalShutdownException

    from jam_contract.executors import spin

    monkeypatch.setenv("JAM_EXECUTOR", kind)

    def shut_down_then_publish(context, publisher):
        context.shutdown()  # what the signal thread does, at the worst moment
        publisher.publish(String(data="late"))

    context, node, executor = _node_with_timer(shut_down_then_publish)
    try:
        with pytest.raises(ExternalShutdownException) as caught:
            spin(executor)
        assert "context is invalid" in str(caught.value.__cause__)
    finally:
        executor.shutdown()
        node.destroy_node()


@pytest.mark.parametrize("kind", ["events", "single"])
def test_a_node_callback_that_meets_the_shutdown_ends_quietly_and_the_spin_stops(kind, monkeypatch):
    """The nodes' publishing callbacks (quiet_at_shutdown): the publish that fails under the signal's
    shutdown ends the callback without an exception, so the EventsExecutor logs no FATAL traceback
    on an ordinary Ctrl-C (the simulator's log had one), and spin() still stops as from the signal;
    an error while the context is up still raises."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from std_msgs.msg import String

    from jam_contract.executors import make_executor, quiet_at_shutdown, spin

    monkeypatch.setenv("JAM_EXECUTOR", kind)

    class Probe(Node):
        @quiet_at_shutdown
        def tick(self, shut_down: bool):
            if shut_down:
                self.context.shutdown()  # what the signal thread does, at the worst moment
            self.publisher.publish(String(data="late"))
            raise RuntimeError("a real bug in a callback")

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Probe("quiet_probe", context=context)
    node.publisher = node.create_publisher(String, "quiet_probe", 10)
    with pytest.raises(RuntimeError, match="a real bug"):
        node.tick(False)
    node.create_timer(0.01, lambda: node.tick(True))
    executor = make_executor(context=context)
    executor.add_node(node)
    try:
        with pytest.raises(ExternalShutdownException) as caught:
            spin(executor)
        assert caught.value.__cause__ is None  # the callback returned: nothing reached the executor
    finally:
        executor.shutdown()
        node.destroy_node()


def test_a_callback_error_while_the_context_is_up_still_propagates():
    from jam_contract.executors import spin

    def fail(context, publisher):
        raise RuntimeError("a real bug in a callback")

    context, node, executor = _node_with_timer(fail)
    try:
        with pytest.raises(RuntimeError, match="a real bug"):
            spin(executor)
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


_SIGINT_MID_CALLBACK = """
import os, signal, sys
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from jam_contract.executors import init_node_process, make_executor, spin

init_node_process(sys.argv)
node = Node("sigint_probe")
finished = []

def step():
    os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C, arriving while a callback runs
    total = 0
    for k in range(200_000):  # Python bytecode, where a KeyboardInterrupt would be raised
        total += k
    finished.append(total)

node.create_timer(0.01, step)
executor = make_executor()
executor.add_node(node)
try:
    spin(executor)
    print("spin returned")
except ExternalShutdownException:
    print("shutdown after", len(finished), "whole callback(s)")
"""


@pytest.mark.parametrize("kind", ["events", "single"])
def test_ctrl_c_ends_a_node_between_callbacks_never_inside_one(kind, tmp_path):
    """With the nodes' init, SIGINT does what SIGTERM does (rclpy shuts the context down; the spin
    ends after the callback under way) instead of raising KeyboardInterrupt inside it."""
    import subprocess
    import sys

    env = ros_env() | {"JAM_EXECUTOR": kind}
    script = tmp_path / "sigint_probe.py"
    script.write_text(_SIGINT_MID_CALLBACK)
    done = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "shutdown after 1 whole callback(s)", (done.stdout, done.stderr[-2000:])


@pytest.mark.parametrize("node", ["simulator", "agent"])
def test_a_node_whose_spin_fails_still_writes_what_it_did(node, tmp_path, monkeypatch):
    """Whatever ends the spin (here an error no handler expects), the simulator's summary and the
    agent's counters are written before the error propagates: jam up's summary is built from them."""
    import rclpy

    from jam_agent import agent_node
    from jam_sim import simulator_node

    module, param = (simulator_node, "summary_path") if node == "simulator" else (agent_node, "stats_path")
    out = tmp_path / f"{node}.json"

    def failing_spin(executor, until=None):
        raise RuntimeError("an error no handler expects")

    monkeypatch.setattr(module, "spin", failing_spin)
    monkeypatch.setenv("ROS_DOMAIN_ID", ros_env()["ROS_DOMAIN_ID"])
    sigint = signal.getsignal(signal.SIGINT)  # a node's main sets it for its own process
    try:
        with pytest.raises(RuntimeError, match="no handler expects"):
            module.main(["prog", "--ros-args", "-p", f"{param}:={out}", "-r", "__ns:=/jammer_0"])
    finally:
        rclpy.try_shutdown()
        signal.signal(signal.SIGINT, sigint)
    written = json.loads(out.read_text())
    assert written["aborted"] is True if node == "simulator" else written["decisions"] == 0

