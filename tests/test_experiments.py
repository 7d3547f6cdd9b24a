"""Evaluation, sweeps (resumable) and the generated results page."""
import json
import math

import numpy as np
import pytest

from jam_sim.config import load_scenario
from jam_training.evaluation.evaluate import evaluate, mean_ci
from jam_training.experiments.report import write_report
from jam_training.experiments.sweep import plan_sweep, run_sweep


def test_mean_ci_uses_student_t():
    r = mean_ci([1.0, 2.0, 3.0, 4.0])
    assert r["mean"] == 2.5 and r["n"] == 4
    assert r["ci95"] == pytest.approx(3.182 * math.sqrt(5 / 3) / 2, rel=1e-3)
    assert math.isnan(mean_ci([5.0])["ci95"])


def test_baselines_order_as_expected():
    cfg = load_scenario("paper_2v2", {"world.episode_steps": 100, "filter.num_particles": 200})
    res = {s: evaluate(cfg, s, 6, 2, progress=False)["all_jammed_pct"]["mean"]
           for s in ("random", "fixed", "heuristic", "oracle")}
    assert res["oracle"] >= res["heuristic"] > res["fixed"]
    assert res["heuristic"] > res["random"]
    # and at their levels (12 / 30 / 92.5 / 99.8 % on these 12 short episodes), not only in order
    assert res["oracle"] > 95 and res["heuristic"] > 80 and res["fixed"] < 45 and res["random"] < 25


def _decide_on_beliefs(controller, means):
    """One decision of a filter-based baseline whose filters believe ``means`` (E, W, M)."""
    E, W, M = means.shape
    controller.filters.step = lambda bearings: (means.reshape(E * W, M), None)
    return controller.decide(np.zeros((E, W, M)), np.zeros((E, W))).actions


def test_heuristic_unowned_adds_the_unowned_adversaries_that_fit_with_its_own():
    from jam_agent.baselines import Heuristic, HeuristicUnowned

    cfg = load_scenario("paper_2v3")  # beam 30°: a span up to 0.9 x 0.524 rad fits
    # jammer 0: own (0) at 0.0 and unowned (2) at 0.3 fit, adversary 1 does not; jammer 1: own (1) at
    # -0.5 and adversary 2 at 0.5 do not fit; the heuristic covers only its own in both
    means = np.array([[[0.0, 1.5, 0.3], [0.0, -0.5, 0.5]]])
    assert _decide_on_beliefs(HeuristicUnowned(cfg, 1), means) == pytest.approx(np.array([[0.15, -0.5]]))
    assert _decide_on_beliefs(Heuristic(cfg, 1), means) == pytest.approx(np.array([[0.0, -0.5]]))
    cfg4 = load_scenario("paper_2v4")  # unowned 2 and 3: both when they fit, else the narrowest one
    means = np.array([[[0.0, 1.5, 0.2, 0.4], [0.0, 0.0, 0.3, -0.2]]])  # jammer 1: own 1 at 0.0
    assert _decide_on_beliefs(HeuristicUnowned(cfg4, 1), means) == pytest.approx(np.array([[0.2, -0.1]]))


def test_heuristic_unowned_is_the_heuristic_when_no_adversary_is_unowned():
    cfg = load_scenario("paper_2v2", {"world.episode_steps": 60})
    a, b = (evaluate(cfg, s, 4, 2, progress=False) for s in ("heuristic", "heuristic_unowned"))
    assert a["per_seed"] == b["per_seed"]
    cfg = load_scenario("paper_2v3", {"world.episode_steps": 60})
    a, b = (evaluate(cfg, s, 4, 1, progress=False) for s in ("heuristic", "heuristic_unowned"))
    assert a["per_seed"] != b["per_seed"]


def test_oracle_is_labelled_centralized():
    cfg = load_scenario("paper_2v2", {"world.episode_steps": 20})
    r = evaluate(cfg, "oracle", 2, 1, progress=False)
    assert r["decentralized"] is False and "not decentralized" in r["label"]


