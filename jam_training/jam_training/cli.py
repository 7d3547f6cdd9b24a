"""`jam`: the one command-line entry point (subcommands; `jam --help` lists them).

Subcommands that print figures accept --json and then print exactly one JSON object on stdout.
This module parses arguments and calls into the parts of jam_training (learning, data, evaluation,
live, experiments, marl); what is shown is shaped there and printed through jam_training.console.
"""
from __future__ import annotations

import argparse
import contextlib
import sys
import time
import tempfile
from pathlib import Path
from typing import Optional, Sequence

from jam_sim.config import (ConfigError, ScenarioConfig, load_scenario, parse_overrides, preset_names, project_path,
                            recipe_names)

from .console import emit, err, note, print_json
from .strategies import ALL_STRATEGIES, TRAINING_STRATEGIES


def _scenario(args) -> ScenarioConfig:
    return load_scenario(args.scenario, parse_overrides(node_overrides(args)))  # --recipe is among them


def node_overrides(args) -> list[str]:
    """--set, then --recipe and --noise as the fields they stand for: the FIELD=VALUE list the ROS
    nodes are given, so that they configure the same world and recipe as this command does."""
    import yaml

    def item(field: str, value) -> str:  # as YAML reads it back (a plain 1e-05 would be a string)
        return f"{field}={yaml.safe_dump(value).splitlines()[0]}"

    items = list(args.set)
    if args.recipe:
        items.append(item("training.recipe", args.recipe))
    if getattr(args, "noise", None) is not None:  # only `jam eval` has a single --noise
        items.append(item("sensing.bearing_noise_std", float(args.noise)))
    return items


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper_2v2", help="preset name or YAML file (default: paper_2v2)")
    p.add_argument("--recipe", default=None, help=f"training recipe: {' | '.join(recipe_names())} (default: the "
                                                  "scenario's training.recipe, else paper)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override one configuration field, e.g. --set sensing.bearing_noise_std=0.2")


def _project_dir_arg(p: argparse.ArgumentParser, flag: str, relative: str, help_text: str) -> None:
    """A directory whose default is in the project's checkout whatever the current directory; a path
    given on the command line is taken as given (a relative one from the current directory)."""
    p.add_argument(flag, default=str(project_path(relative)), help=f"{help_text} (default: %(default)s)")


def _add_ray_args(p: argparse.ArgumentParser, in_process_default: bool = False) -> None:
    """in_process_default: without --workers and --address the command runs in this process, no Ray."""
    p.add_argument("--workers", type=int, default=None,
                   help="jobs running at once on Ray (default: " + (
                       "none: in this process, without Ray" if in_process_default else
                       "every CPU of the Ray cluster") + "; 1 = one at a time)")
    p.add_argument("--address", default=None,
                   help="join a Ray cluster: 'auto' (ray start on this host) or ray://HOST:PORT (default: "
                        + ("with --workers, " if in_process_default else "") + "a local Ray sized to this machine)")


def _ints(text: str, flag: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",")]
    except ValueError as e:
        raise ConfigError(f"{flag} takes comma-separated integers ({e})") from None


def _floats_or_none(text: str, flag: str) -> list[Optional[float]]:
    try:
        return [None if v in ("", "default") else float(v) for v in text.split(",")]
    except ValueError as e:
        raise ConfigError(f"{flag} takes comma-separated numbers or 'default' ({e})") from None


# -- subcommands ---------------------------------------------------------------------------------
def cmd_presets(args) -> int:
    for name in preset_names():
        print(name)
    return 0


def cmd_config(args) -> int:
    print(_scenario(args).to_yaml(), end="")
    return 0


def cmd_sim(args) -> int:
    from .evaluation.evaluate import run_in_process

    cfg = _scenario(args)
    result = run_in_process(cfg, args.episodes, args.envs, args.seed, args.deterministic,
                            progress=not args.json and not args.no_progress)
    emit(result, args.json, f"in-process simulation: {cfg.name}")
    return 0


