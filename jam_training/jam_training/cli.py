"""`jam`: the one command-line entry point (subcommands; `jam --help` lists them).

Subcommands that print figures accept --json and then print exactly one JSON object on stdout.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import tempfile
from typing import Optional, Sequence


from jam_sim.config import ConfigError, ScenarioConfig, load_scenario, parse_overrides, preset_names, recipe_names


def _scenario(args) -> ScenarioConfig:
    return load_scenario(args.scenario, parse_overrides(args.set), recipe=args.recipe)


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper_2v2", help="preset name or YAML file (default: paper_2v2)")
    p.add_argument("--recipe", default=None, help=f"training recipe: {' | '.join(recipe_names())} (default: the "
                                                  "scenario's training.recipe, else paper)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override one configuration field, e.g. --set sensing.bearing_noise_std=0.2")


def _add_ray_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="jobs running at once (default: every CPU of the Ray cluster; 1 = one at a time)")
    p.add_argument("--address", default=None,
                   help="join a Ray cluster: 'auto' (ray start on this host) or ray://HOST:PORT "
                        "(default: a local Ray sized to this machine)")


def _json_safe(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def _emit(result: dict, as_json: bool, title: str) -> None:
    if as_json:
        print(json.dumps(_json_safe(result)))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")

    def rows(prefix, d):
        for k, v in d.items():
            if isinstance(v, dict):
                rows(f"{prefix}{k}.", v)
            else:
                table.add_row(f"{prefix}{k}", f"{v:,.3f}" if isinstance(v, float) else str(v))
    rows("", result)
    Console().print(table)


# -- subcommands ---------------------------------------------------------------------------------
def cmd_presets(args) -> int:
    for name in preset_names():
        print(name)
    return 0


def cmd_config(args) -> int:
    print(_scenario(args).to_yaml(), end="")
    return 0


def run_in_process(cfg: ScenarioConfig, episodes: int, envs: int, seed: int, deterministic: bool,
                   policy_seed: int = 0, progress: bool = True) -> dict:
    """Episodes in batches of ``envs`` on the fast in-process core; episode k uses seed ``seed + k``."""
    import numpy as np
    from tqdm import tqdm

    from jam_agent.team import JammerTeam, make_actor
    from jam_sim.metrics import JamMetrics
    from jam_training.rollout import run_episode_batch

    actor = make_actor(cfg, policy_seed)
    metrics = JamMetrics(cfg.num_adversaries)
    bar = tqdm(total=episodes, desc="episodes", unit="ep", disable=not progress, file=sys.stderr)
    done = 0
    while done < episodes:
        n = min(envs, episodes - done)
        team = JammerTeam(cfg, actor, n, deterministic=deterministic)
        run_episode_batch(cfg, team, seed + done + np.arange(n), metrics=metrics)
        done += n
        bar.update(n)
    bar.close()
    return {"scenario": cfg.name, "policy": f"untrained actor (seed {policy_seed})",
            "deterministic": deterministic, **metrics.summary()}


def cmd_sim(args) -> int:
    cfg = _scenario(args)
    result = run_in_process(cfg, args.episodes, args.envs, args.seed, args.deterministic,
                            progress=not args.json and not args.no_progress)
    _emit(result, args.json, f"in-process simulation: {cfg.name}")
    return 0


def cmd_demo(args) -> int:
    """The main job: a short run of the whole live loop (record -> train on the bag -> hot swap)."""
    args.out = args.out or tempfile.mkdtemp(prefix="jam_demo_")
    args.policy = None
    return cmd_loop(args)


def cmd_bench(args) -> int:
    from jam_training.bench import bench_core

    cfg = _scenario(args)
    if args.target == "core":
        result = bench_core(cfg, quick=args.quick)
    elif args.target == "sweep":
        from jam_training.bench import bench_sweep
        with contextlib.redirect_stdout(sys.stderr):
            result = bench_sweep(args.scenario, episodes=40 if args.quick else 200)
    elif args.target == "env":
        from jam_training.marl.bench import bench_env
        result = bench_env(cfg, num_envs=args.envs, quick=args.quick)
    elif args.target == "ros":
        from jam_training.bench import bench_ros
        result = bench_ros(cfg, args.scenario, episodes=1 if args.quick else 3)
    else:
        from jam_training.bench import bench_train
        result = bench_train(cfg, args.scenario, loop_episodes=2 if args.quick else 10)
    _emit(result, args.json, f"jam bench {args.target}")
    return 0


def cmd_up(args) -> int:
    from jam_training.launcher import run_up

    cfg = _scenario(args)
    episodes = args.episodes if args.episodes is not None else 0
    if not args.json:
        print(f"jam up: '{cfg.name}' {args.mode}, {cfg.num_jammers} agents in their own processes, "
              f"{'until stopped (Ctrl-C)' if episodes == 0 else f'{episodes} episode(s)'}"
              f"{', recording to ' + args.record if args.record else ''}", file=sys.stderr)
    result = run_up(cfg, args.scenario, args.set, args.seed, episodes, args.policy or "", args.record or "",
                    args.mode, args.rate, args.deterministic, args.log_dir,
                    progress=None if args.json else (lambda m: print(f"jam up: {m}", file=sys.stderr)))
    _emit(_up_table(result) if not args.json else result, args.json, f"live system: {cfg.name}")
    return 130 if result.get("interrupted") else 0


def _up_table(result: dict) -> dict:
    keys = ("leader_jammed_pct", "follower_jammed_pct", "all_jammed_pct", "mean_episode_reward", "episodes",
            "steps", "missed_commands", "bag")
    out = {k: result[k] for k in keys if k in result}
    for a in result.get("agents", []):
        out[f"{a['agent']}.decisions"] = a["decisions"]
        out[f"{a['agent']}.policy"] = a["policy_version"]
        out[f"{a['agent']}.latency_p99_ms"] = a["latency_ms"]["p99"]
    return {k: (str(v) if isinstance(v, list) else v) for k, v in out.items()}


def cmd_swap(args) -> int:
    from jam_agent.checkpoint import CheckpointError, read_metadata
    from jam_training.swap import swap_policy

    try:
        read_metadata(args.policy)  # refuse an unreadable file before touching the agents
    except CheckpointError as err:
        raise ConfigError(str(err)) from None
    results = swap_policy(args.policy, args.agent)
    if args.json:
        print(json.dumps(results))
    else:
        for agent, r in results.items():
            print(f"{agent}: {'ok' if r['success'] else 'REFUSED'} {r['reason']}".rstrip())
    return 0 if results and all(r["success"] for r in results.values()) else 1


def cmd_train(args) -> int:
    from jam_training.train import train_run

    cfg = _scenario(args)
    result = train_run(cfg, args.strategy, args.seed, args.out, episodes=args.episodes,
                       progress=not args.no_progress, tensorboard=args.tensorboard, num_threads=args.threads)
    _emit(result, args.json, f"training run: {args.strategy} seed {args.seed}")
    return 0


def _default_strategy_and_policy(args) -> tuple[str, str]:
    """No --strategy: a policy (--policy, else the shipped default) in the mode a live agent with
    action_mode auto acts in - the mode recorded in the file."""
    from jam_agent.checkpoint import CheckpointError, load_policy

    policy = args.policy or _default_policy()
    if not policy:
        raise ConfigError("no --strategy, no --policy and no shipped default policy")
    try:
        mode = load_policy(policy).acting_mode
    except CheckpointError as err:
        raise ConfigError(str(err)) from None
    return ("mappo_det" if mode == "deterministic" else "mappo"), policy


def cmd_eval(args) -> int:
    from jam_training.evaluate import METRICS, evaluate, evaluate_live

    overrides = parse_overrides(args.set)
    if args.noise is not None:
        overrides["sensing.bearing_noise_std"] = args.noise
    cfg = load_scenario(args.scenario, overrides, recipe=args.recipe)
    strategy, policy = (args.strategy, args.policy) if args.strategy else _default_strategy_and_policy(args)
    if args.live:
        if args.strategy:
            raise ConfigError("--live evaluates a policy as the agents run it: give --policy or nothing, no --strategy")
        result = evaluate_live(cfg, args.scenario, args.set, policy, args.episodes,
                               progress=None if args.json else (lambda m: print(f"jam eval --live: {m}",
                                                                                 file=sys.stderr)))
        _emit(result, args.json, "live evaluation (ROS nodes, lockstep)")
        return 0
    try:
        with contextlib.redirect_stdout(sys.stderr):
            result = evaluate(cfg, strategy, args.episodes, args.seeds, policy, progress=not args.json,
                              workers=args.workers, address=args.address)
    except FileNotFoundError as err:
        raise ConfigError(str(err)) from None
    if args.json:
        print(json.dumps(_json_safe(result)))
        return 0
    table = {"strategy": result["label"], "scenario": cfg.name, "p_m": cfg.sensing.bearing_noise_std,
             "episodes x seeds": f"{args.episodes} x {args.seeds}"}
    for k in METRICS:
        m = result[k]
        table[k] = f"{m['mean']:.2f} +- {m['ci95']:.2f}" if m["n"] > 1 else f"{m['mean']:.2f}"
    _emit(table, False, "evaluation (mean +- 95 % interval over seeds)")
    return 0


def cmd_loop(args) -> int:
    from jam_agent.checkpoint import CheckpointError, read_metadata
    from jam_training.loop import run_loop

    policy = args.policy if args.policy is not None else _default_policy()
    if args.recipe is None and policy:  # go on training a policy with the recipe that made it
        try:
            args.recipe = read_metadata(policy).get("recipe")
        except CheckpointError as err:
            raise ConfigError(str(err)) from None
    cfg = _scenario(args)
    out = args.out or tempfile.mkdtemp(prefix="jam_loop_")
    if not args.json:
        print(f"jam loop: {args.iterations} iteration(s) x {args.episodes} lockstep episode(s) of '{cfg.name}', "
              f"starting from {policy or 'an untrained actor'}; output in {out}", file=sys.stderr)

    def report(row):
        if not args.json:
            print(f"iteration {row['iteration']}: leader {row['leader_jammed_pct']:.1f} %  follower "
                  f"{row['follower_jammed_pct']:.1f} %  all {row['all_jammed_pct']:.1f} %  reward "
                  f"{row['mean_episode_reward']:.1f}  [{row['dataset']}; missed {row['missed_commands']}; "
                  f"acted {row['acted_with']} -> swapped in {row['new_version']}; {row['iteration_s']:.1f} s]",
                  file=sys.stderr, flush=True)

    rows = run_loop(cfg, args.scenario, args.set, args.seed, args.iterations, args.episodes, out, policy, report)
    if args.json:
        print(json.dumps(_json_safe({"iterations": rows, "out": out})))
    else:
        _emit({f"iteration {r['iteration']}": f"all {r['all_jammed_pct']:.1f} %, reward {r['mean_episode_reward']:.1f}"
               for r in rows}, False, "jam loop: jamming per iteration")
    return 0


def cmd_ship(args) -> int:
    from jam_training.evaluate import ship_policy

    result = ship_policy(_scenario(args), args.policy, args.out, args.episodes, progress=not args.json)
    _emit(result, args.json, "shipped policy")
    return 0


def _default_policy() -> str:
    from jam_agent.policies import default_policy_path

    p = default_policy_path()
    return str(p) if p else ""


def _floats_or_none(text: str):
    return [None if v in ("", "default") else float(v) for v in text.split(",")]


def cmd_sweep(args) -> int:
    from pathlib import Path

    from jam_training.cluster import SweepInterrupted, placement
    from jam_training.strategies import ALL_STRATEGIES
    from jam_training.sweep import run_sweep

    try:
        noises = _floats_or_none(args.noise)
        seeds = [int(s) for s in args.seeds.split(",")]
        placement(args.place)
    except ValueError as err:
        raise ConfigError(f"--noise and --seeds take comma-separated numbers, --place PATTERN=RESOURCE ({err})") from None
    strategies = args.strategies.split(",")
    unknown = [s for s in strategies if s not in ALL_STRATEGIES]
    if unknown:
        raise ConfigError(f"unknown strategies {unknown}; choose from {', '.join(ALL_STRATEGIES)}")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    overrides = parse_overrides(args.set)
    for sc in args.scenarios.split(","):
        load_scenario(sc, overrides, recipe=args.recipe)  # an unknown preset or recipe fails before anything starts
    try:
        with contextlib.redirect_stdout(sys.stderr):  # Ray's own messages too: stdout is for the result
            result = run_sweep(args.scenarios.split(","), noises, strategies, seeds, args.episodes,
                               args.eval_episodes, args.workers, root=Path(args.results), recipe=args.recipe or "paper",
                               address=args.address, overrides=overrides, place=args.place, progress=not args.json)
    except SweepInterrupted as stop:
        print(f"jam sweep: interrupted; {sum(r.ok for r in stop.results)} job(s) had finished and are kept",
              file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(_json_safe({"evaluations": result.evaluations, "trained": result.trained, "runs": result.runs,
                                     "failures": [{"job": f.name, "error": f.error} for f in result.failures]})))
    else:
        for r in result.evaluations:
            print(f"{r['key']:<24} {r['strategy']:<10} all jammed {r['all_jammed_pct']['mean']:6.1f} %  "
                  f"reward {r['mean_episode_reward']['mean']:8.1f}")
        for line in result.summary_lines():
            print(line, file=sys.stderr)
    return 1 if result.failures else 0


def cmd_ablate(args) -> int:
    from pathlib import Path

    from jam_training.ablation import run_ablation

    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError as err:
        raise ConfigError(f"--seeds takes comma-separated integers ({err})") from None
    with contextlib.redirect_stdout(sys.stderr):
        results = run_ablation(args.scenario, seeds, args.episodes, args.eval_episodes, args.workers,
                               Path(args.results), args.rows.split(",") if args.rows else None, address=args.address,
                               progress=not args.json)
    if args.json:
        print(json.dumps(_json_safe(results)))
    else:
        for r in results:
            print(f"{r['row']:<72} all jammed {r['all_jammed_pct']['mean']:6.1f} %")
    return 0


def cmd_marl(args) -> int:
    """Train a BenchMARL algorithm on a scenario and evaluate it on `jam eval`'s episodes."""
    from pathlib import Path

    try:
        from jam_training.marl.run import run_marl
    except ImportError as err:
        raise ConfigError(f"jam marl needs the MARL extra ({err.name} is missing): "
                          "pip install -r requirements-marl.txt -c constraints.txt") from None
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError as err:
        raise ConfigError(f"--seeds takes comma-separated integers ({err})") from None
    result = run_marl(args.scenario, args.algorithm, seeds, args.episodes, Path(args.results), args.eval_episodes,
                      parse_overrides(args.set), parse_overrides(args.experiment), progress=not args.json)
    _emit({k: result[k] for k in ("label", "scenario", "seeds", "training_episodes", "episodes", "all_jammed_pct",
                                  "leader_jammed_pct", "follower_jammed_pct")}, args.json, "jam marl")
    return 0


