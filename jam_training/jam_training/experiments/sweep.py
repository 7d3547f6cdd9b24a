"""Sweeps: one command over a grid (strategies x seeds x scenarios x p_m) that trains, evaluates
and saves each run under results/runs/<key>/<run>/seed<k>/, resuming where it stopped.
Every training run and every cell's evaluation is a Ray task (jam_training.experiments.cluster).

<key> is the scenario name, plus _pm<p_m> when the bearing noise is not the scenario's own. <run> is
the strategy's training run (mappo_det acts with mappo's), plus _<recipe> for a recipe other than the
paper's: mappo_best. A run directory keeps curve.csv, policy.safetensors (small) and done.json; the
resumable training checkpoint (checkpoint.safetensors, with the critic and optimizer) is not
committed. A trained cell's evaluation is <key>/<run>/eval_<strategy>.json, naming its policy files
from there (seed0/policy.safetensors). Baselines are not trained: <key>/<baseline>[_<recipe>]/eval.json.
"""
from __future__ import annotations

import itertools
import json
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

from jam_sim.config import ConfigError, ScenarioConfig, load_scenario

from ..evaluation.evaluate import evaluate, write_evaluation
from ..evaluation.policies import cell_key
from ..strategies import ALL_STRATEGIES, Strategy, get_strategy
from .cluster import AfterJobs, Job, JobResult, placement, run_jobs

RESULTS = Path("results/runs")


@dataclass(frozen=True)
class Cell:
    scenario: str
    noise: Optional[float]  # None = the scenario's own p_m
    strategy: str
    recipe: str = "paper"

    @property
    def key(self) -> str:
        return cell_key(self.scenario, self.noise)

    def overrides(self) -> dict:
        return {} if self.noise is None else {"sensing.bearing_noise_std": float(self.noise)}

    @property
    def spec(self) -> Strategy:
        return get_strategy(self.strategy)

    @property
    def dir(self) -> str:
        """<key>/<run or baseline>[_<recipe>]: where the cell's runs or its baseline evaluation go."""
        return f"{self.key}/{self.spec.dir_name(self.recipe)}"


def _cells(scenarios, noises, strategies, recipe: str) -> list[Cell]:
    """The grid's cells, each once (``--noise 0.2,0.20`` names one cell twice)."""
    return list(dict.fromkeys(Cell(sc, None if nz is None else float(nz), st, recipe)
                              for sc, nz, st in itertools.product(scenarios, noises, strategies)))


def run_dir(cell: Cell, seed: int, root: Path = RESULTS) -> Path:
    return root / cell.dir / f"seed{seed}"


def check_sweep(scenarios: list[str], strategies: list[str], overrides: dict, recipe: Optional[str],
                workers: Optional[int], place: Optional[list[str]]) -> None:
    """ConfigError for a sweep that cannot run, before anything starts: an unknown strategy, preset
    or recipe, a --place that is not PATTERN=RESOURCE, fewer than one worker."""
    unknown = [s for s in strategies if s not in ALL_STRATEGIES]
    if unknown:
        raise ConfigError(f"unknown strategies {unknown}; choose from {', '.join(ALL_STRATEGIES)}")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if "training.recipe" in overrides:
        raise ConfigError("give the recipe with --recipe, not --set training.recipe (the cells' directories name it)")
    try:
        placement(place)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    for sc in scenarios:
        load_scenario(sc, overrides, recipe=recipe, override_source="--set")


def train_cell(scenario: str, overrides: dict, recipe: str, strategy: str, seed: int, out_dir: str,
               episodes: int) -> dict:
    """One training run: a pure function of its configuration, seed and output directory (a Ray task).
    Resumes from the checkpoint in ``out_dir``; a finished run returns at once. Ray's cancel (the
    sweep's Ctrl-C) is a SIGINT here, after which the run writes the checkpoint of its last whole
    update and stops, as jam train does. SIGTERM stays Ray's: it stops a worker (ray stop, a node
    drained) as a system failure, which Ray retries from the checkpoint."""
    from ..learning.train import train_run

    cfg = load_scenario(scenario, overrides, recipe=recipe)  # an invalid cell fails here, alone
    summary = dict(train_run(cfg, strategy, seed, out_dir, episodes=episodes, progress=False,
                             stop_signals=[signal.SIGINT]))
    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized():  # which host ran it (the summary of a cluster sweep)
        summary["node_ip"] = ray.util.get_node_ip_address()
    return summary


