"""`jam up` supervises its nodes (issue 10): a killed agent or recorder is restarted and the run
goes on; a failing simulator, or a start-up that cannot work, ends `jam up` non-zero with the cause
named at once, never a traceback; every exit path prints the summary."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from rosutil import executable, ros_env, wait_for

EPISODE_STEPS = 1000  # about 3 s an episode here: the kills land mid-run
SMALL = ["--set", f"world.episode_steps={EPISODE_STEPS}"]


def _jam_up(args: list[str], env: dict) -> subprocess.Popen:
    return subprocess.Popen([executable("jam_training", "jam"), "up", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True, text=True)


def _finish(p: subprocess.Popen, timeout: float) -> tuple[str, str]:
    try:
        return p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()


def _pid(pattern: str) -> int:
    """The one process whose command line matches ``pattern`` (a node of this run)."""
    pids = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout.split()
    assert len(pids) == 1, (pattern, pids)
    return int(pids[0])


def _episodes_done(log: Path) -> int:
    try:
        return log.read_text(errors="replace").count(" done: leader ")
    except OSError:
        return 0


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.alone  # how far the run goes on before the recorder's death holds it depends on the load
def test_jam_up_survives_kill_9_of_an_agent_and_of_the_recorder(tmp_path):
    from jam_bag import bag_info, recover
    from jam_contract import topics

    run, bag = tmp_path / "run", tmp_path / "bag"
    params = run / "logs" / "params.yaml"
    sim_log = run / "logs" / "root.simulator.log"
    p = _jam_up(["--episodes", "6", *SMALL, "--record", str(bag), "--log-dir", str(run), "--json"], ros_env())
    try:
        wait_for(lambda: _episodes_done(sim_log) >= 1, 90, interval=0.1, what="episode 0 done")
        os.kill(_pid(f"__ns:=/jammer_0 --params-file {params}$"), signal.SIGKILL)
        # the agent comes back (autostart) and the run goes on; then the recorder goes
        wait_for(lambda: _episodes_done(sim_log) >= 2, 90, interval=0.1, what="episode 1 done")
        time.sleep(1.5)  # more than a flush interval: what was recorded so far is on disk
        recorded_before_kill = bag_info(bag)["message_count"]
        os.kill(_pid(f"__node:=recorder --params-file {params}$"), signal.SIGKILL)
        killed_at_ns = time.time_ns()
        out, err = _finish(p, 150)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 0, err
    assert "Traceback" not in err
    result = json.loads(out)
    assert result["episodes_completed"] == 6 and not result["aborted"], result
    assert result["restarts"] == {"root.recorder": 1, "jammer_0.agent": 1, "jammer_1.agent": 0}
    assert result["bags"] == [str(bag), str(bag) + ".1"]
    assert sum(result["missed_commands"]) > 0  # the beam was held while jammer_0 was away
    assert "killed by SIGKILL" in err and "restarted jammer_0.agent" in err and "restarted root.recorder" in err
    # the killed recorder's bag: readable as it is, then finalized by recover, losing at most a flush interval
    first = bag_info(bag)
    assert not first["finalized"]
    assert first["message_count"] >= recorded_before_kill > 0
    assert killed_at_ns - first["end_ns"] < 3e9  # flush_interval 1 s: the chunk in memory was at most ~1 s
    assert recover(bag)["message_count"] == first["message_count"]
    assert bag_info(bag)["finalized"]
    # the restarted recorder's bag is finalized (SIGINT at the end) and holds the last episodes' messages
    second = bag_info(result["bags"][1])
    assert second["finalized"] and second["message_count"] > 0
    assert _ended(result["bags"][1]), "no episode ended in the restarted recorder's bag"
    ended = _ended(bag) + _ended(result["bags"][1])
    # the simulator is held while the recorder restarts: at most the episode under way is not whole
    assert 5 in _ended(result["bags"][1]) and len(set(range(6)) - set(ended)) <= 1, ended
    per_topic = {t: v["count"] for t, v in bag_info(bag)["topics"].items()}
    assert per_topic.get(topics.jammer_topic(0, topics.DECISION), 0) > EPISODE_STEPS  # jammer_0 before and after


def _ended(bag) -> list[int]:
    """The episodes whose END event is in ``bag``."""
    from rclpy.serialization import deserialize_message

    from jam_bag import iter_messages
    from jam_contract import records, topics
    from jam_interfaces.msg import EpisodeEvent

    events = [deserialize_message(data, EpisodeEvent) for *_, data in iter_messages(bag, [topics.EPISODE])]
    return [e.episode for e in events if e.event == records.EPISODE_END]


@pytest.mark.ros
def test_failing_simulator_exits_non_zero_with_its_own_message(tmp_path):
    # below the simulator's own range (1e-6) but positive: past jam up's check (--rate 0 is refused there)
    p = _jam_up(["--episodes", "1", "--rate", "1e-7", "--log-dir", str(tmp_path / "run")], ros_env())
    out, err = _finish(p, 120)
    assert p.returncode == 1, (out, err)
    assert "Traceback" not in err
    assert "simulator exited with status 2" in err and "parameter 'rate'" in err and "[FATAL]" in err
    assert "episodes" in out and "restarts.jammer_0.agent" in out  # the summary table, even so


@pytest.mark.ros
def test_record_into_a_non_empty_directory_fails_at_once_naming_the_reason(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "keep.txt").write_text("not a bag")
    t0 = time.monotonic()
    p = _jam_up(["--episodes", "1", "--record", str(bag), "--log-dir", str(tmp_path / "run"), "--json"], ros_env())
    out, err = _finish(p, 30)
    assert time.monotonic() - t0 < 10
    # refused as the arguments' fault before any node starts (exit 2, as jam swap refuses a bad file)
    assert p.returncode == 2, err
    assert "Traceback" not in err and out == ""
    assert "--record " + str(bag) + ": output directory already exists and is not empty" in err
    assert not (tmp_path / "run").exists()  # nothing was started to log in it
    assert (bag / "keep.txt").read_text() == "not a bag"


@pytest.mark.ros
def test_simulator_killed_mid_run_fails_the_run_with_what_was_done(tmp_path):
    run = tmp_path / "run"
    sim_log = run / "logs" / "root.simulator.log"
    p = _jam_up(["--episodes", "6", *SMALL, "--log-dir", str(run), "--json"], ros_env())
    try:
        wait_for(lambda: _episodes_done(sim_log) >= 1, 90, interval=0.1, what="episode 0 done")
        os.kill(_pid(f"__node:=simulator --params-file {run / 'logs' / 'params.yaml'}$"), signal.SIGKILL)
        out, err = _finish(p, 60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 1, err
    assert "Traceback" not in err and "jam up: error: simulator was killed by SIGKILL" in err
    result = json.loads(out)
    assert 1 <= result["episodes_completed"] < 6 and result["restarts"] == {"jammer_0.agent": 0, "jammer_1.agent": 0}
    assert len(result["missed_commands"]) == 2 and result["summary_from_log"]  # no time for a summary: its log
    assert "the simulator wrote no summary (exit code -9)" in err
    assert all(code is not None for code in result["exit_codes"].values())  # nothing left running


@pytest.mark.ros
def test_sigterm_prints_the_summary_with_restarts_and_bags(tmp_path):
    run, bag = tmp_path / "run", tmp_path / "bag"
    sim_log = run / "logs" / "root.simulator.log"
    p = _jam_up([*SMALL, "--record", str(bag), "--log-dir", str(run)], ros_env())  # until stopped, table output
    try:
        wait_for(lambda: _episodes_done(sim_log) >= 1, 90, interval=0.1, what="episode 0 done")
        os.kill(_pid(f"__ns:=/jammer_1 --params-file {run / 'logs' / 'params.yaml'}$"), signal.SIGKILL)
        wait_for(lambda: _episodes_done(sim_log) >= 2, 90, interval=0.1, what="episode 1 done (jammer_1 away, back)")
        os.killpg(p.pid, signal.SIGTERM)
        out, err = _finish(p, 60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    assert "Traceback" not in err
    rows = {line.split("│")[1].strip(): line.split("│")[2].strip() for line in out.splitlines() if line.count("│") == 3}
    assert int(rows["episodes"]) >= 1 and rows["restarts.jammer_1.agent"] == "1"  # the table
    assert rows["restarts.jammer_0.agent"] == "0" and rows["restarts.root.recorder"] == "0" and "missed_commands" in rows
    line = err.strip().splitlines()[-1]  # and the summary line, last
    assert re.fullmatch(rf"jam up: [2-9]\d* episode\(s\) done \(interrupted\); missed commands \[\d+, [1-9]\d*\]; "
                        rf"restarts: root.recorder 0, jammer_0.agent 0, jammer_1.agent 1; bags: {re.escape(str(bag))}",
                        line), line


@pytest.mark.ros
def test_recorder_refusing_its_output_fails_the_start_up_with_its_own_message(tmp_path):
    """Past jam up's own check (a directory made in between, or another caller of System): the
    recorder exits, and start-up reports the recorder's message from its log at once."""
    from livesystem import live_system

    from jam_training.live.supervisor import StartupError

    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "x").write_text("")
    t0 = time.monotonic()
    with pytest.raises(StartupError) as failure:
        with live_system(tmp_path, record=str(bag)):
            pass
    assert time.monotonic() - t0 < 15
    message = str(failure.value)
    assert "root.recorder exited with status 1" in message and "output directory already exists" in message
    assert "recorder: error:" in message


