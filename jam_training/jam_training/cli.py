"""`jam`: the one command-line entry point (subcommands; `jam --help` lists them).

Subcommands that print figures accept --json and then print exactly one JSON object on stdout.
Its arguments are declared in jam_training.arguments; this module calls into the parts of
jam_training (learning, data, evaluation, live, experiments, marl) for each subcommand; what is
shown is shaped there and printed through jam_training.console.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
import tempfile
from pathlib import Path
from typing import Optional, Sequence

from jam_sim.config import ConfigError, ScenarioConfig, load_scenario, parse_overrides, preset_names, project_path

from . import arguments
from .console import emit, err, note, print_json


def _scenario(args) -> ScenarioConfig:
    # --recipe and --noise are among them, as the fields they stand for
    return load_scenario(args.scenario, parse_overrides(node_overrides(args)), override_source="--set")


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

    from jam_agent.checkpoint import CheckpointError

    cfg = _scenario(args)
    try:
        from jam_agent.agent_core import ACTION_MODES

        result = run_in_process(cfg, args.episodes, args.envs, args.seed, ACTION_MODES[args.action_mode],
                                progress=not args.json and not args.no_progress, policy=args.policy)
    except CheckpointError as error:
        raise ConfigError(str(error)) from None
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
    from jam_agent.policies import default_policy_path, no_default_warning

    from .live.launcher import check_up_arguments, run_up, up_summary, up_table
    from .live.supervisor import RestartPolicy, UpError

    cfg = _scenario(args)
    check_up_arguments(cfg, args.policy or "", args.record or "")
    episodes = args.episodes if args.episodes is not None else 0
    if not 0 <= args.flush_interval <= 3600 or args.max_restarts < 0 or args.first_episode < 0:
        raise ConfigError("--flush-interval must be in [0, 3600] s, --max-restarts and --first-episode >= 0")
    if not args.json:
        err(f"jam up: '{cfg.name}' {args.mode}, {cfg.num_jammers} agents in their own processes, "
            f"{'until stopped (Ctrl-C)' if episodes == 0 else f'{episodes} episode(s)'}"
            f"{', recording to ' + args.record if args.record else ''}")
    if not args.policy and default_policy_path(cfg.name) is None:  # the agents say it too, but only in their logs
        err(f"jam up: warning: {no_default_warning(cfg)}")
    try:
        result = run_up(cfg, args.scenario, node_overrides(args), args.seed, episodes, args.policy or "",
                        args.record or "", args.mode, args.rate, args.action_mode, args.log_dir,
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
            # FAILED, not REFUSED: most failures are no refusal (an agent missing, gone, or silent)
            print(f"{agent}: {'ok' if r['success'] else 'FAILED'} {r['reason']}".rstrip())
    return 0 if all_swapped(results) else 1


def _scenario_flags(args) -> list[str]:
    """--scenario, --recipe and --set as given: what another command needs to configure the same world."""
    flags = [] if args.scenario == "paper_2v2" else ["--scenario", args.scenario]
    flags += ["--recipe", args.recipe] if args.recipe else []
    return flags + [f for item in args.set for f in ("--set", item)]


def cmd_train(args) -> int:
    import shlex

    from .learning.train import RunPaths, TrainingInterrupted, finished_lines, summary_table, train_run

    if args.bags:
        return _train_on_bags(args)
    if args.policy is not None or args.updates is not None:
        raise ConfigError("--policy and --updates are for training on recorded bags: give --bags too")
    cfg = _scenario(args)
    if foreign := RunPaths(Path(args.out)).foreign():
        raise ConfigError(f"--out {args.out} holds what no training run writes ({', '.join(foreign[:5])}): give a "
                          "new directory, or a run's own to resume it")
    try:
        result = train_run(cfg, args.strategy, args.seed, args.out, episodes=args.episodes,
                           progress=not args.no_progress, tensorboard=args.tensorboard,
                           num_threads=args.threads, stop_signals=True)
    except TrainingInterrupted as stop:
        err(*stop.lines())
        return 128 + stop.signum  # 130 after Ctrl-C, 143 after SIGTERM, as if the signal had ended it
    if args.json:
        print_json(result)
        return 0
    if result["already_finished"]:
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
                         .bearing_noise_std, 1 if args.live else args.seeds or 4, Path(scratch),
                         args.recipe or parse_overrides(args.set).get("training.recipe"))  # a policy's own, or refused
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
    # what it ran under, as a sweep's evaluation records it: a saved result says so itself
    result["overrides"] = {k: v for k, v in parse_overrides(args.set).items() if k != "training.recipe"}
    emit(result if args.json else summary_table(result, cfg), args.json,
         f"evaluation (mean +- 95 % interval over {result['interval_over']})")
    return 0


def cmd_loop(args) -> int:
    from .data.offline import starting_point
    from .live.loop import LoopError, iteration_line, loop_table, run_loop
    from .live.supervisor import StartupError

    if args.out and Path(args.out).is_dir() and any(Path(args.out).iterdir()):
        raise ConfigError(f"--out {args.out} is not empty: each loop writes its own bags and policies; give a new "
                          "directory (go on from a policy there with --policy DIR/policies/iter_<k>.safetensors)")
    policy, args.recipe = starting_point(args.policy, args.recipe, load_scenario(args.scenario).name)
    cfg = _scenario(args)  # with the recipe of the policy it goes on training
    out = args.out or tempfile.mkdtemp(prefix="jam_loop_")
    if not args.json:
        err(f"jam loop: {args.iterations} iteration(s) x {args.episodes} lockstep episode(s) of '{cfg.name}', "
            f"starting from {policy or 'an untrained actor'}; output in {out}")
    try:
        rows = run_loop(cfg, args.scenario, node_overrides(args), args.seed, args.iterations, args.episodes, out,
                        policy, (lambda row: None) if args.json else (lambda row: err(iteration_line(row))))
    except (StartupError, LoopError) as failure:  # a node that did not come up, or died: its logs are kept
        err(f"jam loop: error: {failure}", f"jam loop: logs and what was done so far are in {out}")
        return 1
    except KeyboardInterrupt:
        err(f"jam loop: interrupted; the bags and policies of the iterations done are in {out}")
        return 130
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
        err(*stop.lines("jam sweep"))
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
        err(*stop.lines("jam ablate"))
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
    load_scenario(args.scenario, parse_overrides(args.set), override_source="--set")  # a bad --set named as one
    result = run_marl(args.scenario, args.algorithm, _ints(args.seeds, "--seeds"), args.episodes, Path(args.results),
                      args.eval_episodes, parse_overrides(args.set), parse_overrides(args.experiment),
                      progress=not args.json)
    emit(summary_table(result), args.json, "jam marl")
    return 0


def cmd_report(args) -> int:
    if args.what == "reliability":
        return _report_reliability(args)
    from .experiments.report import ABLATION_TABLES, LONG_RUNS, report_json, write_report

    if not Path(args.results).is_dir():
        raise ConfigError(f"--results {args.results}: no such directory of runs (jam sweep --results writes one)")
    # the checkout's ablation tables and long runs go with the checkout's runs only, unless named
    checkout = Path(args.results).resolve() == project_path("results/runs").resolve()
    tables = ([project_path(t) for t in ABLATION_TABLES] if checkout else []) if args.ablation is None \
        else [Path(a) for a in args.ablation]
    # as for --ablation: not given means the checkout's (with its runs), given empty means none
    long_runs = Path(args.long_runs) if args.long_runs else \
        project_path(LONG_RUNS) if checkout and args.long_runs is None else None
    page = write_report(Path(args.results), Path(args.docs), tables, long_runs)
    if args.json:
        # the page's path, its targets table as data (a CI check: are the targets met?) and how many saved
        # evaluations it was built from
        print_json(report_json(page, Path(args.results)))
    else:
        print(page)
    return 0


def _report_reliability(args) -> int:
    from .experiments.reliability import reliability_page, run_checks

    Path(args.docs).mkdir(parents=True, exist_ok=True)  # before the checks, not after minutes of them
    t0, rows = time.monotonic(), run_checks(quick=args.quick, log=note("jam report reliability"))
    (target := Path(args.docs) / "reliability.md").write_text(reliability_page(rows, time.monotonic() - t0, args.quick))
    print_json([{"number": n, **r.as_json()} for n, r in rows]) if args.json else print(target)
    return 0 if all(r.ok for _, r in rows) else 1


def build_parser() -> argparse.ArgumentParser:
    return arguments.build_parser(sys.modules[__name__])


def _check_ranges(args) -> None:
    """The numbers every command takes, checked before anything runs (the nodes refused a bad seed or
    rate only once every process had started; numpy raised on a negative seed)."""
    from jam_contract.params import INT_MAX

    for name in ("episodes", "envs", "seeds", "iterations", "workers"):
        v = getattr(args, name, None)
        if isinstance(v, int) and v < (0 if args.command == "up" else 1):
            raise ConfigError(f"--{name} must be >= 1, got {v}")
    seeds = getattr(args, "seeds", None)
    if isinstance(seeds, str):  # sweep, ablate, marl: a comma-separated list
        seeds = _ints(seeds, "--seeds")
    if isinstance(seeds, list) and (not seeds or min(seeds) < 0):
        raise ConfigError(f"--seeds must be seeds >= 0, got {args.seeds!r}")
    seed = getattr(args, "seed", None)
    if seed is not None and not 0 <= seed <= INT_MAX - 100_000:  # episode k of a run uses seed + k
        raise ConfigError(f"--seed must be in [0, {INT_MAX - 100_000}] (the nodes' integer parameters), got {seed}")
    if getattr(args, "agents", None) is not None and args.agents < 0:
        raise ConfigError(f"--agents must be >= 0 (0: the scenario's jammer count), got {args.agents}")
    if getattr(args, "rate", None) is not None and not args.rate > 0:
        raise ConfigError(f"--rate must be > 0, got {args.rate}")
    out = getattr(args, "out", None) if args.command in ("train", "loop", "demo") else None  # ship's is a file
    if out and Path(out).exists() and not Path(out).is_dir():
        raise ConfigError(f"--out {out} is a file, not a directory")
    _check_noise(args)


def _check_noise(args) -> None:
    """--noise (eval: one p_m; sweep: a list) by the rule of the field it stands for, in an error that
    names --noise: merged into the overrides, a bad one was blamed on --set, which was not given."""
    from jam_sim.config import from_dict

    noise = getattr(args, "noise", None)
    for value in _floats_or_none(noise, "--noise") if isinstance(noise, str) else [noise]:
        if value is not None:
            from_dict({"sensing": {"bearing_noise_std": value}}, "--noise", ["sensing.bearing_noise_std"], "--noise")


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _check_ranges(args)
        return int(args.func(args) or 0)
    except ConfigError as err:
        print(f"jam: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # the output's reader went away (jam bag info ... | head): no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