def cmd_demo(args) -> int:
    """The main job: a short run of the whole live loop (record -> train on the bag -> hot swap)."""
    args.out = args.out or tempfile.mkdtemp(prefix="jam_demo_")
    args.policy = None
    return cmd_loop(args)


def cmd_bench(args) -> int:
    from .experiments import bench

    cfg = _scenario(args)
    if args.envs is not None and args.target != "env":
        raise ConfigError(f"--envs is for jam bench env: jam bench {args.target} steps its own fixed set")
    if args.target == "env":
        from .marl.bench import bench_env
        result = bench_env(cfg, num_envs=args.envs or 64, quick=args.quick)
    else:
        with contextlib.redirect_stdout(sys.stderr):  # a sweep's Ray output: the JSON alone on stdout
            result = bench.run_benchmark(args.target, cfg, args.scenario, node_overrides(args), args.quick,
                                         set_given=bool(args.set), recipe_given=bool(args.recipe) or
                                         "training.recipe" in parse_overrides(args.set))
    emit(result, args.json, f"jam bench {args.target}")
    return 0


def cmd_up(args) -> int:
    from .live.launcher import run_up, up_summary, up_table
    from .live.supervisor import RestartPolicy, UpError

    cfg = _scenario(args)
    episodes = args.episodes if args.episodes is not None else 0
    if not 0 <= args.flush_interval <= 3600 or args.max_restarts < 0 or args.first_episode < 0:
        raise ConfigError("--flush-interval must be in [0, 3600] s, --max-restarts and --first-episode >= 0")
    if not args.json:
        err(f"jam up: '{cfg.name}' {args.mode}, {cfg.num_jammers} agents in their own processes, "
            f"{'until stopped (Ctrl-C)' if episodes == 0 else f'{episodes} episode(s)'}"
            f"{', recording to ' + args.record if args.record else ''}")
    try:
        result = run_up(cfg, args.scenario, node_overrides(args), args.seed, episodes, args.policy or "",
                        args.record or "", args.mode, args.rate, args.deterministic, args.log_dir,
                        progress=None if args.json else note("jam up"), flush_interval=args.flush_interval,
                        restart_policy=RestartPolicy(max_restarts=args.max_restarts), warn=note("jam up"),
                        first_episode=args.first_episode)
        code = 130 if result.get("interrupted") else 0
    except UpError as failure:  # the summary of what ran, then the cause: no traceback
        result, code = failure.result, 1
    emit(result if args.json else up_table(result), args.json, f"live system: {cfg.name}")
    if not args.json:
        err(f"jam up: {up_summary(result)}")
    if code == 1:
        err(f"jam up: error: {result['error']}")
    return code


def cmd_swap(args) -> int:
    from .live.swap import all_swapped, swap_checked

    expected = 0 if args.agent else (args.agents or load_scenario(args.scenario).num_jammers)
    results = swap_checked(args.policy, args.agent, expected=expected)
    if args.json:
        print_json(results)
    else:
        for agent, r in results.items():
            print(f"{agent}: {'ok' if r['success'] else 'REFUSED'} {r['reason']}".rstrip())
    return 0 if all_swapped(results) else 1


def _scenario_flags(args) -> list[str]:
    """--scenario, --recipe and --set as given: what another command needs to configure the same world."""
    flags = [] if args.scenario == "paper_2v2" else ["--scenario", args.scenario]
    flags += ["--recipe", args.recipe] if args.recipe else []
    return flags + [f for item in args.set for f in ("--set", item)]


