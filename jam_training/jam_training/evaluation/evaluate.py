"""Evaluation: jamming metrics of a strategy over evaluation episodes, mean and 95 % interval over seeds.

In this process, episode batch by episode batch on the fast core (jam_agent.episodes); the same
evaluation with its seeds as Ray tasks, or through the live ROS nodes, is
jam_training.experiments.evaluations.
"""
from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from jam_agent.episodes import run_episode_batch
from jam_sim.config import ConfigError, ScenarioConfig
from jam_sim.metrics import JamMetrics

from ..strategies import get_strategy
from .policies import (check_recipe, eval_policy, first_policy_file, make_controller, policy_files, training_record,
                       training_warnings)

METRICS = ("leader_jammed_pct", "follower_jammed_pct", "all_jammed_pct", "mean_episode_reward")
# Student t quantiles t_{0.975, n-1} for small n (the paper uses 4 seeds)
_T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228,
         15: 2.131, 20: 2.086, 30: 2.042}


def evaluation_seed(seed_index: int, episode: int) -> int:
    """Environment seed of evaluation episode ``episode`` for seed ``seed_index`` (disjoint from training)."""
    return 2_000_000_000 + 100_000 * int(seed_index) + int(episode)


def t975(n: int) -> float:
    """t_{0.975, n-1}; between table entries the smaller df is used (a wider, conservative interval)."""
    df = n - 1
    if df in _T975:
        return _T975[df]
    return _T975[max(k for k in _T975 if k <= df)]


def mean_ci(values) -> dict:
    v = np.asarray([x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))], float)
    if v.size == 0:
        return {"mean": math.nan, "ci95": math.nan, "n": 0}
    half = t975(v.size) * v.std(ddof=1) / math.sqrt(v.size) if v.size > 1 else math.nan
    return {"mean": float(v.mean()), "ci95": float(half), "n": int(v.size)}


def evaluate_seed(cfg: ScenarioConfig, strategy: str, seed_index: int, episodes: int, files, envs: int = 50,
                  on_batch=None) -> dict:
    """Metrics of one seed: its policy files (a trained strategy) on evaluation seed set ``seed_index``."""
    m = JamMetrics(cfg.num_adversaries)
    done = 0
    while done < episodes:
        n = min(envs, episodes - done)
        ctrl = make_controller(strategy, cfg, n, files)
        run_episode_batch(cfg, ctrl, [evaluation_seed(seed_index, done + k) for k in range(n)], metrics=m)
        done += n
        if on_batch is not None:
            on_batch(n)
    return m.summary()


def evaluate_seed_task(config: dict, strategy: str, seed_index: int, episodes: int, files) -> dict:
    """evaluate_seed as a Ray task: the configuration travels as a plain dict."""
    from jam_sim.config import from_dict

    return evaluate_seed(from_dict(config), strategy, seed_index, episodes, files)


def seed_ids(seeds: Union[int, Sequence[int]]) -> list[int]:
    """The seeds of an evaluation: a count n means seeds 0..n-1. Training seed k is evaluated on
    evaluation seed set k, so a seed's result does not depend on which other seeds are evaluated."""
    return list(range(seeds)) if isinstance(seeds, int) else [int(k) for k in seeds]


def seed_policies(cfg: ScenarioConfig, strategy: str, seeds: Union[int, Sequence[int]],
                  policy: Optional[str] = None) -> list:
    """Per seed, the policy files of a trained strategy's training seed; None for a baseline (which
    takes no policy: ConfigError when one is given)."""
    if not get_strategy(strategy).trained:
        if policy:
            raise ConfigError(f"strategy '{strategy}' is a baseline and acts with no policy: drop --policy {policy}, "
                              "or evaluate the policy with a trained strategy (or without --strategy)")
        return [None] * len(seed_ids(seeds))
    return policy_files(policy, strategy, cfg.name, seeds, cfg.training.recipe)


def summarize(cfg: ScenarioConfig, strategy: str, episodes: int, per_seed: list[dict], files: list,
              seeds: Optional[Sequence[int]] = None) -> dict:
    """The evaluation record (eval.json): each metric's mean and 95 % interval over the seeds."""
    s = get_strategy(strategy)
    out = {"strategy": strategy, "label": s.label, "scenario": cfg.name,
           "bearing_noise_std": cfg.sensing.bearing_noise_std, "beamwidth_deg": cfg.beam.beamwidth_deg,
           "adversaries": cfg.num_adversaries, "episodes": episodes, "seeds": len(per_seed),
           "decentralized": not s.centralized}
    for k in METRICS:
        out[k] = mean_ci([r[k] for r in per_seed])
    out["per_seed"] = [{k: r[k] for k in METRICS} for r in per_seed]
    out["seed_ids"] = list(seeds) if seeds is not None else list(range(len(per_seed)))
    if s.trained:
        out["policies"] = [[str(f) for f in fs] for fs in files]
        out["recipe"] = policies_recipe(files, cfg.training.recipe)
    return out


