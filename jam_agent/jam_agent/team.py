"""W decentralized jammers over E environments, batched.

Owner (e, w) is jammer w in environment e. Each owner's filters and action sampling use only
that owner's own bearings, beam angle and random streams: the batch is a speed-up, never a channel
between jammers. A live agent process runs this same class with E = 1 and its own jammer only.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional, Sequence, Union

import numpy as np

from jam_sim.config import ScenarioConfig

from .acting import FrozenActor, PolicyRunner
from .observation import InputFormat, Observation, ObservationBuilder, observation_dim

if TYPE_CHECKING:  # torch only where an actor is made (training, the untrained fallback): agents act without it
    from .actor import Actor

__all__ = ["Decision", "JammerTeam", "actor_input_dim", "make_actor", "new_actor", "observation_dim"]


@dataclass
class Decision:
    inputs: np.ndarray  # (E, W, D) float32 input of the actor
    actions: np.ndarray  # (E, W) beam delta, rad
    log_probs: np.ndarray  # (E, W)
    means: np.ndarray  # (E, W) policy mean
    stds: np.ndarray  # (E, W)


def actor_input_dim(cfg: ScenarioConfig, observation: Observation = "belief") -> int:
    """The input size of an actor trained on ``cfg`` (its encoding, and the index if the policy sees it)."""
    fmt = InputFormat.from_config(cfg)
    return observation_dim(fmt.encoding, cfg.num_adversaries, observation, fmt.index_size, fmt.belief_velocity)


def new_actor(cfg: ScenarioConfig, observation: Observation = "belief") -> Actor:
    """An actor for ``cfg`` (draws from torch's global generator: seed it, or use make_actor)."""
    from .actor import Actor

    return Actor(actor_input_dim(cfg, observation), cfg.policy, cfg.filter.encoding, cfg.num_jammers,
                 cfg.filter.process_noise_std)


def make_actor(cfg: ScenarioConfig, seed: int = 0, observation: Observation = "belief") -> Actor:
    """A freshly initialised actor; the same seed gives the same weights (torch's global RNG untouched)."""
    import torch

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return new_actor(cfg, observation)


class JammerTeam:
    """Particle filters (or raw bearings) + frozen actor(s) for jammers ``jammer_ids`` in E environments.

    ``actor`` is one shared actor (MAPPO, the paper's design) or one actor per jammer (IPPO): torch
    Actors (frozen at set_actor) or FrozenActors.
    """

    def __init__(self, cfg: ScenarioConfig, actor: Union[Actor, FrozenActor, Sequence], num_envs: int = 1,
                 jammer_ids=None, deterministic: bool = False, parallel_filters: bool = False,
                 observation: Observation = "belief"):
        self.cfg = cfg
        self.E = int(num_envs)
        self.jammer_ids = list(range(cfg.num_jammers)) if jammer_ids is None else [int(j) for j in jammer_ids]
        self.W = len(self.jammer_ids)
        self.M = cfg.num_adversaries
        self.observation = observation
        self.deterministic = deterministic
        self.builder: Optional[ObservationBuilder] = None
        self._parallel_filters = parallel_filters
        self.set_actor(actor)

    @property
    def filters(self):
        return self.builder.filters

    def set_actor(self, actor: Union[Actor, FrozenActor, Sequence]) -> None:
        actors = list(actor) if isinstance(actor, (list, tuple)) else [actor]
        if len(actors) not in (1, self.W):
            raise ValueError(f"give one shared actor or one per jammer ({self.W}), got {len(actors)}")
        # the input follows the policy (its encoding and index), not the scenario's default encoding
        formats = {a.input_format for a in actors}
        if len(formats) != 1:
            raise ValueError(f"the actors of one team must share one input format, got {sorted(formats)}")
        fmt = formats.pop()
        expected = observation_dim(fmt.encoding, self.M, self.observation, fmt.index_size, fmt.belief_velocity)
        for a in actors:
            if a.input_dim != expected:
                raise ValueError(f"actor takes {a.input_dim} inputs; scenario '{self.cfg.name}' with "
                                 f"{self.observation} observations (encoding '{fmt.encoding}', index of "
                                 f"{fmt.index_size}) needs {expected}")
        if self.builder is None:
            self.builder = ObservationBuilder(self.cfg, fmt, self.E, self.jammer_ids, self.observation,
                                              self._parallel_filters)
        else:  # a swap keeps the filters' particles
            self.builder.set_format(fmt)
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
        self.builder.reset(seeds)
        p = [PolicyRunner.owner_stream(int(s), w) for s in seeds for w in self.jammer_ids]
        self._set_streams(np.array(p, dtype=np.uint64).reshape(self.E, self.W))

    def inputs(self, bearings: np.ndarray, beams: np.ndarray) -> np.ndarray:
        """Each owner's actor input (E, W, D) from its own bearings (E, W, M) and beam (E, W)."""
        return self.builder(bearings, beams)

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
