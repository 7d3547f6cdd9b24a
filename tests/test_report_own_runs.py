"""`jam report` on what a new user has: `jam train` runs only, a sweep of the best recipe alone (its
heuristic is heuristic_best), one seed a row."""
import json
import math

import pytest

from jam_training.experiments import report


def _metric(mean, seeds, ci95=2.0):
    return {"mean": mean, "ci95": ci95 if seeds > 1 else math.nan, "n": seeds}


def _eval(strategy, recipe, mean, seeds=1, ci95=2.0, noise=0.1):
    m = _metric(mean, seeds, ci95)
    return {"strategy": strategy, "recipe": recipe, "seeds": seeds, "episodes": 50, "bearing_noise_std": noise,
            "training_episodes": 0 if strategy.startswith("heuristic") else 40, "overrides": {},
            "leader_jammed_pct": m, "follower_jammed_pct": m, "all_jammed_pct": m, "mean_episode_reward": m,
            "per_seed": [{"all_jammed_pct": mean}] * seeds}


def _save(root, key, directory, name, r):
    (root / key / directory).mkdir(parents=True, exist_ok=True)
    (root / key / directory / name).write_text(json.dumps(r))


def test_a_results_dir_of_jam_train_runs_only_exits_2_saying_how_to_get_evaluations(tmp_path, capsys):
    from jam_training import cli

    runs, docs = tmp_path / "runs", tmp_path / "docs"
    for name in ("best0", "best1"):  # what `jam train --out runs/<name>` leaves
        (runs / name).mkdir(parents=True)
        (runs / name / "done.json").write_text(json.dumps({"episodes": 40, "policy": "policy.safetensors"}))
        (runs / name / "curve.csv").write_text("episodes,mean_episode_reward,all_jammed_pct\n40,-600,15\n")
        (runs / name / "policy.safetensors").write_bytes(b"\0" * 16)
    assert cli.main(["report", "--results", str(runs), "--docs", str(docs)]) == 2
    err = capsys.readouterr().err
    assert f"no saved evaluations found under {runs}" in err, err
    assert "2 trained run(s)" in err and f"jam sweep --results {runs}" in err and "jam eval" in err and "--json" in err
    assert not (docs / "results.md").exists()
    # one saved evaluation is enough: the page is written as before
    _save(runs, "paper_2v2", "heuristic", "eval.json", _eval("heuristic", None, 90.0, seeds=2))
    assert cli.main(["report", "--results", str(runs), "--docs", str(docs)]) == 0
    assert "| decentralized heuristic |" in (docs / "results.md").read_text()


def test_targets_compare_with_the_heuristic_that_was_run_and_a_cell_nobody_ran_is_not_a_no():
    """A `--recipe best` sweep runs the heuristic only under the recipe (heuristic_best): the target is
    checked against it and says so; where both were run, against the plain one, as before."""
    best = {("paper_2v2", "mappo_det@best"): _eval("mappo_det", "best", 97.0, seeds=2),
            ("paper_2v2", "heuristic@best"): _eval("heuristic", "best", 96.0, seeds=2)}
    rows = report._targets(best)
    at01 = next(r for r in rows if "at p_m 0.1 " in r)
    assert at01.startswith("| beats the heuristic with the recipe's filter at p_m 0.1 (all jammed %; the plain "
                           "heuristic not run) | 97.0 ± 2.0 vs 96.0 ± 2.0 (+1.0 points;"), at01
    assert at01.endswith("| yes |")
    unrun = [r for r in rows if "p_m 0.05" in r or "p_m 0.2" in r or "2v3" in r]
    assert len(unrun) == 3 and all(r.endswith("| not run | n/a |") for r in unrun), unrun
    assert sum("**no**" in r for r in rows) == 0, rows
    both = {**best, ("paper_2v2", "heuristic"): _eval("heuristic", None, 94.0, seeds=2)}
    at01 = next(r for r in report._targets(both) if "at p_m 0.1 " in r)
    assert at01.startswith("| beats the heuristic at p_m 0.1 (all jammed %) | 97.0 ± 2.0 vs 94.0 ± 2.0 (+3.0 points; "
                           "heuristic with the recipe's filter 96.0 ± 2.0;"), at01
    only_heuristic = {**best, ("paper_2v2_pm0.2", "heuristic"): _eval("heuristic", None, 80.0, seeds=2, noise=0.2)}
    at02 = next(r for r in report._targets(only_heuristic) if "p_m 0.2" in r)
    assert at02 == "| beats the heuristic at p_m 0.2 | not run (the best recipe not evaluated) | n/a |"


def test_with_one_seed_a_row_the_ordering_line_is_an_order_of_means_without_intervals():
    one = {("paper_2v2", "mappo@best"): _eval("mappo", "best", 15.8),
           ("paper_2v2", "heuristic@best"): _eval("heuristic", "best", 95.8),
           ("paper_2v2", "random"): {**_eval("random", None, 2.0), "all_jammed_pct": {"mean": 2.0, "ci95": None, "n": 1}}}
    page = "\n".join(report._table_iii(one))
    assert "95 % intervals overlap" not in page, page
    assert ("Order of the mean all-jammed % (decentralized strategies; every row has one seed or evaluation set, so "
            "no interval: an order of means that the runs do not establish): decentralized heuristic, with the best "
            "recipe's filter > MAPPO (stochastic), best recipe > random beam.") in page, page
    two = {k: _eval(r["strategy"], r["recipe"], r["all_jammed_pct"]["mean"], seeds=2) for k, r in one.items()}
    assert "Ordering by all-jammed % (decentralized strategies; ≈ where the 95 % intervals overlap): " \
        in "\n".join(report._table_iii(two))