def cmd_report(args) -> int:
    from pathlib import Path

    from jam_training.report import write_report

    print(write_report(Path(args.results), Path(args.docs), Path(args.ablation)))
    return 0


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
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_up)

    p = sub.add_parser("train", help="train a policy on the fast in-process collector (resumable)")
    _add_scenario_args(p)
    p.add_argument("--strategy", choices=["mappo", "ippo", "nopf"], default="mappo")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--episodes", type=int, default=None, help="default: training.episodes (5000)")
    p.add_argument("--out", required=True, help="run directory; an unfinished run there is resumed")
    p.add_argument("--tensorboard", action="store_true", help="also write TensorBoard logs")
    p.add_argument("--threads", type=int, default=1,
                   help="CPU threads for the collector's particle filters (the same results with any "
                        "number); keep 1 when runs share the machine")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_train)

    from jam_training.strategies import ALL_STRATEGIES

    p = sub.add_parser("eval", help="evaluate a strategy: jammed %% and reward with 95 %% intervals over seeds")
    _add_scenario_args(p)
    p.add_argument("--strategy", choices=ALL_STRATEGIES,
                   help="default: the policy (--policy, else the shipped default) in the mode its file records, "
                        "exactly as a live agent acts with it")
    p.add_argument("--policy", help="checkpoint file, run dir or root of seed*/ runs "
                                    "(default: results/runs/<scenario>/<strategy>[_<recipe>])")
    p.add_argument("--live", action="store_true",
                   help="run the episodes through the ROS nodes in lockstep (evaluation seed set 0)")
    _add_ray_args(p)
    p.add_argument("--noise", type=float, help="bearing noise p_m (rad); shorthand for --set sensing.bearing_noise_std")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per seed")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("ship", help="make a policy the shipped default, in the mode (stochastic or "
                                     "deterministic) that jams more")
    _add_scenario_args(p)
    p.add_argument("--policy", required=True, metavar="FILE")
    p.add_argument("--out", default=None, help="default: jam_agent's shipped default policy file")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per mode")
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
    p.add_argument("--strategies", default="mappo,mappo_det,ippo,nopf,heuristic,fixed,random,oracle")
    p.add_argument("--seeds", default="0,1,2,3")
    p.add_argument("--episodes", type=int, default=5000, help="training episodes per run")
    p.add_argument("--eval-episodes", type=int, default=100)
    _add_ray_args(p)
    p.add_argument("--place", action="append", metavar="PATTERN=RESOURCE",
                   help="run the jobs whose name matches PATTERN (e.g. '*/seed1') on nodes offering the Ray "
                        "custom resource RESOURCE (ray start --resources)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a field in every cell")
    p.add_argument("--recipe", default=None, help=f"training recipe: {' | '.join(recipe_names())} (default paper)")
    p.add_argument("--results", default="results/runs", help="where runs are saved")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("ablate", help="the ablation grid: paper + each change, best - each change (resumable)")
    p.add_argument("--scenario", default="paper_2v2")
    p.add_argument("--seeds", default="0,1,2,3")
    p.add_argument("--episodes", type=int, default=5000, help="training episodes per run")
    p.add_argument("--eval-episodes", type=int, default=100)
    _add_ray_args(p)
    p.add_argument("--rows", help="comma-separated row slugs (default: every row)")
    p.add_argument("--results", default="results/ablation")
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
    p.add_argument("--results", default="results/runs")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_marl)

    p = sub.add_parser("report", help="write docs/results.md and its figures from saved runs")
    p.add_argument("--results", default="results/runs")
    p.add_argument("--ablation", default="results/ablation")
    p.add_argument("--docs", default="docs")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("swap", help="hot-swap a policy checkpoint into running agents")
    p.add_argument("--policy", required=True, metavar="FILE")
    p.add_argument("--agent", action="append", metavar="NAME", help="e.g. jammer_0 (default: every agent found)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_swap)

    from jam_bag.cli import add_bag_commands

    add_bag_commands(sub)

    p = sub.add_parser("bench", help="measure speed and memory: core | env | ros | train | sweep")
    p.add_argument("target", choices=["core", "env", "ros", "train", "sweep"],
                   help="env: the TorchRL env against the core (needs requirements-marl.txt)")
    p.add_argument("--envs", type=int, default=64, help="bench env: environments stepped together")
    _add_scenario_args(p)
    p.add_argument("--quick", action="store_true", help="fewer repetitions (smoke test)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)
    return parser


def _positive(args) -> None:
    for name in ("episodes", "envs", "seeds", "iterations"):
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