@pytest.mark.ray
def test_sweep_resumes_and_report_is_generated(tmp_path):
    from jam_training.experiments.cluster import Cluster

    root, docs = tmp_path / "runs", tmp_path / "docs"
    kw = dict(scenarios=["paper_2v2"], noises=[None], strategies=["mappo", "mappo_det", "fixed"], seeds=[0, 1],
              episodes=10, eval_episodes=3, workers=2, root=root, log=lambda s: None, progress=False)
    plan_kw = {k: kw[k] for k in ("scenarios", "noises", "strategies", "seeds", "episodes", "eval_episodes", "root")}
    plan = plan_sweep(**plan_kw)  # --dry-run: mappo_det acts with mappo's runs, so 2 runs, 3 evaluations
    assert plan["train"] == ["paper_2v2/mappo/seed0", "paper_2v2/mappo/seed1"]
    assert plan["evaluate"] == ["paper_2v2/mappo/eval_mappo.json", "paper_2v2/mappo/eval_mappo_det.json",
                                "paper_2v2/fixed/eval.json"]
    assert not root.exists()  # a dry run writes nothing
    with Cluster(num_cpus=2):  # one local Ray for the four sweeps (each would start and stop its own)
        first = run_sweep(**kw).evaluations
        assert plan_sweep(**plan_kw)["train"] == [] and plan_sweep(**plan_kw)["evaluate"] == []
        again_longer = plan_sweep(**{**plan_kw, "episodes": 20, "eval_episodes": 4})
        assert len(again_longer["train"]) == 2 and len(again_longer["evaluate"]) == 3
        assert {r["strategy"] for r in first} == {"mappo", "mappo_det", "fixed"}
        done = json.loads((root / "paper_2v2" / "mappo" / "seed1" / "done.json").read_text())
        assert done["episodes"] == 10
        assert done["policy"] == "policy.safetensors"  # from its own directory: the run can be copied elsewhere
        stamp = (root / "paper_2v2" / "mappo" / "seed0" / "policy.safetensors").stat().st_mtime_ns
        again = run_sweep(**kw).evaluations  # nothing to train or evaluate again
        assert (root / "paper_2v2" / "mappo" / "seed0" / "policy.safetensors").stat().st_mtime_ns == stamp
        assert [r["all_jammed_pct"] for r in again] == [r["all_jammed_pct"] for r in first]
        # a sweep of seed 1 alone evaluates seed 1 (on its own evaluation set, as among all seeds), not
        # the first run it finds, and does not take the saved two-seed evaluation for its own
        only1 = {r["strategy"]: r for r in run_sweep(**{**kw, "seeds": [1]}).evaluations}
        both = {r["strategy"]: r for r in first}
        for strategy in ("mappo", "mappo_det", "fixed"):
            assert only1[strategy]["seed_ids"] == [1] and both[strategy]["seed_ids"] == [0, 1]
            assert only1[strategy]["per_seed"] == both[strategy]["per_seed"][1:]
        # named from the evaluation's directory (<root>/paper_2v2/mappo/eval_mappo.json)
        assert only1["mappo"]["policies"] == [["seed1/policy.safetensors"]]
        run_sweep(**kw)  # seeds 0 and 1 again: evaluated again, as they were
    page = write_report(root, docs, [], root / "no_long_runs").read_text()  # nothing from the repository
    assert "Table III" in page and "MAPPO (stochastic)" in page and "70 / 38 / 25" in page
    assert "10 training episodes x 2 seeds" in page
    assert f"from the runs saved under `{root.resolve()}/`" in page  # not the checkout's results/runs/
    assert (docs / "figures" / "fig4_learning_curves.png").stat().st_size > 1000


