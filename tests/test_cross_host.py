"""Across hosts: a lockstep run with the simulator (and recorder) and each agent on a host of its own,
the hosts being network namespaces joined by a bridge (jam_training/live/hosts.py). Discovery as on separate
machines: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, or LOCALHOST with ROS_STATIC_PEERS; UDP only, since
processes on different machines share no memory. The jamming must equal the single-host run's."""
from __future__ import annotations

import contextlib
import json
from pathlib import Path

import pytest

from jam_training.live.hosts import HostRun, HostsUnavailable, host_env, hosts, one_host_each
from rosutil import ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.alone]  # leases, cuts: timing

STEPS = 80
DDS_PROFILE = Path(__file__).resolve().parents[1] / "jam_interfaces" / "dds" / "fastdds_profiles.xml"


@pytest.fixture
def net_hosts():
    """hosts(names, net) that skips the test where network namespaces are not available."""
    @contextlib.contextmanager
    def make(names, net):
        try:
            with hosts(names, net) as made:
                yield made
        except HostsUnavailable as err:
            pytest.skip(str(err))
    return make


class Run(HostRun):
    """HostRun plus what the tests read from its bag."""

    def outcome(self) -> list[tuple]:
        """Every step's jamming as the bag has it: (episode, step, jammed, rewards, beams)."""
        from jam_bag import iter_messages
        from jam_contract import codecs, topics
        from jam_interfaces.msg import JamStatus
        from rclpy.serialization import deserialize_message

        out = []
        for _, _, _, data in iter_messages(self.out / "bag", [topics.JAM_STATUS]):
            s = codecs.msg_to_jam_status(deserialize_message(data, JamStatus))
            out.append((s.episode, s.step, tuple(s.jammed), tuple(s.rewards), tuple(s.beam_angles)))
        return out

    def decisions_in_bag(self) -> list[int]:
        from jam_bag import bag_info
        from jam_contract import topics

        table = bag_info(self.out / "bag")["topics"]
        return [table.get(topics.jammer_topic(w, topics.DECISION), {}).get("count", 0)
                for w in range(self.cfg.num_jammers)]


@pytest.fixture(scope="module")
def single_host(tmp_path_factory) -> tuple[dict, list]:
    tmp = tmp_path_factory.mktemp("single_host")
    # in this namespace, beside any other system on the machine: a domain of the suite's
    run = Run(tmp, host_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": ros_env()["ROS_DOMAIN_ID"]}))
    try:
        run.start()
        summary = run.finish()
    finally:
        run.stop()
    return summary, run.outcome()


@pytest.mark.parametrize("discovery", ["SUBNET", "STATIC_PEERS"])
def test_every_node_on_its_own_host_jams_exactly_as_on_one(tmp_path, single_host, discovery, net_hosts):
    ref_summary, ref_outcome = single_host
    assert len(ref_outcome) == STEPS and ref_summary["missed_commands"] == [0, 0]
    with net_hosts(["sim", "a0", "a1"], 203) as net:
        settings = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"} if discovery == "SUBNET" else {
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": ";".join(h.address for h in net.values())}
        run = Run(tmp_path, host_env(settings), one_host_each(net))
        try:
            run.start()
            summary = run.finish()
        finally:
            run.stop()
    assert summary["missed_commands"] == [0, 0], summary
    assert summary["all_jammed_pct"] == ref_summary["all_jammed_pct"]
    assert run.outcome() == ref_outcome  # step by step: jam flags, rewards, beams
    assert run.decisions_in_bag() == run.agent_decisions() == [STEPS, STEPS]


def test_a_three_second_link_cut_holds_the_beam_and_loses_nothing(tmp_path, net_hosts):
    """Agent 0's host is cut off for 3 s in the middle of a run: the simulator holds its beam for
    the steps it misses (each after the 1 s timeout) and goes on; once the link is back, every
    message sent meanwhile arrives (reliable QoS), so the bag holds every step's outcome and every
    decision each agent made, and the other agent misses nothing."""
    steps = 1000  # about 4 s at full speed: the cut comes while it runs
    with net_hosts(["sim", "a0", "a1"], 204) as net:
        run = Run(tmp_path, host_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}), one_host_each(net), steps=steps)
        summary = run.with_cut(net["a0"], 3.0)
    missed = summary["missed_commands"]
    assert 1 <= missed[0] <= 6 and missed[1] == 0, summary
    assert [(e, t) for e, t, *_ in run.outcome()] == [(0, t) for t in range(steps)]
    assert run.decisions_in_bag() == run.agent_decisions(), run.log("root.recorder")
    from jam_bag import GAPS_KEY, bag_info

    assert GAPS_KEY not in (bag_info(tmp_path / "bag")["custom_data"] or {})  # within the lease: no gap


