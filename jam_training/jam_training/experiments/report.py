"""`jam report`: the results page docs/results.md and its figures, generated from saved runs only."""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from jam_sim.config import ConfigError, project_root

from ..strategies import BASELINES, STRATEGIES

PAPER_TABLE_III = {"mappo": {"leader_jammed_pct": 70, "follower_jammed_pct": 38, "all_jammed_pct": 25},
                   "mappo_det": {"leader_jammed_pct": 74, "follower_jammed_pct": 27, "all_jammed_pct": 20}}
ORDER = ["mappo_det@best", "mappo@best", "mappo", "mappo_det", "benchmarl_mappo", "ippo", "nopf", "heuristic",
         "heuristic@best", "heuristic_unowned", "fixed", "random", "oracle"]


def strategy_id(strategy: str, recipe) -> str:
    """A row of the results: the strategy, with @<recipe> unless it is the paper's (or a baseline)."""
    return strategy if recipe in (None, "paper") else f"{strategy}@{recipe}"


def label(sid: str, row: dict | None = None) -> str:
    """The row's name; strategies trained outside the project (BenchMARL) carry their own label."""
    base, _, recipe = sid.partition("@")
    if base not in STRATEGIES:
        return row["label"] if row and "label" in row else base
    if recipe and base in BASELINES:  # a baseline under a recipe differs only by what the recipe tunes
        return STRATEGIES[base].label + f", with the {recipe} recipe's filter"
    return STRATEGIES[base].label + (f", {recipe} recipe" if recipe else "")


def load_evals(root: Path) -> dict:
    """{(key, strategy id): eval dict} for every saved evaluation."""
    out = {}
    for f in sorted(root.glob("*/*/eval.json")) + sorted(root.glob("*/*/eval_*.json")):
        r = json.loads(f.read_text())
        out[(f.parts[-3], strategy_id(r["strategy"], r.get("recipe")))] = r
    return out


def load_curves(root: Path, key: str, trained: str) -> list[np.ndarray]:
    """Per seed: (updates, 3) of episodes, summed episode reward, all-jammed % of the training batches."""
    curves = []
    for f in sorted((root / key / trained).glob("seed*/curve.csv")):
        rows = _read_curve(f)
        if rows:
            curves.append(np.array([[float(r["episodes"]), float(r["mean_episode_reward"]),
                                     float(r["all_jammed_pct"])] for r in rows]))
    return curves


def _read_curve(path: Path) -> list[dict]:
    """A run's curve.csv: one dict a training update."""
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _errorbars_in_percent(means, halves) -> np.ndarray:
    """Asymmetric error bars of a 95 % interval clipped to [0, 100] %."""
    m, h = np.asarray(means, float), np.asarray(halves, float)
    return np.stack([m - np.clip(m - h, 0, 100), np.clip(m + h, 0, 100) - m])


def _fmt(m: dict, digits: int = 1) -> str:
    if m is None or m.get("n", 0) == 0 or m["mean"] is None or (isinstance(m["mean"], float) and math.isnan(m["mean"])):
        return "-"
    ci = m.get("ci95")
    if ci is None or (isinstance(ci, float) and math.isnan(ci)):
        return f"{m['mean']:.{digits}f}"
    return f"{m['mean']:.{digits}f} ± {ci:.{digits}f}"


def _overrides(r: dict) -> dict:
    """The --set an evaluation ran under (its sweep's), the recipe aside (the row's label says it)."""
    return {k: v for k, v in (r.get("overrides") or {}).items() if k != "training.recipe"}


def _overridden(r: dict) -> str:
    return "".join(f"; --set {k}={v}" for k, v in sorted(_overrides(r).items()))


def _half_width(m: dict) -> Optional[float]:
    """A metric's 95 % half-width, or None where it has none (one seed: NaN or None)."""
    ci = m.get("ci95")
    return ci if m.get("n", 1) > 1 and ci is not None and ci == ci else None


def _ordering(evals: dict, key: str, strategies: list[str], overlap: str = " ≈ ") -> str:
    """'A > B ≈ C' by mean all-jammed %: '>' where the 95 % intervals are apart, ``overlap`` where they
    overlap (that order is not established by the seeds); a row without an interval is its mean."""
    def interval(s):
        m = evals[(key, s)]["all_jammed_pct"]
        half = _half_width(m) or 0.0
        return m["mean"] - half, m["mean"] + half

    out = label(strategies[0], evals[(key, strategies[0])])
    for above, below in zip(strategies, strategies[1:]):
        out += (" > " if interval(above)[0] > interval(below)[1] else overlap) + label(below, evals[(key, below)])
    return out


