"""Which policy files a strategy acts with, and the controller that acts with them.

A trained strategy (jam_training.strategies) acts through a JammerTeam on checkpoints found under
results/runs (or given); a baseline is a controller of jam_agent.baselines.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence, Union

from jam_agent.baselines import make_baseline
from jam_agent.checkpoint import CheckpointError, load_policy, read_metadata
from jam_agent.policies import default_policy_path
from jam_agent.team import JammerTeam
from jam_sim.config import ConfigError, ScenarioConfig

from ..strategies import get_strategy

RUNS = Path("results/runs")


def cell_key(scenario: str, noise: Optional[float] = None) -> str:
    """The directory of a sweep's cell of ``scenario`` at p_m ``noise`` (None: the scenario's own)."""
    return scenario if noise is None else f"{scenario}_pm{float(noise):g}"


def default_runs(strategy: str, scenario: str, recipe: str = "paper", noise: Optional[float] = None) -> Path:
    """Where a sweep saves a trained strategy's runs: results/runs/<scenario>[_pm<noise>]/<strategy
    run>[_<recipe>]/ (absolute, so that a Ray worker started elsewhere finds the same files)."""
    return (RUNS / cell_key(scenario, noise) / get_strategy(strategy).dir_name(recipe)).resolve()


def policy_files(policy: Optional[str], strategy: str, scenario: str, seeds: Union[int, Sequence[int]],
                 recipe: str = "paper") -> list[list[Path]]:
    """Per training seed, the checkpoint(s) to act with: one shared file, or one per jammer (IPPO).

    ``policy`` is a file (used for every seed), a run directory (policy.safetensors), or a root
    holding seed*/ run directories; default: default_runs(strategy, scenario, recipe).
    ``seeds``: how many (the first runs found), or which training seeds (their seed<k>/ runs).
    """
    s = get_strategy(strategy)
    root = Path(policy).resolve() if policy else default_runs(strategy, scenario, recipe)
    count = seeds if isinstance(seeds, int) else len(seeds)
    if root.is_file():
        return [[root]] * count
    runs = [root] if (root / "policy.safetensors").exists() else sorted(
        (d for d in root.glob("seed*") if (d / "policy.safetensors").exists()), key=lambda d: int(d.name[4:]))
    if not runs:
        raise FileNotFoundError(f"no trained '{s.run_name}' policy under {root} (train one with `jam train`)")
    if not isinstance(seeds, int) and runs != [root]:  # exactly these seeds' runs, whichever others exist
        found = {d.name: d for d in runs}
        missing = [f"seed{k}" for k in seeds if f"seed{k}" not in found]
        if missing:
            raise FileNotFoundError(f"no trained '{s.run_name}' run {', '.join(missing)} under {root}")
        runs = [found[f"seed{k}"] for k in seeds]
    if len(runs) < count:
        raise FileNotFoundError(f"{count} seeds asked, {len(runs)} trained '{s.run_name}' runs under {root}")
    return [jammer_policy_files(d) if s.trainer == "ippo" else [d / "policy.safetensors"] for d in runs[:count]]


def jammer_policy_files(run: Path) -> list[Path]:
    """An IPPO run's actors, policy_jammer_<w>.safetensors in jammer order.  Missing ones, or ones saved
    at another point of training than the run's policy.safetensors (a stale copy), are refused: either
    would otherwise evaluate as that run with other actors."""
    files = sorted(run.glob("policy_jammer_*.safetensors"), key=lambda f: int(f.stem.rsplit("_", 1)[1]))
    if not files:
        raise FileNotFoundError(f"{run}: no policy_jammer_<w>.safetensors (an IPPO run has an actor per jammer)")
    trained = read_metadata(run / "policy.safetensors").get("training_episodes")
    saved_at = {f.name: read_metadata(f).get("training_episodes") for f in files}
    stale = [f"{name} ({n})" for name, n in saved_at.items() if n != trained]
    if stale:
        raise CheckpointError(f"{run}: {', '.join(stale)} saved at other training episodes than "
                              f"policy.safetensors ({trained}): stale per-jammer policies")
    return files


def make_controller(strategy: str, cfg: ScenarioConfig, num_envs: int, files: Optional[list[Path]] = None):
    """A controller for ``num_envs`` environments: a JammerTeam on ``files`` (a trained strategy) or
    the baseline."""
    s = get_strategy(strategy)
    if not s.trained:
        return make_baseline(strategy, cfg, num_envs)
    actors = [load_policy(f, cfg, s.observation).actor for f in files]
    return JammerTeam(cfg, actors[0] if len(actors) == 1 else actors, num_envs, deterministic=s.deterministic,
                      observation=s.observation)


def default_strategy_and_policy(policy: Optional[str]) -> tuple[str, str]:
    """No strategy given: ``policy`` (else the shipped default) in the mode a live agent with
    action_mode auto acts in - the mode recorded in the file."""
    policy = policy or str(default_policy_path() or "")
    if not policy:
        raise ConfigError("no --strategy, no --policy and no shipped default policy")
    try:
        mode = load_policy(policy).acting_mode
    except CheckpointError as err:
        raise ConfigError(str(err)) from None
    return ("mappo_det" if mode == "deterministic" else "mappo"), policy