# -- the parts, without ROS ---------------------------------------------------------------------------

def test_a_run_without_the_simulators_summary_is_read_from_its_log():
    from jam_training.live.launcher import episodes_from_log
    log = "\n".join([
        "[INFO] [1.0] [simulator]: scenario 'paper_2v2' (2 jammers, 2 adversaries), lockstep, seed 0",
        "[INFO] [2.0] [simulator]: episode 0 done: leader 98.1 % follower 95.9 % all 94.0 % (cumulative), missed commands [0, 0]",
        "[INFO] [3.0] [simulator]: episode 1 done: leader 99.0 % follower 97.5 % all 96.6 % (cumulative), missed commands [0, 7]",
        "[FATAL] [3.1] [simulator]: Exception in 'subscriptions' callback:"])
    assert episodes_from_log(log) == {"episodes_completed": 2, "missed_commands": [0, 7], "summary_from_log": True}
    cut = log.rsplit("\n", 1)[0][:-4]  # a kill cut the last line short: the line before has them
    assert episodes_from_log(cut) == {"episodes_completed": 2, "missed_commands": [0, 0], "summary_from_log": True}
    assert episodes_from_log("[INFO] [1.0] [simulator]: scenario 'paper_2v2'") == {"episodes_completed": 0,
                                                                                   "summary_from_log": True}


