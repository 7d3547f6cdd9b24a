"""`jam ablate`: which change of the best recipe buys how much.

Rows: the paper recipe, the paper recipe plus each change on its own, the best recipe, and the best
recipe minus each change (that change's fields back at the paper's values). Every row trains MAPPO
for each seed and evaluates the deterministic policy (the mode the best recipe ships in) on the
common evaluation episodes. Saved under <results>/<scenario>/<row>/seed<k>/ plus eval.json per row,
resumable like `jam sweep`; `jam report` turns them into the ablation table.
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Any, Optional

from jam_sim.config import ConfigError, ScenarioConfig, load_scenario

from ..evaluation.evaluate import evaluate, mean_ci, write_evaluation
from .cluster import AfterJobs, Job, JobResult, run_jobs
from .sweep import current_evaluation, run_finished, train_cell

ABLATION_RESULTS = Path("results/ablation")

# each change of the best recipe, as the configuration fields it sets
CHANGES: dict[str, tuple[str, ...]] = {
    "relative belief encoding": ("filter.encoding",),
    "filter process noise p_p 0.08": ("filter.process_noise_std",),
    "own-then-unowned adversary order (own-first at 2v2)": ("policy.adversary_order",),
    "discount 0 (the beam's choice changes no future state)": ("training.discount",),
    "jammer index in the actor input": ("policy.jammer_index",),
    "team training reward": ("training.train_reward",),
    "critic on beliefs + global state": ("policy.critic_input",),
    "separate optimizers and clipping": ("training.separate_optimizers", "training.actor_max_grad_norm",
                                         "training.critic_max_grad_norm"),
    "value normalization": ("training.value_normalization",),
    "Huber value loss": ("training.value_loss", "training.huber_delta"),
    "orthogonal init": ("policy.init",),
    "state-independent log-std (init -2)": ("policy.log_std_mode", "policy.log_std_init"),
    "input normalization": ("policy.input_normalization",),
    "PPO schedule (clip 0.2, 4 epochs x 2 minibatches, 20 episodes/update, LR annealing, critic 128x128)": (
        "training.clip", "training.epochs", "training.num_minibatches", "training.minibatch_size",
        "training.episodes_per_update", "training.lr_annealing", "policy.critic_hidden"),
    # one part of the schedule on its own: more environments collected per update (issue 7 lists it apart)
    "20 episodes per update": ("training.episodes_per_update",),
}


def _get(cfg: ScenarioConfig, dotted: str) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        node = getattr(node, part)
    return list(node) if isinstance(node, tuple) else node


def slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")[:48]


def ablation_rows(scenario: str = "paper_2v2") -> list[dict]:
    """[{name, base, change, recipe, overrides}] in table order."""
    paper, best = load_scenario(scenario, recipe="paper"), load_scenario(scenario, recipe="best")
    rows = [{"name": "paper recipe", "base": "paper", "change": None, "recipe": "paper", "overrides": {}}]
    for change, fields in CHANGES.items():
        rows.append({"name": f"paper + {change}", "base": "paper", "change": change, "recipe": "paper",
                     "overrides": {f: _get(best, f) for f in fields}})
    rows.append({"name": "best recipe", "base": "best", "change": None, "recipe": "best", "overrides": {}})
    for change, fields in CHANGES.items():
        rows.append({"name": f"best - {change}", "base": "best", "change": change, "recipe": "best",
                     "overrides": {f: _get(paper, f) for f in fields}})
    return rows


def _run_name(row: dict, seed: int) -> str:
    """A row's training run as a job name: <row slug>/seed<k>."""
    return f"{slug(row['name'])}/seed{seed}"


def _ablation_jobs(rows: list[dict], scenario: str, seeds: list[int], episodes: int, root: Path) -> list[Job]:
    """The row x seed runs not finished yet (train_run resumes each from its checkpoint)."""
    jobs = []
    for row in rows:
        cfg = load_scenario(scenario, row["overrides"], recipe=row["recipe"])
        for seed in seeds:
            out = root / scenario / slug(row["name"]) / f"seed{seed}"
            if run_finished(out, cfg, "mappo", seed, episodes):
                continue
            jobs.append(Job(_run_name(row, seed), train_cell, dict(
                scenario=scenario, overrides=row["overrides"], recipe=row["recipe"], strategy="mappo", seed=seed,
                out_dir=str(out), episodes=episodes)))
    return jobs


def _current_row(row_dir: Path, eval_episodes: int, seeds: list[int], episodes: int) -> Optional[dict]:
    """A row's saved evaluation if it is of this budget (else it is redone)."""
    return current_evaluation(row_dir / "eval.json", eval_episodes, seeds, episodes)


def _selected_rows(scenario: str, only: Optional[list[str]]) -> list[dict]:
    rows = ablation_rows(scenario)
    unknown = sorted(set(only or []) - {slug(r["name"]) for r in rows} - {r["name"] for r in rows})
    if unknown:
        raise ConfigError(f"unknown ablation rows {unknown}; the rows: {', '.join(slug(r['name']) for r in rows)}")
    return [r for r in rows if not only or slug(r["name"]) in only or r["name"] in only]