def test_ros_benchmark_reports_the_median_run_and_every_loss():
    from jam_training.experiments.bench import summarize_ros_runs

    def run(rate, p99, lost):
        return {"lockstep_steps_per_s": rate, "messages_lost": lost, "missed_commands": lost,
                "decision_latency_ms": {"jammer_0": {"p50": 0.5, "p99": p99}}}

    out = summarize_ros_runs([run(610.0, 1.5, 0), run(520.0, 2.4, 1), run(580.0, 1.7, 0)])
    assert out["lockstep_steps_per_s"] == 580.0 and out["decision_latency_ms"]["jammer_0"]["p99"] == 1.7
    assert out["lockstep_steps_per_s_runs"] == [610.0, 520.0, 580.0] and out["runs"] == 3
    assert out["decision_p99_ms_worst_run"] == {"jammer_0": 2.4}  # a bad run is not hidden by the median
    assert out["messages_lost"] == 1 and out["missed_commands"] == 1
    assert summarize_ros_runs([run(400.0, 1.0, 0)])["lockstep_steps_per_s"] == 400.0


def test_ros_benchmark_charges_each_node_its_cpu_between_the_first_and_the_last_step():
    from jam_training.experiments.bench import _node_name, cpu_ms_per_step

    assert _node_name(["/venv/bin/python", "/ws/install/jam_agent/lib/jam_agent/agent", "--ros-args", "-r",
                       "__node:=agent", "-r", "__ns:=/jammer_1"]) == "jammer_1/agent"
    assert _node_name(["/venv/bin/python", "/ws/install/jam_sim/lib/jam_sim/simulator", "--ros-args"]) == "simulator"
    assert _node_name(["/venv/bin/python", "-c", "pass"]) is None
    assert _node_name(["/venv/bin/python", "/ws/install/jam_bag/lib/jam_bag/recorder", "--ros-args", "-r",
                       "__node:=recorder_b"]) == "recorder_b"
    # start-up CPU before the first step (10 s of it here) is not charged; a node seen only after the
    # start, gone before the end, or restarted meanwhile (two processes) has no figure, not a wrong one
    sim, agent, late = ("simulator", 1), ("jammer_0/agent", 2), ("late", 5)
    samples = [(0.0, {sim: 10.0, agent: 5.0, ("recorder", 3): 2.0}),
               (1.0, {sim: 10.5, agent: 5.4, ("recorder", 4): 0.1}),
               (2.0, {sim: 11.5, agent: 6.2, late: 1.0, ("recorder", 4): 0.3}),
               (3.0, {late: 1.5})]
    out = cpu_ms_per_step(samples, 0.5, 2.0, steps=100)
    assert out["cpu_ms_per_step"] == pytest.approx({"simulator": 12.5, "jammer_0/agent": 10.0})
    assert out["cpu_ms_per_step_total"] == pytest.approx(22.5)
    assert out["busy_cores"] == pytest.approx(2.25 / 1.5)
    assert cpu_ms_per_step(samples, 5.0, 6.0, steps=100) == {} and cpu_ms_per_step([], 0.0, 1.0, 10) == {}


def test_training_benchmark_reports_the_pair_of_median_ratio():
    """Training and collection alone are timed in pairs; the pair of median ratio is reported, its
    two timings together (not the median of each, which could come from different pairs)."""
    from jam_training.experiments.bench import summarize_paired_runs

    out = summarize_paired_runs([4.0, 6.0, 4.4], [2.5, 3.0, 3.2])
    assert out["best_over_collect_runs"] == [1.6, 2.0, 4.4 / 3.2]
    assert out["best_over_collect"] == 1.6 and out["best_runs"] == 3
    assert (out["best_seconds_per_100_episodes"], out["collect_seconds_per_100_episodes"]) == (4.0, 2.5)


