"""The live record-train-swap loop end to end, and `jam up` stopped with SIGINT."""
import json
import os
import signal
import subprocess

import pytest

from rosutil import executable, ros_env, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_loop_trains_on_real_bags(tmp_path):
    """The loop with the best recipe: its critic's global state comes from the bags' ground truth.
    Each iteration acts with the policy swapped in by the one before, and its PPO update improves the
    clipped surrogate on the iteration's own recorded batch (a wrong log-prob join, sign or critic
    input would not) within a small KL."""
    from jam_sim.config import load_scenario
    from jam_training.live.launcher import on_domain
    from jam_training.live.loop import run_loop

    cfg = load_scenario("paper_2v2", recipe="best")
    env = ros_env()
    with on_domain(env["ROS_DOMAIN_ID"]):  # the loop's own graph queries and swaps
        rows = run_loop(cfg, "paper_2v2", [], seed=3, iterations=2, episodes_per_iteration=4, out_dir=tmp_path,
                        policy=None, env=env)
    why = [(r["dataset"], r["missed_commands"]) for r in rows]
    assert [r["episodes"] for r in rows] == [4, 4], why
    for prev, row in zip(rows, rows[1:]):
        assert row["acted_with"] == prev["new_version"]  # the swapped-in actor acted next
    assert all(r["missed_commands"] == [0, 0] for r in rows)
    for r in rows:
        assert r["surrogate_gain"] > 0, r
        assert 0 <= r["approx_kl"] < 0.05, r


def test_jam_up_sigint_stops_everything_and_finalizes_the_bag(tmp_path):
    jam = executable("jam_training", "jam")
    bag = tmp_path / "bag"
    env = ros_env()
    p = subprocess.Popen([jam, "up", "--record", str(bag), "--log-dir", str(tmp_path / "run"), "--json"], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, text=True)
    try:
        from jam_bag import bag_info, messages_recorded

        # the unfinalized bag, read while it grows
        wait_for(lambda: messages_recorded(bag) > 2000, 90, interval=0.5, what="episodes under way and recorded")
        os.killpg(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    result = json.loads(out)
    assert result["interrupted"] and result["bag"] == str(bag)
    # nothing left behind: every process of the run is gone
    # each stopped as from a signal, not with a traceback (a publish that met the shutdown once
    # crashed the simulator, and the run lost its summary)
    logs = tmp_path / "run" / "logs"
    for key, code in result["exit_codes"].items():
        # a string, not a tuple: pytest shortens a tuple's repr in the middle, where the traceback is
        assert code == 0, f"{key} exited {code}; its log ends:\n" + (logs / f"{key}.log").read_text(errors="replace")[-3000:]
    pids = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
    assert pids == []
    info = bag_info(bag)
    assert info["finalized"] and info["message_count"] > 0
    assert (bag / "metadata.yaml").exists()
    assert result["missed_commands"] == [0, 0]


def test_jam_train_on_recorded_bags_goes_on_training_the_policy_the_agents_acted_with(tmp_path, capsys):
    """jam up --record (agents acting stochastically with the shipped default's weights), then jam
    train --bags: one PPO update on the recorded episodes moves the actor itself, although the
    policy it goes on from is at the end of the best recipe's LR annealing (the schedules count
    afresh from it; they counted from zero, at learning rate 0, changing only the input statistics)."""
    import torch

    from jam_agent.checkpoint import load_policy, save_policy
    from jam_agent.policies import default_policy_path
    from jam_sim.config import load_scenario
    from jam_training.cli import main

    short = ["--set", "world.episode_steps=50"]
    best = load_scenario("paper_2v2", {"world.episode_steps": 50}, recipe="best")
    shipped = load_policy(str(default_policy_path()), best)
    stochastic = tmp_path / "stochastic.safetensors"  # no acting_mode: agents on auto act stochastically
    save_policy(stochastic, shipped.actor, best, int(shipped.metadata["training_episodes"]),
                shipped.metadata["observation"], extra_metadata={"recipe": "best"})
    bag = tmp_path / "bag"
    up = subprocess.run([executable("jam_training", "jam"), "up", "--episodes", "2", "--record", str(bag), *short,
                         "--policy", str(stochastic), "--log-dir", str(tmp_path / "run"), "--json"], env=ros_env(),
                        capture_output=True, text=True, timeout=120)
    assert up.returncode == 0, up.stderr[-3000:]
    assert main(["train", "--bags", str(bag), "--policy", str(stochastic), "--out", str(tmp_path / "offline"), *short,
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert (result["episodes"], result["acted_with"], result["warnings"]) == (2, [shipped.version], [])
    trained = load_policy(result["policy"], best)
    assert trained.version == result["version"] != shipped.version
    before, after = shipped.actor.state_dict(), trained.actor.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("body.")), "the actor did not move"
    # from the shipped default (the default --policy): the same weights acted, sampled: nothing to warn of
    assert main(["train", "--bags", str(bag), "--out", str(tmp_path / "again"), *short, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["warnings"] == []
    # the bag's own .mcap file holds the same episodes (it was refused as no bag directory)
    assert main(["train", "--bags", str(next(bag.glob("*.mcap"))), "--out", str(tmp_path / "lone"), *short,
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 2
    (tmp_path / "empty").mkdir()
    assert main(["train", "--bags", str(tmp_path / "empty"), "--out", str(tmp_path / "none"), *short]) == 2
    assert "not a rosbag2 bag" in capsys.readouterr().err  # the bag library's message, not a traceback
    assert main(["train", "--bags", str(bag), "--out", str(tmp_path / "offline"), "--updates", "0", *short]) == 2