def _ordering_line(evals: dict, key: str, strategies: list[str]) -> str:
    """The ordering sentence under a table: by the intervals where a row has one, else (every row one
    seed or evaluation set) only the order of the means, said to be that."""
    if any(_half_width(evals[(key, s)]["all_jammed_pct"]) is not None for s in strategies):
        return ("Ordering by all-jammed % (decentralized strategies; ≈ where the 95 % intervals overlap): "
                + _ordering(evals, key, strategies) + ".")
    return ("Order of the mean all-jammed % (decentralized strategies; every row has one seed or evaluation "
            "set, so no interval: an order of means that the runs do not establish): "
            + _ordering(evals, key, strategies, overlap=" = ") + ".")  # no intervals: equal means only overlap


def _scale(r: dict) -> str:
    one = " (no interval)" if r["seeds"] == 1 else ""
    if r["strategy"] in BASELINES:  # its seeds are evaluation sets (of r['episodes'] episodes each)
        return (f"not trained; {r['episodes']} eval episodes x {r['seeds']} set{'' if r['seeds'] == 1 else 's'}{one}"
                + _overridden(r))
    if r.get("interval_over") == "evaluation sets":  # a `jam eval` of one policy, saved here: one training run
        seed = f" (seed {r['training_seed']})" if "training_seed" in r else ""
        return (f"one policy{seed}, {r.get('training_episodes', '?')} training episodes; {r['episodes']} eval episodes "
                f"x {r['seeds']} set{'' if r['seeds'] == 1 else 's'}{one}" + _overridden(r))
    seeds = f"{r['seeds']} seed{'' if r['seeds'] == 1 else 's'}{one}"
    return f"{r.get('training_episodes', '?')} training episodes x {seeds}; {r['episodes']} eval episodes each" \
        + _overridden(r)


def _plot_curves(ax, curves, label):
    if not curves:
        return
    n = min(len(c) for c in curves)
    eps = curves[0][:n, 0]
    # the paper's Fig. 4 plots the cumulative average of the summed episode reward
    cum = np.stack([np.cumsum(c[:n, 1]) / np.arange(1, n + 1) for c in curves])
    ax.plot(eps, cum.mean(0), label=f"{label} ({len(curves)} seed{'' if len(curves) == 1 else 's'})")
    if len(curves) > 1:
        ax.fill_between(eps, cum.min(0), cum.max(0), alpha=0.2)


def _best_of(evals: dict, key: str):
    """The best-recipe row of a cell in the mode that jams more (the shipped mode), or None."""
    rows = [evals[(key, s)] for s in ("mappo_det@best", "mappo@best") if (key, s) in evals]
    return max(rows, key=lambda r: r["all_jammed_pct"]["mean"]) if rows else None


@dataclass(frozen=True)
class Target:
    """One row of the targets table: what it checks, what was measured (the page's text), met (None:
    a cell nobody ran) and ``numbers``: the row's cell, the best recipe's strategy id and, where it
    compares numbers, them as floats (a missing interval as None)."""
    target: str
    measured: str
    met: Optional[bool]
    numbers: dict = field(default_factory=dict)

    def as_json(self) -> dict:
        return {"target": self.target, "measured": self.measured, "met": self.met, **self.numbers}

    def markdown(self) -> str:
        met = "n/a" if self.met is None else "yes" if self.met else "**no**"
        return f"| {self.target} | {self.measured} | {met} |"


def _number(x) -> Optional[float]:
    """A saved value as a float, None where there is none (no interval of one seed: NaN or None)."""
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def _compared(m: dict, prefix: str = "") -> dict:
    return {f"{prefix}mean": _number(m["mean"]), f"{prefix}ci95": _number(m.get("ci95"))}


