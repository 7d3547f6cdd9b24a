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
import os
import platform
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np
import torch

from jam_agent.checkpoint import CheckpointError, load_policy, read_metadata, save_policy
from jam_agent.team import JammerTeam, actor_input_dim
from jam_sim.config import ConfigError, ScenarioConfig, from_dict
from jam_sim.world import global_state_dim

from ..strategies import training_strategy
from .allocator import keep_freed_memory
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

    def foreign(self) -> list[str]:
        """What the directory holds that no training run writes (a bag, a user's files): a run is not
        trained into it. Hidden files (.DS_Store, an editor's) do not count."""
        files = {p.name for p in (self.checkpoint, self.policy, self.curve, self.done, self.imitation)}
        own = files | {f"{n}.tmp" for n in files} | {f"{self.curve.name}.partial", ".lock", "tensorboard"}
        ippo = re.compile(r"policy_jammer_\d+\.safetensors(\.tmp)?")  # jammer_policy(w)
        return sorted(p.name for p in self.root.iterdir() if p.name not in own and not p.name.startswith(".")
                      and not ippo.fullmatch(p.name)) if self.root.is_dir() else []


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
    if saved is not None and (what := _resume_difference(saved, cfg)) is not None:
        raise CheckpointError(f"{path} was trained with another configuration ({what}); resume it with that one, "
                              f"or {_ELSEWHERE}")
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
    # the whole training scenario (--set included): what jam eval and the agents compare the scenario they act in with
    meta = {"strategy": strategy, "recipe": cfg.training.recipe, "scenario_config": cfg.model_dump_json()}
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


def _resume_difference(saved_json: str, cfg: ScenarioConfig) -> Optional[str]:
    """What makes a checkpoint's configuration (its JSON) another one than ``cfg`` to resume with:
    the first field that differs, as a finished run's refusal names it; None when only bookkeeping
    differs (how often it checkpoints, the total: _check_same_run checks that one)."""
    if saved_json == cfg.model_dump_json():
        return None
    saved = json.loads(saved_json)
    try:
        from_dict(saved)
    except ConfigError:
        return "one this version of the schema no longer reads"
    return _config_difference(saved, cfg)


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
    rows = list(csv.reader(path.open(newline=""))) if path.exists() else []
    kept = [rows[0] if rows else CURVE_FIELDS] + [r for r in rows[1:] if r and int(r[0]) <= updates]
    partial = path.with_name(path.name + ".partial")  # replaced at once: an interrupt leaves either curve whole
    with partial.open("w", newline="") as f:
        csv.writer(f).writerows(kept)
    os.replace(partial, path)
    return float(kept[-1][kept[0].index("seconds")]) if len(kept) > 1 else 0.0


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
              progress: bool = True, tensorboard: bool = False, num_threads: int = 1,
              stop_signals: Union[bool, Sequence[int]] = False) -> dict:
    """Train (or resume) one run; returns the final summary. Safe to interrupt at any point; RunBusy
    while another process trains the same directory. Interrupted (KeyboardInterrupt, or with
    ``stop_signals`` True: SIGINT / SIGTERM, or the signals listed), it writes the resume state of its last whole update and raises
    TrainingInterrupted; resumed, it goes on bit-identically."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    with _exclusive(Path(out_dir)):
        return _train_run(cfg, strategy, seed, out_dir, episodes, progress, tensorboard, num_threads, stop_signals)


class TrainingInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C (or SIGTERM): where it got to and what the same command resumes from."""

    def __init__(self, signum: int, out: Path, episodes: int, total: int, checkpoint_episodes: Optional[int],
                 checkpoint_age: Optional[float]):
        super().__init__(f"training interrupted after {episodes} of {total} episodes")
        self.signum, self.out, self.episodes, self.total = int(signum), out, episodes, total
        self.checkpoint_episodes, self.checkpoint_age = checkpoint_episodes, checkpoint_age

    def __reduce__(self):  # picklable (a Ray task's error), though its arguments are not its message
        return type(self), (self.signum, self.out, self.episodes, self.total, self.checkpoint_episodes,
                            self.checkpoint_age)

    def lines(self, prefix: str = "jam train") -> list[str]:
        name = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}.get(self.signum, f"signal {self.signum}")
        head = f"{prefix}: interrupted ({name}) after {self.episodes} of {self.total} episodes in {self.out}"
        if self.checkpoint_episodes is None:
            return [head, f"{prefix}: no checkpoint yet: the same command starts the run again"]
        age = "just now" if self.checkpoint_age < 1 else f"{_duration(self.checkpoint_age)} ago"
        lost = self.episodes - self.checkpoint_episodes
        return [head, f"{prefix}: the checkpoint (written {age}) holds {self.checkpoint_episodes} episodes"
                      + (f"; the {lost} since are trained again" if lost > 0 else "")
                      + ": the same command resumes from it"]


