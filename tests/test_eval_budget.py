"""`jam eval` states the training budget of what it evaluates (the policy file's metadata, or its
run's done.json) and what its interval is over (one policy on several evaluation seed sets, or one
policy per training seed), and refuses a --recipe that contradicts the policy file's own."""
import json
from pathlib import Path

import pytest

from jam_agent.checkpoint import save_policy
from jam_agent.team import make_actor
from jam_sim.config import load_scenario
from jam_training.cli import main
from jam_training.evaluation.evaluate import summary_table

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--episodes", "1", "--set", "world.episode_steps=30"]  # 1 episode of 30 steps per seed


def _policy(path: Path, episodes: int = 0, recipe: str = "paper", seed=None, actor_seed: int = 3) -> Path:
    """An untrained actor saved as a run's policy: ``episodes`` recorded (0: save_policy's default,
    none given); with ``seed``, the run's done.json too, as `jam train` writes it."""
    cfg = load_scenario("paper_2v2", recipe=recipe)
    version = save_policy(path, make_actor(cfg, actor_seed), cfg, episodes,
                          extra_metadata={"strategy": "mappo", "recipe": recipe})
    if seed is not None:
        (path.parent / "done.json").write_text(json.dumps(
            {"strategy": "mappo", "seed": seed, "episodes": episodes, "policy_version": version,
             "policy": path.name}))
    return path


def _eval_json(capsys, *argv) -> dict:
    assert main(["eval", *argv, *SHORT, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_one_policy_file_states_its_budget_and_seed_and_that_the_interval_is_over_evaluation_sets(
        tmp_path, capsys, monkeypatch):
    """Before: the table said "episodes x seeds 1 x 2" and "interval over seeds", the JSON no budget."""
    policy = _policy(tmp_path / "run" / "policy.safetensors", 200, seed=0)
    result = _eval_json(capsys, "--policy", str(policy), "--seeds", "2")
    assert (result["training_episodes"], result["training_seed"], result["interval_over"]) == (
        200, 0, "evaluation sets")
    assert summary_table(result, load_scenario("paper_2v2"))["budget"] == (
        "policy trained 200 episodes (seed 0); 1 eval episode x 2 evaluation sets; interval over evaluation sets")
    monkeypatch.setenv("COLUMNS", "250")  # the table unfolded
    assert main(["eval", "--policy", str(policy), "--seeds", "2", *SHORT]) == 0
    out = capsys.readouterr().out
    assert "policy trained 200 episodes (seed 0); 1 eval episode x 2 evaluation sets" in out
    assert "interval over evaluation sets)" in out and "interval over seeds" not in out  # the title too


def test_the_budget_from_the_metadata_alone_and_unknown_when_nothing_records_it(tmp_path, capsys):
    # a done.json of another run beside the file (another policy version) is not this file's
    _policy(tmp_path / "other" / "policy.safetensors", 500, seed=4)
    copied = _policy(tmp_path / "other" / "copied.safetensors", 200, actor_seed=5)
    result = _eval_json(capsys, "--policy", str(copied), "--seeds", "2")
    assert result["training_episodes"] == 200 and "training_seed" not in result
    assert summary_table(result, load_scenario("paper_2v2"))["budget"].startswith("policy trained 200 episodes; ")
    unknown = _policy(tmp_path / "bare.safetensors")  # no budget given: save_policy records 0
    result = _eval_json(capsys, "--policy", str(unknown), "--seeds", "2")
    assert "training_episodes" not in result and "training_seed" not in result
    assert summary_table(result, load_scenario("paper_2v2"))["budget"] == (
        "training budget unknown; 1 eval episode x 2 evaluation sets; interval over evaluation sets")


def test_a_root_of_seed_runs_states_each_runs_budget_and_that_the_interval_is_over_training_seeds(tmp_path, capsys):
    for k in (0, 1):
        _policy(tmp_path / "root" / f"seed{k}" / "policy.safetensors", 200, seed=k)
    result = _eval_json(capsys, "--policy", str(tmp_path / "root"), "--seeds", "2")
    assert (result["training_episodes"], result["training_seeds"], result["interval_over"]) == (
        200, [0, 1], "training seeds")
    assert summary_table(result, load_scenario("paper_2v2"))["budget"] == (
        "2 policies trained 200 episodes each (seeds 0, 1); 1 eval episode x 2 training seeds, each on its own "
        "evaluation set; interval over training seeds")


def test_the_shipped_default_and_a_baseline_state_theirs(capsys):
    result = _eval_json(capsys, "--seeds", "1")  # shipped from the committed best-recipe run seed1
    assert (result["training_episodes"], result["training_seed"]) == (5000, 1)
    result = _eval_json(capsys, "--strategy", "heuristic", "--seeds", "2")
    assert summary_table(result, load_scenario("paper_2v2"))["budget"] == (
        "not trained (baseline); 1 eval episode x 2 evaluation sets; interval over evaluation sets")


@pytest.mark.parametrize("flag", [["--recipe", "paper"], ["--set", "training.recipe=paper"]])
def test_a_recipe_that_contradicts_the_policy_files_own_is_refused_naming_both(flag, tmp_path, capsys):
    """Before: evaluated exactly as without it, and the JSON said "recipe": "best"."""
    policy = _policy(tmp_path / "best0" / "policy.safetensors", 200, recipe="best", seed=0)
    assert main(["eval", "--policy", str(policy), *flag, "--seeds", "1", *SHORT]) == 2
    says = capsys.readouterr().err
    assert f"--recipe paper contradicts {policy}, a policy trained with the 'best' recipe" in says
    assert "drop --recipe (or give --recipe best)" in says


def test_a_recipe_that_agrees_with_the_policy_or_builds_the_untrained_actor_is_taken(tmp_path, capsys):
    policy = _policy(tmp_path / "best0" / "policy.safetensors", 200, recipe="best", seed=0)
    assert _eval_json(capsys, "--policy", str(policy), "--recipe", "best", "--seeds", "1")["recipe"] == "best"
    # no default shipped for the scenario: the untrained actor is made under the recipe asked for
    result = _eval_json(capsys, "--scenario", "paper_2v2_beam15", "--recipe", "best", "--seeds", "1")
    assert result["label"] == "untrained actor (policy seed 0)" and result["training_episodes"] == 0


def test_a_paper_run_that_records_no_recipe_is_refused_another(capsys):
    """A file from before recipes were recorded is the paper recipe's (as checkpoint.training_scenario
    reads it); it records no filter process noise either, so --recipe best would run its filters at
    the best recipe's."""
    policy = ROOT / "results/runs/paper_2v2/mappo/seed1/policy.safetensors"
    assert main(["eval", "--strategy", "mappo", "--recipe", "best", "--policy", str(policy), "--seeds", "1", *SHORT]) == 2
    assert "a policy trained with the 'paper' recipe (it records none" in capsys.readouterr().err


def test_a_file_copied_into_a_run_of_the_same_budget_is_not_taken_for_that_run(tmp_path):
    """The review's case: seed2's policy copied into seed0/ (both 200 episodes) was given seed 0's
    done.json through the IPPO per-jammer rule; only policy_jammer_<w> files are a run's own."""
    from jam_training.evaluation.policies import training_record

    _policy(tmp_path / "seed0" / "policy.safetensors", 200, seed=0)
    copied = _policy(tmp_path / "seed0" / "copied.safetensors", 200, actor_seed=5)
    assert training_record(copied) == {"episodes": 200, "seed": None}  # its own metadata: the seed unknown
