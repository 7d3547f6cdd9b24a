"""What a 2-jammer policy does with the adversaries nobody owns (docs/results_notes.md, 2v3 / 2v4).

For jammer w (own adversary w by the heuristic's convention) and each adversary u >= 2 that no jammer
owns: how often their true bearings fit in one beam, and how often the jammer's beam then covers both.
Also the heuristic's numbers on the same episodes (evaluation seed set 0).

    python scripts/pair_coverage.py paper_2v3 results/runs/paper_2v3/mappo_best/seed0/policy.safetensors
"""
import argparse

import numpy as np

from jam_agent.episodes import run_episode_batch
from jam_sim.angles import wrap
from jam_sim.config import load_scenario
from jam_sim.world import BatchedWorld, _true_bearings
from jam_training.evaluation.evaluate import evaluation_seed
from jam_training.evaluation.policies import make_controller


def coverage(cfg, controller, episodes: int) -> dict:
    seeds = [evaluation_seed(0, k) for k in range(episodes)]
    _, traj = run_episode_batch(cfg, controller, seeds, record=True)
    s = traj.stacked()
    world = BatchedWorld(cfg, len(seeds))
    world.reset(seeds)
    g = world.geometry
    T, E = s["positions"].shape[:2]
    W, M, hw = cfg.num_jammers, cfg.num_adversaries, cfg.beam.half_width
    true = np.empty((T, E, W, M))
    for t in range(T):
        _true_bearings(s["positions"][t], g.positions, g.facings, g.signs, true[t])
    covered = np.abs(wrap(true - s["beams"][..., None])) <= hw  # (T, E, W, M), after each step
    out = {"all jammed %": 100 * covered.any(axis=2).all(-1).mean()}
    for w in range(W):
        for u in range(W, M):
            fit = np.abs(wrap(true[..., w, w] - true[..., w, u])) <= 2 * hw
            both = covered[..., w, w] & covered[..., w, u]
            out[f"jammer {w}: {w} and {u} fit %"] = 100 * fit.mean()
            out[f"jammer {w}: covers {w} and {u} when they fit %"] = 100 * both[fit].mean()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario")
    p.add_argument("policy")
    p.add_argument("--recipe", default="best")
    p.add_argument("--episodes", type=int, default=50)
    a = p.parse_args()
    cfg = load_scenario(a.scenario, recipe=a.recipe)
    for name, ctrl in (("policy (deterministic)", make_controller("mappo_det", cfg, a.episodes, [a.policy])),
                       ("heuristic", make_controller("heuristic", cfg, a.episodes))):
        print(name + ": " + "; ".join(f"{k} {v:.1f}" for k, v in coverage(cfg, ctrl, a.episodes).items()))


if __name__ == "__main__":
    main()