def test_an_earlier_recipes_ablation_table_keeps_its_rows_and_says_what_they_were_trained_with(tmp_path):
    """Rows whose change is no longer in today's list (an earlier best recipe) still appear, after their
    base, with their difference to it; the table's about.txt is its caption."""
    def row(name, base, change, seeds):
        d = tmp_path / "abl" / "paper_2v2" / name.replace(" ", "_")
        d.mkdir(parents=True)
        m = sum(seeds) / len(seeds)
        (d / "eval.json").write_text(json.dumps({
            "row": name, "base": base, "change": change, "training_episodes": 50, "seeds": len(seeds),
            "episodes": 3, "all_jammed_pct": {"mean": m, "ci95": 1.0, "n": len(seeds)},
            "per_seed": [{"all_jammed_pct": v} for v in seeds]}))

    row("best - a change since retired", "best", "a change since retired", [80.0, 84.0])
    row("best recipe", "best", None, [90.0, 92.0])
    row("paper recipe", "paper", None, [60.0, 64.0])
    (tmp_path / "abl" / "about.txt").write_text("trained with discount 0.99\n")
    page = write_report(tmp_path / "runs", tmp_path / "docs", [tmp_path / "abl"], tmp_path / "no_long_runs").read_text()
    lines = [ln for ln in page.splitlines() if ln.startswith("| paper recipe") or ln.startswith("| best")]
    assert [ln.split(" | ")[0] for ln in lines] == ["| paper recipe", "| best recipe", "| best - a change since retired"]
    assert "| -9.0 ± " in lines[2]  # per seed: 80 - 90 and 84 - 92
    assert "(trained with discount 0.99):" in page


def test_fig4_takes_the_30_degree_curves_from_the_long_runs_and_tables_what_they_buy(tmp_path, monkeypatch):
    """The paper's Fig. 4 runs to 15,000 episodes at 30°: where long runs exist, their curves replace
    the Table III runs' at that beam (the other beams keep theirs), and a table sets the long runs'
    evaluation beside the same strategy's at the Table III budget."""
    from jam_training.experiments import report

    def run(root, key, episodes, all_jammed):
        for seed in (0, 1):
            d = root / key / "mappo_best" / f"seed{seed}"
            d.mkdir(parents=True)
            (d / "curve.csv").write_text("episodes,mean_episode_reward,all_jammed_pct\n" + "".join(
                f"{e},{-100 + e / 100},{50}\n" for e in range(1000, episodes + 1, 1000)))
        metric = {"mean": all_jammed, "ci95": 0.5, "n": 2}
        (root / key / "mappo_best" / "eval_mappo_det.json").write_text(json.dumps({
            "strategy": "mappo_det", "recipe": "best", "seeds": 2, "episodes": 100, "training_episodes": episodes,
            "bearing_noise_std": 0.1, "all_jammed_pct": metric, "leader_jammed_pct": metric,
            "follower_jammed_pct": metric, "mean_episode_reward": metric,
            "per_seed": [{"all_jammed_pct": all_jammed}] * 2}))

    run(tmp_path / "runs", "paper_2v2", 5000, 98.2)
    run(tmp_path / "runs", "paper_2v2_beam15", 5000, 90.6)
    run(tmp_path / "long", "paper_2v2", 15000, 98.7)
    plotted = []
    monkeypatch.setattr(report, "_plot_curves", lambda ax, curves, lab: (plotted.append(lab), ax.plot([0], [0], label=lab)))
    page = write_report(tmp_path / "runs", tmp_path / "docs", [], tmp_path / "long").read_text()
    assert plotted == ["MAPPO best recipe, beam 15°, 5,000 episodes", "MAPPO best recipe, beam 30°, 15,000 episodes"]
    row = next(ln for ln in page.splitlines() if ln.startswith("| 2v2 | MAPPO (deterministic), best recipe"))
    assert row.startswith("| 2v2 | MAPPO (deterministic), best recipe | 98.2 ± 0.5 (5000 training episodes x 2 seeds; "
                          "100 eval episodes each) | 98.7 ± 0.5 (15000 training")
    assert row.endswith("| 98.7 / 98.7 | - |")  # per seed; no hand rule evaluated in this cell
    assert (report._cell("paper_2v4_pm0.2"), report._cell("paper_2v2_beam15")) == ("2v4, p_m 0.2", "2v2, beam 15°")
    for name, value in (("heuristic", 94.1), ("heuristic_unowned", 94.1)):
        metric = {"mean": value, "ci95": 0.9, "n": 4}
        (tmp_path / "runs" / "paper_2v2" / name).mkdir()
        (tmp_path / "runs" / "paper_2v2" / name / "eval.json").write_text(json.dumps({
            "strategy": name, "seeds": 4, "episodes": 100, "bearing_noise_std": 0.1, "all_jammed_pct": metric,
            "leader_jammed_pct": metric, "follower_jammed_pct": metric, "mean_episode_reward": metric}))
    page = write_report(tmp_path / "runs", tmp_path / "docs3", [], tmp_path / "long").read_text()
    row = next(ln for ln in page.splitlines() if ln.startswith("| 2v2 | MAPPO (deterministic), best recipe"))
    assert row.endswith("| 94.1 ± 0.9 (decentralized heuristic) |")  # the cell's best hand rule beside it
    plotted.clear()
    write_report(tmp_path / "runs", tmp_path / "docs2", [], tmp_path / "none")  # no long runs: the 5,000 curves
    assert "MAPPO best recipe, beam 30°, 5,000 episodes" in plotted


