"""Training runs: in-process collection + PPO updates, resumable, with CSV/TensorBoard logs.

A run directory holds:
  checkpoint.safetensors  actor(s) + critic(s) + optimizer state + metadata (resume from here)
  policy.safetensors      the shared actor alone, for agent nodes (IPPO: policy_jammer_<w>.safetensors)
  curve.csv               one row per update: episodes, jamming metrics of the collected batch, losses
  imitation.json          the warm start's teacher, episodes and fit (training.imitation_teacher only)
  done.json               written when the run has finished all its episodes, with the platform
                          that finished it (torch's CPU kernels round differently per instruction set);
                          it names the policy file relative to its own directory
"""
from __future__ import annotations

import contextlib
import csv
import fcntl
import json
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from jam_agent.checkpoint import CheckpointError, load_policy, read_metadata, save_policy
from jam_agent.team import JammerTeam, actor_input_dim
from jam_sim.config import ConfigError, ScenarioConfig, from_dict
from jam_sim.world import global_state_dim

from ..strategies import training_strategy
from .imitation import imitation_warm_start
from .mappo import Learner
from .rollouts import RolloutBatch, collect, training_seed

METRIC_FIELDS = ["leader_jammed_pct", "follower_jammed_pct", "all_jammed_pct", "mean_episode_reward"]
STAT_FIELDS = ["actor_loss", "value_loss", "entropy", "approx_kl", "clip_frac", "explained_variance",
               "actor_grad_norm", "critic_grad_norm", "policy_std", "surrogate_gain"]
CURVE_FIELDS = ["update", "episodes", *METRIC_FIELDS, *STAT_FIELDS, "seconds"]

# Where a refused request can go instead (the run directory comes from jam train's --out, or from
# the results root of jam sweep / jam ablate)
_ELSEWHERE = "train it in another directory (jam train --out, jam sweep / jam ablate --results)"

# Fields that do not change what a run learns: how often it checkpoints, and the default budget
# (the total it trains to is checked on its own)
_BOOKKEEPING = ("training.checkpoint_every", "training.episodes")


@dataclass
class RunPaths:
    root: Path

    @property
    def checkpoint(self) -> Path:
        return self.root / "checkpoint.safetensors"

    @property
    def policy(self) -> Path:
        return self.root / "policy.safetensors"

    def jammer_policy(self, w: int) -> Path:
        return self.root / f"policy_jammer_{w}.safetensors"

    @property
    def curve(self) -> Path:
        return self.root / "curve.csv"

    @property
    def done(self) -> Path:
        return self.root / "done.json"

    @property
    def imitation(self) -> Path:
        return self.root / "imitation.json"


def new_learner(cfg: ScenarioConfig, strategy: str, seed: int) -> Learner:
    s = training_strategy(strategy)
    return Learner.create(s.trainer, actor_input_dim(cfg, s.observation), cfg.num_jammers, cfg.policy, cfg.training,
                          seed, encoding=cfg.filter.encoding, state_dim=global_state_dim(cfg),
                          process_noise_std=cfg.filter.process_noise_std)


def save_learner(path: Path, learner: Learner, cfg: ScenarioConfig, strategy: str, observation: str,
                 seed: int, total: Optional[int] = None) -> str:
    """Resume state; ``total``: the episodes the run trains to, which its schedules count towards."""
    tensors, state_meta = learner.state_tensors()
    if total is not None:
        state_meta = {**state_meta, "episodes_total": int(total)}
    return save_policy(path, learner.actors[0], cfg, training_episodes=learner.episodes, observation=observation,
                       extra=tensors,
                       extra_metadata={"strategy": strategy, "updates": learner.updates, "seed": seed,
                                       "learner_mode": learner.mode, "num_jammers": len(cfg.world.jammers),
                                       "recipe": cfg.training.recipe, "config": cfg.model_dump_json(),
                                       **state_meta})


