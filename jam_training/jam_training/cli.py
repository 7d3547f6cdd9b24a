"""`jam`: the one command-line entry point (subcommands; `jam --help` lists them).

Subcommands that print figures accept --json and then print exactly one JSON object on stdout.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Optional, Sequence

import yaml

from jam_sim.config import ConfigError, ScenarioConfig, load_scenario, preset_names


def _parse_overrides(pairs: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pair in pairs or ():
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set expects FIELD=VALUE (e.g. sensing.bearing_noise_std=0.2), got '{pair}'")
        out[key.strip()] = yaml.safe_load(value)
    return out


def _scenario(args) -> ScenarioConfig:
    return load_scenario(args.scenario, _parse_overrides(args.set))


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper_2v2", help="preset name or YAML file (default: paper_2v2)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override one configuration field, e.g. --set sensing.bearing_noise_std=0.2")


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
    """The main job. Until the live ROS system lands, a short in-process run of the whole core."""
    cfg = _scenario(args)
    print(f"jam demo: {args.episodes} episode(s) of '{cfg.name}' ({cfg.num_jammers} jammers, "
          f"{cfg.num_adversaries} adversaries, {cfg.filter.num_particles} particles) in-process; "
          "the policy is an untrained seeded actor until training lands.", file=sys.stderr)
    result = run_in_process(cfg, args.episodes, args.episodes, args.seed, False, progress=not args.json)
    _emit(result, args.json, f"jamming metrics: {cfg.name}")
    return 0


def cmd_bench(args) -> int:
    from jam_training.bench import bench_core

    cfg = _scenario(args)
    if args.target == "core":
        result = bench_core(cfg, quick=args.quick)
    else:  # argparse restricts the choices
        raise SystemExit(f"unknown benchmark {args.target}")
    _emit(result, args.json, f"jam bench {args.target}")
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

    p = sub.add_parser("demo", help="the main job: a short run of the whole loop")
    _add_scenario_args(p)
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench", help="measure speed and memory (core)")
    p.add_argument("target", choices=["core"])
    _add_scenario_args(p)
    p.add_argument("--quick", action="store_true", help="fewer repetitions (smoke test)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)
    return parser


def _positive(args) -> None:
    for name in ("episodes", "envs"):
        v = getattr(args, name, None)
        if v is not None and v < 1:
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
