"""What a 2-jammer policy does with the adversaries nobody owns (docs/results_notes.md, 2v3 / 2v4).

For jammer w (own adversary w by the heuristic's convention) and each adversary u >= 2 that no jammer
owns: how often their true bearings fit in one beam, and how often the jammer's beam then covers both.
Also the heuristic's numbers on the same episodes (evaluation seed set 0).

    python scripts/pair_coverage.py paper_2v3 results/runs/paper_2v3/mappo_best/seed0/policy.safetensors
"""
import argparse

import numpy as np

from jam_sim.angles import wrap
from jam_sim.config import load_scenario
from jam_sim.world import BatchedWorld
from jam_training.evaluation.evaluate import evaluation_seed
from jam_training.evaluation.policies import make_controller


def coverage(cfg, controller, episodes: int) -> dict:
    """Steps the world as jam_agent.episodes.run_episode_batch does, reading the world's own jam flags
    per jammer and its true bearings after each step."""
    seeds = [evaluation_seed(0, k) for k in range(episodes)]
    world = BatchedWorld(cfg, len(seeds))
    bearings = world.reset(seeds)
    controller.reset(seeds)
    W, M, hw = cfg.num_jammers, cfg.num_adversaries, cfg.beam.half_width
    all_jammed, fit, both = [], {}, {}
    for _ in range(cfg.world.episode_steps):
        res = world.step(controller.decide(bearings, world.beams.copy(), world).actions)
        bearings, true = res.bearings, world.true_bearings()
        all_jammed.append(res.jammed_any.all(-1))
        for w in range(W):
            for u in range(W, M):
                f = np.abs(wrap(true[:, w, w] - true[:, w, u])) <= 2 * hw
                fit.setdefault((w, u), []).append(f)
                both.setdefault((w, u), []).append(f & res.jammed[:, w, w] & res.jammed[:, w, u])
    out = {"all jammed %": 100 * np.mean(all_jammed)}
    for (w, u), f in fit.items():
        out[f"jammer {w}: {w} and {u} fit %"] = 100 * np.mean(f)
        out[f"jammer {w}: covers {w} and {u} when they fit %"] = 100 * np.sum(both[(w, u)]) / max(np.sum(f), 1)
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