def load_learner(path: Path, cfg: ScenarioConfig, strategy: str, seed: int) -> Learner:
    """Resume state; refused when the checkpoint was made with another configuration."""
    ckpt = load_policy(path, cfg, training_strategy(strategy).observation)
    if ckpt.metadata.get("strategy", strategy) != strategy:
        raise CheckpointError(f"{path} is a '{ckpt.metadata['strategy']}' run, not '{strategy}'")
    saved = ckpt.metadata.get("config")
    if saved is not None and saved != cfg.model_dump_json():
        raise CheckpointError(f"{path} was trained with another configuration (recipe "
                              f"'{ckpt.metadata.get('recipe', 'paper')}'); resume it with that one, or {_ELSEWHERE}")
    learner = new_learner(cfg, strategy, seed)
    learner.actors[0].load_state_dict(ckpt.actor.state_dict())
    if ckpt.extra:
        try:
            learner.load_state_tensors(ckpt.extra, ckpt.metadata)
        except (KeyError, ValueError, RuntimeError) as err:
            raise CheckpointError(f"{path}: resume state does not fit this learner ({err})") from None
    learner.episodes = int(ckpt.metadata["training_episodes"])
    learner.updates = int(ckpt.metadata.get("updates", "0"))
    return learner


def export_policies(paths: RunPaths, learner: Learner, cfg: ScenarioConfig, observation: str, strategy: str) -> str:
    meta = {"strategy": strategy, "recipe": cfg.training.recipe}
    version = save_policy(paths.policy, learner.actors[0], cfg, learner.episodes, observation, extra_metadata=meta)
    if len(learner.actors) > 1:
        for w, a in enumerate(learner.actors):
            save_policy(paths.jammer_policy(w), a, cfg, learner.episodes, observation, extra_metadata=meta)
    return version


def schedules_count_to_total(cfg: ScenarioConfig) -> bool:
    """The learning rate or the entropy coefficient follow episodes done / total episodes."""
    return bool(cfg.training.lr_annealing or cfg.training.entropy_coef_final is not None)


def _check_same_run(checkpoint: Path, cfg: ScenarioConfig, seed: int, total: int) -> None:
    """A run resumes with its own seed, and with its own total where the schedules count towards it."""
    meta = read_metadata(checkpoint)
    if int(meta.get("seed", seed)) != int(seed):
        raise ConfigError(f"{checkpoint} is a run of seed {meta['seed']}, not {seed}: {_ELSEWHERE}")
    saved_total = meta.get("episodes_total")  # not in checkpoints saved before it was recorded
    if saved_total is not None and int(saved_total) != total and schedules_count_to_total(cfg):
        raise ConfigError(f"{checkpoint} trains to {saved_total} episodes, and its learning-rate / entropy "
                          f"schedules count towards that: resume it with --episodes {saved_total}, or {_ELSEWHERE}")


def _config_difference(saved: dict, cfg: ScenarioConfig) -> Optional[str]:
    """The first field in which a finished run's recorded configuration differs from ``cfg``, read
    through today's schema: a field added since then counts at its default.  None if they agree,
    or if the record no longer fits the schema (a field removed since): then it cannot be compared."""
    try:
        then = from_dict(saved).model_dump(mode="json")
    except ConfigError:
        return None
    now = cfg.model_dump(mode="json")
    for dotted in _BOOKKEEPING:
        section, key = dotted.split(".")
        then[section].pop(key, None)
        now[section].pop(key, None)
    return _first_difference(then, now)


def _first_difference(saved, asked, prefix: str = "") -> Optional[str]:
    if isinstance(saved, dict) and isinstance(asked, dict):
        for key in sorted(set(saved) | set(asked)):
            diff = _first_difference(saved.get(key), asked.get(key), f"{prefix}{key}.")
            if diff:
                return diff
        return None
    return None if saved == asked else f"{prefix.rstrip('.')} is {saved!r} there, {asked!r} here"


def finished_run(out_dir, cfg: ScenarioConfig, strategy: str, seed: int, episodes: int) -> Optional[dict]:
    """The done.json of a run finished at ``episodes`` with this configuration, strategy and seed; None
    while there is training to do (none yet, or a finished run to train on).  ConfigError when the
    directory holds another run, whose results would otherwise pass for this one's."""
    path = Path(out_dir) / "done.json"
    if not path.exists():
        return None
    done = json.loads(path.read_text())
    there = f"{out_dir} holds a finished run"
    if (done.get("strategy", strategy), int(done.get("seed", seed))) != (strategy, int(seed)):
        raise ConfigError(f"{there} of {done.get('strategy')} seed {done.get('seed')}, not {strategy} seed {seed}")
    if done.get("config") is not None:  # runs finished before it was recorded: not checked
        diff = _config_difference(done["config"], cfg)
        if diff:
            raise ConfigError(f"{there} with another configuration ({diff}): {_ELSEWHERE}")
    trained = int(done.get("episodes", 0))
    if trained > episodes:
        raise ConfigError(f"{there} of {trained} episodes, more than the {episodes} asked: its results would be "
                          f"labelled {episodes}; ask for --episodes {trained}, or {_ELSEWHERE}")
    if trained < episodes and schedules_count_to_total(cfg):
        raise ConfigError(f"{there} of {trained} episodes whose learning-rate / entropy schedules ran to that "
                          f"total: training on to {episodes} would start them again; {_ELSEWHERE}")
    return done if trained == episodes else None


