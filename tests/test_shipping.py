"""The shipped default policies: one per scenario, written by `jam ship` into the source tree (never the
install space), compared with the default they replace; `jam eval` and the agent core say when a policy
is used outside its training scenario; `jam eval` labels a policy by its own file."""
import hashlib
import json
import shutil
from pathlib import Path

import pytest

import jam_agent.checkpoint as checkpoint
import jam_agent.policies as policies
from jam_agent.agent_core import AgentCore
from jam_agent.checkpoint import (Mismatch, load_policy, read_metadata, save_policy, scenario_differences,
                                  training_mismatches)
from jam_agent.policies import default_policy_path, repository_root, source_policy_dir
from jam_agent.team import make_actor
from jam_sim.config import ConfigError, load_scenario
from jam_training.cli import main
from jam_training.evaluation import shipping
from jam_training.evaluation.evaluate import evaluate
from jam_training.evaluation.policies import default_strategy_and_policy

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "results" / "runs"
SHORT = ["--episodes", "1", "--set", "world.episode_steps=30"]  # quick evaluations (1 episode of 30 steps)
# the 2v2 default the docs' numbers describe (commit a41c72c): it must stay this file
DEFAULT_2V2_SHA256 = "a18e9059bd6053a5e03603cd31a966a8cfbf5e5e3a6f09ef632272289d5497fd"


def _untrained(path: Path, scenario="paper_2v2") -> Path:
    cfg = load_scenario(scenario)
    save_policy(path, make_actor(cfg, 3), cfg, extra_metadata={"strategy": "mappo"})
    return path


# -- 1. jam ship: per scenario, into the source tree, compared with what it replaces -------------
def test_ship_writes_the_scenarios_own_default_into_the_source_tree_even_when_run_from_an_install(monkeypatch,
                                                                                                  tmp_path):
    """jam_agent imported from ros_ws/install (not a symlink install) used to make `jam ship` overwrite
    the installed, scenario-blind default_paper_2v2.safetensors."""
    monkeypatch.delenv("JAM_ROOT", raising=False)
    install = ROOT / "ros_ws/install/jam_agent/lib/python3.11/site-packages/jam_agent/policies"
    assert source_policy_dir(install) == ROOT / "jam_agent" / "jam_agent" / "policies"
    # a package outside any checkout: the venv env.sh activates (<root>/.venv) names the checkout
    monkeypatch.setattr(policies, "POLICY_DIR", tmp_path / "site-packages" / "jam_agent" / "policies")
    monkeypatch.setenv("VIRTUAL_ENV", str(ROOT / ".venv"))
    assert repository_root() == ROOT
    target = shipping.ship_target(load_scenario("paper_2v3"), None)
    assert target == ROOT / "jam_agent/jam_agent/policies/default_paper_2v3.safetensors"
    monkeypatch.delenv("VIRTUAL_ENV")
    with pytest.raises(ConfigError, match="--out"):
        shipping.ship_target(load_scenario("paper_2v3"), None)
    monkeypatch.setenv("JAM_ROOT", str(ROOT))  # env.sh's: the checkout, whatever jam_agent's location
    assert shipping.ship_target(load_scenario("paper_2v3"), None) == target


def test_ship_refuses_to_replace_a_default_with_one_that_jams_less_unless_forced(tmp_path, capsys):
    target = tmp_path / "default.safetensors"
    shutil.copy(default_policy_path("paper_2v2"), target)
    before = target.read_bytes()
    weaker = _untrained(tmp_path / "untrained.safetensors")
    assert main(["ship", "--policy", str(weaker), "--out", str(target), *SHORT]) == 2
    message = capsys.readouterr().err
    assert "not shipped" in message and "less than the" in message and "--force" in message
    assert target.read_bytes() == before
    assert main(["ship", "--policy", str(weaker), "--out", str(target), *SHORT, "--json"]) == 2
    capsys.readouterr()

    assert main(["ship", "--policy", str(weaker), "--out", str(target), *SHORT, "--force", "--json"]) == 0
    out = capsys.readouterr()
    result = json.loads(out.out)
    old = result["replaced"]
    assert old["version"] == "c634a64b9ebe" and old["acting_mode"] == "deterministic"
    assert result["forced"] and old["all_jammed_pct"] > result["all_jammed_pct"]
    assert (f"version c634a64b9ebe (deterministic): all jammed {old['all_jammed_pct']:.2f} % -> "
            f"{result['all_jammed_pct']:.2f} % (--force" in out.err)
    assert read_metadata(target)["version"] == result["version"] == load_policy(weaker).version