def test_stability_table_finds_each_long_runs_largest_update_and_the_std_jump_after_it(tmp_path):
    """The table under Fig. 4 that shows why the paper recipe's seeds trade places: per seed, the update
    with the largest KL, the policy std before it and after, and the batches' all-jammed % around it."""
    from jam_training.experiments.report import _stability_table

    header = "update,episodes,all_jammed_pct,approx_kl,policy_std\n"
    for trained, spike in (("mappo", 40), ("mappo_best", None)):
        d = tmp_path / "paper_2v2" / trained / "seed0"
        d.mkdir(parents=True)
        rows = [(u, u * 10, 80.0 if spike is None or u < spike else 10.0, 5.0 if u == spike else 0.01,
                 2.0 if spike is not None and u > spike else 0.06) for u in range(1, 101)]
        (d / "curve.csv").write_text(header + "".join(",".join(map(str, r)) + "\n" for r in rows))
    table = _stability_table(tmp_path)
    paper = next(ln for ln in table if ln.startswith("| paper | 0 |"))
    assert paper == "| paper | 0 | 1,000 | 5 | 400 | 0.060 -> 2.000 | 80 -> 10 |"
    best = next(ln for ln in table if ln.startswith("| best | 0 |"))
    assert "| 0.01 | 10 | 0.060 -> 0.060 | 80 -> 80 |" in best  # the first of equal KLs; nothing jumps
    assert _stability_table(tmp_path / "none") == []