def _duration(seconds: float) -> str:
    minutes, s = divmod(int(seconds), 60)
    hours, m = divmod(minutes, 60)
    return f"{hours} h {m} min" if hours else f"{m} min {s} s" if m else f"{s} s"


class _Stopper:
    """Ctrl-C and SIGTERM while a run trains. Collecting (most of the time) the run stops at once and
    the batch is dropped: the learner is as its last update left it. During an update, its curve row
    or a checkpoint (``critical``) the signal waits for it to end. A second signal stops at once.
    ``install``: handle the signals (True: SIGINT and SIGTERM, as jam train does, or the signals
    listed; the main thread only); else only KeyboardInterrupt is seen, wherever it comes."""

    def __init__(self, install):
        self.signum: Optional[int] = None
        self.busy = False
        self.torn = False  # stopped inside a critical part: the learner or the run files may be half-changed
        on_main = threading.current_thread() is threading.main_thread()
        self._signals = ((signal.SIGINT, signal.SIGTERM) if install is True else tuple(install or ())) if on_main else ()
        self._previous: dict = {}

    def __enter__(self) -> "_Stopper":
        if self._signals:
            for s in self._signals:
                if signal.getsignal(s) is not signal.SIG_IGN:  # an ignored one (nohup, a background job) stays so
                    self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)

    def _handle(self, signum, frame) -> None:
        again, self.signum = self.signum is not None, self.signum or signum
        if again or not self.busy:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def critical(self):
        self.busy = True
        try:
            yield
        except BaseException:
            self.torn = True
            raise
        finally:
            self.busy = False
        if self.signum is not None:  # came while it ran: stop now that it is whole
            raise KeyboardInterrupt


@dataclass
class _Run:
    cfg: ScenarioConfig
    strategy: str
    seed: int
    total: int
    paths: RunPaths
    observation: str
    parallel_filters: bool
    learner: Optional[Learner] = None
    saved_updates: Optional[int] = None  # the resume state on disk: its updates, episodes, and when written
    saved_episodes: int = 0
    saved_at: float = 0.0

    def save(self) -> None:
        save_learner(self.paths.checkpoint, self.learner, self.cfg, self.strategy, self.observation, self.seed,
                     self.total)
        self.saved_updates, self.saved_episodes, self.saved_at = self.learner.updates, self.learner.episodes, time.time()

    def start(self) -> float:
        """Load the resume state, or start the run; the training seconds already done."""
        cfg, paths = self.cfg, self.paths
        if paths.checkpoint.exists():
            _check_same_run(paths.checkpoint, cfg, self.seed, self.total)
            self.learner = load_learner(paths.checkpoint, cfg, self.strategy, self.seed)
            self.saved_updates, self.saved_episodes = self.learner.updates, self.learner.episodes
            self.saved_at = paths.checkpoint.stat().st_mtime
            return _truncate_curve(paths.curve, self.learner.updates)  # rows past the checkpoint are redone
        self.learner = new_learner(cfg, self.strategy, self.seed)
        if cfg.training.imitation_teacher is not None:  # redone identically if the run stops before its first checkpoint
            paths.imitation.write_text(json.dumps(
                imitation_warm_start(self.learner, cfg, self.seed, self.observation), indent=1))
        with paths.curve.open("w", newline="") as f:
            csv.writer(f).writerow(CURVE_FIELDS)
        return 0.0

    def interrupted(self, stop: _Stopper) -> TrainingInterrupted:
        """Write the resume state of the last whole update (unless the stop tore one), and say so."""
        learner = self.learner
        if learner is not None and not stop.torn and learner.updates > 0 and learner.updates != self.saved_updates:
            stop.busy = True  # a second signal stops the write: the temp file is dropped, the last checkpoint stays
            self.save()
        episodes = self.learner.episodes if self.learner is not None else 0
        saved = self.saved_updates is not None
        return TrainingInterrupted(stop.signum or signal.SIGINT, self.paths.root, episodes, self.total,
                                   self.saved_episodes if saved else None,
                                   max(0.0, time.time() - self.saved_at) if saved else None)


