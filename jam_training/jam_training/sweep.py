"""Sweeps: one command over a grid (strategies x seeds x scenarios x p_m) that trains, evaluates
and saves each run under results/runs/<key>/<strategy>/seed<k>/, resuming where it stopped.

<key> is the scenario name, plus _pm<p_m> when the bearing noise is not the scenario's own.
A run directory keeps: curve.csv, policy.safetensors (small), done.json, eval.json; the resumable
training checkpoint (checkpoint.safetensors, with the critic and optimizer) is not committed.
Baselines are not trained: results/runs/<key>/<baseline>/eval.json.
"""
from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from jam_sim.config import load_scenario

from .evaluate import evaluate
from .strategies import TRAINED, trained_dir_name

RESULTS = Path("results/runs")


@dataclass(frozen=True)
class Cell:
    scenario: str
    noise: Optional[float]  # None = the scenario's own p_m
    strategy: str
    recipe: str = "paper"

    @property
    def key(self) -> str:
        return self.scenario if self.noise is None else f"{self.scenario}_pm{self.noise:g}"

    def overrides(self) -> dict:
        return {} if self.noise is None else {"sensing.bearing_noise_std": float(self.noise)}


def baseline_dir_name(strategy: str, recipe: str) -> str:
    return strategy if recipe == "paper" else f"{strategy}_{recipe}"


def run_dir(cell: Cell, seed: int, root: Path = RESULTS) -> Path:
    trained = trained_dir_name(cell.strategy, cell.recipe) if cell.strategy in TRAINED else cell.strategy
    return root / cell.key / trained / f"seed{seed}"


def _train_cmd(cell: Cell, seed: int, episodes: int, root: Path) -> list[str]:
    cmd = [sys.executable, "-m", "jam_training.cli", "train", "--scenario", cell.scenario, "--recipe", cell.recipe,
           "--strategy", TRAINED[cell.strategy][0], "--seed", str(seed), "--episodes", str(episodes),
           "--out", str(run_dir(cell, seed, root)), "--no-progress", "--json"]
    for k, v in cell.overrides().items():
        cmd += ["--set", f"{k}={v}"]
    return cmd


def run_training_jobs(todo: list[tuple[list[str], Path, str]], jobs: int, log) -> None:
    """Run (command, run directory, label) training jobs, ``jobs`` at a time; output in train.log."""
    todo = list(todo)
    running: list[tuple[subprocess.Popen, str, float]] = []
    while todo or running:
        while todo and len(running) < jobs:
            cmd, out, name = todo.pop(0)
            out.mkdir(parents=True, exist_ok=True)
            with open(out / "train.log", "a") as log_file:
                p = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT)
            running.append((p, name, time.monotonic()))
            log(f"  started {name}")
        time.sleep(2.0)
        for item in list(running):
            p, name, t0 = item
            if p.poll() is not None:
                running.remove(item)
                state = "done" if p.returncode == 0 else f"FAILED (exit {p.returncode}, see train.log)"
                log(f"  {state}: {name} in {time.monotonic() - t0:.0f} s")


def run_sweep(scenarios: list[str], noises: list[Optional[float]], strategies: list[str], seeds: list[int],
              episodes: int, eval_episodes: int = 100, jobs: int = 2, root: Path = RESULTS,
              log=lambda s: print(s, file=sys.stderr, flush=True), recipe: str = "paper") -> list[dict]:
    """Train every (cell, seed) not finished yet (``jobs`` in parallel), then evaluate each cell.
    A baseline acts on the recipe's configuration too (its filter, if the recipe tunes it); under a
    recipe other than the paper's it is saved as <baseline>_<recipe>, beside the scenario's own."""
    cells = [Cell(sc, nz, st, recipe) for sc, nz, st in itertools.product(scenarios, noises, strategies)]
    # 1. training, resumable: train_run resumes from a checkpoint and skips finished runs
    todo = []
    for cell in cells:
        if cell.strategy not in TRAINED or cell.strategy == "mappo_det":
            continue
        for seed in seeds:
            done = run_dir(cell, seed, root) / "done.json"
            if done.exists() and json.loads(done.read_text()).get("episodes", 0) >= episodes:
                continue
            todo.append((cell, seed))
    todo = list(dict.fromkeys(todo))
    log(f"sweep: {len(cells)} cells, {len(todo)} training run(s) to do, {jobs} at a time")
    run_training_jobs([(_train_cmd(cell, seed, episodes, root), run_dir(cell, seed, root),
                        f"{cell.key} {cell.strategy} seed {seed}") for cell, seed in todo], jobs, log)
    # 2. evaluation of each cell: per seed for trained strategies, K seed sets for baselines
    results = []
    for cell in cells:
        cfg = load_scenario(cell.scenario, cell.overrides(), recipe=cell.recipe)
        if cell.strategy in TRAINED:
            runs = [run_dir(cell, s, root) for s in seeds]
            if not all((r / "policy.safetensors").exists() for r in runs):
                log(f"  skip eval {cell.key} {cell.strategy}: not every seed trained")
                continue
            target = runs[0].parent / f"eval_{cell.strategy}.json"
            policy = str(runs[0].parent)
        else:
            target = root / cell.key / baseline_dir_name(cell.strategy, cell.recipe) / "eval.json"
            policy = None
        if target.exists():
            prev = json.loads(target.read_text())
            if prev.get("episodes") == eval_episodes and prev.get("seeds") == len(seeds) \
                    and prev.get("training_episodes") == episodes:
                results.append(prev)
                continue
        r = evaluate(cfg, cell.strategy, eval_episodes, len(seeds), policy, progress=False)
        r["training_episodes"] = episodes if cell.strategy in TRAINED else 0
        r["key"] = cell.key
        r["recipe"] = cell.recipe
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(r, indent=1))
        log(f"  evaluated {cell.key} {cell.strategy}: all jammed {r['all_jammed_pct']['mean']:.1f} %")
        results.append(r)
    return results