def test_ship_refuses_a_policy_of_another_scenario_before_evaluating_anything(monkeypatch, tmp_path):
    monkeypatch.setattr(shipping, "evaluate", lambda *a, **k: pytest.fail("evaluated a policy that does not fit"))
    with pytest.raises(ConfigError, match="trained for 3 adversaries, scenario has 2"):
        shipping.ship_policy(load_scenario("paper_2v2"), str(RUNS / "paper_2v3/mappo_best/seed0/policy.safetensors"),
                             str(tmp_path / "x.safetensors"))
    ippo = RUNS / "paper_2v2/ippo/seed0/policy.safetensors"
    with pytest.raises(ConfigError, match="'ippo' policy: a shipped default is one shared MAPPO actor"):
        shipping.ship_policy(load_scenario("paper_2v2"), str(ippo), str(tmp_path / "x.safetensors"))
    assert not (tmp_path / "x.safetensors").exists()


def test_ship_into_an_empty_place_says_nothing_was_replaced_and_records_the_training_scenario(tmp_path, capsys):
    policy = RUNS / "paper_2v2_pm0.2/mappo_best/seed0/policy.safetensors"  # trained at p_m 0.2
    target = tmp_path / "default.safetensors"
    assert main(["ship", "--policy", str(policy), "--out", str(target), *SHORT]) == 0
    err = capsys.readouterr().err
    assert "none replaced" in err and "sensing.bearing_noise_std: trained 0.2, now 0.1" in err
    recorded = json.loads(read_metadata(target)["scenario_config"])
    assert recorded["sensing"]["bearing_noise_std"] == 0.2 and recorded["training"]["recipe"] == "best"


# -- 2. a default per scenario; none: the untrained actor, with a warning -----------------------
def test_every_preset_with_a_shipped_default_fits_it_and_the_2v2_default_is_unchanged():
    assert hashlib.sha256(default_policy_path("paper_2v2").read_bytes()).hexdigest() == DEFAULT_2V2_SHA256
    assert default_policy_path() == default_policy_path("paper_2v2")  # the callers that name no scenario
    for name in ("paper_2v2", "paper_2v3", "paper_2v4"):
        path = default_policy_path(name)
        assert path is not None and path.name == f"default_{name}.safetensors", name
        ckpt = load_policy(path, load_scenario(name))  # refused if it did not fit
        assert ckpt.metadata["recipe"] == "best" and ckpt.acting_mode == "deterministic", name
    assert default_policy_path("paper_2v2_beam15") is None
    assert default_policy_path("../etc/passwd") is None


