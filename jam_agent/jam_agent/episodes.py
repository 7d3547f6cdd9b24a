"""The fast in-process path: world + decentralized team stepped together for E environments.

Training, evaluation and `jam sim` step their episodes through run_episode_batch; it needs the world and a controller only (a JammerTeam, or a baseline of
jam_agent.baselines).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from jam_sim.config import ScenarioConfig
from jam_sim.metrics import JamMetrics
from jam_sim.world import BatchedWorld, global_state


@dataclass
class Trajectory:
    """Per-step arrays of a batch of episodes, step axis first: (T, E, ...)."""

    positions: list = field(default_factory=list)  # (E, M, 2) after each step
    bearings: list = field(default_factory=list)  # (E, W, M) observation used for the decision
    beams: list = field(default_factory=list)  # (E, W) after each step
    actions: list = field(default_factory=list)  # (E, W)
    log_probs: list = field(default_factory=list)
    inputs: list = field(default_factory=list)  # (E, W, D)
    rewards: list = field(default_factory=list)  # (E, W)
    jammed_any: list = field(default_factory=list)  # (E, M)
    states: list = field(default_factory=list)  # (E, S) global state at the decision (critic, training only)

    def stacked(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in self.__dict__.items() if v}


def run_episode_batch(cfg: ScenarioConfig, team, seeds, record: bool = False,
                      metrics: Optional[JamMetrics] = None,
                      on_step: Optional[Callable[[int], None]] = None) -> tuple[JamMetrics, Optional[Trajectory]]:
    """One episode in each of E environments (seeds (E,)); returns metrics and, if asked, the trajectory.

    ``team`` is a JammerTeam or any controller with reset(seeds) and decide(bearings, beams, world).
    """
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
    world = BatchedWorld(cfg, len(seeds))
    metrics = metrics if metrics is not None else JamMetrics(cfg.num_adversaries)
    traj = Trajectory() if record else None
    bearings = world.reset(seeds)
    team.reset(seeds)
    ep_reward = np.zeros(len(seeds))
    for t in range(cfg.world.episode_steps):
        beams_before = world.beams.copy()
        if traj is not None:
            traj.states.append(global_state(cfg, world.pos, beams_before, t))
        d = team.decide(bearings, beams_before, world)
        res = world.step(d.actions)
        metrics.add_step(res.jammed_any, res.rewards)
        ep_reward += res.rewards.sum(axis=1)
        if traj is not None:
            traj.positions.append(world.pos.copy())
            traj.bearings.append(bearings)
            traj.beams.append(res.beams)
            traj.actions.append(d.actions)
            if hasattr(d, "log_probs"):  # learned policies; baselines have no belief inputs
                traj.log_probs.append(d.log_probs)
                traj.inputs.append(d.inputs)
            traj.rewards.append(res.rewards)
            traj.jammed_any.append(res.jammed_any)
        bearings = res.bearings
        if on_step is not None:
            on_step(t)
    metrics.end_episodes(ep_reward)
    return metrics, traj
