"""`jam marl`: train a BenchMARL algorithm on a scenario, then evaluate it as `jam eval` does.

A run directory results/runs/<scenario>/benchmarl_<algorithm>/seed<k>/ holds
  policy.safetensors  the policy's weights (no pickle), with run.json naming what rebuilds it;
  eval.json           the project's metrics on evaluation seed set k (``evaluation_seed``), 100
                      episodes by default, the policy acting deterministically;
  done.json           written last: a finished run is skipped when the command runs again;
  benchmarl/          BenchMARL's own folder (csv and TensorBoard logs, its config pickles): not
                      committed, not loaded.
and results/runs/<scenario>/benchmarl_<algorithm>/eval_benchmarl_<algorithm>.json aggregates the
finished seeds for `jam report` (Table III), in `jam eval`'s format.
"""
from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Callable, Optional, Sequence

import torch
from safetensors.torch import load_file, save_file

from jam_sim.config import ConfigError, ScenarioConfig, load_scenario
from jam_sim.metrics import JamMetrics

from ..evaluation.evaluate import METRICS, evaluation_seed, mean_ci, write_evaluation

CONTINUOUS_ALGORITHMS = ("mappo", "ippo", "masac", "isac", "maddpg", "iddpg")


def strategy_name(algorithm: str) -> str:
    return f"benchmarl_{algorithm}"


def _library_versions() -> dict:
    import benchmarl
    import tensordict
    import torchrl

    return {"benchmarl": benchmarl.__version__, "torchrl": torchrl.__version__, "tensordict": tensordict.__version__}


def strategy_label(algorithm: str, versions: Optional[dict] = None) -> str:
    v = versions or _library_versions()
    return f"BenchMARL {algorithm.upper()} (benchmarl {v['benchmarl']}, defaults)"


def make_experiment(scenario: str, algorithm: str, seed: int, folder: Path, episodes: int,
                    overrides: Optional[dict] = None, experiment_overrides: Optional[dict] = None,
                    loggers=("csv", "tensorboard")):
    """A BenchMARL Experiment with the library's default configs (its YAML files) for ``algorithm``
    and its MLP, stopped after ``episodes`` training episodes; ``experiment_overrides`` sets
    ExperimentConfig fields by name (an unknown name is an error)."""
    from benchmarl.algorithms import algorithm_config_registry
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from .benchmarl_task import JammingTask, LogAllJammedOnEvaluation

    if algorithm not in CONTINUOUS_ALGORITHMS:
        raise ConfigError(f"algorithm '{algorithm}': the jamming task has continuous actions; "
                         f"choose one of {', '.join(CONTINUOUS_ALGORITHMS)}")
    cfg = load_scenario(scenario, overrides or None)
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = int(episodes) * cfg.world.episode_steps
    config.loggers = list(loggers)
    config.render = False
    config.save_folder = str(folder)
    config.checkpoint_interval = 0
    config.checkpoint_at_end = False
    for key, value in (experiment_overrides or {}).items():
        if not hasattr(config, key):
            raise ConfigError(f"unknown BenchMARL experiment field '{key}'")
        setattr(config, key, value)
    folder.mkdir(parents=True, exist_ok=True)
    return Experiment(task=JammingTask.for_scenario(scenario, overrides), algorithm_config=algorithm_config_registry[
        algorithm].get_from_yaml(), model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
        seed=int(seed), config=config, callbacks=[LogAllJammedOnEvaluation()])


def evaluate_policy(cfg: ScenarioConfig, policy, seed_index: int, episodes: int, envs: int = 50,
                    on_batch: Optional[Callable[[int], None]] = None) -> dict:
    """The project's metrics of a TorchRL policy on evaluation seed set ``seed_index`` (the episodes
    `jam eval` plays for training seed ``seed_index``), acting deterministically."""
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from .torchrl_env import JammingTorchEnv

    metrics = JamMetrics(cfg.num_adversaries)
    done = 0
    while done < episodes:
        n = min(envs, episodes - done)
        env = JammingTorchEnv(cfg, n)
        seeds = torch.tensor([evaluation_seed(seed_index, done + k) for k in range(n)], dtype=torch.int64)
        td = env.reset(TensorDict({"episode_seed": seeds}, batch_size=[n]))
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            rollout = env.rollout(cfg.world.episode_steps, policy, auto_reset=False, tensordict=td,
                                  break_when_any_done=False)
        jammed_any = rollout["next", "agents", "info", "jammed_any"][:, :, 0].numpy()  # (n, T, M)
        rewards = rollout["next", "agents", "reward"][..., 0].numpy()  # (n, T, W)
        for t in range(jammed_any.shape[1]):
            metrics.add_step(jammed_any[:, t], rewards[:, t])
        metrics.end_episodes(rewards.sum(axis=(1, 2)))
        done += n
        if on_batch is not None:
            on_batch(n)
    return metrics.summary()


def _save_policy(policy, path: Path) -> None:
    tensors = {k: v.detach().contiguous().clone() for k, v in policy.state_dict().items() if torch.is_tensor(v)}
    save_file(tensors, str(path))