def plan_ablation(scenario: str, seeds: list[int], episodes: int, eval_episodes: int, root: Path = ABLATION_RESULTS,
                  only: Optional[list[str]] = None) -> dict:
    """What run_ablation would do now, without doing it (`jam ablate --dry-run`), as plan_sweep."""
    root = Path(root).resolve()
    rows = _selected_rows(scenario, only)
    return {"root": str(root), "train": [j.name for j in _ablation_jobs(rows, scenario, seeds, episodes, root)],
            "training_episodes": episodes, "eval_episodes": eval_episodes,
            "evaluate": [slug(r["name"]) for r in rows
                         if _current_row(root / scenario / slug(r["name"]), eval_episodes, seeds, episodes) is None]}


def run_ablation(scenario: str, seeds: list[int], episodes: int, eval_episodes: int, workers: Optional[int] = None,
                 root: Path = ABLATION_RESULTS, only: Optional[list[str]] = None,
                 log=lambda s: print(s, file=sys.stderr, flush=True), address: Optional[str] = None,
                 progress: bool = True) -> tuple[list[dict], list[JobResult]]:
    """Train every row x seed not finished yet (Ray tasks, as `jam sweep`) and evaluate each row as
    soon as its last seed is trained. Returns the rows' evaluations, in table order, and the jobs
    that failed (each logged too)."""
    root = Path(root).resolve()
    rows = _selected_rows(scenario, only)
    todo = _ablation_jobs(rows, scenario, seeds, episodes, root)

    def evaluation(i: int, failed: set[str]):
        """Row i's evaluation job; its saved evaluation if still current; None if a seed did not train."""
        row, row_dir = rows[i], root / scenario / slug(rows[i]["name"])
        prev = _current_row(row_dir, eval_episodes, seeds, episodes)
        if prev is not None:
            return prev
        if any(_run_name(row, s) in failed for s in seeds) or not all(
                (row_dir / f"seed{s}" / "policy.safetensors").exists() for s in seeds):
            log(f"  skip eval {row['name']}: not every seed trained")
            return None
        return Job(f"{slug(row['name'])}/eval.json", evaluate_row, dict(
            scenario=scenario, row=row, seeds=list(seeds), eval_episodes=eval_episodes, training_episodes=episodes,
            row_dir=str(row_dir)))

    names = {j.name for j in todo}
    evaluations = AfterJobs([(i, {_run_name(row, s) for s in seeds} & names) for i, row in enumerate(rows)], evaluation)
    done = run_jobs(address, evaluations() + todo, workers, progress, evaluations, log,
                    f"ablation: {len(rows)} rows x {len(seeds)} seeds, {len(todo)} training run(s) to do")
    results = evaluations.values(done)  # in table order
    for r in results:
        log(f"  evaluated {r['row']}: all jammed {r['all_jammed_pct']['mean']:.1f} %")
    return results, [r for r in done if not r.ok]


def evaluate_row(scenario: str, row: dict, seeds: list[int], eval_episodes: int, training_episodes: int,
                 row_dir: str) -> dict:
    """One row's evaluation (the deterministic policy of every seed), written to its eval.json (a Ray task)."""
    cfg = load_scenario(scenario, row["overrides"], recipe=row["recipe"])
    r = evaluate(cfg, "mappo_det", eval_episodes, list(seeds), row_dir, progress=False)
    r.update(row=row["name"], base=row["base"], change=row["change"], overrides=row["overrides"],
             training_episodes=training_episodes, recipe=row["recipe"])
    return write_evaluation(Path(row_dir) / "eval.json", r)


def result_line(r: dict) -> str:
    """One row's evaluation in a line (`jam ablate` without --json)."""
    return f"{r['row']:<72} all jammed {r['all_jammed_pct']['mean']:6.1f} %"


def ablation_table(root: Path = ABLATION_RESULTS, scenario: str = "paper_2v2") -> list[str]:
    """Markdown lines of the ablation table (empty when no row was run)."""
    evals = {}
    for f in sorted((root / scenario).glob("*/eval.json")):
        r = json.loads(f.read_text())
        evals[r["row"]] = r
    if not evals:
        return []
    lines = ["| row | all jammed % (deterministic) | change vs its base (points) | scale |", "|---|---|---|---|"]
    order = {row["name"]: k for k, row in enumerate(ablation_rows(scenario))}
    # today's rows in table order; a row of an earlier recipe's table after its own base's
    for r in sorted(evals.values(), key=lambda r: (r["base"] == "best", r["change"] is not None,
                                                   order.get(r["row"], len(order)), r["row"])):
        m = r["all_jammed_pct"]
        base = evals.get("paper recipe" if r["base"] == "paper" else "best recipe")
        if r["change"] is None or base is None:
            delta = "-"
        else:  # a difference of the per-seed means: seed k of both rows shares its training and eval episodes
            d = mean_ci([a["all_jammed_pct"] - b["all_jammed_pct"] for a, b in zip(r["per_seed"], base["per_seed"])])
            delta = f"{d['mean']:+.1f} ± {d['ci95']:.1f}" if d["n"] > 1 else f"{d['mean']:+.1f}"
        lines.append(f"| {r['row']} | {m['mean']:.1f} ± {m['ci95']:.1f} | {delta} | {r['training_episodes']} "
                     f"training episodes x {r['seeds']} seeds; {r['episodes']} eval episodes each |")
    return lines
