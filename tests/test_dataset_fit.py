"""Rollout datasets from bags recorded with another configuration than the trainer's: each episode is
left out for the cause (steps per episode, actor input size, scenario, jammer or adversary count),
counted under it, not for the jam status it seems to miss or the messages that seem malformed."""
import numpy as np
import pytest

pytest.importorskip("rclpy")

from jam_agent.team import actor_input_dim  # noqa: E402
from bagutil import in_order  # noqa: E402
from jam_bag import BagWriter  # noqa: E402
from jam_contract import codecs, records as rec, topics  # noqa: E402
from jam_sim.config import load_scenario  # noqa: E402
from jam_training.data.dataset import read_rollouts  # noqa: E402

T = 5
CFG = load_scenario("paper_2v2", {"world.episode_steps": T})  # the paper recipe: a 5-number actor input
D = actor_input_dim(CFG)
STEPS_REASON = "recorded with {} steps per episode, this configuration has {} (world.episode_steps)"


def _write(bag, episodes):
    """episodes: [dict(steps=, dim=, scenario=, adversaries=, end=, bad_status=, run=)], each entry one
    episode (numbered in order) of synthetic records as the simulator and agents publish them: jammer 1
    turns its beam by its action 0.1 every step. ``end``: the END event (False: cut before it)."""
    with BagWriter(bag) as w:
        put = in_order(w)
        for ep, e in enumerate(episodes):
            steps, dim, name, m = e.get("steps", T), e.get("dim", D), e.get("scenario", "paper_2v2"), e.get("adversaries", 2)
            run = e.get("run", 0)
            put(topics.EPISODE, "jam_interfaces/msg/EpisodeEvent", codecs.episode_event_to_msg(
                rec.EpisodeEvent(ep, rec.EPISODE_START, 0, 100 + ep, name, run_id=run)))
            for step in range(steps):
                for j in range(2):
                    d = rec.DecisionRecord(ep, step, step, f"jammer_{j}", np.full(dim, ep + step / 10, np.float32),
                                           0.1 * j, -1.0, "v1", run)
                    put(topics.jammer_topic(j, topics.DECISION), "jam_interfaces/msg/DecisionRecord",
                        codecs.decision_to_msg(d, j))
                beams = np.array([0.0, 0.1 * (step + 1)])
                s = rec.JamStatus(ep, step, step, np.arange(m) == 0, (np.arange(m) == 0).astype(int),
                                  np.array([1.0, -2.0]), beams, run)
                msg = codecs.jam_status_to_msg(s)
                if e.get("bad_status") == step:  # inconsistent in itself: 3 beams for 2 rewards
                    msg.beam_angles = [0.0, 0.0, 0.0]
                put(topics.JAM_STATUS, "jam_interfaces/msg/JamStatus", msg)
                put(topics.GROUND_TRUTH, "jam_interfaces/msg/GroundTruth", codecs.ground_truth_to_msg(
                    rec.GroundTruth(ep, step, step, np.zeros((m, 2)), np.zeros(m), run)))
            if e.get("end", True):
                put(topics.EPISODE, "jam_interfaces/msg/EpisodeEvent", codecs.episode_event_to_msg(
                    rec.EpisodeEvent(ep, rec.EPISODE_END, steps, 100 + ep, name, run_id=run)))


def test_episodes_of_another_length_are_left_out_for_it_not_for_missing_jam_status(tmp_path):
    """A bag recorded with --set world.episode_steps=50 read without it (400 steps): the END event says
    how many steps the episodes had; longer ones too, and one cut before its END past the last step."""
    bag = tmp_path / "bag"
    _write(bag, [dict(steps=50), dict(steps=50), dict(steps=50, end=False)])
    batch, report = read_rollouts([bag], load_scenario("paper_2v2"), D)
    assert report.left_out == {STEPS_REASON.format(50, 400): 2, "without an END event": 1}, report.line()
    assert report.malformed_messages == 0 and batch.num_episodes == 0
    assert f"2 {STEPS_REASON.format(50, 400)} [episodes 0, 1]" in report.line()

    _write(tmp_path / "long", [dict(), dict(steps=8), dict(steps=8, end=False), dict()])
    batch, report = read_rollouts([tmp_path / "long"], CFG, D)
    assert report.left_out == {STEPS_REASON.format(8, T): 1,
                               f"recorded with more than {T} steps per episode, this configuration has {T} "
                               "(world.episode_steps)": 1}, report.line()
    assert list(batch.episodes) == [0, 3] and report.malformed_messages == 0
    assert f"1 {STEPS_REASON.format(8, T)} [episode 1]" in report.line()


