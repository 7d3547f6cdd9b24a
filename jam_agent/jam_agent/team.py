"""W decentralized jammers over E environments, batched.

Owner (e, w) is jammer w in environment e. Each owner's filters and action sampling use only
that owner's own bearings, beam angle and random streams: the batch is a speed-up, never a channel
between jammers. A live agent process runs this same class with E = 1 and its own jammer only.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence, Union

import numpy as np
import torch

from jam_sim.angles import wrap
from jam_sim.config import ScenarioConfig

from .actor import Actor, PolicyRunner
from .encoding import encode, input_dim
from .particle_filter import BatchedParticleFilter

Observation = Literal["belief", "raw"]


@dataclass
class Decision:
    inputs: np.ndarray  # (E, W, D) float32 input of the actor
    actions: np.ndarray  # (E, W) beam delta, rad
    log_probs: np.ndarray  # (E, W)
    means: np.ndarray  # (E, W) policy mean
    stds: np.ndarray  # (E, W)


def observation_dim(encoding: str, num_adversaries: int, observation: Observation = "belief",
                    index_size: int = 0, belief_velocity: bool = False) -> int:
    """belief: [phi, encoded belief per adversary, (belief mean change per adversary)]; raw (no
    particle filter): [phi, bearings]; then the one-hot jammer index (index_size entries, 0 = none)."""
    base = input_dim(encoding, num_adversaries) if observation == "belief" else 1 + num_adversaries
    velocity = num_adversaries if belief_velocity and observation == "belief" else 0
    return base + velocity + int(index_size)


def actor_input_dim(cfg: ScenarioConfig, observation: Observation = "belief") -> int:
    """The input size of an actor trained on ``cfg`` (its encoding, and the index if the policy sees it)."""
    return observation_dim(cfg.filter.encoding, cfg.num_adversaries, observation,
                           cfg.num_jammers if cfg.policy.jammer_index else 0, cfg.policy.belief_velocity)


def new_actor(cfg: ScenarioConfig, observation: Observation = "belief") -> Actor:
    """An actor for ``cfg`` (draws from torch's global generator: seed it, or use make_actor)."""
    return Actor(actor_input_dim(cfg, observation), cfg.policy, cfg.filter.encoding, cfg.num_jammers,
                 cfg.filter.process_noise_std)


def make_actor(cfg: ScenarioConfig, seed: int = 0, observation: Observation = "belief") -> Actor:
    """A freshly initialised actor; the same seed gives the same weights (torch's global RNG untouched)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return new_actor(cfg, observation)


class JammerTeam:
    """Particle filters (or raw bearings) + frozen actor(s) for jammers ``jammer_ids`` in E environments.

    ``actor`` is one shared actor (MAPPO, the paper's design) or one actor per jammer (IPPO).
    """

    def __init__(self, cfg: ScenarioConfig, actor: Union[Actor, Sequence[Actor]], num_envs: int = 1,
                 jammer_ids=None, deterministic: bool = False, parallel_filters: bool = False,
                 observation: Observation = "belief"):
        self.cfg = cfg
        self.E = int(num_envs)
        self.jammer_ids = list(range(cfg.num_jammers)) if jammer_ids is None else [int(j) for j in jammer_ids]
        self.W = len(self.jammer_ids)
        self.M = cfg.num_adversaries
        self.observation = observation
        self.filters = BatchedParticleFilter(self.E * self.W, self.M, cfg.filter, cfg.sensing.bearing_noise_std,
                                             parallel=parallel_filters)
        self.deterministic = deterministic
        self._prev_mean = None  # each owner's belief means of the last step (belief_velocity)
        self.set_actor(actor)

    def set_actor(self, actor: Union[Actor, Sequence[Actor]]) -> None:
        actors = list(actor) if isinstance(actor, (list, tuple)) else [actor]
        if len(actors) not in (1, self.W):
            raise ValueError(f"give one shared actor or one per jammer ({self.W}), got {len(actors)}")
        # the input follows the policy (its encoding and index), not the scenario's default encoding
        specs = {a.input_format for a in actors}
        if len(specs) != 1:
            raise ValueError(f"the actors of one team must share one input format, got {sorted(specs)}")
        self.encoding, self.index_size, order, self.belief_velocity, process_noise = specs.pop()
        # the filters predict with the p_p the policy was trained with (a swap changes it between steps)
        self.filters.process_noise_std = self.cfg.filter.process_noise_std if process_noise is None else process_noise
        # per owner jammer, the adversary order of its input: own (w mod M) first, or index order
        self._order = None if order == "fixed" else \
            np.array([[(j + i) % self.M for i in range(self.M)] for j in self.jammer_ids])
        expected = observation_dim(self.encoding, self.M, self.observation, self.index_size, self.belief_velocity)
        for a in actors:
            if a.input_dim != expected:
                raise ValueError(f"actor takes {a.input_dim} inputs; scenario '{self.cfg.name}' with "
                                 f"{self.observation} observations (encoding '{self.encoding}', index of "
                                 f"{self.index_size}) needs {expected}")
        if self.index_size and max(self.jammer_ids) >= self.index_size:
            raise ValueError(f"the actor knows {self.index_size} jammer indices; jammer {max(self.jammer_ids)} "
                             "is beyond them")
        streams = self._get_streams() if hasattr(self, "runners") else None
        if len(actors) == 1:  # one runner over every owner, in owner order (e, w)
            self.runners = [PolicyRunner(actors[0], self.E * self.W, self.deterministic)]
        else:  # one runner per jammer over its E owners
            self.runners = [PolicyRunner(a, self.E, self.deterministic) for a in actors]
        if streams is not None:  # a swap keeps each owner's sampling stream where it is
            self._set_streams(streams)

    def _set_streams(self, streams: np.ndarray) -> None:
        """streams (E, W) of policy stream states."""
        if len(self.runners) == 1:
            self.runners[0].rng[:] = streams.reshape(-1)
        else:
            for w, r in enumerate(self.runners):
                r.rng[:] = streams[:, w]

    def _get_streams(self) -> np.ndarray:
        if len(self.runners) == 1:
            return self.runners[0].rng.reshape(self.E, self.W).copy()
        return np.stack([r.rng for r in self.runners], axis=1)

    def reset(self, seeds) -> None:
        """Per-environment seeds (E,): owner (e, w) takes jammer w's streams of seed e."""
        seeds = np.broadcast_to(np.asarray(seeds, dtype=np.int64), (self.E,))
        f = [BatchedParticleFilter.owner_stream(int(s), w) for s in seeds for w in self.jammer_ids]
        p = [PolicyRunner.owner_stream(int(s), w) for s in seeds for w in self.jammer_ids]
        self.filters.reset(np.array(f, dtype=np.uint64))
        self._prev_mean = None  # no belief before the first step: its change reads 0
        self._set_streams(np.array(p, dtype=np.uint64).reshape(self.E, self.W))

    def inputs(self, bearings: np.ndarray, beams: np.ndarray) -> np.ndarray:
        """Each owner's actor input (E, W, D) from its own bearings (E, W, M) and beam (E, W)."""
        E, W, M = self.E, self.W, self.M
        if self.observation == "raw":
            # the no-particle-filter baseline still runs no filter: NaN (missing) bearings become 0
            b = self._reorder(np.nan_to_num(np.asarray(bearings, dtype=np.float64).reshape(E, W, M)))
            x = np.concatenate([np.asarray(beams).reshape(E, W, 1), b], axis=-1).astype(np.float32)
        else:
            mean, var = self.filters.step(np.asarray(bearings).reshape(E * W, M))
            change = None
            if self.belief_velocity:
                change = np.zeros_like(mean) if self._prev_mean is None else wrap(mean - self._prev_mean)
                self._prev_mean = mean
                change = self._reorder(change.reshape(E, W, M)).astype(np.float32)
            mean, var = (self._reorder(v.reshape(E, W, M)).reshape(E * W, M) for v in (mean, var))
            x = encode(np.asarray(beams).reshape(E * W), mean, var, self.encoding).reshape(E, W, -1)
            if change is not None:
                x = np.concatenate([x, change], axis=-1)
        if self.index_size:
            onehot = np.zeros((E, W, self.index_size), np.float32)
            onehot[:, np.arange(W), self.jammer_ids] = 1.0
            x = np.concatenate([x, onehot], axis=-1)
        return x

    def _reorder(self, per_adversary: np.ndarray) -> np.ndarray:
        """(E, W, M) in index order -> each jammer's own order."""
        if self._order is None:
            return per_adversary
        return np.take_along_axis(per_adversary, np.broadcast_to(self._order[None], per_adversary.shape), axis=-1)

    def decide(self, bearings: np.ndarray, beams: np.ndarray, world=None) -> Decision:
        """bearings (E, W, M) and own beam angles (E, W) -> each jammer's action. ``world`` is unused
        (decentralized); the argument exists so that centralized baselines share the interface."""
        E, W = self.E, self.W
        x = self.inputs(bearings, beams)
        if len(self.runners) == 1:
            a, lp, mu, sd = (v.reshape(E, W) for v in self.runners[0].act(x.reshape(E * W, -1)))
        else:
            outs = [r.act(x[:, w]) for w, r in enumerate(self.runners)]
            a, lp, mu, sd = (np.stack([o[k] for o in outs], axis=1) for k in range(4))
        return Decision(x, a, lp, mu, sd)
