"""Jamming metrics (SPEC.md section 3): leader / follower / all jammed %, episode reward."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class JamMetrics:
    """Accumulates per-step jam flags and rewards over any number of environments and episodes."""

    num_adversaries: int
    steps: int = 0
    leader_jammed: int = 0
    follower_jammed: float = 0.0  # sum over steps of the fraction of followers jammed
    all_jammed: int = 0
    reward_total: float = 0.0  # summed over jammers
    episodes: int = 0
    episode_rewards: list = field(default_factory=list)

    def add_step(self, jammed_any: np.ndarray, rewards: np.ndarray) -> None:
        """jammed_any: (E, M) bool; rewards: (E, W)."""
        jammed_any = np.asarray(jammed_any, dtype=bool)
        self.steps += jammed_any.shape[0]
        self.leader_jammed += int(jammed_any[:, 0].sum())
        if self.num_adversaries > 1:
            self.follower_jammed += float(jammed_any[:, 1:].mean(axis=1).sum())
        self.all_jammed += int(jammed_any.all(axis=1).sum())
        self.reward_total += float(np.asarray(rewards).sum())

    def end_episodes(self, episode_rewards) -> None:
        """Episode rewards summed over jammers, one per finished episode."""
        vals = [float(r) for r in np.atleast_1d(episode_rewards)]
        self.episode_rewards.extend(vals)
        self.episodes += len(vals)

    def summary(self) -> dict:
        n = max(self.steps, 1)
        return {
            "leader_jammed_pct": 100.0 * self.leader_jammed / n,
            "follower_jammed_pct": 100.0 * self.follower_jammed / n if self.num_adversaries > 1 else math.nan,
            "all_jammed_pct": 100.0 * self.all_jammed / n,
            "mean_episode_reward": float(np.mean(self.episode_rewards)) if self.episode_rewards else math.nan,
            "steps": self.steps,
            "episodes": self.episodes,
        }
