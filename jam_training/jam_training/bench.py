"""Benchmarks behind `jam bench ...`: figures measured here, never typed by hand."""
from __future__ import annotations

import resource
import time

import numba
import numpy as np

from jam_agent.particle_filter import BatchedParticleFilter
from jam_agent.team import JammerTeam, make_actor
from jam_sim.config import ScenarioConfig
from jam_sim.world import BatchedWorld


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def particle_steps_per_s(cfg: ScenarioConfig, owners: int = 256, steps: int = 40) -> float:
    """Filter throughput on one core: (owners x M filters x N particles) per second."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        pf = BatchedParticleFilter(owners, cfg.num_adversaries, cfg.filter, cfg.sensing.bearing_noise_std)
        pf.reset(np.arange(owners, dtype=np.uint64))
        obs = np.random.default_rng(0).uniform(-np.pi, np.pi, (steps + 1, owners, cfg.num_adversaries))
        pf.step(obs[0])  # compile / warm up
        t0 = time.perf_counter()
        for t in range(steps):
            pf.step(obs[t + 1])
        dt = time.perf_counter() - t0
    finally:
        numba.set_num_threads(threads)
    return owners * cfg.num_adversaries * cfg.filter.num_particles * steps / dt


def env_steps_per_s(cfg: ScenarioConfig, num_envs: int, steps: int = 100, parallel: bool = True) -> float:
    """World + every jammer's filters + actor forward, E environments stepped together."""
    world = BatchedWorld(cfg, num_envs)
    team = JammerTeam(cfg, make_actor(cfg, 0), num_envs, parallel_filters=parallel)
    seeds = np.arange(num_envs)
    bearings = world.reset(seeds)
    team.reset(seeds)
    for _ in range(3):  # warm up
        bearings = world.step(team.decide(bearings, world.beams).actions).bearings
    t0 = time.perf_counter()
    for _ in range(steps):
        bearings = world.step(team.decide(bearings, world.beams).actions).bearings
    return num_envs * steps / (time.perf_counter() - t0)


def bench_core(cfg: ScenarioConfig, sizes=(1, 64, 256), quick: bool = False) -> dict:
    pps = particle_steps_per_s(cfg, steps=10 if quick else 40)
    env = {str(E): env_steps_per_s(cfg, E, steps=20 if quick else (400 if E == 1 else 100)) for E in sizes}
    return {
        "scenario": cfg.name,
        "particles": cfg.filter.num_particles,
        "jammers": cfg.num_jammers,
        "adversaries": cfg.num_adversaries,
        "numba_threads": numba.get_num_threads(),
        "particle_steps_per_s": pps,
        "env_steps_per_s": env,
        "peak_rss_mb": _peak_rss_mb(),
    }