def evaluate_cell(scenario: str, overrides: dict, recipe: str, strategy: str, eval_episodes: int, seeds: list[int],
                  policy: Optional[str], target: str, extra: dict) -> dict:
    """One cell's evaluation (every seed), written to ``target`` (a Ray task)."""
    cfg = load_scenario(scenario, overrides, recipe=recipe)
    r = evaluate(cfg, strategy, eval_episodes, seeds, policy, progress=False)
    r.update(extra)
    Path(target).parent.mkdir(parents=True, exist_ok=True)
    return write_evaluation(Path(target), r)


def _log(s: str) -> None:
    print(s, file=sys.stderr, flush=True)


@dataclass
class SweepResult:
    evaluations: list[dict]
    failures: list[JobResult]
    trained: int
    runs: list = None  # [{"job", "node_ip", "seconds"}] of the training runs done now

    def as_json(self) -> dict:
        return {"evaluations": self.evaluations, "trained": self.trained, "runs": self.runs,
                "failures": [{"job": f.name, "error": f.error} for f in self.failures]}

    def evaluation_lines(self) -> list[str]:
        """One line per cell, with its budget: training episodes (a trained strategy) x seeds, and
        evaluation episodes per seed."""
        def budget(r: dict) -> str:
            recipe = f"{r['recipe']} recipe, " if r.get("recipe") not in (None, "paper") else ""
            trained = f"{r['training_episodes']} training episodes x " if r.get("training_episodes") else ""
            return f"{recipe}{trained}{r['seeds']} seed(s), {r['episodes']} eval episodes each"

        return [f"{r['key']:<24} {r['strategy']:<10} all jammed {r['all_jammed_pct']['mean']:6.1f} %  "
                f"reward {r['mean_episode_reward']['mean']:8.1f}  ({budget(r)})" for r in self.evaluations]

    def summary_lines(self) -> list[str]:
        out = [f"sweep: {self.trained} training run(s) done, {len(self.evaluations)} cell(s) evaluated, "
               f"{len(self.failures)} failed"]
        out += [f"  FAILED {f.name}: {f.error}" for f in self.failures]
        return out


def run_finished(out: Path, cfg: ScenarioConfig, strategy: str, seed: int, episodes: int) -> bool:
    """A run directory finished at ``episodes`` with this configuration, strategy and seed; ConfigError
    when it holds another run (learning.train.finished_run)."""
    from ..learning.train import finished_run

    return finished_run(out, cfg, strategy, seed, episodes) is not None


def _training_jobs(cells: list[Cell], seeds: list[int], episodes: int, root: Path, recipe: str,
                   overrides: dict, where) -> list[Job]:
    """The (cell, seed) runs not finished yet; train_run resumes each from its checkpoint."""
    jobs, seen = [], set()
    for cell in cells:
        if not cell.spec.trained:
            continue
        try:
            cfg = load_scenario(cell.scenario, {**overrides, **cell.overrides()}, recipe=recipe)
        except ConfigError:
            cfg = None  # an invalid cell: its jobs fail alone, in train_cell, with this error
        for seed in seeds:
            out = run_dir(cell, seed, root)
            if out in seen or (cfg is not None and run_finished(out, cfg, cell.spec.run_name, seed, episodes)):
                continue
            seen.add(out)
            name = _run_name(cell, seed, root)
            jobs.append(Job(name, train_cell, dict(scenario=cell.scenario, overrides={**overrides, **cell.overrides()},
                                                   recipe=recipe, strategy=cell.spec.run_name,
                                                   seed=seed, out_dir=str(out), episodes=episodes), where(name)))
    return jobs