def _beats_heuristic(evals: dict, key: str, what: str) -> Target:
    # the plain heuristic where it was run, else the heuristic under the best recipe (a sweep with
    # --recipe best runs only that one: <key>/heuristic_best)
    b, hb = _best_of(evals, key), evals.get((key, "heuristic@best"))
    h = evals.get((key, "heuristic")) or hb
    if b is None or h is None:
        missing = [n for n, r in (("the best recipe", b), ("the heuristic", h)) if r is None]
        return Target(f"beats the heuristic at {what}", "not run" if len(missing) == 2 else f"not run ({missing[0]} "
                      "not evaluated)", None, {"cell": key})
    d = b["all_jammed_pct"]["mean"] - h["all_jammed_pct"]["mean"]
    hu = evals.get((key, "heuristic_unowned"))
    # the row names the heuristic it compares with where it is not the plain one
    which, note = (" with the recipe's filter", "; the plain heuristic not run") if h is hb else ("", "")
    extra = f"; heuristic with the recipe's filter {_fmt(hb['all_jammed_pct'])}" if hb and h is not hb else ""
    if hu and key.startswith(("paper_2v3", "paper_2v4")):  # where it differs from the heuristic
        extra += f"; heuristic + the unowned that fit {_fmt(hu['all_jammed_pct'])}"
    numbers = {"cell": key, "strategy": strategy_id(b["strategy"], "best"), **_compared(b["all_jammed_pct"]),
               "heuristic": "heuristic@best" if h is hb else "heuristic",
               **_compared(h["all_jammed_pct"], "heuristic_"), "difference_points": float(d)}
    return Target(f"beats the heuristic{which} at {what} (all jammed %{note})",
                  f"{_fmt(b['all_jammed_pct'])} vs {_fmt(h['all_jammed_pct'])} ({d:+.1f} points{extra}; {_scale(b)})",
                  bool(d > 0), numbers)


def target_rows(evals: dict) -> list[Target]:
    """The learning targets (issue 7) checked against the saved evaluations: met, or missed by how much;
    none without a best-recipe evaluation of paper_2v2. The page's table and `jam report --json`."""
    best = _best_of(evals, "paper_2v2")
    if best is None:
        return []
    m = best["all_jammed_pct"]
    seeds = [float(s["all_jammed_pct"]) for s in best["per_seed"]]
    sid = strategy_id(best["strategy"], "best")
    rows = [Target("2v2, p_m 0.1: all jammed >= 95 % on average", f"{_fmt(m)} ({label(sid)}; {_scale(best)})",
                   bool(m["mean"] >= 95), {"cell": "paper_2v2", "strategy": sid, **_compared(m)}),
            Target("... and every seed >= 90 %", ", ".join(f"{v:.1f}" for v in seeds), bool(min(seeds) >= 90),
                   {"cell": "paper_2v2", "strategy": sid, "per_seed": seeds})]
    for key, what in (("paper_2v2_pm0.05", "p_m 0.05"), ("paper_2v2", "p_m 0.1"), ("paper_2v2_pm0.2", "p_m 0.2"),
                      ("paper_2v2_pm0.3", "p_m 0.3"), ("paper_2v3", "2v3, p_m 0.1"), ("paper_2v4", "2v4, p_m 0.1")):
        rows.append(_beats_heuristic(evals, key, what))
    return rows


def _targets(evals: dict) -> list[str]:
    """The targets table of the page, rendered from target_rows (none: no section)."""
    rows = target_rows(evals)
    if not rows:
        return []
    return ["## Targets of the best recipe (checked by `jam report` from the saved evaluations)", "",
            "| target | measured | met |", "|---|---|---|", *(r.markdown() for r in rows), ""]


def report_json(page: Path, root: Path) -> dict:
    """`jam report --json`: the page, its targets table as data and how many saved evaluations it is built from."""
    evals = load_evals(root)
    return {"page": str(page), "targets": [t.as_json() for t in target_rows(evals)], "evaluations": len(evals)}


HEADER = ["# Results", "",
          "Generated by `jam report` from the runs saved under `{root}` (never edited by hand).",
          "Regenerate: the `jam sweep` runs that wrote them (the checkout's: `scripts/paper_scale.sh`; finished runs "
          "are skipped, unfinished ones resume), then `jam report`. A row's scale says its budget and any `--set`.", "",
          "Intervals are 95 % Student-t intervals over seeds (training seeds for trained strategies, "
          "evaluation seed sets for baselines). A table gives the half-width after ±, unclipped: over few seeds "
          "(t = 3.18 at 4 seeds, 12.71 at 2) it can run past 0 or 100 %; the figures clip it to [0, 100] %. "
          "Every evaluation of a cell uses the same evaluation episodes "
          "(common random numbers). \"all jammed\" is the paper's \"both jammed\" for two adversaries.", ""]
