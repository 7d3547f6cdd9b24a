"""scripts/actor_sensitivity.py: what a trained actor's beam follows, input by input."""
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from jam_agent.team import make_actor
from jam_sim.config import load_scenario

from scriptutil import load_script

ROOT = Path(__file__).resolve().parents[1]
BEST = ROOT / "results/runs/paper_2v2/mappo_best"


@pytest.fixture(scope="module")
def sensitivity():
    return load_script("actor_sensitivity")


def test_derivatives_are_those_of_finite_differences(sensitivity):
    cfg = load_scenario("paper_2v2", recipe="best")
    actor = make_actor(cfg, seed=3)
    with torch.no_grad():  # a larger output layer than the initial 0.01 scale, so derivatives are not ~0
        actor.body[-1].weight.mul_(100.0)
    x = np.random.default_rng(0).normal(size=(64, actor.input_dim)).astype(np.float32)
    eps = 1e-2
    finite = []
    for i in range(actor.input_dim):
        up, down = x.copy(), x.copy()
        up[:, i] += eps
        down[:, i] -= eps
        with torch.no_grad():
            diff = actor(torch.from_numpy(up))[0] - actor(torch.from_numpy(down))[0]
        finite.append(float((diff / (2 * eps)).abs().mean()))
    assert sensitivity.derivatives(actor, x) == pytest.approx(finite, rel=2e-2, abs=1e-4)
    assert max(finite) > 0.1


@pytest.mark.parametrize("recipe, sets, names", [
    ("paper", {}, ["phi", "mean 1", "var 1", "mean 2", "var 2"]),
    ("best", {}, ["phi", "mean - phi 1", "var 1", "mean - phi 2", "var 2", "index 0", "index 1"]),
    ("paper", {"filter.encoding": "cossin", "policy.belief_velocity": True},
     ["phi", "cos mean 1", "sin mean 1", "var 1", "cos mean 2", "sin mean 2", "var 2", "mean change 1", "mean change 2"]),
])
def test_every_input_feature_is_named_in_the_order_it_is_built(sensitivity, recipe, sets, names):
    cfg = load_scenario("paper_2v2", sets, recipe=recipe)
    assert sensitivity.input_names(make_actor(cfg), cfg.num_adversaries) == names
    raw = make_actor(cfg, observation="raw")
    assert sensitivity.input_names(raw, cfg.num_adversaries, "raw")[:3] == ["phi", "bearing 1", "bearing 2"]


def test_a_best_recipe_actor_follows_one_belief_per_jammer(sensitivity):
    """The committed best-recipe policies aim at an adversary's belief: about 1 rad of beam per rad
    of one belief mean (0.88-0.92 measured over 10 episodes), and almost nothing for the other."""
    if not (BEST / "seed0/policy.safetensors").exists():
        pytest.skip("the committed best-recipe policy of paper_2v2 is missing")
    result = sensitivity.measure("paper_2v2", None, {0: BEST / "seed0/policy.safetensors"}, episodes=2)
    row = result["seeds"][0]
    means = [i for i, name in enumerate(row["features"]) if name.startswith("mean - phi")]
    for per_jammer in row["derivative_per_jammer"]:
        followed = sorted(per_jammer[i] for i in means)
        assert followed[-1] > 0.7 and followed[0] < 0.1
    assert len(row["input_std"]) == len(row["features"]) == len(row["normalizer_scale"])


def test_the_command_prints_the_table_and_writes_the_json(sensitivity, tmp_path, monkeypatch, capsys):
    if not (BEST / "seed0/policy.safetensors").exists():
        pytest.skip("the committed best-recipe policy of paper_2v2 is missing")
    out = tmp_path / "result.json"
    monkeypatch.setattr("sys.argv", ["actor_sensitivity.py", "paper_2v2", "--runs", str(BEST), "--seeds", "0,1",
                                     "--episodes", "1", "--json", str(out)])
    sensitivity.main()
    printed = capsys.readouterr().out
    assert "| input | seed 0 jammer 0 | seed 0 jammer 1 | seed 1 jammer 0 | seed 1 jammer 1 |" in printed
    assert "| mean - phi 2 |" in printed
    saved = json.loads(out.read_text())
    assert saved["episodes_per_seed"] == 1 and list(saved["seeds"]) == ["0", "1"]


@pytest.mark.parametrize("args, says", [(["paper_2v2", "--runs", "/nonexistent"], "no such checkpoint file"),
                                        (["paper_2v9", "--runs", "/nonexistent"], "unknown scenario preset"),
                                        (["paper_2v2", "--runs", "/nonexistent", "--seeds", "a"], "invalid literal")])
def test_bad_input_is_one_clear_line_not_a_traceback(sensitivity, monkeypatch, args, says):
    monkeypatch.setattr("sys.argv", ["actor_sensitivity.py", *args, "--episodes", "1"])
    with pytest.raises(SystemExit) as exit_:
        sensitivity.main()
    assert str(exit_.value).startswith("actor_sensitivity: ") and says in str(exit_.value)
