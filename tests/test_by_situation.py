"""scripts/by_situation.py: a policy against a rule, split by situation, on the same episodes."""
import json
from pathlib import Path

import numpy as np
import pytest

from jam_sim.config import load_scenario
from jam_training.evaluation.evaluate import evaluate_seed

from scriptutil import load_script

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "results/runs/paper_2v3/mappo_best/seed0/policy.safetensors"


@pytest.fixture(scope="module")
def by_situation():
    return load_script("by_situation")


def test_bins_split_the_steps_and_weigh_back_to_the_whole(by_situation):
    values = np.array([0.5, 0.8, 1.0, 2.0, 3.0, 4.0])
    rule = np.array([1, 1, 0, 0, 1, 0], bool)
    policy = np.array([1, 0, 1, 0, 0, 0], bool)
    rows = by_situation.by_bins(values, (0.9, 2.5), rule, policy)
    assert [r["steps_pct"] for r in rows] == pytest.approx([100 * 2 / 6, 100 * 2 / 6, 100 * 2 / 6])
    assert [(r["rule"], r["policy"]) for r in rows] == [(100, 50), (0, 50), (50, 0)]
    assert rows[0]["low"] == -np.inf and rows[-1]["high"] == np.inf
    for key, flags in (("rule", rule), ("policy", policy)):
        assert sum(r[key] * r["steps_pct"] / 100 for r in rows) == pytest.approx(100 * flags.mean())


def test_assignment_counts_who_covers_whom(by_situation):
    jammed = np.zeros((4, 1, 2, 3), bool)  # T=4 steps, 1 episode, 2 jammers, 3 adversaries
    jammed[:, 0, 0] = [[1, 0, 1], [0, 1, 1], [0, 0, 1], [1, 1, 0]]  # jammer 0 holds 2, not its own 0
    jammed[:, 0, 1] = [[0, 1, 0], [0, 1, 0], [0, 1, 0], [0, 0, 0]]  # jammer 1 holds its own, 1
    a = by_situation.assignment(jammed)
    assert a["covers_pct"] == [[50.0, 50.0, 75.0], [0.0, 75.0, 0.0]]
    assert a["holds"] == [2, 1]  # the one each covers most, whatever the convention
    assert a["two_or_more_without_held_pct"] == [25.0, 0.0]  # jammer 0's last step: 0 and 1 without 2


def test_compare_is_paired_and_matches_the_evaluation(by_situation):
    """Both strategies step the same worlds (compare raises otherwise), the overall numbers are those
    `jam eval` reports on the same evaluation episodes (set 1 for training seed 1), and every step
    falls in one bin."""
    if not POLICY.exists():
        pytest.skip("the committed best-recipe policy of paper_2v3 is missing")
    result = by_situation.compare("paper_2v3", None, {1: POLICY}, "heuristic_unowned", episodes=3)
    cfg = load_scenario("paper_2v3")
    rule = evaluate_seed(cfg, "heuristic_unowned", 1, 3, None)["all_jammed_pct"]
    policy = evaluate_seed(load_scenario("paper_2v3", recipe="best"), "mappo_det", 1, 3, [POLICY])["all_jammed_pct"]
    assert result["all_jammed"] == pytest.approx({"rule": rule, "policy": policy})
    for rows in (result["by_fit"], result["by_belief_std_deg"]):
        assert sum(r["steps_pct"] for r in rows) == pytest.approx(100)
        assert sum(r["policy"] * r["steps_pct"] / 100 for r in rows if r["steps_pct"]) == pytest.approx(policy)
    assert set(result["assignment"]) == {1}
    assert np.shape(result["assignment"][1]["policy"]["covers_pct"]) == (2, 3)
    assert result["assignment"][1]["rule"]["holds"] == [0, 1]  # the rules' convention: w mod M
    stds = [r["low"] for r in result["by_belief_std_deg"][1:]]
    assert 0 < stds[0] <= stds[1] <= stds[2] < 90  # quartiles of an angle in degrees


def test_the_command_prints_the_tables_and_writes_the_json(by_situation, tmp_path, monkeypatch, capsys):
    if not POLICY.exists():
        pytest.skip("the committed best-recipe policy of paper_2v3 is missing")
    out = tmp_path / "result.json"
    monkeypatch.setattr("sys.argv", ["by_situation.py", "paper_2v3", "--runs", str(POLICY.parents[1]),
                                     "--seeds", "0", "--episodes", "2", "--json", str(out)])
    by_situation.main()
    printed = capsys.readouterr().out
    assert "narrowest span (beam widths)" in printed and "seed 0 policy jammer 0:" in printed
    saved = json.loads(out.read_text())
    assert saved["episodes_per_seed"] == 2 and list(saved["assignment"]) == ["0"]


@pytest.mark.parametrize("args, says", [(["paper_2v3", "--runs", "/nonexistent"], "no such checkpoint file"),
                                        (["paper_2v9", "--runs", "/nonexistent"], "unknown scenario preset"),
                                        (["paper_2v3", "--runs", "/nonexistent", "--seeds", "a"], "invalid literal")])
def test_bad_input_is_one_clear_line_not_a_traceback(by_situation, monkeypatch, args, says):
    monkeypatch.setattr("sys.argv", ["by_situation.py", *args, "--episodes", "2"])
    with pytest.raises(SystemExit) as exit_:
        by_situation.main()
    assert str(exit_.value).startswith("by_situation: ") and says in str(exit_.value)