def _short_lease_profile(path: Path, lease_s: int) -> Path:
    """The project's Fast DDS profile plus a default participant whose lease is ``lease_s`` (Fast
    DDS's default is 20 s; announced every second): a cut past it takes seconds, not half a minute."""
    participant = (f'<participant profile_name="jam_test_short_lease" is_default_profile="true"><rtps><builtin>'
                   f'<discovery_config><leaseDuration><sec>{lease_s}</sec></leaseDuration><leaseAnnouncement>'
                   f'<sec>1</sec></leaseAnnouncement></discovery_config></builtin></rtps></participant>')
    path.write_text(DDS_PROFILE.read_text().replace("</profiles>", participant + "\n  </profiles>"))
    return path


def test_a_cut_longer_than_the_lease_is_a_gap_in_the_bag_and_its_episode_is_left_out(tmp_path, net_hosts):
    """Agent 0's host is cut off for twice the DDS lease (4 s here): every participant drops it, and
    on its return it must be discovered and matched anew; what it publishes until the recorder's
    subscription has matched it again is lost (volatile samples). The recorder says so: a gap marker
    in the bag and in metadata.yaml, a warning; the dataset leaves the episode out for that reason.
    The run itself goes on (the beam held meanwhile) and the other agent misses nothing.
    (`jam report reliability` makes the same cut, 26 s, at Fast DDS's default lease of 20 s.)"""
    from jam_bag import GAPS_KEY, bag_info
    from jam_agent.checkpoint import load_policy
    from jam_agent.policies import default_policy_path
    from jam_training.data.dataset import read_rollouts

    steps, lease_s, cut_s = 1000, 4, 8.0
    env = host_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                    "FASTRTPS_DEFAULT_PROFILES_FILE": str(_short_lease_profile(tmp_path / "dds.xml", lease_s))})
    with net_hosts(["sim", "a0", "a1"], 205) as net:
        run = Run(tmp_path, env, one_host_each(net), steps=steps)
        summary = run.with_cut(net["a0"], cut_s)
    missed = summary["missed_commands"]
    assert missed[0] >= 5 and missed[1] == 0, summary  # a step waits its 1 s timeout while agent 0 is away
    gaps = json.loads(bag_info(tmp_path / "bag")["custom_data"][GAPS_KEY])
    assert {g["topic"] for g in gaps} >= {"/jammer_0/decision", "/jammer_0/beam_command"}, gaps
    assert all(g["node"].endswith("/jammer_0/agent") or "UNKNOWN" in g["node"] for g in gaps), gaps
    assert all(g["to_ns"] - g["from_ns"] > (cut_s - 2) * 1e9 for g in gaps), gaps  # from the cut to the new match
    assert "lost and found again" in run.log("root.recorder")
    _, report = read_rollouts([tmp_path / "bag"], run.cfg, load_policy(str(default_policy_path()), run.cfg).actor.input_dim)
    assert report.left_out == {"with a recording gap (a publisher lost and found again)": 1}, report.line()
    assert report.malformed_messages == 0, report.line()
