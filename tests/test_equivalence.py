"""The live ROS system and the fast in-process core produce the same trajectories, and a bag and
the in-process collector give the same training batch (same seed, same policy)."""
import numpy as np
import pytest

from livesystem import live_system, start_simulator

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SEED, EPISODES, STEPS = 11, 2, 150


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    from jam_agent.checkpoint import load_policy, save_policy
    from jam_agent.team import make_actor
    from jam_sim.config import load_scenario

    tmp = tmp_path_factory.mktemp("equivalence")
    overrides = [f"world.episode_steps={STEPS}"]
    cfg = load_scenario("paper_2v2", {"world.episode_steps": STEPS})
    policy = tmp / "policy.safetensors"
    save_policy(policy, make_actor(cfg, 3), cfg)
    bag = tmp / "bag"
    with live_system(tmp, overrides=overrides, seed=SEED, episodes=EPISODES, record=str(bag),
                     policy=str(policy)) as (system, env, plan):
        sim = start_simulator(system, plan)
        assert sim.wait(120) == 0
    import json
    summary = json.loads((tmp / "simulator.json").read_text())
    assert summary["missed_commands"] == [0, 0], summary  # every beam came from the agents' decisions
    return cfg, load_policy(policy, cfg).actor, bag


def _bag_arrays(bag, cfg):
    from rclpy.serialization import deserialize_message

    from jam_contract import codecs
    from jam_interfaces.msg import Bearings, GroundTruth, JamStatus
    from jam_bag import iter_messages

    W, M = cfg.num_jammers, cfg.num_adversaries
    shape = (EPISODES, STEPS)
    out = {"positions": np.full(shape + (M, 2), np.nan), "bearings": np.full(shape + (W, M), np.nan),
           "beams": np.full(shape + (W,), np.nan), "rewards": np.full(shape + (W,), np.nan)}
    for topic, _, _, data in iter_messages(bag):
        if topic.endswith("/bearings"):
            o = codecs.msg_to_observation(deserialize_message(data, Bearings), M)
            out["bearings"][o.episode, o.step, int(topic.split("/")[1].split("_")[1])] = o.bearings
        elif topic == "/world/ground_truth":
            g = codecs.msg_to_ground_truth(deserialize_message(data, GroundTruth), M)
            out["positions"][g.episode, g.step] = g.positions
        elif topic == "/world/jam_status":
            s = codecs.msg_to_jam_status(deserialize_message(data, JamStatus), W, M)
            out["beams"][s.episode, s.step] = s.beam_angles
            out["rewards"][s.episode, s.step] = s.rewards
    return out


def test_the_stopped_system_recorded_every_decision_its_agents_made(recorded, tmp_path_factory):
    """Stopping a recording system deactivates the agents before it signals them (a signal shuts
    the context down: no time to wait for acknowledgements), so their last records are in the bag."""
    from jam_bag import bag_info
    from jam_contract import topics

    cfg, _, bag = recorded
    counts = bag_info(bag)["topics"]
    for w in range(cfg.num_jammers):
        log = (bag.parent / "logs" / f"jammer_{w}.agent.log").read_text()
        assert "deactivated: every command and decision acknowledged" in log, log[-2000:]
        assert counts[topics.jammer_topic(w, topics.DECISION)]["count"] == EPISODES * STEPS


def test_live_trajectory_equals_in_process(recorded):
    from jam_agent.team import JammerTeam
    from jam_agent.episodes import run_episode_batch

    cfg, actor, bag = recorded
    live = _bag_arrays(bag, cfg)
    for k in range(EPISODES):
        _, traj = run_episode_batch(cfg, JammerTeam(cfg, actor, 1), [SEED + k], record=True)
        s = traj.stacked()
        for key in ("positions", "bearings", "beams", "rewards"):
            np.testing.assert_array_equal(live[key][k], s[key][:, 0], err_msg=f"{key}, episode {k}")


def test_bag_and_collector_give_the_same_training_batch(recorded):
    from jam_agent.team import JammerTeam, actor_input_dim
    from jam_training.data.dataset import read_rollouts
    from jam_training.learning.rollouts import collect

    cfg, actor, bag = recorded
    from_bag, report = read_rollouts([bag], cfg, actor_input_dim(cfg))
    assert report.episodes_used == EPISODES and not report.left_out
    in_proc = collect(cfg, JammerTeam(cfg, actor, EPISODES), [SEED + k for k in range(EPISODES)],
                      episode_ids=np.arange(EPISODES))
    for key in ("inputs", "actions", "log_probs", "rewards", "jammed", "episodes"):
        np.testing.assert_array_equal(getattr(from_bag, key), getattr(in_proc, key), err_msg=key)


def test_bag_reads_back_with_rosbags_and_counts_match(recorded):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    from jam_bag import bag_info, bag_schemas

    cfg, _, bag = recorded
    info = bag_info(bag)
    assert info["finalized"]
    store = get_typestore(Stores.ROS2_JAZZY)
    for type_name, text in bag_schemas(bag).items():
        if type_name.startswith("jam_interfaces/"):
            store.register(get_types_from_msg(text.split("=" * 80)[0], type_name))
    counts = {}
    with AnyReader([bag], default_typestore=store) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/world/jam_status":
                msg = reader.deserialize(raw, conn.msgtype)
                assert len(msg.rewards) == cfg.num_jammers
    import yaml
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    recorded_counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == {t: n for t, n in recorded_counts.items() if n}
    assert counts["/world/jam_status"] == EPISODES * STEPS
    assert counts["/jammer_0/decision"] == counts["/jammer_1/bearings"] == EPISODES * STEPS
    assert counts["/world/episode"] == 2 * EPISODES


def test_live_evaluation_of_the_default_policy_equals_the_in_process_one(tmp_path, monkeypatch):
    """`jam eval --live` runs the shipped default through the ROS nodes (agents in action_mode auto,
    evaluation seed set 0): the same episodes, the same jamming, to the step, as `jam eval`; and it
    leaves no run directory behind once it has succeeded."""
    import os
    import tempfile

    from rosutil import ros_env

    from jam_agent.policies import default_policy_path
    from jam_sim.config import load_scenario
    from jam_training.evaluation.evaluate import evaluate
    from jam_training.experiments.evaluations import evaluate_live

    cfg = load_scenario("paper_2v2", {"world.episode_steps": STEPS})
    env = ros_env()
    saved = {k: os.environ.get(k) for k in env if k.startswith("ROS_")}
    os.environ.update({k: v for k, v in env.items() if k.startswith("ROS_")})
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    try:
        said = []
        live = evaluate_live(cfg, "paper_2v2", [f"world.episode_steps={STEPS}"], str(default_policy_path()), 2,
                             progress=said.append)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    here = evaluate(cfg, "mappo_det", 2, 1, str(default_policy_path()), progress=False)["per_seed"][0]
    assert live["missed_commands"] == [0, 0]
    assert (live["training_episodes"], live["training_seed"]) == (5000, 1)  # the shipped default's run, as jam eval says
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("jam_")] == []  # a good run's logs go
    assert any("logs in" in line and "kept only if the run fails" in line for line in said), said  # as it said
    for k in ("leader_jammed_pct", "follower_jammed_pct", "all_jammed_pct", "mean_episode_reward"):
        assert live[k] == pytest.approx(here[k], abs=1e-9), k