def load_policy(run_dir: Path):
    """Rebuild a finished run's policy: a BenchMARL experiment of the same task, algorithm and
    models (no training), with the saved weights loaded (safetensors: no code runs on load)."""
    meta = json.loads((run_dir / "run.json").read_text())
    scratch = Path(tempfile.mkdtemp(prefix="jam-marl-"))
    try:
        exp = make_experiment(meta["scenario"], meta["algorithm"], meta["seed"], scratch, 1,
                              meta.get("overrides"), meta.get("experiment_overrides"), loggers=())
        saved = load_file(str(run_dir / "policy.safetensors"))
        state = exp.policy.state_dict()  # tensors, plus TensorDict entries such as __batch_size
        expected = {k for k, v in state.items() if torch.is_tensor(v)}
        if set(saved) != expected or any(saved[k].shape != state[k].shape for k in expected):
            raise ConfigError(f"{run_dir}/policy.safetensors does not fit a {meta['algorithm']} policy of "
                              f"'{meta['scenario']}' (missing {sorted(expected - set(saved))[:3]}, unexpected "
                              f"{sorted(set(saved) - expected)[:3]})")
        state.update(saved)
        exp.policy.load_state_dict(state)
        return exp.policy, meta
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def train_one(scenario: str, algorithm: str, seed: int, episodes: int, run_dir: Path, eval_episodes: int = 100,
              overrides: Optional[dict] = None, experiment_overrides: Optional[dict] = None,
              progress: bool = True) -> dict:
    """Train, save the policy, evaluate on the project's episodes; skipped if done.json exists, and
    refused if that finished run was trained with other settings (its results would be mistaken for these)."""
    if (run_dir / "done.json").exists():
        _check_same_run(run_dir, {"episodes": episodes, "overrides": overrides or {},
                                  "experiment_overrides": experiment_overrides or {}})
        saved = json.loads((run_dir / "eval.json").read_text())
        if saved.get("eval_episodes", eval_episodes) != eval_episodes:
            raise ConfigError(f"{run_dir} was evaluated on {saved['eval_episodes']} episodes, not {eval_episodes}: "
                              "give --results another directory, or the same --eval-episodes")
        return saved
    versions = _library_versions()
    bench_dir = run_dir / "benchmarl"
    shutil.rmtree(bench_dir, ignore_errors=True)  # an interrupted run starts over (BenchMARL resumes from pickles only)
    exp = make_experiment(scenario, algorithm, seed, bench_dir, episodes, overrides, experiment_overrides)
    exp.run()
    _save_policy(exp.policy, run_dir / "policy.safetensors")
    meta = {"scenario": scenario, "algorithm": algorithm, "seed": seed, "episodes": episodes,
            "frames": exp.total_frames, "overrides": overrides or {}, "experiment_overrides": experiment_overrides or {},
            "library_versions": versions, "train_seconds": round(float(exp.total_time), 1)}
    (run_dir / "run.json").write_text(json.dumps(meta, indent=1))
    cfg = load_scenario(scenario, overrides or None)
    result = {**evaluate_policy(cfg, exp.policy, seed, eval_episodes), "seed": seed, "eval_episodes": eval_episodes}
    exp.close()
    (run_dir / "eval.json").write_text(json.dumps(result, indent=1))
    (run_dir / "done.json").write_text(json.dumps({"strategy": strategy_name(algorithm), **meta}, indent=1))
    return result


def _check_same_run(run_dir: Path, requested: dict) -> None:
    saved = json.loads((run_dir / "run.json").read_text())
    for key, value in json.loads(json.dumps(requested)).items():  # as run.json holds them
        if saved.get(key) != value:
            raise ConfigError(f"{run_dir} holds a finished run with {key} {saved.get(key)!r}, not {value!r}: "
                              "give --results another directory for these settings")


def aggregate(root: Path, scenario: str, algorithm: str, seeds: Optional[Sequence[int]] = None) -> Optional[dict]:
    """Finished seeds (of ``seeds``, default all) -> eval_<strategy>.json in `jam eval`'s format (one
    row of Table III)."""
    runs = sorted((d for d in root.glob("seed*") if (d / "done.json").exists()
                   and (seeds is None or int(d.name[4:]) in {int(k) for k in seeds})), key=lambda d: int(d.name[4:]))
    if not runs:
        return None
    per_seed = [json.loads((d / "eval.json").read_text()) for d in runs]
    metas = [json.loads((d / "run.json").read_text()) for d in runs]
    cfg = load_scenario(scenario, metas[0].get("overrides") or None)
    versions = metas[0]["library_versions"]
    out = {"strategy": strategy_name(algorithm), "label": strategy_label(algorithm, versions), "scenario": cfg.name,
           "bearing_noise_std": cfg.sensing.bearing_noise_std, "beamwidth_deg": cfg.beam.beamwidth_deg,
           "adversaries": cfg.num_adversaries, "episodes": per_seed[0]["eval_episodes"], "seeds": len(runs),
           "decentralized": True, "training_episodes": metas[0]["episodes"], "library_versions": versions,
           "acting": "deterministic"}
    for k in METRICS:
        out[k] = mean_ci([s[k] for s in per_seed])
    out["per_seed"] = [{k: s[k] for k in METRICS} for s in per_seed]
    out["policies"] = [[str(d / "policy.safetensors")] for d in runs]
    return write_evaluation(root / f"eval_{strategy_name(algorithm)}.json", out)


def run_marl(scenario: str, algorithm: str, seeds, episodes: int, results: Path, eval_episodes: int = 100,
             overrides: Optional[dict] = None, experiment_overrides: Optional[dict] = None,
             progress: bool = True) -> dict:
    root = Path(results) / scenario / strategy_name(algorithm)
    for seed in seeds:
        if progress:
            print(f"jam marl: {algorithm} on {scenario}, seed {seed}, {episodes} episodes", file=sys.stderr)
        train_one(scenario, algorithm, int(seed), episodes, root / f"seed{seed}", eval_episodes, overrides,
                  experiment_overrides, progress)
    return aggregate(root, scenario, algorithm, seeds)


def summary_table(result: dict) -> dict:
    """`jam marl`'s table: what ran, and the jamming metrics over its seeds."""
    return {k: result[k] for k in ("label", "scenario", "seeds", "training_episodes", "episodes", "all_jammed_pct",
                                   "leader_jammed_pct", "follower_jammed_pct")}