def test_plan_sets_the_recorders_flush_interval_and_the_cli_passes_it(tmp_path):
    from jam_sim.config import load_scenario
    from jam_training.cli import build_parser
    from jam_training.live.launcher import system_plan, write_params_file

    cfg = load_scenario("paper_2v2")
    recorder = next(s for s in system_plan(cfg, "paper_2v2", [], 0, 1, record="/tmp/b") if s.executable == "recorder")
    assert recorder.parameters["flush_interval"] == 1.0
    plan = system_plan(cfg, "paper_2v2", [], 0, 1, record="/tmp/b", flush_interval=0.25)
    assert "flush_interval: 0.25" in write_params_file(plan, tmp_path / "p.yaml").read_text()
    args = build_parser().parse_args(["up"])
    assert (args.flush_interval, args.max_restarts) == (1.0, 3)
    assert build_parser().parse_args(["up", "--flush-interval", "0.5"]).flush_interval == 0.5


def test_restart_command_overrides_come_after_the_params_file():
    from jam_training.live.launcher import NodeSpec

    cmd = NodeSpec("jam_agent", "agent", "agent", "/jammer_0").command(Path("/p.yaml"), {"autostart": True,
                                                                                        "output": "/b.1"})
    assert cmd[cmd.index("--params-file"):] == ["--params-file", "/p.yaml", "-p", "autostart:=true", "-p",
                                                'output:="/b.1"']


def test_sibling_bags_and_back_off(tmp_path):
    from jam_training.live.supervisor import RestartPolicy, output_dir_problem, sibling_bag

    record = tmp_path / "bag"
    assert sibling_bag(record, 1) == tmp_path / "bag.1"
    (tmp_path / "bag.1").mkdir()
    assert sibling_bag(record, 1) == tmp_path / "bag.1"  # empty: usable
    (tmp_path / "bag.1" / "x").write_text("")
    assert sibling_bag(record, 1) == tmp_path / "bag.2"  # taken by an earlier run: the next free one
    assert "output directory already exists and is not empty" in output_dir_problem(tmp_path / "bag.1")
    assert output_dir_problem(tmp_path / "bag.2") is None
    assert [RestartPolicy().delay(n) for n in range(5)] == [0.5, 1.0, 2.0, 2.0, 2.0]


class _FakeSystem:
    """launcher.System's interface, with shell one-liners as nodes."""

    def __init__(self, tmp_path, plan, commands):
        self.plan, self.commands, self.procs, self.logs, self.started = plan, commands, {}, {}, []
        self.log_dir = tmp_path

    @staticmethod
    def key(spec):
        return f"{spec.namespace.strip('/') or 'root'}.{spec.name}"

    def start(self, spec, overrides=None, log_name=""):
        key = self.key(spec)
        self.logs[key] = self.log_dir / (log_name or f"{key}.log")
        with open(self.logs[key], "wb") as log:
            self.procs[key] = subprocess.Popen(["sh", "-c", self.commands[spec.executable]], stdout=log,
                                               stderr=subprocess.STDOUT, start_new_session=True)
        self.started.append((key, time.monotonic(), dict(overrides or {})))
        return self.procs[key]

    def stop(self, key):
        from jam_training.live.launcher import stop_group
        return stop_group(self.procs[key], timeout=2)

    def failure(self, key):
        from jam_training.live.supervisor import describe_exit
        return describe_exit(key, self.procs[key].returncode, self.logs[key])