# runs to 15,000 training episodes (`jam sweep ... --episodes 15000 --results`): Fig. 4's 30° beam, as the
# paper's, and any other cell trained longer; each beside its 5,000-episode evaluation
LONG_RUNS = Path("results/runs_15k")


def shown(path: Path) -> Path:
    """``path`` as the page names it: relative to the checkout when inside it (the page must not
    depend on the machine or the directory it was generated from)."""
    try:
        return Path(path).resolve().relative_to(project_root().resolve())
    except ValueError:
        return Path(path)
# one table each: today's best recipe, then the tables of the best recipe before discount 0 joined it
ABLATION_TABLES = (Path("results/ablation_5000"), Path("results/ablation"), Path("results/ablation_discount099_5000"),
                   Path("results/ablation_discount099_400"))
BEST_AND_BASELINES = ["mappo_det@best", "mappo@best", "mappo", "heuristic", "heuristic@best", "heuristic_unowned"]
NOISE_FIGURES = (  # (file, metric, y label, title, scenario prefixes, strategies)
    ("fig5_all_jammed_vs_noise", "all_jammed_pct", "all adversaries jammed %", "Fig. 5", ["paper_2v2"], ORDER),
    ("fig6_reward_vs_noise", "mean_episode_reward", "episode reward (sum over jammers)", "Fig. 6", ["paper_2v2"], ORDER),
    ("fig7_reward_vs_noise_3_4_adversaries", "mean_episode_reward", "episode reward (sum over jammers)", "Fig. 7",
     ["paper_2v3", "paper_2v4"], BEST_AND_BASELINES),
    ("fig7b_all_jammed_vs_noise_3_4_adversaries", "all_jammed_pct", "all adversaries jammed %", "Fig. 7b",
     ["paper_2v3", "paper_2v4"], BEST_AND_BASELINES))


def _table_iii(evals: dict) -> list[str]:
    lines = ["## Table III: 2 jammers, 2 adversaries, beam 30°, p_m = 0.1", "",
             "| strategy | leader jammed % | follower jammed % | all jammed % | episode reward (sum over jammers) "
             "| paper leader / follower / both % | scale |", "|---|---|---|---|---|---|---|"]
    for s in ORDER:
        r = evals.get(("paper_2v2", s))
        if r is None:
            continue
        paper = PAPER_TABLE_III.get(s) if not _overrides(r) else None  # other settings: not the paper's cell
        ptxt = " / ".join(str(paper[k]) for k in ("leader_jammed_pct", "follower_jammed_pct", "all_jammed_pct")) \
            if paper else "-"
        lines.append(f"| {label(s, r)} | {_fmt(r['leader_jammed_pct'])} | {_fmt(r['follower_jammed_pct'])} | "
                     f"{_fmt(r['all_jammed_pct'])} | {_fmt(r['mean_episode_reward'], 0)} | {ptxt} | {_scale(r)} |")
    ranked = sorted((s for s in ORDER if ("paper_2v2", s) in evals and s != "oracle"),
                    key=lambda s: -evals[("paper_2v2", s)]["all_jammed_pct"]["mean"])
    if ranked:
        lines += ["", _ordering_line(evals, "paper_2v2", ranked), ""]
    if ("paper_2v2", "benchmarl_mappo") in evals:
        lines += ["The BenchMARL row is `jam marl --algorithm mappo` (docs/marl.md): BenchMARL's own MAPPO with "
                  "every default of the library (its experiment, algorithm and MLP configs), on the paper recipe's "
                  "observations through `JammingTorchEnv`, evaluated on the same episodes as every other row, "
                  "acting deterministically.", ""]
    return lines