def _evaluation_target(cell: Cell, seeds: list[int], root: Path) -> tuple[Path, Optional[str]]:
    """Where a cell's evaluation is saved, and the directory of its runs (None: a baseline)."""
    if cell.spec.trained:
        runs = run_dir(cell, seeds[0], root).parent
        return runs / f"eval_{cell.strategy}.json", str(runs)
    return root / cell.dir / "eval.json", None


def _saved_evaluation(target: Path) -> Optional[dict]:
    try:
        return json.loads(target.read_text())
    except (OSError, ValueError):
        return None


def _refuse_another_set(target: Path, saved_evaluation: dict, overrides: dict) -> None:
    saved = saved_evaluation.get("overrides", {})  # evaluations saved before it was recorded had no --set
    if saved != json.loads(json.dumps(overrides)):
        raise ConfigError(f"{target} was evaluated with --set {saved}, not {overrides}: give --results another "
                          "directory for these settings")


def current_evaluation(target: Path, eval_episodes: int, seeds: Sequence[int], training_episodes: int,
                       overrides: Optional[dict] = None) -> Optional[dict]:
    """The saved evaluation if it is of these seeds and this budget (else it is redone).  With
    ``overrides`` (a sweep's --set, which its cells' directories do not name): ConfigError if it was
    made with others, rather than one evaluation passing for, or replacing, the other."""
    prev = _saved_evaluation(target)
    if prev is None:  # missing, or unreadable (written by an older version when killed): redo it
        return None
    if overrides is not None:
        _refuse_another_set(target, prev, overrides)
    prev_seeds = prev.get("seed_ids", list(range(prev.get("seeds", 0))))  # older files: seeds 0..n-1
    same = (prev.get("episodes"), prev_seeds, prev.get("training_episodes")) == (
        eval_episodes, [int(k) for k in seeds], training_episodes)
    return prev if same else None


def plan_sweep(scenarios: list[str], noises: list[Optional[float]], strategies: list[str], seeds: list[int],
               episodes: int, eval_episodes: int = 100, root: Path = RESULTS, recipe: str = "paper",
               overrides: Optional[dict] = None) -> dict:
    """What run_sweep would do now, without doing it (`jam sweep --dry-run`): the training runs not
    finished yet and the cells whose evaluation is missing or of another budget."""
    root = Path(root).resolve()
    cells = _cells(scenarios, noises, strategies, recipe)
    train = _training_jobs(cells, seeds, episodes, root, recipe, dict(overrides or {}), placement(None))
    evaluate_ = [str(t.relative_to(root)) for cell in cells for t, _ in [_evaluation_target(cell, seeds, root)]
                 if current_evaluation(t, eval_episodes, seeds, episodes if cell.spec.trained else 0,
                                       dict(overrides or {})) is None]
    return {"root": str(root), "train": [j.name for j in train], "training_episodes": episodes,
            "evaluate": evaluate_, "eval_episodes": eval_episodes}


def plan_lines(plan: dict, what: str = "sweep") -> list[str]:
    """A plan of plan_sweep (or plan_ablation) in lines."""
    return [f"{what} (dry run) in {plan['root']}: {len(plan['train'])} training run(s) of "
            f"{plan['training_episodes']} episodes to do, {len(plan['evaluate'])} evaluation(s) of "
            f"{plan['eval_episodes']} episodes per seed to do", *(f"  train    {n}" for n in plan["train"]),
            *(f"  evaluate {n}" for n in plan["evaluate"])]


