"""`jam bench env`: the TorchRL env against the project's core, in one run, on the same work."""
from __future__ import annotations

import time

import numpy as np
import torch

from jam_agent.acting import PolicyRunner
from jam_agent.team import make_actor
from jam_sim.config import ScenarioConfig

from ..experiments.bench import env_steps_per_s


def torchrl_env_steps_per_s(cfg: ScenarioConfig, num_envs: int, steps: int = 100) -> float:
    """The core loop's work (world + filters + frozen actor forward) through JammingTorchEnv: the
    actor reads (agents, observation) and writes (agents, action); the env steps and auto-resets
    as a TorchRL collector drives it (``step_and_maybe_reset``)."""
    from .torchrl_env import JammingTorchEnv

    env = JammingTorchEnv(cfg, num_envs, seed=0, parallel_filters=True)
    runner = PolicyRunner(make_actor(cfg, 0), num_envs * cfg.num_jammers)
    runner.rng[:] = np.arange(runner.rng.size, dtype=np.uint64)
    E, W = num_envs, cfg.num_jammers

    def act(td):
        x = td.get(("agents", "observation")).numpy().reshape(E * W, -1)
        a = runner.act(x)[0].astype(np.float32).reshape(E, W, 1)
        td.set(("agents", "action"), torch.from_numpy(a))
        return td

    td = env.reset()
    for _ in range(3):  # warm up
        _, td = env.step_and_maybe_reset(act(td))
    t0 = time.perf_counter()
    for _ in range(steps):
        _, td = env.step_and_maybe_reset(act(td))
    return num_envs * steps / (time.perf_counter() - t0)


def bench_env(cfg: ScenarioConfig, num_envs: int = 64, quick: bool = False, repeats: int = 3) -> dict:
    """Median over interleaved repetitions, so that a change of machine load hits both sides alike."""
    import tensordict
    import torchrl

    steps = 20 if quick else 100
    core, trl = [], []
    for _ in range(1 if quick else repeats):
        core.append(env_steps_per_s(cfg, num_envs, steps=steps))
        trl.append(torchrl_env_steps_per_s(cfg, num_envs, steps=steps))
    c, t = float(np.median(core)), float(np.median(trl))
    return {"scenario": cfg.name, "recipe": cfg.training.recipe, "num_envs": num_envs,
            "torchrl_env_steps_per_s": round(t), "core_env_steps_per_s": round(c), "ratio": round(t / c, 3),
            "torchrl": torchrl.__version__, "tensordict": tensordict.__version__,
            "runs": {"torchrl": [round(v) for v in trl], "core": [round(v) for v in core]}}