def cmd_train(args) -> int:
    import shlex

    from .learning.train import TrainingInterrupted, finished_lines, finished_run, summary_table, train_run

    if args.bags:
        return _train_on_bags(args)
    if args.policy is not None or args.updates is not None:
        raise ConfigError("--policy and --updates are for training on recorded bags: give --bags too")
    cfg = _scenario(args)
    total = args.episodes if args.episodes is not None else cfg.training.episodes
    finished_before = Path(args.out).is_dir() and finished_run(args.out, cfg, args.strategy, args.seed, total) is not None
    try:
        result = train_run(cfg, args.strategy, args.seed, args.out, episodes=args.episodes,
                           progress=not args.no_progress, tensorboard=args.tensorboard,
                           num_threads=args.threads, stop_signals=True)
    except TrainingInterrupted as stop:
        err(*stop.lines())
        return 128 + stop.signum  # 130 after Ctrl-C, 143 after SIGTERM, as if the signal had ended it
    if args.json:
        print_json(result | {"already_finished": finished_before})
        return 0
    if finished_before:
        err(*finished_lines(result, cfg))
    emit(summary_table(result), False, f"training run: {args.strategy} seed {args.seed}")
    err("evaluate it: " + shlex.join(["jam", "eval", "--policy", result["policy"], *_scenario_flags(args)]))
    return 0


def _train_on_bags(args) -> int:
    """jam train --bags: PPO updates on recorded rollouts from --policy (default: the shipped default)."""
    from .data.offline import starting_point, train_on_bags

    if args.episodes is not None or args.tensorboard or args.strategy != "mappo":
        raise ConfigError("--bags trains the shared MAPPO actor on the recorded episodes: --episodes, "
                          "--tensorboard and --strategy do not apply")
    policy, args.recipe = starting_point(args.policy, args.recipe, load_scenario(args.scenario).name)
    updates = 1 if args.updates is None else args.updates
    result = train_on_bags(_scenario(args), args.bags, policy, args.seed, args.out, updates)
    err(*(f"jam train: warning: {w}" for w in result["warnings"]), f"swap it in: jam swap --policy {result['policy']}")
    emit(result, args.json, f"training on {result['episodes']} recorded episode(s)")
    return 0


def cmd_eval(args) -> int:
    from .evaluation.evaluate import eval_plan, summary_table
    from .experiments.evaluations import evaluate_live, run_evaluation

    cfg = _scenario(args)
    if args.live:
        given = [flag for flag, v in (("--strategy", args.strategy), ("--seeds", args.seeds),
                                      ("--workers", args.workers), ("--address", args.address)) if v is not None]
        if given:
            raise ConfigError(f"--live evaluates a policy as the agents run it, on evaluation set 0 in this "
                              f"machine's ROS nodes: give --policy or nothing, not {', '.join(given)}")
    with tempfile.TemporaryDirectory(prefix="jam_eval_") as scratch:  # the untrained actor's file, if needed
        plan = eval_plan(cfg, args.strategy, args.policy, args.noise, load_scenario(args.scenario).sensing
                         .bearing_noise_std, 1 if args.live else args.seeds or 4, Path(scratch))
        err(*plan.warnings)
        if plan.untrained and args.address:  # the actor's file is in this machine's scratch directory
            raise ConfigError(f"no shipped default policy for '{cfg.name}' to evaluate on the cluster at "
                              f"{args.address}: give --policy (a path every worker reads)")
        if args.live:
            result = evaluate_live(cfg, args.scenario, node_overrides(args), plan.live_policy, args.episodes,
                                   progress=None if args.json else note("jam eval --live"))
            emit(result, args.json, "live evaluation (ROS nodes, lockstep)")
            return 0
        with contextlib.redirect_stdout(sys.stderr):
            result = plan.labelled(run_evaluation(cfg, plan.strategy, args.episodes, args.seeds or 4, plan.policy,
                                                  args.workers, args.address, progress=not args.json))
    emit(result if args.json else summary_table(result, cfg), args.json,
         "evaluation (mean +- 95 % interval over seeds)")
    return 0