def _truncate_curve(path: Path, updates: int) -> float:
    """Keep the curve rows of the first ``updates`` updates (a resumed run repeats the rest); the
    training seconds they took, which the resumed rows count on from."""
    if not path.exists():
        return 0.0
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    kept = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= updates]
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(kept)
    return float(kept[-1][rows[0].index("seconds")]) if len(kept) > 1 else 0.0


class RunBusy(ConfigError):
    """The run directory is being trained by another process (a second `jam train` or sweep on it)."""


@contextlib.contextmanager
def _exclusive(root: Path):
    """An advisory lock on a run directory while this process trains it: without it, two sweeps over
    the same results both resume the same run and append the same rows to its curve.csv. The kernel
    releases it when the process ends, however it ends."""
    f = open(root / ".lock", "a")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise RunBusy(f"{root}: another process is training this run; wait for it or stop it") from None
    try:
        yield
    finally:
        f.close()


def training_platform() -> dict:
    """What a run's last digits depend on: library versions, the CPU kernels torch dispatches to (AVX2
    and AVX-512 sum in other orders, so float32 losses differ in the last bits between them) and the
    CPU numba compiles the filters for.  A virtual machine's model name ("AMD EPYC") hides which CPU
    it is: the committed p_m 0.05 IPPO runs, retrained on a host of the same name, left their curves
    after 21 to 357 of 500 updates."""
    import llvmlite.binding
    import numba

    info: dict[str, str] = {}
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "cpu family", "model", "stepping"):
                info.setdefault(key.strip(), value.strip())
    return {"torch": torch.__version__, "numpy": np.__version__, "numba": numba.__version__,
            "python": platform.python_version(), "machine": platform.machine(), "cpu": info.get("model name", ""),
            "cpu_id": " ".join(f"{k} {info[k]}" for k in ("cpu family", "model", "stepping") if k in info),
            "numba_target_cpu": llvmlite.binding.get_host_cpu_name(),
            "torch_cpu_capability": torch.backends.cpu.get_cpu_capability()}