def _fig4(plt, root: Path, figs: Path, long_root: Optional[Path] = LONG_RUNS) -> list[str]:
    """The paper's Fig. 4: learning curves per beamwidth; the 30° beam from the 15,000-episode runs of
    long_root where there are some, as the paper's runs to 15,000 there, and the rest from root."""
    fig, ax = plt.subplots(figsize=(9, 4))
    plotted = False
    for key, beam in (("paper_2v2_beam15", "15°"), ("paper_2v2", "30°"), ("paper_2v2_beam45", "45°")):
        for trained, recipe in (("mappo", "paper recipe"), ("mappo_best", "best recipe")):
            c = load_curves(long_root, key, trained) if key == "paper_2v2" and long_root else []
            c = c or load_curves(root, key, trained)
            if c:
                episodes = min(int(x[-1, 0]) for x in c)
                _plot_curves(ax, c, f"MAPPO {recipe}, beam {beam}, {episodes:,} episodes")
                plotted = True
    lines = []
    if plotted:
        ax.set_xlabel("training episode")
        ax.set_ylabel("cumulative average of the summed episode reward")
        ax.set_title("Fig. 4: learning curves, 2v2, p_m = 0.1")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # clear of the curves
        fig.tight_layout()
        fig.savefig(figs / "fig4_learning_curves.png", dpi=120)
        lines = ["## Fig. 4: learning curves per beamwidth", "", "![Fig. 4](figures/fig4_learning_curves.png)",
                 "", "Band: the seeds' minimum to maximum. Each curve's training budget is in its legend."]
        if long_root:
            lines += _long_runs_table(long_root, load_evals(root)) + _stability_table(long_root)
    plt.close(fig)
    return lines + [""] if lines else []


def _cell(key: str) -> str:
    """A results key as the tables name it: paper_2v4_pm0.2 -> 2v4, p_m 0.2."""
    parts = key.removeprefix("paper_").split("_")
    return ", ".join([parts[0]] + [p.replace("pm", "p_m ").replace("beam", "beam ") + ("°" if p.startswith("beam")
                                                                                     else "") for p in parts[1:]])


def _long_runs_table(long_root: Path, evals: dict) -> list[str]:
    """What training to 15,000 episodes buys: each long run's evaluation beside the same strategy's at
    the budget of results/runs, and the cell's best hand rule (same evaluation episodes)."""
    longer = load_evals(long_root)
    rows = []
    rank = lambda kv: (kv[0][0], ORDER.index(kv[0][1]) if kv[0][1] in ORDER else 99)  # noqa: E731
    for (key, sid), r in sorted(longer.items(), key=rank):
        short = evals.get((key, sid))
        hands = [evals[(key, h)] for h in ("heuristic", "heuristic_unowned") if (key, h) in evals]
        hand = max(hands, key=lambda h: h["all_jammed_pct"]["mean"]) if hands else None
        seeds = " / ".join(f"{p['all_jammed_pct']:.1f}" for p in r.get("per_seed", []))
        rows.append(f"| {_cell(key)} | {label(sid, r)} | {_fmt(short['all_jammed_pct']) if short else '-'} "
                    f"({_scale(short) if short else 'not run'}) | {_fmt(r['all_jammed_pct'])} ({_scale(r)}) | {seeds} | "
                    + (f"{_fmt(hand['all_jammed_pct'])} ({label(hand['strategy'])}) |" if hand else "- |"))
    if not rows:
        return []
    return ["", f"All jammed % after the longer training (`{shown(long_root)}`; p_m = 0.1 and beam 30° unless the cell "
            "says otherwise):", "",
            "| cell | strategy | at the 5,000-episode budget | after the longer training | per seed | best hand rule |",
            "|---|---|---|---|---|---|", *rows]


def _worst_update(rows: list[dict], window: int = 20) -> str:
    """One run's largest single-update KL, where it happened, and what the policy's std and the
    training batches' all-jammed % were over the `window` updates before it and after it."""
    kl = [float(r["approx_kl"]) for r in rows]
    i = int(np.argmax(kl))
    before, after = rows[max(0, i - window):i] or rows[:1], rows[i:i + window]
    jammed = lambda rs: np.mean([float(r["all_jammed_pct"]) for r in rs])  # noqa: E731
    std = "-"
    if rows[0].get("policy_std") not in (None, ""):
        std = (f"{np.median([float(r['policy_std']) for r in before]):.3f} -> "
               f"{max(float(r['policy_std']) for r in after):.3f}")
    return f"{kl[i]:.3g} | {int(float(rows[i]['episodes'])):,} | {std} | {jammed(before):.0f} -> {jammed(after):.0f}"


