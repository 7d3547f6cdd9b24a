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
        rows = run_loop(cfg, "paper_2v2", [], seed=3, iterations=3, episodes_per_iteration=4, out_dir=tmp_path,
                        policy=None, env=env)
    why = [(r["dataset"], r["missed_commands"]) for r in rows]
    assert [r["episodes"] for r in rows] == [4, 4, 4], why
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
