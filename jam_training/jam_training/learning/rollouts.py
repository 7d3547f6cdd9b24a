"""Rollout batches: what the trainer consumes, from a bag or from the fast in-process collector.

Both sources give the same arrays for the same seed and policy
(tests/test_equivalence.py::test_bag_and_collector_give_the_same_training_batch).
Shapes: N episodes, T steps, W jammers, M adversaries, D actor inputs.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from jam_agent.episodes import run_episode_batch
from jam_agent.team import JammerTeam
from jam_sim.config import ScenarioConfig
from jam_sim.metrics import JamMetrics


def training_seed(run_seed: int, episode: int) -> int:
    """Environment seed of training episode ``episode`` of run ``run_seed`` (disjoint from evaluation)."""
    return 1_000_003 * (int(run_seed) + 1) + int(episode)


@dataclass
class RolloutBatch:
    inputs: np.ndarray  # (N, T, W, D) float32: each jammer's actor input
    actions: np.ndarray  # (N, T, W) float64
    log_probs: np.ndarray  # (N, T, W) behaviour log-probabilities
    rewards: np.ndarray  # (N, T, W) individual rewards
    jammed: np.ndarray  # (N, T, M) bool, by any jammer
    episodes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # (N,) episode ids
    versions: list = field(default_factory=list)  # (N,) policy version that acted
    states: Optional[np.ndarray] = None  # (N, T, S) float32 global state at each decision, if known

    @property
    def num_episodes(self) -> int:
        return self.inputs.shape[0]

    @property
    def num_jammers(self) -> int:
        return self.inputs.shape[2]

    def critic_inputs(self) -> np.ndarray:
        """(N, T, W * D): the concatenated belief inputs of all jammers (centralized critic)."""
        N, T, W, D = self.inputs.shape
        return self.inputs.reshape(N, T, W * D)

    def metrics(self) -> dict:
        m = JamMetrics(self.jammed.shape[-1])
        N, T = self.rewards.shape[:2]
        m.add_step(self.jammed.reshape(N * T, -1), self.rewards)
        m.end_episodes(self.rewards.sum(axis=(1, 2)))
        return m.summary()

    @staticmethod
    def concat(batches: list["RolloutBatch"]) -> "RolloutBatch":
        states = None if any(b.states is None for b in batches) else np.concatenate([b.states for b in batches])
        return RolloutBatch(*(np.concatenate([getattr(b, k) for b in batches]) for k in
                              ("inputs", "actions", "log_probs", "rewards", "jammed", "episodes")),
                            versions=sum((b.versions for b in batches), []), states=states)


def collect(cfg: ScenarioConfig, team: JammerTeam, seeds, episode_ids=None, version: str = "") -> RolloutBatch:
    """One episode per environment of ``team`` (seeds (E,)), recorded as a RolloutBatch."""
    seeds = np.asarray(seeds, dtype=np.int64)
    _, traj = run_episode_batch(cfg, team, seeds, record=True)
    s = traj.stacked()  # (T, E, ...)
    return RolloutBatch(
        inputs=np.ascontiguousarray(s["inputs"].swapaxes(0, 1)),
        actions=np.ascontiguousarray(s["actions"].swapaxes(0, 1)),
        log_probs=np.ascontiguousarray(s["log_probs"].swapaxes(0, 1)),
        rewards=np.ascontiguousarray(s["rewards"].swapaxes(0, 1)),
        jammed=np.ascontiguousarray(s["jammed_any"].swapaxes(0, 1)),
        episodes=np.asarray(episode_ids if episode_ids is not None else seeds, dtype=np.int64),
        versions=[version] * len(seeds),
        states=np.ascontiguousarray(s["states"].swapaxes(0, 1)),
    )