def test_supervisor_restarts_with_back_off_then_gives_up_naming_the_error(tmp_path):
    from jam_training.live.launcher import NodeSpec
    from jam_training.live.supervisor import RestartPolicy, Supervisor

    plan = [NodeSpec("jam_bag", "recorder", "recorder", "/", {"output": str(tmp_path / "bag")}),
            NodeSpec("jam_agent", "agent", "agent", "/jammer_0"), NodeSpec("jam_sim", "simulator", "simulator")]
    system = _FakeSystem(tmp_path, plan, {"agent": "echo '[ERROR] [agent]: boom' >&2; exit 3", "recorder": "sleep 30",
                                          "simulator": "sleep 30"})
    for spec in plan:
        system.start(spec)
    said: list[str] = []
    sup = Supervisor(system, RestartPolicy(max_restarts=2, backoff_s=(0.2, 0.4)), said.append)
    try:
        deadline, error = time.monotonic() + 20, None
        while error is None and time.monotonic() < deadline:
            error = sup.check()
            time.sleep(0.02)
        assert error is not None and "jammer_0.agent exited with status 3: [ERROR] [agent]: boom" in error
        assert "gave up after 2 restart(s)" in error
        assert sup.restarts == {"root.recorder": 0, "jammer_0.agent": 2}  # the simulator is never restarted
        agent = [(t, o) for k, t, o in system.started if k == "jammer_0.agent"]
        assert [o for _, o in agent] == [{}, {"autostart": True}, {"autostart": True}]
        gaps = [b[0] - a[0] for a, b in zip(agent, agent[1:])]
        assert gaps[0] >= 0.2 and gaps[1] >= 0.4, gaps  # the back-off grows
        assert (tmp_path / "jammer_0.agent.2.log").exists()
        # the recorder: killed, restarted into the next sibling bag directory
        os.kill(system.procs["root.recorder"].pid, signal.SIGKILL)
        wait_for(lambda: sup.check() is None and sup.restarts["root.recorder"] == 1, 5, what="recorder restart")
        assert system.started[-1][2] == {"output": str(tmp_path / "bag.1")}
        assert sup.bags == [str(tmp_path / "bag"), str(tmp_path / "bag.1")]
        assert any("root.recorder was killed by SIGKILL" in s for s in said)
    finally:
        for key in list(system.procs):
            system.stop(key)


def test_a_simulator_that_does_not_answer_its_pause_is_said_not_to_be_held(tmp_path):
    """A CI run under load lost two episodes from the bags after a kill -9 of the recorder: the hold
    failed (2 s to find /simulator/pause, 2 s for its answer) and nobody said so. A failed hold is
    said; a failed resume is tried once more."""
    from jam_training.live.launcher import NodeSpec
    from jam_training.live.supervisor import RestartPolicy, Supervisor

    plan = [NodeSpec("jam_bag", "recorder", "recorder", "/", {"output": str(tmp_path / "bag")}),
            NodeSpec("jam_sim", "simulator", "simulator")]
    system = _FakeSystem(tmp_path, plan, {"recorder": "sleep 30", "simulator": "sleep 30"})
    for spec in plan:
        system.start(spec)
    said, holds = [], []
    sup = Supervisor(system, RestartPolicy(backoff_s=(0.1,)), said.append, hold=lambda paused: holds.append(paused) and False)
    try:
        os.kill(system.procs["root.recorder"].pid, signal.SIGKILL)
        wait_for(lambda: sup.check() is None and sup.restarts["root.recorder"] == 1, 5, what="recorder restart")
        assert holds == [True, False, False]  # the resume asked twice
        assert any("the simulator did not answer its ~/pause: the run goes on unrecorded" in s for s in said), said
        assert any("did not answer its ~/pause to resume" in s for s in said), said
    finally:
        for key in list(system.procs):
            system.stop(key)