def run_sweep(scenarios: list[str], noises: list[Optional[float]], strategies: list[str], seeds: list[int],
              episodes: int, eval_episodes: int = 100, workers: Optional[int] = None, root: Path = RESULTS,
              log=_log, recipe: str = "paper", address: Optional[str] = None,
              overrides: Optional[dict] = None, place: Optional[list[str]] = None,
              progress: bool = True) -> SweepResult:
    """Train every (cell, seed) not finished yet and evaluate each cell as soon as its last seed is
    trained, as Ray tasks (at most ``workers`` at a time): a long sweep leaves each finished cell's
    evaluation behind while it goes on, to commit. A cell that fails (invalid configuration, or a
    worker lost more often than Ray retries) fails alone; its error is in the result's summary.

    A baseline acts on the recipe's configuration too (its filter, if the recipe tunes it); under a
    recipe other than the paper's it is saved as <baseline>_<recipe>, beside the scenario's own."""
    root = Path(root).resolve()  # every worker writes there: on a cluster, a shared path
    cells = _cells(scenarios, noises, strategies, recipe)
    where = placement(place)
    base = dict(overrides or {})
    for cell in cells:  # an evaluation made with another --set stops the sweep now, not after hours of training
        target = _evaluation_target(cell, seeds, root)[0]
        if (saved := _saved_evaluation(target)) is not None:
            _refuse_another_set(target, saved, base)
    # training is resumable: train_run resumes from a checkpoint and skips finished runs
    train_jobs = _training_jobs(cells, seeds, episodes, root, recipe, base, where)
    to_train = {j.name for j in train_jobs}
    # each cell's evaluation waits for its runs still to train (none for a baseline; mappo_det's
    # are mappo's)
    evaluations = AfterJobs(
        [(cell, {n for n in (_run_name(cell, s, root) for s in seeds) if n in to_train} if cell.spec.trained else set())
         for cell in cells],
        lambda cell, failed: _evaluation_job(cell, seeds, eval_episodes, episodes, root, recipe, base, failed, log, where))
    done = run_jobs(address, evaluations() + train_jobs, workers, progress, evaluations, log,
                    f"sweep: {len(cells)} cells, {len(train_jobs)} training run(s) to do")
    trained = [r for r in done if r.name not in evaluations.key_of]
    failures = [r for r in done if not r.ok]
    results = evaluations.values(done)  # in cell order
    for r in results:
        log(f"  evaluated {r['key']} {r['strategy']}: all jammed {r['all_jammed_pct']['mean']:.1f} %")
    runs = [{"job": r.name, "node_ip": r.value.get("node_ip"), "seconds": round(r.seconds, 1)}
            for r in trained if r.ok]
    return SweepResult(results, failures, sum(r.ok for r in trained), runs)


def _run_name(cell: Cell, seed: int, root: Path) -> str:
    """A training run's job name: its directory under the results root."""
    return str(run_dir(cell, seed, root).relative_to(root))


def _evaluation_job(cell: Cell, seeds: list[int], eval_episodes: int, episodes: int, root: Path, recipe: str,
                    base: dict, failed_runs: set, log, where):
    """A cell's evaluation job; its saved evaluation (a dict) if that is current; None if a seed of
    it did not train."""
    extra = {"training_episodes": episodes if cell.spec.trained else 0, "key": cell.key, "recipe": recipe,
             "overrides": base}
    target, policy = _evaluation_target(cell, seeds, root)
    if cell.spec.trained:
        runs = [run_dir(cell, s, root) for s in seeds]
        if any(_run_name(cell, s, root) in failed_runs for s in seeds) or not all(
                (r / "policy.safetensors").exists() for r in runs):
            log(f"  skip eval {cell.key} {cell.strategy}: not every seed trained")
            return None
    prev = current_evaluation(target, eval_episodes, seeds, extra["training_episodes"], base)
    if prev is not None:
        return prev
    name = str(target.relative_to(root))
    return Job(name, evaluate_cell, dict(
        scenario=cell.scenario, overrides={**base, **cell.overrides()}, recipe=recipe, strategy=cell.strategy,
        eval_episodes=eval_episodes, seeds=list(seeds), policy=policy, target=str(target), extra=extra), where(name))