def _train_run(cfg: ScenarioConfig, strategy: str, seed: int, out_dir, episodes: Optional[int],
               progress: bool, tensorboard: bool, num_threads: int, stop_signals) -> dict:
    observation = training_strategy(strategy).observation  # ValueError for a strategy that is not trained
    # Torch stays on one thread whatever num_threads: a multi-threaded GEMM sums in another order, and
    # a run's result must not depend on the machine it ran on. num_threads > 1 (a run alone on the
    # machine) runs the collector's filters in parallel instead: bit-identical, every owner has its own
    # stream, and the filters are most of the collection time; and an update's critic beside its actor.
    torch.set_num_threads(1)
    keep_freed_memory()  # the same numbers, fewer page faults (allocator.py)
    parallel_filters = num_threads > 1
    if parallel_filters:
        import numba
        numba.set_num_threads(min(num_threads, numba.config.NUMBA_NUM_THREADS))
    total = int(episodes if episodes is not None else cfg.training.episodes)
    paths = RunPaths(Path(out_dir))
    paths.root.mkdir(parents=True, exist_ok=True)
    done = finished_run(paths.root, cfg, strategy, seed, total)
    if done is not None:
        return _answer(done, paths, already_finished=True)
    run = _Run(cfg, strategy, seed, total, paths, observation, parallel_filters)
    with _Stopper(stop_signals) as stop:
        try:
            _train(run, run.start(), stop, progress, tensorboard)
        except KeyboardInterrupt:
            raise run.interrupted(stop) from None
    learner = run.learner
    run.save()
    version = export_policies(paths, learner, cfg, observation, strategy)
    config = cfg.model_dump(mode="json")
    config["training"]["episodes"] = total  # what it trained to (--episodes), not the default budget
    summary = {"strategy": strategy, "seed": seed, "scenario": cfg.name, "episodes": learner.episodes,
               "updates": learner.updates, "policy_version": version,
               "policy": paths.policy.name,  # beside done.json: the record holds wherever the run is copied
               "platform": training_platform(),  # of the process that finished it (a resume may move)
               "config": config}  # what finished_run checks a request against
    if paths.imitation.exists():  # the warm start's teacher episodes come on top of the PPO episodes
        summary["imitation"] = json.loads(paths.imitation.read_text())
    paths.done.write_text(json.dumps(summary, indent=1))
    return _answer(summary, paths)