def test_legends_say_1_seed_and_1_set():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    curve = np.array([[10.0, -5.0, 1.0], [20.0, -4.0, 2.0]])
    fig, ax = plt.subplots()
    report._plot_curves(ax, [curve], "MAPPO")
    report._plot_curves(ax, [curve, curve], "IPPO")
    assert ax.get_legend_handles_labels()[1] == ["MAPPO (1 seed)", "IPPO (2 seeds)"]
    plt.close(fig)
    assert report._budget(_eval("heuristic", None, 90.0, seeds=1)) == "50 eval ep. x 1 set"
    assert report._budget(_eval("heuristic", None, 90.0, seeds=4)) == "50 eval ep. x 4 sets"
    assert report._budget(_eval("mappo", None, 90.0, seeds=1)) == "40 ep. x 1 seed"


def test_a_saved_jam_eval_of_one_policy_is_scaled_as_one_run_on_evaluation_sets():
    """The advice above saves `jam eval --json` of one policy: its 4 seeds are 4 evaluation sets of
    one trained run, not 4 training seeds (the page read '? training episodes x 4 seeds')."""
    one = _eval("mappo", "best", 80.0, seeds=4) | {"interval_over": "evaluation sets", "training_seed": 0}
    assert report._scale(one) == "one policy (seed 0), 40 training episodes; 50 eval episodes x 4 sets"
    assert report._scale(_eval("mappo", "best", 80.0, seeds=4)) == "40 training episodes x 4 seeds; 50 eval episodes each"
    assert report._budget(one) == "40 ep., 1 policy x 4 sets"  # the figures' legends


def _report_json(runs, docs, capsys) -> dict:
    from jam_training import cli

    assert cli.main(["report", "--results", str(runs), "--docs", str(docs), "--json"]) == 0
    # strict JSON: no NaN where a row of one seed has no interval
    return json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))


def _page_targets(page: str) -> list[list[str]]:
    """The cells of the rows of the page's targets table."""
    lines = page.split("## Targets of the best recipe", 1)[1].split("\n\n")[1].splitlines()
    assert lines[:2] == ["| target | measured | met |", "|---|---|---|"], lines
    return [line.removeprefix("| ").removesuffix(" |").split(" | ") for line in lines[2:]]


def test_report_json_gives_the_pages_targets_table_as_data(tmp_path, capsys):
    """`jam report --json` for a CI check: one object a row of the page's targets table, met as the
    page's yes / **no** / n/a, with the numbers the row compares."""
    runs, docs = tmp_path / "runs", tmp_path / "docs"
    _save(runs, "paper_2v2", "mappo_det_best", "eval.json", _eval("mappo_det", "best", 97.0, seeds=2))
    _save(runs, "paper_2v2", "heuristic", "eval.json", _eval("heuristic", None, 94.0, seeds=2))
    _save(runs, "paper_2v2_pm0.2", "mappo_det_best", "eval.json", _eval("mappo_det", "best", 85.0, seeds=2, noise=0.2))
    _save(runs, "paper_2v2_pm0.2", "heuristic", "eval.json", _eval("heuristic", None, 90.0, seeds=1, noise=0.2))
    _save(runs, "paper_2v3", "heuristic", "eval.json", _eval("heuristic", None, 40.0, seeds=2))
    out = _report_json(runs, docs, capsys)
    assert out["page"] == str(docs / "results.md") and out["evaluations"] == 5
    rows = _page_targets((docs / "results.md").read_text())
    assert len(out["targets"]) == len(rows) == 8
    met = {"yes": True, "**no**": False, "n/a": None}
    assert [[t["target"], t["measured"], t["met"]] for t in out["targets"]] == [[a, b, met[c]] for a, b, c in rows]
    assert [t["met"] for t in out["targets"]] == [True, True, None, True, False, None, None, None]
    mean, seeds, _, at01, at02, _, at2v3, _ = out["targets"]
    assert mean == {"target": "2v2, p_m 0.1: all jammed >= 95 % on average", "measured": mean["measured"], "met": True,
                    "cell": "paper_2v2", "strategy": "mappo_det@best", "mean": 97.0, "ci95": 2.0}
    assert seeds["per_seed"] == [97.0, 97.0]
    assert {k: v for k, v in at01.items() if k not in ("target", "measured")} == {
        "met": True, "cell": "paper_2v2", "strategy": "mappo_det@best", "mean": 97.0, "ci95": 2.0,
        "heuristic": "heuristic", "heuristic_mean": 94.0, "heuristic_ci95": 2.0, "difference_points": 3.0}
    assert at02["difference_points"] == -5.0 and at02["heuristic_ci95"] is None  # one seed: no interval
    assert at2v3 == {"target": "beats the heuristic at 2v3, p_m 0.1", "measured": "not run (the best recipe not evaluated)",
                     "met": None, "cell": "paper_2v3"}


def test_report_json_without_a_best_recipe_evaluation_of_paper_2v2_has_no_targets(tmp_path, capsys):
    runs, docs = tmp_path / "runs", tmp_path / "docs"
    _save(runs, "paper_2v2", "heuristic", "eval.json", _eval("heuristic", None, 90.0, seeds=2))
    _save(runs, "paper_2v3", "mappo_det_best", "eval.json", _eval("mappo_det", "best", 50.0, seeds=2))  # not 2v2
    out = _report_json(runs, docs, capsys)
    assert out == {"page": str(docs / "results.md"), "targets": [], "evaluations": 2}
    assert "Targets of the best recipe" not in (docs / "results.md").read_text()
