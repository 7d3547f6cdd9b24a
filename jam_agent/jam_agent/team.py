"""W decentralized jammers over E environments, batched.

Owner b = e * W + w is jammer w in environment e. Each owner's filters and action sampling use only
that owner's own bearings, beam angle and random streams: the batch is a speed-up, never a channel
between jammers. A live agent process runs this same class with E = 1, W = 1 (its own jammer).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from jam_sim.config import ScenarioConfig

from .actor import Actor, PolicyRunner
from .encoding import encode, input_dim
from .particle_filter import BatchedParticleFilter


@dataclass
class Decision:
    inputs: np.ndarray  # (E, W, D) float32 belief input of the actor
    actions: np.ndarray  # (E, W) beam delta, rad
    log_probs: np.ndarray  # (E, W)
    means: np.ndarray  # (E, W) policy mean
    stds: np.ndarray  # (E, W)


def make_actor(cfg: ScenarioConfig, seed: int = 0) -> Actor:
    """A freshly initialised actor; the same seed gives the same weights."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return Actor(input_dim(cfg.filter.encoding, cfg.num_adversaries), cfg.policy)


class JammerTeam:
    """Particle filters + the shared frozen actor for jammers ``jammer_ids`` in E environments."""

    def __init__(self, cfg: ScenarioConfig, actor: Actor, num_envs: int = 1, jammer_ids=None,
                 deterministic: bool = False, parallel_filters: bool = False):
        self.cfg = cfg
        self.E = int(num_envs)
        self.jammer_ids = list(range(cfg.num_jammers)) if jammer_ids is None else [int(j) for j in jammer_ids]
        self.W = len(self.jammer_ids)
        self.M = cfg.num_adversaries
        expected = input_dim(cfg.filter.encoding, self.M)
        if actor.input_dim != expected:
            raise ValueError(f"actor takes {actor.input_dim} inputs; scenario '{cfg.name}' with encoding "
                             f"'{cfg.filter.encoding}' needs {expected}")
        self.filters = BatchedParticleFilter(self.E * self.W, self.M, cfg.filter, cfg.sensing.bearing_noise_std,
                                             parallel=parallel_filters)
        self.policy = PolicyRunner(actor, self.E * self.W, deterministic)

    def reset(self, seeds) -> None:
        """Per-environment seeds (E,): owner (e, w) takes jammer w's streams of seed e."""
        seeds = np.broadcast_to(np.asarray(seeds, dtype=np.int64), (self.E,))
        f = [BatchedParticleFilter.owner_stream(int(s), w) for s in seeds for w in self.jammer_ids]
        p = [PolicyRunner.owner_stream(int(s), w) for s in seeds for w in self.jammer_ids]
        self.filters.reset(np.array(f, dtype=np.uint64))
        self.policy.reset(np.array(p, dtype=np.uint64))

    def set_actor(self, actor: Actor) -> None:
        self.policy.set_actor(actor)

    def decide(self, bearings: np.ndarray, beams: np.ndarray) -> Decision:
        """bearings (E, W, M) and own beam angles (E, W) -> each jammer's action."""
        E, W, M = self.E, self.W, self.M
        mean, var = self.filters.step(np.asarray(bearings).reshape(E * W, M))
        x = encode(np.asarray(beams).reshape(E * W), mean, var, self.cfg.filter.encoding)
        a, lp, mu, sd = self.policy.act(x)
        return Decision(x.reshape(E, W, -1), a.reshape(E, W), lp.reshape(E, W), mu.reshape(E, W), sd.reshape(E, W))