def test_noise_figures_give_each_strategy_one_look_a_panel_per_scenario_and_every_budget(tmp_path, monkeypatch):
    """Figs. 5-7: a strategy has the same colour, line and marker in every panel and figure (baselines
    dashed), 2v3 and 2v4 are panels on one shared y scale, and the table gives each row's budget, per
    p_m where the cells were trained at different budgets."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.axes import Axes

    def cell(key, sid, noise, episodes, seeds):
        strategy, _, recipe = sid.partition("@")
        metric = {"mean": 40.0, "ci95": 2.0, "n": seeds}
        (tmp_path / "runs" / key / sid).mkdir(parents=True)
        (tmp_path / "runs" / key / sid / f"eval_{strategy}.json").write_text(json.dumps({
            "strategy": strategy, "recipe": recipe or None, "seeds": seeds, "episodes": 100,
            "training_episodes": episodes, "bearing_noise_std": noise, "all_jammed_pct": metric,
            "leader_jammed_pct": metric, "follower_jammed_pct": metric, "mean_episode_reward": metric}))

    for scenario in ("paper_2v3", "paper_2v4"):
        cell(scenario, "mappo_det@best", 0.1, 5000, 4)
        cell(f"{scenario}_pm0.2", "mappo_det@best", 0.2, 400, 2)
        cell(scenario, "heuristic", 0.1, None, 4)
    styles = []
    real_errorbar = Axes.errorbar
    monkeypatch.setattr(Axes, "errorbar", lambda ax, x, y, **kw: (
        styles.append((ax.get_subplotspec().colspan.start, kw["color"], kw["linestyle"], kw["marker"])), real_errorbar(ax, x, y, **kw))[1])
    page = write_report(tmp_path / "runs", tmp_path / "docs", [], tmp_path / "none").read_text()
    fig7b = styles[len(styles) // 2:]  # Fig. 7 then Fig. 7b: the same series, in order
    assert [s[0] for s in fig7b] == [0, 0, 1, 1]  # 2v3 in the first panel, 2v4 in the second
    assert fig7b[0][1:] == fig7b[2][1:] and fig7b[1][1:] == fig7b[3][1:]  # one look in both panels
    assert fig7b[0][2:] == ("-", "o") and fig7b[1][2:] == ("--", "s") and fig7b[0][1] != fig7b[1][1]
    assert styles[: len(styles) // 2] == fig7b  # and in both figures
    row = next(ln for ln in page.splitlines() if ln.startswith("| MAPPO (deterministic), best recipe, 2v4 |"))
    assert row.endswith("| p_m 0.1: 5000 training episodes x 4 seeds; 100 eval episodes each; "
                        "p_m 0.2: 400 training episodes x 2 seeds; 100 eval episodes each |")


def test_ablation_dry_run_lists_the_rows_left_to_train_and_evaluate(tmp_path):
    from jam_training.experiments.ablation import plan_ablation

    plan = plan_ablation("paper_2v2", [0, 1], 10, 3, tmp_path, only=["paper_recipe", "best_recipe"])
    assert plan["train"] == ["paper_recipe/seed0", "paper_recipe/seed1", "best_recipe/seed0", "best_recipe/seed1"]
    assert plan["evaluate"] == ["paper_recipe", "best_recipe"]
    done = tmp_path / "paper_2v2" / "paper_recipe" / "seed1"
    done.mkdir(parents=True)
    (done / "done.json").write_text(json.dumps({"episodes": 10}))
    assert "paper_recipe/seed1" not in plan_ablation("paper_2v2", [0, 1], 10, 3, tmp_path, only=["paper_recipe"])["train"]


def test_a_truncated_saved_evaluation_is_redone_not_fatal(tmp_path):
    """A sweep killed while an older version wrote eval JSON left half a file: it counts as missing."""
    from jam_training.evaluation.evaluate import write_json_atomically
    from jam_training.experiments.sweep import current_evaluation

    target = tmp_path / "eval_mappo.json"
    target.write_text('{"episodes": 100, "seed_ids": [0, 1')
    assert current_evaluation(target, 100, [0, 1], 5000) is None
    write_json_atomically(target, {"episodes": 100, "seed_ids": [0, 1], "training_episodes": 5000})
    assert current_evaluation(target, 100, [0, 1], 5000)["seed_ids"] == [0, 1]
    assert [p.name for p in tmp_path.iterdir()] == ["eval_mappo.json"]  # no temporary file left


def test_a_cell_named_twice_in_a_grid_is_one_cell(tmp_path):
    plan = plan_sweep(["paper_2v2"], [0.2, 0.20], ["mappo", "mappo"], [0], 10, 3, tmp_path)
    assert plan["train"] == ["paper_2v2_pm0.2/mappo/seed0"] and plan["evaluate"] == ["paper_2v2_pm0.2/mappo/eval_mappo.json"]


def test_jam_ablate_exits_non_zero_when_a_job_failed(monkeypatch, capsys):
    from jam_training import cli
    from jam_training.experiments import ablation
    from jam_training.experiments.cluster import JobResult

    monkeypatch.setattr(ablation, "run_ablation", lambda *a, **k: ([], [JobResult("paper_recipe/eval.json", False,
                                                                                  error="ValueError: bad policy")]))
    assert cli.main(["ablate", "--seeds", "0", "--episodes", "2", "--eval-episodes", "2"]) == 1
    assert "paper_recipe/eval.json: ValueError: bad policy" in capsys.readouterr().err


def test_table_iii_names_a_cells_set_and_orders_only_what_the_intervals_separate():
    """A sweep run with --set (40-step episodes) is not the paper's cell: its scale says the --set and
    the paper's column is left empty; the ordering line uses '>' only where the 95 % intervals are
    apart and '≈' where they overlap (two seeds of a tiny sweep establish no order)."""
    from jam_training.experiments.report import _table_iii

    def row(strategy, mean, ci95, overrides=None):
        m = {"mean": mean, "ci95": ci95, "n": 2}
        return {"strategy": strategy, "seeds": 2, "episodes": 3, "training_episodes": 20, "overrides": overrides,
                "leader_jammed_pct": m, "follower_jammed_pct": m, "all_jammed_pct": m, "mean_episode_reward": m}

    short = {"world.episode_steps": 40}
    evals = {("paper_2v2", "heuristic"): row("heuristic", 90.0, 2.0, short),
             ("paper_2v2", "mappo"): row("mappo", 60.0, 40.0, short),
             ("paper_2v2", "random"): row("random", 5.0, 1.0, short)}
    page = "\n".join(_table_iii(evals))
    assert "--set world.episode_steps=40" in page and "70 / 38 / 25" not in page
    assert "decentralized heuristic ≈ MAPPO (stochastic) > random" in page, page
    evals = {k: {**r, "overrides": {}} for k, r in evals.items()}  # the paper's settings: its numbers beside
    assert "70 / 38 / 25" in "\n".join(_table_iii(evals))


def test_the_sweep_s_result_lines_say_each_cell_s_budget():
    """The fourth walkthrough: `paper_2v2  mappo  all jammed 71.3 %` named neither recipe nor budget."""
    from jam_training.experiments.sweep import SweepResult

    def cell(strategy, training_episodes, recipe=None):
        return {"key": "paper_2v2", "strategy": strategy, "seeds": 1, "episodes": 50, "training_episodes": training_episodes,
                "all_jammed_pct": {"mean": 71.25}, "mean_episode_reward": {"mean": 1000.0},
                **({"recipe": recipe} if recipe else {})}

    lines = SweepResult([cell("mappo", 200, "best"), cell("mappo", 200, "paper"), cell("heuristic", 0)], [], 2, []).evaluation_lines()
    assert lines[0].endswith("all jammed   71.2 %  reward   1000.0  (best recipe, 200 training episodes x 1 seed(s), "
                             "50 eval episodes each)"), lines
    assert lines[1].endswith("(200 training episodes x 1 seed(s), 50 eval episodes each)"), lines
    assert lines[2].endswith("(1 seed(s), 50 eval episodes each)"), lines


def test_the_sweep_benchmark_leaves_no_directory_behind(tmp_path, monkeypatch):
    """jam bench sweep made its runs under mkdtemp and never removed them (one was left in /tmp
    today); its workload is faked here, the clean-up is not."""
    import contextlib
    import tempfile
    from types import SimpleNamespace

    from jam_training.experiments import bench, cluster, sweep

    def fake_sweep(seeds, root, **kw):
        for s in seeds:
            (root / f"seed{s}").mkdir(parents=True)
            (root / f"seed{s}" / "done.json").write_text(json.dumps({"policy_version": f"v{s}"}))
        return SimpleNamespace(runs=[{"job": f"seed{s}"} for s in seeds], trained=len(seeds))

    monkeypatch.setattr(sweep, "run_sweep", fake_sweep)
    monkeypatch.setattr(cluster, "Cluster", lambda **kw: contextlib.nullcontext())
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    assert bench.bench_sweep()["identical_results"] is True
    assert list(tmp_path.iterdir()) == []


def test_the_ablation_changes_cover_every_field_the_best_recipe_sets():
    """Each field of presets/recipes/best.yaml belongs to a row of the ablation ('paper + change',
    'best - change'): a field added to the recipe and to no row would be in no table."""
    from jam_sim.config import load_recipe
    from jam_training.experiments.ablation import CHANGES, ablation_rows

    recipe = {f"{section}.{name}" for section, fields in load_recipe("best").items() for name in fields}
    covered = {f for fields in CHANGES.values() for f in fields}
    assert recipe - covered == set()
    assert covered - recipe <= {"training.minibatch_size"}  # the paper's size, which num_minibatches replaces
    rows = ablation_rows()
    assert len(rows) == 2 + 2 * len(CHANGES) and len({r["name"] for r in rows}) == len(rows)