def policies_recipe(files: list, default: str) -> str:
    """The recipe that trained ``files``, as their metadata records it (checkpoint.recorded_recipe: paper
    for files that record none; ``default``, the scenario's, for no file or an unreadable one);
    several: their names joined by '+'."""
    from jam_agent.checkpoint import CheckpointError, read_metadata, recorded_recipe

    recipes = []
    for f in (f for fs in files for f in fs):
        try:
            recipe = recorded_recipe(read_metadata(f))  # as check_recipe reads it: none recorded is paper
        except CheckpointError:
            recipe = default
        if recipe not in recipes:
            recipes.append(recipe)
    return "+".join(recipes) or default


def write_evaluation(path: Path, record: dict) -> dict:
    """Save an evaluation record with its policy files named relative to the record's directory
    (``seed0/policy.safetensors``): the cell reads the same on any clone, and a record made in a
    worktree names no path that outlives it.  Returns what was saved."""
    base = path.parent.resolve()

    def relative(f: str) -> str:
        p = Path(f).resolve()
        return p.relative_to(base).as_posix() if p.is_relative_to(base) else str(f)

    if record.get("policies"):
        record = {**record, "policies": [[relative(f) for f in seed_files] for seed_files in record["policies"]]}
    write_json_atomically(path, record)
    return record


def write_json_atomically(path: Path, value) -> None:
    """Write JSON to a temporary file beside ``path`` and rename it: a job killed mid-write (Ctrl-C
    cancels running jobs) leaves the old file or none, never half of one."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(value, indent=1))
    os.replace(tmp, path)


def evaluate(cfg: ScenarioConfig, strategy: str, episodes: int, seeds: Union[int, Sequence[int]],
             policy: Optional[str] = None, envs: int = 50, progress: bool = True) -> dict:
    """Per seed (a count, or the training seeds): a trained strategy's policy of that training seed
    (baselines: a fresh seed set), in this process (jam_training.experiments.evaluations runs the
    seeds as Ray tasks: the same result)."""
    from tqdm import tqdm

    ids = seed_ids(seeds)
    files = seed_policies(cfg, strategy, seeds, policy)
    bar = tqdm(total=episodes * len(ids), desc=f"eval {strategy}", unit="ep", disable=not progress, file=sys.stderr)
    per_seed = [evaluate_seed(cfg, strategy, k, episodes, files[j], envs, bar.update) for j, k in enumerate(ids)]
    bar.close()
    return summarize(cfg, strategy, episodes, per_seed, files, ids)


def summary_table(result: dict, cfg: ScenarioConfig) -> dict:
    """`jam eval`'s table of an evaluation: its training budget and scale (evaluation_scale), then
    each metric as mean +- 95 % interval."""
    table = {"strategy": result["label"], "scenario": cfg.name, "p_m": cfg.sensing.bearing_noise_std,
             "budget": evaluation_scale(result)}
    if result.get("overrides"):
        table["overrides (--set)"] = ", ".join(f"{k}={v}" for k, v in sorted(result["overrides"].items()))
    for k in METRICS:
        m = result[k]
        table[k] = f"{m['mean']:.2f} +- {m['ci95']:.2f}" if m["n"] > 1 else f"{m['mean']:.2f}"
    return table


def training_budget(result: dict) -> dict:
    """What trained the policies of an evaluation record (summarize's), as `jam eval` records it:
    ``interval_over`` - "evaluation sets" when one policy acted on every seed (a file, one run, a
    baseline: its seeds are evaluation seed sets), else "training seeds" (each seed's run on its own
    set) - and, where their files or runs' done.json say it, ``training_episodes`` (one budget; 0 for
    a baseline), ``training_episodes_per_seed`` (budgets that differ), ``training_seed`` (one policy)
    or ``training_seeds``."""
    files = result.get("policies")
    if files is None:  # a baseline: not trained
        return {"training_episodes": 0, "interval_over": "evaluation sets"}
    one = len({tuple(fs) for fs in files}) == 1
    records = [training_record(Path(fs[0])) for fs in (files[:1] if one else files)]  # a run's first file: its own
    out = {"interval_over": "evaluation sets" if one else "training seeds"}
    budgets = [r["episodes"] for r in records]
    if None not in budgets:
        if len(set(budgets)) == 1:
            out["training_episodes"] = budgets[0]
        else:
            out["training_episodes_per_seed"] = budgets
    seeds = [r["seed"] for r in records]
    if one and seeds[0] is not None:
        out["training_seed"] = seeds[0]
    elif not one and None not in seeds:
        out["training_seeds"] = seeds
    return out


def evaluation_scale(result: dict) -> str:
    """One line of what was evaluated, in report's words: the training budget ("training budget
    unknown" where nothing records it), the evaluation episodes per set, and what the interval is over."""
    n, sets = result["seeds"], f"{result['seeds']} evaluation set{'' if result['seeds'] == 1 else 's'}"
    # a record labelled() did not see: a baseline's seeds are evaluation sets, trained runs' their seeds
    over = result.get("interval_over", "training seeds" if "policies" in result else "evaluation sets")
    if "policies" not in result:
        trained = "not trained (baseline)"
    elif result.get("untrained"):
        trained = "not trained (untrained actor)"
    elif over == "evaluation sets":
        episodes, seed = result.get("training_episodes"), result.get("training_seed")
        trained = "training budget unknown" if episodes is None else \
            f"policy trained {episodes} episodes" + ("" if seed is None else f" (seed {seed})")
    else:
        seeds = result.get("training_seeds") or result.get("seed_ids")
        which = f" (seeds {', '.join(map(str, seeds))})" if seeds else ""
        if "training_episodes" in result:
            trained = f"{n} policies trained {result['training_episodes']} episodes each{which}"
        elif "training_episodes_per_seed" in result:
            trained = f"{n} policies trained {', '.join(map(str, result['training_episodes_per_seed']))} episodes{which}"
        else:
            trained = f"{n} policies{which}, training budget unknown"
        sets = f"{n} training seeds, each on its own evaluation set"
    interval = "no interval" if n == 1 else f"interval over {over}"
    return f"{trained}; {result['episodes']} eval episode{'' if result['episodes'] == 1 else 's'} x {sets}; {interval}"