def train_run(cfg: ScenarioConfig, strategy: str, seed: int, out_dir, episodes: Optional[int] = None,
              progress: bool = True, tensorboard: bool = False, num_threads: int = 1) -> dict:
    """Train (or resume) one run; returns the final summary. Safe to interrupt at any point; RunBusy
    while another process trains the same directory."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    with _exclusive(Path(out_dir)):
        return _train_run(cfg, strategy, seed, out_dir, episodes, progress, tensorboard, num_threads)


def _train_run(cfg: ScenarioConfig, strategy: str, seed: int, out_dir, episodes: Optional[int],
               progress: bool, tensorboard: bool, num_threads: int) -> dict:
    observation = training_strategy(strategy).observation  # ValueError for a strategy that is not trained
    # Torch stays on one thread whatever num_threads: a multi-threaded GEMM sums in another order, and
    # a run's result must not depend on the machine it ran on. num_threads > 1 (a run alone on the
    # machine) runs the collector's filters in parallel instead: bit-identical, every owner has its own
    # stream, and the filters are most of the collection time; and an update's critic beside its actor.
    torch.set_num_threads(1)
    parallel_filters = num_threads > 1
    if parallel_filters:
        import numba
        numba.set_num_threads(min(num_threads, numba.config.NUMBA_NUM_THREADS))
    tcfg = cfg.training
    total = int(episodes if episodes is not None else tcfg.episodes)
    paths = RunPaths(Path(out_dir))
    paths.root.mkdir(parents=True, exist_ok=True)
    done = finished_run(paths.root, cfg, strategy, seed, total)
    if done is not None:
        return _answer(done, paths)
    if paths.checkpoint.exists():
        _check_same_run(paths.checkpoint, cfg, seed, total)
        learner = load_learner(paths.checkpoint, cfg, strategy, seed)
        seconds_before = _truncate_curve(paths.curve, learner.updates)  # rows past the checkpoint are redone
    else:
        seconds_before = 0.0
        learner = new_learner(cfg, strategy, seed)
        if tcfg.imitation_teacher is not None:  # redone identically if the run stops before its first checkpoint
            paths.imitation.write_text(json.dumps(
                imitation_warm_start(learner, cfg, seed, observation), indent=1))
        with paths.curve.open("w", newline="") as f:
            csv.writer(f).writerow(CURVE_FIELDS)
    learner.parallel_update = parallel_filters  # bit-identical either way (test_training)
    writer = None
    if tensorboard:
        from torch.utils.tensorboard import SummaryWriter
        writer = SummaryWriter(str(paths.root / "tensorboard"))
    from tqdm import tqdm

    bar = tqdm(total=total, initial=learner.episodes, desc=f"{strategy} seed {seed}", unit="ep",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    t_start = time.perf_counter() - seconds_before  # `seconds` counts the run's training time across resumes
    while learner.episodes < total:
        n = min(tcfg.episodes_per_update, total - learner.episodes)
        ids = learner.episodes + np.arange(n)
        team = JammerTeam(cfg, learner.acting(), n, observation=observation, parallel_filters=parallel_filters)
        batch = collect(cfg, team, [training_seed(seed, int(k)) for k in ids], episode_ids=ids)
        gen = torch.Generator().manual_seed(int(seed) * 100_003 + learner.updates)
        stats = learner.update(batch, tcfg, gen, progress=learner.episodes / total)
        metrics = batch.metrics()
        row = {"update": learner.updates, "episodes": learner.episodes, **{k: metrics[k] for k in METRIC_FIELDS},
               **{k: stats[k] for k in STAT_FIELDS}, "seconds": round(time.perf_counter() - t_start, 3)}
        with paths.curve.open("a", newline="") as f:
            csv.DictWriter(f, CURVE_FIELDS).writerow(row)
        if writer is not None:
            for k, v in row.items():
                if k not in ("update", "episodes"):
                    writer.add_scalar(k, v, learner.episodes)
        if learner.updates % tcfg.checkpoint_every == 0 or learner.episodes >= total:
            save_learner(paths.checkpoint, learner, cfg, strategy, observation, seed, total)
        bar.update(n)
        bar.set_postfix(all=f"{metrics['all_jammed_pct']:.1f}%", reward=f"{metrics['mean_episode_reward']:.0f}")
    bar.close()
    if writer is not None:
        writer.close()
    save_learner(paths.checkpoint, learner, cfg, strategy, observation, seed, total)
    version = export_policies(paths, learner, cfg, observation, strategy)
    summary = {"strategy": strategy, "seed": seed, "scenario": cfg.name, "episodes": learner.episodes,
               "updates": learner.updates, "policy_version": version,
               "policy": paths.policy.name,  # beside done.json: the record holds wherever the run is copied
               "platform": training_platform(),  # of the process that finished it (a resume may move)
               "config": cfg.model_dump(mode="json")}  # what finished_run checks a request against
    if paths.imitation.exists():  # the warm start's teacher episodes come on top of the PPO episodes
        summary["imitation"] = json.loads(paths.imitation.read_text())
    paths.done.write_text(json.dumps(summary, indent=1))
    return _answer(summary, paths)


def _answer(done: dict, paths: RunPaths) -> dict:
    """What train_run returns for a finished run, the first time or again: its done.json, with the
    policy file where it is now (done.json names it from its own directory)."""
    return done | {"policy": str(paths.root / done.get("policy", paths.policy.name))}


def train_on_batch(learner: Learner, batch: RolloutBatch, cfg: ScenarioConfig, seed: int = 0) -> dict:
    """One PPO update on a given batch (e.g. read from a bag)."""
    gen = torch.Generator().manual_seed(int(seed) * 100_003 + learner.updates)
    return learner.update(batch, cfg.training, gen, progress=min(learner.episodes / cfg.training.episodes, 1.0))