def _stability_table(long_root: Path, key: str = "paper_2v2") -> list[str]:
    """Why a long run's seeds trade places: each seed's largest single-update KL, from curve.csv."""
    rows = []
    for trained in ("mappo", "mappo_best"):
        for f in sorted((long_root / key / trained).glob("seed*/curve.csv")):
            curve = _read_curve(f)
            if curve and "approx_kl" in curve[0]:
                recipe = "best" if trained.endswith("_best") else "paper"
                rows.append(f"| {recipe} | {f.parent.name.removeprefix('seed')} | {int(float(curve[-1]['episodes'])):,} | "
                            f"{_worst_update(curve)} |")
    if not rows:
        return []
    return ["", f"Training stability of these runs ({_cell(key)}; `curve.csv`, one row per update of "
            "the shared actor): each seed's largest approximate KL between the policy before and after one "
            "update, the policy's standard deviation (rad; median of the 20 updates before, largest of the 20 "
            "from it on) and the all-jammed % of the training batches over the same updates:", "",
            "| recipe | seed | training episodes | largest KL of one update | at episode | policy std | "
            "all jammed % (training batches) |", "|---|---|---|---|---|---|---|", *rows]


def _by_noise(evals: dict, prefix: str, strategy: str) -> list:
    """[(p_m, eval)] of a strategy over the noise cells of a scenario prefix, by p_m."""
    pts = [(r["bearing_noise_std"], r) for (key, s), r in evals.items()
           if s == strategy and (key == prefix or key.startswith(prefix + "_pm"))]
    return sorted(pts, key=lambda p: p[0])


def _style(colors, sid: str) -> dict:
    """One look per strategy in every figure: its own colour (ORDER's place in a 13+ colour palette),
    solid with circles when trained, dashed with squares for a baseline."""
    i = ORDER.index(sid) if sid in ORDER else len(ORDER)
    trained = sid.partition("@")[0] not in BASELINES
    return dict(color=colors[i % len(colors)], linestyle="-" if trained else "--", marker="o" if trained else "s")


def _budget(r: dict) -> str:
    if r["strategy"] in BASELINES:
        return f"{r['episodes']} eval ep. x {r['seeds']} set{'' if r['seeds'] == 1 else 's'}"
    if r.get("interval_over") == "evaluation sets":  # one policy (a saved jam eval), as _scale says
        return f"{r.get('training_episodes', '?')} ep., 1 policy x {r['seeds']} set{'' if r['seeds'] == 1 else 's'}"
    return f"{r.get('training_episodes', '?')} ep. x {r['seeds']} seed{'' if r['seeds'] == 1 else 's'}"


def _budget_by_noise(pts) -> str:
    """A series' budget: one, or each with the p_m values it holds at."""
    by_scale: dict = {}
    for p, r in pts:
        by_scale.setdefault(_scale(r), []).append(f"{p:g}")
    if len(by_scale) == 1:
        return next(iter(by_scale))
    return "; ".join(f"p_m {', '.join(ps)}: {scale}" for scale, ps in by_scale.items())


def _noise_figure(plt, evals: dict, figs: Path, fig_name, metric, ylabel, title, prefixes, strategies) -> list[str]:
    tab20 = plt.cm.tab20.colors
    colors = tab20[0::2] + tab20[1::2]  # the ten strong colours first, then their light twins
    # one panel per scenario, on one shared y scale; a strategy looks the same in every panel
    fig, axes = plt.subplots(1, len(prefixes), figsize=(max(9.0, 5.0 * len(prefixes)), 4.2), sharey=True, squeeze=False)
    rows, handles = [], {}
    for prefix, ax in zip(prefixes, axes[0]):
        for s in strategies:
            pts = _by_noise(evals, prefix, s)
            if not pts:
                continue
            y = [r[metric]["mean"] for _, r in pts]
            e = [0 if r[metric].get("ci95") is None or math.isnan(r[metric]["ci95"] or math.nan)
                 else r[metric]["ci95"] for _, r in pts]
            budgets = sorted({_budget(r) for _, r in pts})
            lab = label(s, pts[0][1])
            line = ax.errorbar([p for p, _ in pts], y, yerr=_errorbars_in_percent(y, e) if metric.endswith("_pct")
                               else e, capsize=3, **_style(colors, s))
            handles.setdefault(lab, {"line": line, "budgets": set()})["budgets"].update(budgets)
            rows.append((lab + ("" if len(prefixes) == 1 else f", {prefix[-3:]}"), pts))
        ax.set_xlabel("bearing noise p_m (rad)")
        if len(prefixes) > 1:
            ax.set_title(prefix[-3:])
        if metric.endswith("_pct"):
            ax.set_ylim(0, 100)
    lines = []
    if rows:
        noises = sorted({p for _, pts in rows for p, _ in pts})
        axes[0][0].set_ylabel(ylabel)
        fig.suptitle(f"{title}: {ylabel} against p_m")
        legend = [f"{lab} ({' / '.join(sorted(h['budgets'])) if len(h['budgets']) < 3 else 'budgets: see table'})"
                  for lab, h in handles.items()]
        fig.tight_layout()
        # below the panels, clear of the data; the saved image grows to hold it
        fig.legend([h["line"] for h in handles.values()], legend, fontsize=7, ncol=2, loc="upper center",
                   bbox_to_anchor=(0.5, 0.0), frameon=False)
        fig.savefig(figs / f"{fig_name}.png", dpi=120, bbox_inches="tight")
        lines += [f"## {title}: {ylabel} against p_m", "", f"![{title}](figures/{fig_name}.png)", "",
                  "| strategy | " + " | ".join(f"p_m = {p:g}" for p in noises) + " | budget |",
                  "|---|" + "---|" * len(noises) + "---|"]
        for lab, pts in rows:
            at = dict(pts)
            lines.append(f"| {lab} | " + " | ".join(_fmt(at[p][metric], 0 if 'reward' in metric else 1)
                                                  if p in at else "-" for p in noises)
                         + f" | {_budget_by_noise(pts)} |")
        lines += [""]
    plt.close(fig)
    return lines