def run_in_process(cfg: ScenarioConfig, episodes: int, envs: int, seed: int, deterministic: Optional[bool],
                   policy_seed: int = 0, progress: bool = True, policy: Optional[str] = None) -> dict:
    """`jam sim`: episodes in batches of ``envs`` on the fast in-process core, acted by the
    ``policy`` file (CheckpointError when it does not fit ``cfg``) or an untrained actor; episode k
    uses seed ``seed + k``. ``deterministic`` None: as an agent acts by default, in the mode the
    policy file recommends (the untrained actor samples)."""
    from tqdm import tqdm

    from jam_agent.checkpoint import load_policy
    from jam_agent.team import JammerTeam, make_actor

    loaded = load_policy(policy, cfg) if policy else None
    actor = loaded.actor if loaded else make_actor(cfg, policy_seed)
    if deterministic is None:
        deterministic = loaded is not None and loaded.acting_mode == "deterministic"
    metrics = JamMetrics(cfg.num_adversaries)
    bar = tqdm(total=episodes, desc="episodes", unit="ep", disable=not progress, file=sys.stderr)
    done = 0
    while done < episodes:
        n = min(envs, episodes - done)
        team = JammerTeam(cfg, actor, n, deterministic=deterministic)
        run_episode_batch(cfg, team, seed + done + np.arange(n), metrics=metrics)
        done += n
        bar.update(n)
    bar.close()
    return {"scenario": cfg.name, "policy": f"{policy} (version {loaded.version})" if loaded else
            f"untrained actor (seed {policy_seed})",
            "deterministic": deterministic, **metrics.summary()}


@dataclass
class EvalPlan:
    """What `jam eval` evaluates: the strategy, its policy argument, and what to warn about first."""
    strategy: str
    policy: Optional[str]
    untrained: bool  # no policy given or shipped for the scenario: the agents' untrained seeded actor
    warnings: list[str] = field(default_factory=list)

    @property
    def live_policy(self) -> str:
        """The agents' policy_path: one file (a run's or the first seed's), "" (their own fallback:
        the untrained actor) when there is none."""
        return "" if self.untrained or not self.policy else str(first_policy_file(self.policy))

    def labelled(self, result: dict) -> dict:
        """``result`` with what trained its policies (training_budget), and the untrained actor named."""
        if self.untrained:
            return result | {"label": "untrained actor (policy seed 0)", "policies": [["untrained-seed0"]] * result["seeds"],
                             "untrained": True, "training_episodes": 0, "interval_over": "evaluation sets"}
        return result | training_budget(result)


def eval_plan(cfg: ScenarioConfig, strategy: Optional[str], policy: Optional[str], noise: Optional[float],
              own_noise: float, seeds: int, scratch: Path, recipe: Optional[str] = None) -> EvalPlan:
    """`jam eval`'s plan (evaluation.policies.eval_policy), its policy files resolved up front (a
    missing run, a baseline given a policy, a policy another strategy made or another ``recipe`` -
    the one asked for, --recipe - trained: ConfigError), with a warning for each policy used outside
    its training scenario, or for the untrained actor (made under ``recipe``: no file of its own)."""
    from jam_agent.checkpoint import CheckpointError, load_acting_policy
    from jam_agent.policies import no_default_warning

    strategy, policy, untrained = eval_policy(cfg, strategy, policy, noise, own_noise, scratch)
    try:
        files = list(dict.fromkeys(f for fs in seed_policies(cfg, strategy, seeds, policy) if fs for f in fs))
        for f in files:  # read now (numpy, no torch): a corrupt or unfitting file is refused before anything runs
            load_acting_policy(str(f), cfg, get_strategy(strategy).observation)
    except (FileNotFoundError, CheckpointError) as e:
        raise ConfigError(str(e)) from None
    if not untrained:
        check_recipe(files, recipe)
    warnings = [no_default_warning(cfg)] if untrained else training_warnings(cfg, files)
    return EvalPlan(strategy, policy, untrained, [f"jam eval: warning: {w}" for w in warnings])