def cmd_loop(args) -> int:
    from .data.offline import starting_point
    from .live.loop import iteration_line, loop_table, run_loop

    policy, args.recipe = starting_point(args.policy, args.recipe, load_scenario(args.scenario).name)
    cfg = _scenario(args)  # with the recipe of the policy it goes on training
    out = args.out or tempfile.mkdtemp(prefix="jam_loop_")
    if not args.json:
        err(f"jam loop: {args.iterations} iteration(s) x {args.episodes} lockstep episode(s) of '{cfg.name}', "
            f"starting from {policy or 'an untrained actor'}; output in {out}")
    rows = run_loop(cfg, args.scenario, node_overrides(args), args.seed, args.iterations, args.episodes, out, policy,
                    (lambda row: None) if args.json else (lambda row: err(iteration_line(row))))
    emit({"iterations": rows, "out": out} if args.json else loop_table(rows), args.json,
         "jam loop: jamming per iteration")
    return 0


def cmd_ship(args) -> int:
    from .evaluation.shipping import ship_lines, ship_policy

    result = ship_policy(_scenario(args), args.policy, args.out, args.episodes, progress=not args.json,
                         force=args.force)
    err(*ship_lines(result))
    emit(result, args.json, "shipped policy")
    return 0


def _print_plan(plan: dict, as_json: bool, what: str) -> int:
    """A --dry-run's plan: what is left to train and evaluate, as JSON or one line each."""
    from .experiments.sweep import plan_lines

    if as_json:
        print_json(plan)
    else:
        print("\n".join(plan_lines(plan, what)))
    return 0


def cmd_sweep(args) -> int:
    from .experiments.cluster import SweepInterrupted
    from .experiments.sweep import check_sweep, plan_sweep, run_sweep

    noises, seeds = _floats_or_none(args.noise, "--noise"), _ints(args.seeds, "--seeds")
    scenarios, strategies = args.scenarios.split(","), args.strategies.split(",")
    overrides = parse_overrides(args.set)
    check_sweep(scenarios, strategies, overrides, args.recipe, args.workers, args.place)
    if args.dry_run:
        plan = plan_sweep(scenarios, noises, strategies, seeds, args.episodes, args.eval_episodes,
                          root=Path(args.results), recipe=args.recipe or "paper", overrides=overrides)
        return _print_plan(plan, args.json, "sweep")
    try:
        with contextlib.redirect_stdout(sys.stderr):  # Ray's own messages too: stdout is for the result
            result = run_sweep(scenarios, noises, strategies, seeds, args.episodes, args.eval_episodes, args.workers,
                               root=Path(args.results), recipe=args.recipe or "paper", address=args.address,
                               overrides=overrides, place=args.place, progress=not args.json)
    except SweepInterrupted as stop:
        err(f"jam sweep: interrupted; {sum(r.ok for r in stop.results)} job(s) had finished and are kept")
        return 130
    if args.json:
        print_json(result.as_json())
    else:
        for line in result.evaluation_lines():
            print(line)
        err(*result.summary_lines())
    return 1 if result.failures else 0


def cmd_ablate(args) -> int:
    from .experiments.ablation import plan_ablation, result_line, run_ablation
    from .experiments.cluster import SweepInterrupted

    seeds = _ints(args.seeds, "--seeds")
    only = args.rows.split(",") if args.rows else None
    if args.dry_run:
        plan = plan_ablation(args.scenario, seeds, args.episodes, args.eval_episodes, Path(args.results), only)
        return _print_plan(plan, args.json, "ablation")
    try:
        with contextlib.redirect_stdout(sys.stderr):
            results, failures = run_ablation(args.scenario, seeds, args.episodes, args.eval_episodes, args.workers,
                                             Path(args.results), only, address=args.address, progress=not args.json)
    except SweepInterrupted as stop:
        err(f"jam ablate: interrupted; {sum(r.ok for r in stop.results)} job(s) had finished and are kept")
        return 130
    if args.json:
        print_json(results)
    else:
        for r in results:
            print(result_line(r))
    if failures:
        err(f"jam ablate: {len(failures)} job(s) failed: " + "; ".join(f"{r.name}: {r.error}" for r in failures))
    return 1 if failures else 0


