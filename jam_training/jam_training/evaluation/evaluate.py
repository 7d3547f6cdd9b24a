"""Evaluation: jamming metrics of a strategy over evaluation episodes, mean and 95 % interval over seeds."""
from __future__ import annotations

import math
import sys
from typing import Optional

import numpy as np

from jam_sim.config import ScenarioConfig
from jam_sim.metrics import JamMetrics

from .rollout import run_episode_batch
from .strategies import LABELS, TRAINED, make_controller, policy_files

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


def _evaluate_seed_task(config: dict, strategy: str, seed_index: int, episodes: int, files) -> dict:
    """evaluate_seed as a Ray task: the configuration travels as a plain dict."""
    from jam_sim.config import from_dict

    return evaluate_seed(from_dict(config), strategy, seed_index, episodes, files)


def evaluate(cfg: ScenarioConfig, strategy: str, episodes: int, seeds: int, policy: Optional[str] = None,
             envs: int = 50, progress: bool = True, workers: Optional[int] = None,
             address: Optional[str] = None) -> dict:
    """Per seed: a trained strategy's policy of that training seed (baselines: a fresh seed set).

    With ``workers`` or ``address``, the seeds run as Ray tasks; the result is the same."""
    from tqdm import tqdm

    recipe = cfg.training.recipe
    files = policy_files(policy, strategy, cfg.name, seeds, recipe) if strategy in TRAINED else [None] * seeds
    if workers is not None or address is not None:
        from .cluster import Cluster, Job

        config = cfg.model_dump(mode="json")
        jobs = [Job(f"{strategy}/seed{j}", _evaluate_seed_task, dict(
            config=config, strategy=strategy, seed_index=j, episodes=episodes,
            files=None if files[j] is None else [str(f) for f in files[j]])) for j in range(seeds)]
        with Cluster(address) as cluster:
            results = cluster.run(jobs, workers, progress, unit="seed")
        failed = [r for r in results if not r.ok]
        if failed:
            raise RuntimeError("; ".join(f"{r.name}: {r.error}" for r in failed))
        per_seed = [r.value for r in results]
    else:
        bar = tqdm(total=episodes * seeds, desc=f"eval {strategy}", unit="ep", disable=not progress, file=sys.stderr)
        per_seed = [evaluate_seed(cfg, strategy, j, episodes, files[j], envs, bar.update) for j in range(seeds)]
        bar.close()
    out = {"strategy": strategy, "label": LABELS[strategy], "scenario": cfg.name,
           "bearing_noise_std": cfg.sensing.bearing_noise_std, "beamwidth_deg": cfg.beam.beamwidth_deg,
           "adversaries": cfg.num_adversaries, "episodes": episodes, "seeds": seeds,
           "decentralized": strategy != "oracle"}
    for k in METRICS:
        out[k] = mean_ci([s[k] for s in per_seed])
    out["per_seed"] = [{k: s[k] for k in METRICS} for s in per_seed]
    if strategy in TRAINED:
        out["policies"] = [[str(f) for f in fs] for fs in files]
        out["recipe"] = recipe
    return out


def ship_policy(cfg: ScenarioConfig, policy: str, out: Optional[str], episodes: int = 100,
                progress: bool = True) -> dict:
    """Copy ``policy`` to the shipped default (or ``out``), recording the acting mode that jams
    more all adversaries on evaluation seed set 0; agents with action_mode auto then act in it."""
    from pathlib import Path

    from jam_agent.checkpoint import load_policy, save_policy
    from jam_agent.policies import DEFAULT_POLICY

    scores = {mode: evaluate(cfg, strat, episodes, 1, policy, progress=progress)["all_jammed_pct"]["mean"]
              for mode, strat in (("stochastic", "mappo"), ("deterministic", "mappo_det"))}
    mode = max(scores, key=scores.get)
    ckpt = load_policy(policy, cfg)
    meta = {k: v for k, v in ckpt.metadata.items() if k in ("strategy", "recipe", "seed", "scenario_config")}
    target = Path(out) if out else DEFAULT_POLICY
    version = save_policy(target, ckpt.actor, cfg, int(ckpt.metadata["training_episodes"]),
                          ckpt.metadata["observation"], extra_metadata={**meta, "acting_mode": mode,
                                                                        "shipped_from": str(policy)})
    return {"policy": str(target), "version": version, "acting_mode": mode,
            **{f"all_jammed_pct_{m}": v for m, v in scores.items()}, "episodes": episodes}


def evaluate_live(cfg: ScenarioConfig, scenario: str, overrides: list, policy: str, episodes: int,
                  progress=None) -> dict:
    """``episodes`` lockstep episodes through the ROS nodes (agents in action_mode auto), seeded as
    evaluation seed set 0: the same episodes as ``evaluate``'s first seed set."""
    from .launcher import run_up

    result = run_up(cfg, scenario, overrides, evaluation_seed(0, 0), episodes, policy, "", "lockstep", 10.0,
                    False, None, progress=progress)
    return {"policy": policy, "episodes": result.get("episodes"), "seed_set": 0,
            **{k: result.get(k) for k in METRICS}, "missed_commands": result.get("missed_commands"),
            "agents": [{k: a.get(k) for k in ("agent", "policy_version", "decisions")} for a in result.get("agents", [])]}
