"""Rollout datasets from bags: complete episodes are used, anything else is left out and counted."""
import json

import numpy as np
import pytest

pytest.importorskip("rclpy")

from jam_contract import codecs, records as rec, topics  # noqa: E402
from jam_sim.config import load_scenario  # noqa: E402
from bagutil import in_order  # noqa: E402
from jam_bag import GAP_TOPIC, BagWriter  # noqa: E402
from jam_training.data.dataset import read_rollouts  # noqa: E402

T = 5
CFG = load_scenario("paper_2v2", {"world.episode_steps": T})
D = 5


def _write(bag, episodes, gaps=()):
    """episodes: {episode or (run id, episode): set of things to omit}; writes a bag of synthetic
    records. ("before", k) omits the START event and steps < k, ("from", k) steps >= k and the end."""
    with BagWriter(bag) as w:
        put = in_order(w)
        for key, omit in episodes.items():
            run, ep = key if isinstance(key, tuple) else (0, key)
            first = max([k for o, k in (o for o in omit if isinstance(o, tuple) and o[0] == "before")], default=0)
            last = min([k for o, k in (o for o in omit if isinstance(o, tuple) and o[0] == "from")], default=T)
            if first == 0:
                put(topics.EPISODE, "jam_interfaces/msg/EpisodeEvent", codecs.episode_event_to_msg(
                    rec.EpisodeEvent(ep, rec.EPISODE_START, 0, 100 + ep, "paper_2v2", run_id=run)))
            for step in range(first, last):
                for j in range(2):
                    if ("decision", step, j) in omit:
                        continue
                    d = rec.DecisionRecord(ep, step, step, f"jammer_{j}",
                                           np.full(D, ep + step / 10 + run / 1000, np.float32), 0.1 * j, -1.0, "v1",
                                           run)
                    put(topics.jammer_topic(j, topics.DECISION), "jam_interfaces/msg/DecisionRecord",
                        codecs.decision_to_msg(d, j))
                if ("status", step) not in omit:
                    # jammer 1 turns its beam by its action 0.1 every step - unless its command timed out
                    held = any(o[0] == "held" and o[1] <= step for o in omit if isinstance(o, tuple))
                    beams = np.array([0.0, 0.1 * (step + 1) if not held else 0.0])
                    s = rec.JamStatus(ep, step, step, np.array([True, False]), np.array([1, 0]),
                                      np.array([1.0, -2.0]), beams, run)
                    put(topics.JAM_STATUS, "jam_interfaces/msg/JamStatus", codecs.jam_status_to_msg(s))
            end = rec.EPISODE_ABORT if "abort" in omit else rec.EPISODE_END
            if "end" not in omit and last == T:
                put(topics.EPISODE, "jam_interfaces/msg/EpisodeEvent",
                    codecs.episode_event_to_msg(rec.EpisodeEvent(ep, end, T, 100 + ep, "paper_2v2", run_id=run)))
        for from_ns, to_ns in gaps:  # as the recorder marks a publisher lost and found again
            from std_msgs.msg import String

            put(GAP_TOPIC, "std_msgs/msg/String", String(data=json.dumps(
                {"topic": "/jammer_1/decision", "node": "/jammer_1/agent", "from_ns": from_ns, "to_ns": to_ns})))


def test_incomplete_episodes_are_left_out_and_counted(tmp_path):
    bag = tmp_path / "bag"
    _write(bag, {0: set(), 1: {("decision", 3, 1)}, 2: {"abort"}, 3: {("status", 0)}, 4: {"end"}, 5: set(),
                 6: {("held", 2)}})
    batch, report = read_rollouts([bag], CFG, D)
    assert report.episodes_seen == 7 and report.episodes_used == 2
    assert report.left_out == {"missing decision records": 1, "aborted": 1, "missing jam status": 1,
                               "without an END event": 1, "with commands not applied (timeouts)": 1}
    assert list(batch.episodes) == [0, 5]
    assert batch.inputs.shape == (2, T, 2, D)
    np.testing.assert_array_equal(batch.rewards[0, :, 0], np.ones(T))
    np.testing.assert_allclose(batch.inputs[1, 2, 0], np.full(D, 5.2, np.float32))
    assert batch.actions[0, 0, 1] == pytest.approx(0.1)
    assert "2 of 7 episodes complete and used" in report.line()


def test_truncated_bag_keeps_complete_episodes(tmp_path):
    bag = tmp_path / "bag"
    _write(bag, {e: set() for e in range(600)})  # several chunks
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * 0.5)])  # what a SIGKILL mid-write leaves
    (bag / "metadata.yaml").unlink()
    batch, report = read_rollouts([bag], CFG, D)
    assert 0 < report.episodes_used < 600 and report.truncated_bags == 1
    assert list(batch.episodes) == list(range(report.episodes_used))  # a prefix of whole episodes
    assert report.episodes_seen - report.episodes_used <= 1  # at most the one cut mid-way


def test_episodes_are_keyed_by_run_a_restarted_simulator_does_not_merge_into_the_first(tmp_path):
    """A simulator killed in episode 1 and restarted numbers its episodes from 0 again, with a new
    run id: four episodes, not two merged ones; the cut one is left out, the complete ones used."""
    bag = tmp_path / "bag"
    _write(bag, {(11, 0): set(), (11, 1): {"end"}, (22, 0): set(), (22, 1): set()})
    batch, report = read_rollouts([bag], CFG, D)
    assert (report.episodes_seen, report.episodes_used, report.runs) == (4, 3, 2)
    assert report.left_out == {"without an END event": 1}
    assert list(batch.episodes) == [0, 0, 1]  # runs in the order the bag shows them
    np.testing.assert_allclose(batch.inputs[:, 0, 0, 0], [0.011, 0.022, 1.022], rtol=1e-6)
    assert "(from 2 runs)" in report.line()


def test_one_run_across_two_bags_is_one_episode(tmp_path):
    """A restarted recorder writes a second bag of the same run: an episode split across the two is
    whole again (same run id), where keying by bag would have dropped both halves."""
    _write(tmp_path / "bag", {(5, 0): {("from", 3)}})
    _write(tmp_path / "bag.1", {(5, 0): {("before", 3)}})
    batch, report = read_rollouts([tmp_path / "bag", tmp_path / "bag.1"], CFG, D)
    assert (report.episodes_seen, report.episodes_used, report.runs) == (1, 1, 1), report.line()
    assert batch.inputs.shape == (1, T, 2, D)
    # every step once, in order, each from the bag that holds it (inputs = episode + step / 10 + run / 1000)
    np.testing.assert_allclose(batch.inputs[0, :, 0, 0], [step / 10 + 0.005 for step in range(T)], rtol=1e-6)


def test_an_incomplete_episode_under_a_recording_gap_is_counted_under_the_gap(tmp_path):
    """The recorder lost jammer 1's agent for a while: the episode that misses its decisions is left
    out for the gap; a complete episode in the same span is used (nothing of it is missing)."""
    bag = tmp_path / "bag"
    _write(bag, {0: set(), 1: {("decision", 2, 1), ("decision", 3, 1)}}, gaps=[(0, 10**9)])
    batch, report = read_rollouts([bag], CFG, D)
    assert report.left_out == {"with a recording gap (a publisher lost and found again)": 1}, report.line()
    assert list(batch.episodes) == [0]