def cmd_marl(args) -> int:
    """Train a BenchMARL algorithm on a scenario and evaluate it on `jam eval`'s episodes."""
    try:
        from .marl.run import run_marl, summary_table
    except ImportError as e:
        raise ConfigError(f"jam marl needs the MARL extra ({e.name} is missing): "
                          "pip install -r requirements-marl.txt -c constraints.txt") from None
    result = run_marl(args.scenario, args.algorithm, _ints(args.seeds, "--seeds"), args.episodes, Path(args.results),
                      args.eval_episodes, parse_overrides(args.set), parse_overrides(args.experiment),
                      progress=not args.json)
    emit(summary_table(result), args.json, "jam marl")
    return 0


def cmd_report(args) -> int:
    if args.what == "reliability":
        return _report_reliability(args)
    from .experiments.report import ABLATION_TABLES, write_report

    tables = [project_path(t) for t in ABLATION_TABLES] if args.ablation is None else [Path(a) for a in args.ablation]
    page = write_report(Path(args.results), Path(args.docs), tables, Path(args.long_runs))
    if args.json:
        print_json({"page": str(page)})
    else:
        print(page)
    return 0


def _report_reliability(args) -> int:
    from .experiments.reliability import reliability_page, run_checks

    t0, rows = time.monotonic(), run_checks(quick=args.quick, log=note("jam report reliability"))
    (target := Path(args.docs) / "reliability.md").write_text(reliability_page(rows, time.monotonic() - t0, args.quick))
    print_json([{"number": n, **r.as_json()} for n, r in rows]) if args.json else print(target)
    return 0 if all(r.ok for _, r in rows) else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jam", description="Distributed RF-jammer simulation, agents and training.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("presets", help="list the scenario presets")
    p.set_defaults(func=cmd_presets)

    p = sub.add_parser("config", help="print a scenario's full configuration as YAML")
    _add_scenario_args(p)
    p.set_defaults(func=cmd_config)

    p = sub.add_parser("sim", help="run episodes on the fast in-process core and print jamming metrics")
    _add_scenario_args(p)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--envs", type=int, default=64, help="environments stepped together")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--deterministic", action="store_true", help="act with the policy mean")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("demo", help="the main job: a short live loop (2 x 3 episodes: record, train, hot-swap)")
    _add_scenario_args(p)
    p.add_argument("--iterations", type=int, default=2)
    p.add_argument("--episodes", type=int, default=3, help="lockstep episodes per iteration")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="bags, policies and logs (default: a temp dir)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("up", help="run the live ROS 2 system: simulator, one agent process per jammer, recorder")
    _add_scenario_args(p)
    p.add_argument("--episodes", type=int, default=None, help="episodes to run (default: until stopped)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--record", metavar="DIR", help="record every topic into this rosbag2 directory")
    p.add_argument("--policy", metavar="FILE", help="policy checkpoint (default: the shipped default policy)")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--rate", type=float, default=10.0, help="steps per second of sim time (realtime: wall rate)")
    p.add_argument("--deterministic", action="store_true")
    p.add_argument("--log-dir", help="where node logs and summaries go (default: a temp dir)")
    p.add_argument("--flush-interval", type=float, default=1.0, metavar="S",
                   help="the recorder ends its bag chunk at least every S seconds: a killed recorder loses at "
                        "most that much (default 1.0; 0 = at chunk size only)")
    p.add_argument("--max-restarts", type=int, default=3, metavar="N",
                   help="restarts per agent or recorder that dies, after 0.5, 1, 2 s (default 3)")
    p.add_argument("--first-episode", type=int, default=0, metavar="K",
                   help="number the episodes from K (seed + K, ...); not needed for running agents any more: "
                        "a new simulator run has a new run id")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_up)

    p = sub.add_parser("train", help="train a policy on the fast in-process collector (resumable)")
    _add_scenario_args(p)
    p.add_argument("--strategy", choices=TRAINING_STRATEGIES, default="mappo")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes to train to (default: training.episodes, 5000); a finished run asked for more "
                        "trains on, unless its schedules count to its total (the best recipe's LR annealing)")
    p.add_argument("--out", required=True, help="run directory; an unfinished or interrupted run there is resumed "
                                                "from its last checkpoint (Ctrl-C and SIGTERM write one)")
    p.add_argument("--tensorboard", action="store_true", help="also write TensorBoard logs")
    p.add_argument("--threads", type=int, default=1, help="CPU threads for the collector's particle filters (the "
                   "same results with any number; keep 1 when runs share the machine: measure first)")
    g = p.add_argument_group("on recorded bags, instead of the in-process collector")
    g.add_argument("--bags", nargs="+", metavar="BAG", help="rosbag2 directories (jam up --record): their complete episodes")
    g.add_argument("--policy", help="the policy to train on (default: the shipped default; '' an untrained actor)")
    g.add_argument("--updates", type=int, help="PPO updates on the recorded batch (default 1)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval", help="evaluate a strategy: jammed %% and reward with 95 %% intervals over seeds")
    _add_scenario_args(p)
    p.add_argument("--strategy", choices=ALL_STRATEGIES,
                   help="default: the policy (--policy, else the scenario's shipped default) as its file records: "
                        "its strategy and acting mode, exactly as a live agent acts with it")
    p.add_argument("--policy", help="checkpoint file, run dir or root of seed*/ runs (default: the sweep's, "
                                    "results/runs/<scenario>[_pm<noise>]/<strategy>[_<recipe>])")
    p.add_argument("--live", action="store_true",
                   help="run the episodes through the ROS nodes in lockstep (evaluation seed set 0)")
    _add_ray_args(p, in_process_default=True)
    p.add_argument("--noise", type=float, help="bearing noise p_m (rad); shorthand for --set sensing.bearing_noise_std")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per seed")
    p.add_argument("--seeds", type=int, default=None, help="seeds (training runs and evaluation sets) to "
                                                           "evaluate (default: 4; --live: evaluation set 0 only)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("ship", help="make a policy the scenario's shipped default (in the repository's source tree), "
                                     "in the mode (stochastic or deterministic) that jams more")
    _add_scenario_args(p)
    p.add_argument("--policy", required=True, metavar="FILE", help="a MAPPO policy file (or run dir) of the scenario")
    p.add_argument("--out", default=None, help="default: jam_agent/jam_agent/policies/default_<scenario>.safetensors "
                                               "of the source tree (scripts/setup.sh installs it for the nodes)")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per mode (and of the old default)")
    p.add_argument("--force", action="store_true", help="replace the default even with a policy that jams less")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_ship)

    p = sub.add_parser("loop", help="the live loop: record K episodes, train on the bag, hot-swap, repeat")
    _add_scenario_args(p)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--episodes", type=int, default=10, help="lockstep episodes per iteration")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", help="start from this checkpoint (default: the shipped default policy)")
    p.add_argument("--out", help="bags, policies and logs (default: a temp dir)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_loop)

    p = sub.add_parser("sweep", help="train + evaluate a grid of runs (resumable), saved under results/runs")
    p.add_argument("--scenarios", default="paper_2v2", help="comma-separated presets")
    p.add_argument("--noise", default="default", help="comma-separated p_m values ('default' = the scenario's)")
    p.add_argument("--strategies", default="mappo,mappo_det,ippo,nopf,heuristic,fixed,random,oracle",
                   help=f"comma-separated, of {', '.join(ALL_STRATEGIES)}")
    p.add_argument("--seeds", default="0,1,2,3")
    p.add_argument("--episodes", type=int, default=5000, help="training episodes per run")
    p.add_argument("--eval-episodes", type=int, default=100)
    _add_ray_args(p)
    p.add_argument("--place", action="append", metavar="PATTERN=RESOURCE",
                   help="run the jobs whose name matches PATTERN (e.g. '*/seed1') on nodes offering the Ray "
                        "custom resource RESOURCE (ray start --resources)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a field in every cell")
    p.add_argument("--recipe", default=None, help=f"training recipe: {' | '.join(recipe_names())} (default paper)")
    _project_dir_arg(p, "--results", "results/runs", "where runs are saved")
    p.add_argument("--dry-run", action="store_true", help="list the runs and evaluations left to do, and stop")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("ablate", help="the ablation grid: paper + each change, best - each change (resumable)")
    p.add_argument("--scenario", default="paper_2v2")
    p.add_argument("--seeds", default="0,1,2,3")
    p.add_argument("--episodes", type=int, default=5000, help="training episodes per run")
    p.add_argument("--eval-episodes", type=int, default=100)
    _add_ray_args(p)
    p.add_argument("--rows", help="comma-separated row slugs (default: every row)")
    _project_dir_arg(p, "--results", "results/ablation", "where the ablation's runs are saved")
    p.add_argument("--dry-run", action="store_true", help="list the runs and evaluations left to do, and stop")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_ablate)

    p = sub.add_parser("marl", help="train a BenchMARL algorithm (mappo, ippo, masac, ...) on a scenario, then "
                                    "evaluate it on jam eval's episodes (resumable by seed)")
    p.add_argument("--algorithm", default="mappo", help="mappo | ippo | masac | isac | maddpg | iddpg")
    p.add_argument("--scenario", default="paper_2v2")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a scenario field")
    p.add_argument("--experiment", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a BenchMARL ExperimentConfig field (default: the library's defaults)")
    p.add_argument("--seeds", default="0,1,2,3")
    p.add_argument("--episodes", type=int, default=5000, help="training episodes per seed")
    p.add_argument("--eval-episodes", type=int, default=100)
    _project_dir_arg(p, "--results", "results/runs", "where runs are saved")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_marl)

    p = sub.add_parser("report", help="write docs/results.md and its figures from saved runs, or docs/reliability.md "
                                      "from running every fault and bad input")
    p.add_argument("what", nargs="?", choices=["results", "reliability"], default="results")
    p.add_argument("--quick", action="store_true", help="reliability: only the checks that take seconds")
    p.add_argument("--json", action="store_true")
    _project_dir_arg(p, "--results", "results/runs", "the sweep's runs")
    p.add_argument("--ablation", nargs="+", default=None,
                   help="ablation results directories: one table each")
    _project_dir_arg(p, "--long-runs", "results/runs_15k",
                     "runs trained to 15,000 episodes (jam sweep --results): Fig. 4 takes its 30° curves from "
                     "there; a table sets each beside its 5,000-episode evaluation")
    _project_dir_arg(p, "--docs", "docs", "where the page and its figures are written")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("swap", help="hot-swap a policy checkpoint into running agents")
    p.add_argument("--policy", required=True, metavar="FILE")
    p.add_argument("--agent", action="append", metavar="NAME", help="e.g. jammer_0 (default: every agent)")
    p.add_argument("--agents", type=int, default=0, metavar="N",
                   help="agents to wait for (default: the scenario's jammer count)")
    p.add_argument("--scenario", default="paper_2v2", help="preset name or YAML file (for the jammer count)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_swap)

    from jam_bag.cli import add_bag_commands

    add_bag_commands(sub)

    p = sub.add_parser("bench", help="measure speed and memory: core | env | ros | train | sweep")
    p.add_argument("target", choices=["core", "env", "ros", "train", "sweep"],
                   help="env: the TorchRL env against the core (needs requirements-marl.txt)")
    p.add_argument("--envs", type=int, default=None, help="bench env only: environments stepped together (default 64)")
    _add_scenario_args(p)
    p.add_argument("--quick", action="store_true", help="fewer repetitions (smoke test)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)
    return parser


def _positive(args) -> None:
    for name in ("episodes", "envs", "seeds", "iterations", "workers"):
        v = getattr(args, name, None)
        if isinstance(v, int) and v < (0 if args.command == "up" else 1):
            raise ConfigError(f"--{name} must be >= 1, got {v}")


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _positive(args)
        return int(args.func(args) or 0)
    except ConfigError as err:
        print(f"jam: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
