"""Evaluations run elsewhere than this process: the seeds of `jam eval` as Ray tasks, or the
episodes through the live ROS nodes (`jam eval --live`). Both give what the in-process
jam_training.evaluation.evaluate gives for the same episodes (tests/test_cluster.py,
tests/test_equivalence.py).
"""
from __future__ import annotations

from typing import Optional

from jam_sim.config import ScenarioConfig

from ..evaluation.evaluate import (METRICS, evaluate, evaluate_seed_task, evaluation_seed, seed_ids, seed_policies,
                                   summarize)
from ..live.launcher import ScratchRunDir, run_up
from .cluster import Cluster, Job


def evaluate_on_ray(cfg: ScenarioConfig, strategy: str, episodes: int, seeds: int, policy: Optional[str] = None,
                    workers: Optional[int] = None, address: Optional[str] = None, progress: bool = True) -> dict:
    """``evaluate`` with each seed a Ray task (at most ``workers`` at a time, on the cluster at
    ``address`` or a local Ray); RuntimeError naming every seed that failed."""
    files = seed_policies(cfg, strategy, seeds, policy)
    ids = seed_ids(seeds)
    config = cfg.model_dump(mode="json")
    jobs = [Job(f"{strategy}/seed{k}", evaluate_seed_task, dict(
        config=config, strategy=strategy, seed_index=k, episodes=episodes,
        files=None if fs is None else [str(f) for f in fs])) for k, fs in zip(ids, files)]
    with Cluster(address) as cluster:
        results = cluster.run(jobs, workers, progress, unit="seed")
    failed = [r for r in results if not r.ok]
    if failed:
        raise RuntimeError("; ".join(f"{r.name}: {r.error}" for r in failed))
    return summarize(cfg, strategy, episodes, [r.value for r in results], files, ids)


def run_evaluation(cfg: ScenarioConfig, strategy: str, episodes: int, seeds: int, policy: Optional[str] = None,
                   workers: Optional[int] = None, address: Optional[str] = None, progress: bool = True) -> dict:
    """`jam eval`: in this process, or on Ray when ``workers`` or ``address`` is given."""
    if workers is None and address is None:
        return evaluate(cfg, strategy, episodes, seeds, policy, progress=progress)
    return evaluate_on_ray(cfg, strategy, episodes, seeds, policy, workers, address, progress)


def evaluate_live(cfg: ScenarioConfig, scenario: str, overrides: list, policy: str, episodes: int,
                  progress=None) -> dict:
    """``episodes`` lockstep episodes through the ROS nodes (agents in action_mode auto), seeded as
    evaluation seed set 0: the same episodes as ``evaluate``'s first seed set.  The nodes' logs are
    kept only when the run fails (UpError names them)."""
    from pathlib import Path

    from ..evaluation.policies import training_record

    with ScratchRunDir("jam_eval_live_") as run_dir:
        result = run_up(cfg, scenario, overrides, evaluation_seed(0, 0), episodes, policy, "", "lockstep", 10.0,
                        "auto", str(run_dir.path), progress=progress, scratch=True)
    trained = training_record(Path(policy)) if policy else {"episodes": 0, "seed": None}  # "": the untrained actor
    budget = {f"training_{k}": v for k, v in trained.items() if v is not None}  # as jam eval's: what is known
    return {"policy": policy, "episodes": result.get("episodes"), "seed_set": 0, **budget,
            **{k: result.get(k) for k in METRICS}, "missed_commands": result.get("missed_commands"),
            "agents": [{k: a.get(k) for k in ("agent", "policy_version", "decisions")} for a in result.get("agents", [])]}