def test_a_restarted_agent_takes_the_policy_its_team_acts_with(tmp_path):
    """After a `jam swap`, the team acts with another policy than the run started with: a restarted
    agent is given that one (asked of the agents still running), not the original."""
    from jam_training.live.launcher import NodeSpec
    from jam_training.live.supervisor import RestartPolicy, Supervisor

    plan = [NodeSpec("jam_agent", "agent", "agent", f"/jammer_{w}", {"policy_path": "/a.safetensors"})
            for w in range(2)] + [NodeSpec("jam_sim", "simulator", "simulator")]
    system = _FakeSystem(tmp_path, plan, {"agent": "sleep 30", "simulator": "sleep 30"})
    for spec in plan:
        system.start(spec)
    asked: list[list[str]] = []
    answers = iter(["/b.safetensors"])  # then no answer
    sup = Supervisor(system, RestartPolicy(backoff_s=(0.1,)), lambda s: None,
                     team_policy=lambda agents: asked.append(agents) or next(answers, None))
    try:
        os.kill(system.procs["jammer_0.agent"].pid, signal.SIGKILL)
        wait_for(lambda: sup.check() is None and sup.restarts["jammer_0.agent"] == 1, 5, what="agent restart")
        assert asked == [["/jammer_1/agent"]]
        assert system.started[-1][0] == "jammer_0.agent"
        assert system.started[-1][2] == {"autostart": True, "policy_path": "/b.safetensors"}
        # both gone at once: nobody answers, so the last policy the team named
        for w in range(2):
            os.kill(system.procs[f"jammer_{w}.agent"].pid, signal.SIGKILL)
        wait_for(lambda: sup.check() is None and sup.restarts["jammer_1.agent"] == 1, 5, what="both restarted")
        assert all(o == {"autostart": True, "policy_path": "/b.safetensors"} for _, _, o in system.started[-2:])
    finally:
        for key in list(system.procs):
            system.stop(key)


@pytest.mark.ros
@pytest.mark.slow
def test_an_agent_restarted_after_a_swap_acts_with_the_swapped_policy(tmp_path):
    """jam up, jam swap to policy b, then kill -9 of jammer_0: the agent jam up restarts loads b, as
    jammer_1 acts with it, not the policy the run started with."""
    from jam_agent.checkpoint import read_metadata
    from rosutil import policy_of_another_version

    b = policy_of_another_version(tmp_path / "b.safetensors")
    run, env = tmp_path / "run", ros_env()
    logs = run / "logs"
    p = _jam_up([*SMALL, "--log-dir", str(run), "--json"], env)  # until stopped: however long the swap takes
    try:
        wait_for(lambda: _episodes_done(logs / "root.simulator.log") >= 1, 90, interval=0.1, what="episode 0 done")
        swap = subprocess.run([executable("jam_training", "jam"), "swap", "--policy", str(b), "--json"], env=env,
                              capture_output=True, text=True, timeout=90)
        assert swap.returncode == 0, swap.stdout + swap.stderr
        os.kill(_pid(f"__ns:=/jammer_0 --params-file {logs / 'params.yaml'}$"), signal.SIGKILL)
        restarted = logs / "jammer_0.agent.1.log"
        wait_for(lambda: restarted.exists() and " configured: " in restarted.read_text(errors="replace"), 90,
                 interval=0.2, what="jammer_0 restarted and configured")
        done = _episodes_done(logs / "root.simulator.log")
        wait_for(lambda: _episodes_done(logs / "root.simulator.log") > done, 90, interval=0.1,
                 what="an episode with the restarted agent")
        os.kill(p.pid, signal.SIGINT)
        out, err = _finish(p, 60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err  # interrupted, as asked
    result = json.loads(out)
    assert result["restarts"]["jammer_0.agent"] == 1, result
    version = read_metadata(b)["version"]
    assert {a["agent"]: a["policy_version"] for a in result["agents"]} == {"jammer_0": version, "jammer_1": version}


@pytest.mark.parametrize("raised, keep, kept", [(None, False, False), (ValueError, False, False),
                                                ("up", False, True), (None, True, True)])
def test_a_scratch_run_directory_stays_only_for_a_failed_run_or_when_kept(raised, keep, kept, monkeypatch, tmp_path):
    """jam eval --live and jam bench ros: the logs of a run that went well, or that failed before
    run_up could say why, go; an UpError's message names logs that must still be there."""
    import tempfile

    from jam_training.live.launcher import ScratchRunDir
    from jam_training.live.supervisor import UpError

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    error = UpError("the simulator exited (log: ...)", {}) if raised == "up" else raised and raised("bad plan")
    try:
        with ScratchRunDir("jam_test_") as run_dir:
            (run_dir.path / "logs").mkdir()
            run_dir.keep = keep
            if error:
                raise error
    except (UpError, ValueError):
        pass
    assert run_dir.path.parent == tmp_path
    assert run_dir.path.exists() == kept
