"""What the scripts that measure a run directory's policies share: their arguments, each training
seed's policy file, one clear line for bad input, and the JSON they can write."""
import argparse
import json

from jam_agent.checkpoint import CheckpointError
from jam_sim.config import ConfigError


def parser(description: str, episodes: int) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("scenario")
    p.add_argument("--noise", type=float, default=None, help="p_m (default: the scenario's)")
    p.add_argument("--runs", required=True, help="a run directory with seed<k>/policy.safetensors")
    p.add_argument("--seeds", default="0,1,2,3")
    p.add_argument("--episodes", type=int, default=episodes, help="evaluation episodes per seed")
    p.add_argument("--json", help="also write the result here")
    return p


def measure_or_exit(name: str, measure, args, *extra) -> tuple[dict, dict]:
    """(policies {seed: file}, measure(scenario, noise, policies, *extra)); a missing policy, an
    unknown scenario or bad --seeds ends the command with one line naming it, not a traceback."""
    try:
        policies = {int(k): f"{args.runs}/seed{k}/policy.safetensors" for k in args.seeds.split(",")}
        return policies, measure(args.scenario, args.noise, policies, *extra)
    except (CheckpointError, ConfigError, ValueError) as err:
        raise SystemExit(f"{name}: {err}") from None


def save_json(path, result: dict) -> None:
    if path:
        with open(path, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=1)
