"""Which policy files an evaluation acts with: IPPO's per-jammer actors are found, and missing or stale
ones refused; every committed evaluation names policy files that are in the tree, beside it, and
saved at the training budget it states (so that `jam eval` on them gives its numbers); every finished
run's done.json names the policy file beside it."""
import json
from pathlib import Path

import pytest
from safetensors import safe_open

from jam_agent.checkpoint import CheckpointError, save_policy
from jam_agent.team import make_actor
from jam_sim.config import load_scenario
from jam_training.evaluation.policies import policy_files

ROOT = Path(__file__).resolve().parents[1]
# the directories `jam report` reads trained cells from (results/experiments keeps no policies)
COMMITTED_EVALUATIONS = sorted(p for pattern in ("results/runs*/**/eval*.json", "results/ablation*/**/eval*.json")
                               for p in ROOT.glob(pattern))


def _ippo_run(run: Path, episodes=(100, 100, 100)) -> Path:
    """A run directory as IPPO training leaves it: policy.safetensors and one actor per jammer, saved at
    ``episodes`` (shared file, jammer 0, jammer 1)."""
    cfg = load_scenario()
    run.mkdir(parents=True)
    names = ["policy.safetensors", "policy_jammer_0.safetensors", "policy_jammer_1.safetensors"]
    for k, (name, n) in enumerate(zip(names, episodes)):
        save_policy(run / name, make_actor(cfg, k), cfg, training_episodes=n)
    return run


def test_an_ippo_run_acts_with_each_jammers_own_actor(tmp_path):
    run = _ippo_run(tmp_path / "seed0")
    assert policy_files(str(run), "ippo", "paper_2v2", 1) == [
        [run / "policy_jammer_0.safetensors", run / "policy_jammer_1.safetensors"]]
    assert policy_files(str(run), "mappo", "paper_2v2", 1) == [[run / "policy.safetensors"]]


def test_an_ippo_run_without_its_per_jammer_actors_is_refused(tmp_path):
    run = _ippo_run(tmp_path / "seed0")
    for f in run.glob("policy_jammer_*"):
        f.unlink()
    # before, it acted with policy.safetensors (jammer 0's actor) for both jammers
    with pytest.raises(FileNotFoundError, match="policy_jammer_<w>.safetensors"):
        policy_files(str(run), "ippo", "paper_2v2", 1)


def test_a_stale_per_jammer_actor_is_refused(tmp_path):
    run = _ippo_run(tmp_path / "seed0", episodes=(5000, 400, 5000))  # jammer 0's left from a shorter run
    with pytest.raises(CheckpointError, match=r"policy_jammer_0.safetensors \(400\).*\(5000\): stale"):
        policy_files(str(run), "ippo", "paper_2v2", 1)


def test_committed_evaluations_name_their_own_current_policies():
    assert COMMITTED_EVALUATIONS, "no committed evaluations found"
    problems = []
    for e in COMMITTED_EVALUATIONS:
        saved = json.loads(e.read_text())
        for seed_files in saved.get("policies") or []:
            for name in seed_files:
                # named from the evaluation's own directory: the same on every clone and machine
                f, where = e.parent / name, f"{e.relative_to(ROOT)}: {name}"
                if Path(name).is_absolute() or len(Path(name).parts) != 2 or not f.is_file():
                    problems.append(f"{where} is not seed<k>/<file> of a policy file beside it")
                    continue
                with safe_open(str(f), framework="np") as policy:  # BenchMARL's files are not jam policies
                    trained = (policy.metadata() or {}).get("training_episodes")
                if trained is not None and trained != str(saved.get("training_episodes")):
                    problems.append(f"{where} was saved at {trained} episodes, not {saved.get('training_episodes')}")
            if saved["strategy"] == "ippo" and not all(Path(f).name.startswith("policy_jammer_") for f in seed_files):
                problems.append(f"{e.relative_to(ROOT)}: an IPPO seed evaluated without per-jammer actors")
    assert not problems, "\n".join(problems)


def test_committed_finished_runs_name_the_policy_beside_them():
    """done.json names its policy from its own directory (runs were trained in other worktrees)."""
    records = sorted(ROOT.glob("results/**/done.json"))
    assert records, "no committed finished runs found"
    problems = [f"{d.relative_to(ROOT)}: {policy!r}" for d in records
                for policy in [json.loads(d.read_text()).get("policy")]
                if isinstance(policy, str) and (Path(policy).name != policy or not (d.parent / policy).is_file())]
    assert not problems, "policy files not named as beside their done.json:\n" + "\n".join(problems)