def test_eval_of_a_2v3_scenario_acts_with_its_own_default(capsys):
    """Before: default_paper_2v2.safetensors does not fit scenario 'paper_2v3'."""
    assert main(["eval", "--scenario", "paper_2v3", "--seeds", "1", *SHORT, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["policies"] == [[str(default_policy_path("paper_2v3"))]]
    assert result["label"] == "MAPPO (deterministic)" and result["recipe"] == "best"


def test_eval_without_a_default_for_the_scenario_uses_the_untrained_actor_and_says_so(capsys):
    assert default_strategy_and_policy(None, load_scenario("paper_2v2_beam15")) == ("mappo", "")
    assert main(["eval", "--scenario", "paper_2v2_beam15", "--seeds", "1", *SHORT, "--json"]) == 0
    out = capsys.readouterr()
    result = json.loads(out.out)
    assert result["label"] == "untrained actor (policy seed 0)" and result["policies"] == [["untrained-seed0"]]
    assert "untrained seeded actor" in out.err and "--policy" in out.err
    assert "results/runs/paper_2v2_beam15/mappo_best/seed<k>" in out.err
    # on a cluster the untrained actor's scratch file is out of the workers' reach: refused, before Ray
    assert main(["eval", "--scenario", "paper_2v2_beam15", "--seeds", "1", *SHORT, "--address", "10.0.0.9:6379"]) == 2
    assert "give --policy (a path every worker reads)" in capsys.readouterr().err


# -- 3. used outside its training scenario: named, field by field ------------------------------
def test_scenario_differences_name_each_training_relevant_field():
    trained = load_scenario("paper_2v2", recipe="best")
    now = trained.with_overrides({"sensing.bearing_noise_std": 0.2, "beam.beamwidth_deg": 15.0,
                                  "world.episode_steps": 50, "filter.process_noise_std": 0.03})
    assert scenario_differences(trained, now) == [Mismatch("beam.beamwidth_deg", 30.0, 15.0),
                                                  Mismatch("sensing.bearing_noise_std", 0.1, 0.2)]
    assert str(scenario_differences(trained, now)[1]) == "sensing.bearing_noise_std: trained 0.1, now 0.2"
    assert scenario_differences(trained, trained.with_overrides({"world.episode_steps": 50})) == []


def test_training_mismatches_of_committed_policies_and_the_default():
    meta = read_metadata(default_policy_path("paper_2v2"))  # it records no scenario_config: its preset
    assert training_mismatches(meta, load_scenario("paper_2v2")) == []
    assert [m.field for m in training_mismatches(meta, load_scenario("paper_2v2_beam15"))] == ["beam.beamwidth_deg"]
    cell = RUNS / "paper_2v2_pm0.2/mappo_best/seed0/policy.safetensors"  # the sweep's cell at p_m 0.2
    at = load_scenario("paper_2v2", {"sensing.bearing_noise_std": 0.2})
    assert training_mismatches(read_metadata(cell), at, cell) == []
    assert training_mismatches(read_metadata(cell), load_scenario("paper_2v2"), cell) == [
        Mismatch("sensing.bearing_noise_std", 0.2, 0.1)]


def test_agent_core_lists_where_its_policy_was_trained_otherwise():
    core = AgentCore(load_scenario("paper_2v2", {"sensing.bearing_noise_std": 0.2}), 0, 0)
    assert core.training_mismatches == []  # the untrained actor
    core.load(str(default_policy_path("paper_2v2")), immediate=True)
    assert core.training_mismatches == ["sensing.bearing_noise_std: trained 0.1, now 0.2"]
    core = AgentCore(load_scenario("paper_2v2"), 1, 0)
    core.load(str(default_policy_path("paper_2v2")), immediate=True)
    assert core.training_mismatches == []


def test_eval_at_another_noise_warns_that_the_default_was_trained_at_another(capsys):
    assert main(["eval", "--noise", "0.2", "--seeds", "1", *SHORT, "--json"]) == 0
    assert "sensing.bearing_noise_std: trained 0.1, now 0.2" in capsys.readouterr().err
    # the sweep's own cell at p_m 0.2: trained there, nothing to warn about
    assert main(["eval", "--strategy", "mappo_det", "--recipe", "best", "--noise", "0.2", "--seeds", "1", *SHORT]) == 0
    assert "outside what it was trained on" not in capsys.readouterr().err


# -- 4. labels from the policy file; a baseline takes no policy ---------------------------------
def test_the_recipe_of_an_evaluation_is_the_policy_files():
    """Before: "paper", the configuration's, for the shipped best-recipe default."""
    cfg = load_scenario("paper_2v2", {"world.episode_steps": 30})
    assert cfg.training.recipe == "paper"
    assert evaluate(cfg, "mappo_det", 1, 1, str(default_policy_path("paper_2v2")), progress=False)["recipe"] == "best"


@pytest.mark.parametrize("strategy, says", [
    ("ippo", "is a 'mappo' policy, not a 'ippo' one: evaluate it with --strategy mappo or --strategy mappo_det"),
    ("heuristic", "strategy 'heuristic' is a baseline and acts with no policy"),
])
def test_eval_refuses_a_policy_the_strategy_would_mislabel_or_ignore(strategy, says, capsys):
    policy = RUNS / "paper_2v2/mappo_best/seed1/policy.safetensors"
    assert main(["eval", "--strategy", strategy, "--policy", str(policy), "--seeds", "1", *SHORT]) == 2
    assert says in capsys.readouterr().err


# -- 5. --policy DIR without --strategy ---------------------------------------------------------
@pytest.mark.parametrize("policy, strategy, first", [
    ("paper_2v2/mappo_best", "mappo", "paper_2v2/mappo_best/seed0/policy.safetensors"),  # a root of seed*/ runs
    ("paper_2v2/mappo_best/seed1", "mappo", "paper_2v2/mappo_best/seed1/policy.safetensors"),  # a run dir
    ("paper_2v2/ippo", "ippo", "paper_2v2/ippo/seed0/policy_jammer_0.safetensors"),
    # an IPPO run's policy.safetensors: the run's actor per jammer, not jammer 0's for all
    ("paper_2v2/ippo/seed0/policy.safetensors", "ippo", "paper_2v2/ippo/seed0/policy_jammer_0.safetensors"),
])
def test_eval_of_a_run_directory_without_strategy_acts_as_its_files_say(policy, strategy, first, capsys):
    """Before: "<dir>: no such checkpoint file"."""
    assert main(["eval", "--policy", str(RUNS / policy), "--seeds", "1", *SHORT, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["strategy"] == strategy and result["policies"][0][0] == str(RUNS / first)
    if strategy == "ippo":
        assert result["policies"][0][1] == str(RUNS / first).replace("jammer_0", "jammer_1")


def test_a_saved_policy_is_readable_by_everyone_the_umask_allows(tmp_path):
    """safetensors writes its files 0600: a default shipped so, and installed, was its owner's only."""
    path = _untrained(tmp_path / "p.safetensors")
    assert path.stat().st_mode & 0o777 == 0o666 & ~checkpoint._umask()