def test_decision_records_of_another_actor_input_size_are_left_out_for_it_not_as_malformed(tmp_path):
    """Agents acting with a best-recipe policy (7-number actor input) recorded the bag; the paper
    recipe's actor takes 5: each such episode is counted under that, no message is malformed, and an
    episode the agents acted with a 5-input policy (before a swap) is used."""
    best = actor_input_dim(load_scenario("paper_2v2", recipe="best"))
    assert (best, D) == (7, 5)
    bag = tmp_path / "bag"
    _write(bag, [dict(), dict(dim=best), dict(dim=best)])
    batch, report = read_rollouts([bag], CFG, D, states=True)
    reason = ("decision records hold 7 actor inputs, this recipe's actor takes 5 "
              "(a policy trained with another recipe or encoding?)")
    assert report.left_out == {reason: 2}, report.line()
    assert report.malformed_messages == 0, report.line()
    assert list(batch.episodes) == [0] and batch.inputs.shape == (1, T, 2, D)
    assert report.line() == f"1 of 3 episodes complete and used; left out: 2 {reason} [episodes 1, 2]"


def test_episodes_of_another_scenario_are_left_out_for_it(tmp_path):
    """Same sizes, another scenario (the episodes' events name it): its jamming is another's, so the
    episode is left out for the scenario, even complete; an episode with no scenario name is used.
    Episodes of several runs are named with their run (numbered in the order the bags show them)."""
    bag = tmp_path / "bag"
    _write(bag, [dict(scenario="paper_2v2_beam45", run=7), dict(run=7), dict(scenario="", run=7),
                 dict(scenario="paper_2v2_beam45", run=9)])
    batch, report = read_rollouts([bag], CFG, D)
    reason = "recorded in scenario 'paper_2v2_beam45', this configuration is 'paper_2v2' (--scenario)"
    assert report.left_out == {reason: 2}, report.line()
    assert list(batch.episodes) == [1, 2]
    assert f"2 {reason} [episodes 0 (run 1), 3 (run 2)]" in report.line()


def test_episodes_of_another_adversary_count_are_left_out_for_it_not_as_malformed(tmp_path):
    """Recorded with --set world.num_adversaries=3 (same scenario name): the jam status and ground truth
    hold 3 adversaries; the episode is left out for that, its messages are not malformed. A message
    inconsistent in itself still is, and its episode misses that jam status."""
    bag = tmp_path / "bag"
    _write(bag, [dict(adversaries=3, dim=7), dict(), dict(bad_status=2)])
    batch, report = read_rollouts([bag], CFG, D, states=True)
    assert report.left_out == {"recorded with 2 jammers and 3 adversaries, this configuration has 2 and 2 "
                               "(world.num_jammers, world.num_adversaries)": 1, "missing jam status": 1}, report.line()
    assert report.malformed_messages == 1, report.line()
    assert list(batch.episodes) == [1]
    assert "left out: 1 missing jam status [episode 2]; 1 recorded with 2 jammers" in report.line()
    assert report.line().endswith(" [episode 0]; 1 malformed messages skipped")


def test_jam_train_bags_names_the_cause_when_no_episode_fits(tmp_path, capsys):
    """The walkthrough: `jam train --bags` (an untrained actor: the paper recipe, 5 inputs, 400 steps)
    on a bag recorded with --set world.episode_steps=50, and on one recorded by best-recipe agents
    (7 inputs): the refusal names the cause and the episodes."""
    from jam_training.cli import main

    _write(tmp_path / "short", [dict(steps=50), dict(steps=50)])
    assert main(["train", "--bags", str(tmp_path / "short"), "--policy", "", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert f"left out: 2 {STEPS_REASON.format(50, 400)} [episodes 0, 1])" in err, err
    assert "missing jam status" not in err

    _write(tmp_path / "best", [dict(steps=400, dim=7)])
    assert main(["train", "--bags", str(tmp_path / "best"), "--policy", "", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert ("left out: 1 decision records hold 7 actor inputs, this recipe's actor takes 5 (a policy trained with "
            "another recipe or encoding?) [episode 0])") in err, err
    assert "malformed" not in err