def _train(run: _Run, seconds_before: float, stop: _Stopper, progress: bool, tensorboard: bool) -> None:
    """PPO updates until the run's total; a checkpoint every training.checkpoint_every updates and at the end."""
    cfg, tcfg, learner, paths, seed = run.cfg, run.cfg.training, run.learner, run.paths, run.seed
    learner.parallel_update = run.parallel_filters  # bit-identical either way (test_training)
    writer = None
    if tensorboard:
        from torch.utils.tensorboard import SummaryWriter
        writer = SummaryWriter(str(paths.root / "tensorboard"))
    from tqdm import tqdm

    bar = tqdm(total=run.total, initial=learner.episodes, desc=f"{run.strategy} seed {seed}", unit="ep",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    t_start = time.perf_counter() - seconds_before  # `seconds` counts the run's training time across resumes
    try:
        while learner.episodes < run.total:
            n = min(tcfg.episodes_per_update, run.total - learner.episodes)
            ids = learner.episodes + np.arange(n)
            team = JammerTeam(cfg, learner.acting(), n, observation=run.observation,
                              parallel_filters=run.parallel_filters)
            batch = collect(cfg, team, [training_seed(seed, int(k)) for k in ids], episode_ids=ids)
            with stop.critical():
                gen = torch.Generator().manual_seed(int(seed) * 100_003 + learner.updates)
                stats = learner.update(batch, tcfg, gen, progress=learner.episodes / run.total)
                metrics = batch.metrics()
                row = {"update": learner.updates, "episodes": learner.episodes,
                       **{k: metrics[k] for k in METRIC_FIELDS}, **{k: stats[k] for k in STAT_FIELDS},
                       "seconds": round(time.perf_counter() - t_start, 3)}
                with paths.curve.open("a", newline="") as f:
                    csv.DictWriter(f, CURVE_FIELDS).writerow(row)
                if writer is not None:
                    for k, v in row.items():
                        if k not in ("update", "episodes"):
                            writer.add_scalar(k, v, learner.episodes)
                if learner.updates % tcfg.checkpoint_every == 0 or learner.episodes >= run.total:
                    run.save()
            bar.update(n)
            bar.set_postfix(all=f"{metrics['all_jammed_pct']:.1f}%", reward=f"{metrics['mean_episode_reward']:.0f}")
    finally:
        bar.close()
        if writer is not None:
            writer.close()


def curve_tail(path: Path, updates: int = 10) -> Optional[dict]:
    """How the run ended: the mean all-jammed % and episode reward of the curve's last ``updates``
    rows (a row counts the episodes up to and including its update's batch)."""
    if not path.exists():
        return None
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return None
    tail, before = rows[-updates:], int(rows[-updates - 1]["episodes"]) if len(rows) > updates else 0
    mean = lambda k: round(float(np.mean([float(r[k]) for r in tail])), 3)  # noqa: E731
    return {"updates": len(tail), "episodes": int(tail[-1]["episodes"]) - before,
            "all_jammed_pct": mean("all_jammed_pct"), "mean_episode_reward": mean("mean_episode_reward")}


def _answer(done: dict, paths: RunPaths, already_finished: bool = False) -> dict:
    """What train_run returns for a finished run, the first time or again (``already_finished``): its
    done.json, with the policy file where it is now (done.json names it from its own directory), the
    curve, and how the run ended (``final``: its last updates, from the curve)."""
    return done | {"policy": str(paths.root / done.get("policy", paths.policy.name)), "curve": str(paths.curve),
                   "final": curve_tail(paths.curve), "already_finished": already_finished}


def summary_table(result: dict) -> dict:
    """jam train's summary for people (--json gives the whole record, configuration included)."""
    final = result.get("final") or {}
    last = f"last {final.get('updates', 0)} updates, {final.get('episodes', 0)} episodes"
    table = {"scenario": result["scenario"], "recipe": (result.get("config") or {}).get("training", {}).get("recipe"),
             "strategy": result["strategy"], "seed": result["seed"], "episodes trained": result["episodes"],
             "updates": result["updates"]}
    if "imitation" in result:
        table["imitation episodes"] = result["imitation"].get("episodes")
    if final:
        table[f"all jammed % ({last})"] = final["all_jammed_pct"]
        table[f"episode reward ({last})"] = final["mean_episode_reward"]
    return table | {"policy": result["policy"], "curve": result["curve"]}


def finished_lines(result: dict, cfg: ScenarioConfig, prefix: str = "jam train") -> list[str]:
    """What to say when the run asked for had finished already: nothing was trained, and how to train on."""
    n, root = result["episodes"], Path(result["policy"]).parent
    lines = [f"{prefix}: {root} holds this run already finished at {n} episodes: nothing trained"]
    if schedules_count_to_total(cfg):
        lines.append(f"{prefix}: its learning-rate / entropy schedules ran to {n} episodes, so it is not trained "
                     f"further: for a longer run, train a new one in another --out with a larger --episodes")
    else:
        lines.append(f"{prefix}: to train it further, run the same command with a larger --episodes "
                     f"(e.g. --episodes {2 * n}): it resumes from its last checkpoint")
    return lines


def train_on_batch(learner: Learner, batch: RolloutBatch, cfg: ScenarioConfig, seed: int = 0,
                   started_at: int = 0) -> dict:
    """One PPO update on a given batch (e.g. read from a bag). Its schedules (LR annealing, entropy)
    count from ``started_at``, the episodes of the policy this training goes on from: a finished
    best-recipe policy would otherwise be at the end of its annealing, learning rate 0."""
    keep_freed_memory()
    gen = torch.Generator().manual_seed(int(seed) * 100_003 + learner.updates)
    progress = min(max(learner.episodes - started_at, 0) / cfg.training.episodes, 1.0)
    return learner.update(batch, cfg.training, gen, progress=progress)
