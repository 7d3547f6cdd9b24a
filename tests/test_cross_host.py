"""Across hosts: a lockstep run with the simulator (and recorder) and each agent on a host of its own,
the hosts being network namespaces joined by a bridge (tests/netns.py). Discovery as on separate
machines: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, or LOCALHOST with ROS_STATIC_PEERS; UDP only, since
processes on different machines share no memory. The jamming must equal the single-host run's."""
from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

import pytest

from netns import cut, hosts
from rosutil import stop, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SCENARIO, SEED, STEPS = "paper_2v2", 5, 80
READY_PROBE = ("import sys; from jam_training.live.launcher import wait_for_recorder_ready as w; "
               "sys.exit(0 if w(sys.argv[1:], 60) else 1)")


def _env(discovery: dict) -> dict:
    env = dict(os.environ)
    env.pop("ROS_STATIC_PEERS", None)
    env.update(ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 100)), PYTHONUNBUFFERED="1",
               FASTDDS_BUILTIN_TRANSPORTS="UDPv4", **discovery)
    return env


class Run:
    """One lockstep run of the launcher's plan, each node started by hand on its host (None: here)."""

    def __init__(self, tmp: Path, env: dict, host_of=lambda key: None, steps: int = STEPS):
        from jam_sim.config import load_scenario, parse_overrides
        from jam_training.live.launcher import System, system_plan, write_params_file

        overrides = [f"world.episode_steps={steps}"]
        cfg = load_scenario(SCENARIO, parse_overrides(overrides))
        self.tmp, self.env, self.host_of, self.cfg = tmp, env, host_of, cfg
        self.plan = system_plan(cfg, SCENARIO, overrides, SEED, 1, record=str(tmp / "bag"), run_dir=str(tmp))
        self.params = write_params_file(self.plan, tmp / "params.yaml")
        self.key = System.key
        self.procs: dict[str, subprocess.Popen] = {}

    def _start(self, argv: list[str], key: str) -> subprocess.Popen:
        host = self.host_of(key)
        p = subprocess.Popen(host.command(argv) if host else argv, env=self.env, start_new_session=True,
                             stdout=open(self.tmp / f"{key}.log", "wb"), stderr=subprocess.STDOUT)
        self.procs[key] = p
        return p

    def start(self) -> None:
        from jam_contract import topics

        by_kind = {kind: [s for s in self.plan if s.executable == kind] for kind in ("recorder", "agent", "simulator")}
        for spec in by_kind["recorder"] + by_kind["agent"]:  # agents configure and activate themselves
            self._start(spec.command(self.params, {"autostart": True} if spec.executable == "agent" else None),
                        self.key(spec))
        decisions = [topics.jammer_topic(w, topics.DECISION) for w in range(self.cfg.num_jammers)]
        probe = self._start([sys.executable, "-c", READY_PROBE, *decisions], "root.ready_probe")
        assert probe.wait(90) == 0, self.log("root.recorder")  # the recorder hears every agent
        self._start(by_kind["simulator"][0].command(self.params), "root.simulator")

    def finish(self, timeout: float = 180.0) -> dict:
        assert self.procs["root.simulator"].wait(timeout) == 0, self.log("root.simulator")
        self.stop()
        return json.loads((self.tmp / "simulator.json").read_text())

    def stop(self) -> None:
        for key in sorted(self.procs, key=lambda k: (0 if "simulator" in k else 2 if "recorder" in k else 1)):
            stop(self.procs[key])

    def log(self, key: str) -> str:
        p = self.tmp / f"{key}.log"
        return p.read_text(errors="replace")[-3000:] if p.exists() else ""

    def outcome(self) -> list[tuple]:
        """Every step's jamming as the bag has it: (episode, step, jammed, rewards, beams)."""
        from jam_bag import iter_messages
        from jam_contract import codecs, topics
        from jam_interfaces.msg import JamStatus
        from rclpy.serialization import deserialize_message

        out = []
        for _, _, _, data in iter_messages(self.tmp / "bag", [topics.JAM_STATUS]):
            s = codecs.msg_to_jam_status(deserialize_message(data, JamStatus))
            out.append((s.episode, s.step, tuple(s.jammed), tuple(s.rewards), tuple(s.beam_angles)))
        return out

    def decisions_in_bag(self) -> list[int]:
        from jam_bag import bag_info
        from jam_contract import topics

        table = bag_info(self.tmp / "bag")["topics"]
        return [table.get(topics.jammer_topic(w, topics.DECISION), {}).get("count", 0)
                for w in range(self.cfg.num_jammers)]

    def agent_decisions(self) -> list[int]:
        return [json.loads((self.tmp / f"agent_{w}.json").read_text())["decisions"]
                for w in range(self.cfg.num_jammers)]


def _recorded(bag: Path) -> int:
    """Messages in the bag so far (the recorder flushes every second), 0 before its first chunk."""
    from jam_bag import BagError, bag_info

    try:
        return bag_info(bag)["message_count"]
    except (BagError, OSError, KeyError):
        return 0