def _ablation(roots: list[Path]) -> list[str]:
    """One ablation table per results root (each at one scale: a row is compared only with the base
    of its own root, so that no difference mixes training budgets)."""
    from .ablation import ablation_table

    tables = [(root, table) for root in roots if (table := ablation_table(root))]
    if not tables:
        return []
    lines = ["## Ablation: which change of the best recipe buys how much (2v2, p_m = 0.1)", "",
             "Each change on its own on top of the paper recipe, and each change removed from the best "
             "recipe (its fields back at the paper's values). The change column is the mean over seeds of "
             "the per-seed difference to the row's base in the same table (same training and evaluation "
             "episodes), with its 95 % interval. Regenerate: `jam ablate --results DIR` (the scale is in "
             "the last column; one table per results directory, each at one scale)."]
    for root, table in tables:
        about = root / "about.txt"  # what the rows of an earlier recipe's table were trained with
        lines += ["", f"From `{shown(root)}`" + (f" ({about.read_text().strip()})" if about.exists() else "") + ":", "", *table]
    return lines + [""]


def _nothing_to_report(root: Path) -> str:
    """Why a results directory gives no page: no saved evaluation in the layout the report reads
    (`jam train` runs are trained, not evaluated), and what writes one."""
    runs = sum(1 for _ in root.rglob("done.json")) if root.is_dir() else 0
    found = f"; it holds {runs} trained run(s) (done.json), which the report does not evaluate" if runs else ""
    return (f"no saved evaluations found under {root} (the report reads <scenario>/<strategy>/eval*.json){found}. "
            f"`jam sweep --results {root}` trains and evaluates in that layout; to evaluate one policy, save the "
            f"output of `jam eval --policy RUN/policy.safetensors --json` as {root}/<scenario>/<name>/eval.json "
            "(Table III is scenario paper_2v2)")


def write_report(root: Path = Path("results/runs"), docs: Path = Path("docs"),
                 ablation: Sequence[Path] = ABLATION_TABLES, long_runs: Optional[Path] = LONG_RUNS) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    evals = load_evals(root)
    tables = _ablation([Path(a) for a in ablation])
    if not evals and not tables:
        raise ConfigError(_nothing_to_report(root))
    figs = docs / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    lines = [line.format(root=f"{shown(root)}/") for line in HEADER] + _table_iii(evals) + _fig4(plt, root, figs, Path(long_runs) if long_runs else None)
    for figure in NOISE_FIGURES:
        lines += _noise_figure(plt, evals, figs, *figure)
    lines += _targets(evals) + tables
    notes = docs / "results_notes.md"
    if notes.exists():  # hand-written discussion lives in its own file and is appended verbatim
        lines += ["", notes.read_text()]
    out = docs / "results.md"
    out.write_text("\n".join(lines) + "\n")
    return out