def _host_of(net: dict):
    """The simulator and the recorder on host "sim", agent w on host "a<w>"."""
    def host_of(key: str) -> Optional[object]:
        return net[f"a{key.split('.')[0].rsplit('_', 1)[1]}"] if key.startswith("jammer_") else net["sim"]
    return host_of


@pytest.fixture(scope="module")
def single_host(tmp_path_factory) -> tuple[dict, list]:
    tmp = tmp_path_factory.mktemp("single_host")
    run = Run(tmp, _env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}))
    try:
        run.start()
        summary = run.finish()
    finally:
        run.stop()
    return summary, run.outcome()


@pytest.mark.parametrize("discovery", ["SUBNET", "STATIC_PEERS"])
def test_every_node_on_its_own_host_jams_exactly_as_on_one(tmp_path, single_host, discovery):
    ref_summary, ref_outcome = single_host
    assert len(ref_outcome) == STEPS and ref_summary["missed_commands"] == [0, 0]
    with hosts(["sim", "a0", "a1"]) as net:
        settings = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"} if discovery == "SUBNET" else {
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": ";".join(h.address for h in net.values())}
        run = Run(tmp_path, _env(settings), _host_of(net))
        try:
            run.start()
            summary = run.finish()
        finally:
            run.stop()
    assert summary["missed_commands"] == [0, 0], summary
    assert summary["all_jammed_pct"] == ref_summary["all_jammed_pct"]
    assert run.outcome() == ref_outcome  # step by step: jam flags, rewards, beams
    assert run.decisions_in_bag() == run.agent_decisions() == [STEPS, STEPS]


def test_a_three_second_link_cut_holds_the_beam_and_loses_nothing(tmp_path):
    """Agent 0's host is cut off for 3 s in the middle of a run: the simulator holds its beam for
    the steps it misses (each after the 1 s timeout) and goes on; once the link is back, every
    message sent meanwhile arrives (reliable QoS), so the bag holds every step's outcome and every
    decision each agent made, and the other agent misses nothing."""
    steps = 1000  # about 4 s at full speed: the cut comes while it runs
    with hosts(["sim", "a0", "a1"], net=204) as net:
        run = Run(tmp_path, _env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}), _host_of(net), steps=steps)
        try:
            run.start()
            wait_for(lambda: _recorded(tmp_path / "bag") > 300, 60, interval=0.2, what="the run under way")
            cut(net["a0"], down=True)
            time.sleep(3.0)
            cut(net["a0"], down=False)
            summary = run.finish()
        finally:
            run.stop()
    missed = summary["missed_commands"]
    assert 1 <= missed[0] <= 6 and missed[1] == 0, summary
    assert [(e, t) for e, t, *_ in run.outcome()] == [(0, t) for t in range(steps)]
    assert run.decisions_in_bag() == run.agent_decisions(), run.log("root.recorder")
    from jam_bag import GAPS_KEY, bag_info

    assert GAPS_KEY not in (bag_info(tmp_path / "bag")["custom_data"] or {})  # within the lease: no gap


def test_a_cut_longer_than_the_lease_is_a_gap_in_the_bag_and_its_episode_is_left_out(tmp_path):
    """Agent 0's host is cut off for 26 s, past the DDS lease: every participant drops it, and on
    its return it must be discovered and matched anew; what it publishes until the recorder's
    subscription has matched it again is lost (volatile samples). The recorder says so: a gap marker
    in the bag and in metadata.yaml, a warning; the dataset leaves the episode out for that reason.
    The run itself goes on (the beam held meanwhile) and the other agent misses nothing."""
    from jam_bag import GAPS_KEY, bag_info
    from jam_agent.team import actor_input_dim
    from jam_training.data.dataset import read_rollouts

    steps, cut_s = 1000, 26.0
    with hosts(["sim", "a0", "a1"], net=205) as net:
        run = Run(tmp_path, _env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}), _host_of(net), steps=steps)
        try:
            run.start()
            wait_for(lambda: _recorded(tmp_path / "bag") > 300, 60, interval=0.2, what="the run under way")
            cut(net["a0"], down=True)
            time.sleep(cut_s)
            cut(net["a0"], down=False)
            summary = run.finish(300)
        finally:
            run.stop()
    missed = summary["missed_commands"]
    assert missed[0] >= 20 and missed[1] == 0, summary
    gaps = json.loads(bag_info(tmp_path / "bag")["custom_data"][GAPS_KEY])
    assert {g["topic"] for g in gaps} >= {"/jammer_0/decision", "/jammer_0/beam_command"}, gaps
    assert all(g["node"].endswith("/jammer_0/agent") or "UNKNOWN" in g["node"] for g in gaps), gaps
    assert all(g["to_ns"] - g["from_ns"] > 20e9 for g in gaps), gaps  # from the cut to the new match
    assert "lost and found again" in run.log("root.recorder")
    _, report = read_rollouts([tmp_path / "bag"], run.cfg, actor_input_dim(run.cfg))
    assert report.left_out == {"with a recording gap (a publisher lost and found again)": 1}, report.line()
