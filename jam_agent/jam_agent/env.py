"""PettingZoo ParallelEnv over the world and each jammer's own particle filters.

Observation of jammer w: its encoded belief input [phi_w, belief of adversary 1..M] (or, with
``observation="raw"``, [phi_w, noisy bearings] for the no-particle-filter baseline).
Action: the beam delta in radians (Box), added to phi_w and clipped to [-pi/2, pi/2].
"""
from __future__ import annotations

import math
from typing import Literal, Optional

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from jam_sim.config import ScenarioConfig, load_scenario
from jam_sim.world import BatchedWorld

from .encoding import encode, input_dim
from .particle_filter import BatchedParticleFilter


class JammingParallelEnv(ParallelEnv):
    metadata = {"name": "jamming_v0", "render_modes": []}

    def __init__(self, cfg: Optional[ScenarioConfig] = None, observation: Literal["belief", "raw"] = "belief"):
        self.cfg = cfg if cfg is not None else load_scenario()
        self.observation_mode = observation
        self.possible_agents = [f"jammer_{w}" for w in range(self.cfg.num_jammers)]
        self.agents: list[str] = []
        self._world = BatchedWorld(self.cfg, 1)
        self._filters = BatchedParticleFilter(self.cfg.num_jammers, self.cfg.num_adversaries, self.cfg.filter,
                                              self.cfg.sensing.bearing_noise_std)
        self._obs_dim = (input_dim(self.cfg.filter.encoding, self.cfg.num_adversaries) if observation == "belief"
                         else 1 + self.cfg.num_adversaries)
        self._seed = 0
        # one space object per agent (PettingZoo expects the same object on every call):
        # beam angles lie in [-pi/2, pi/2]; belief features within [-2pi, 2pi]
        self._observation_spaces = {a: spaces.Box(-2 * math.pi, 2 * math.pi, shape=(self._obs_dim,), dtype=np.float32)
                                    for a in self.possible_agents}
        self._action_spaces = {a: spaces.Box(-math.pi, math.pi, shape=(1,), dtype=np.float32)
                               for a in self.possible_agents}

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def _observe(self, bearings: np.ndarray) -> dict[str, np.ndarray]:
        beams = self._world.beams[0]
        if self.observation_mode == "raw":
            x = np.concatenate([beams[:, None], bearings[0]], axis=1).astype(np.float32)
        else:
            mean, var = self._filters.step(bearings[0])
            x = encode(beams, mean, var, self.cfg.filter.encoding)
        return {a: x[w] for w, a in enumerate(self.possible_agents)}

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None:
            self._seed = int(seed)
        else:
            self._seed += 1  # a fresh episode each reset, still reproducible from the first seed
        self.agents = list(self.possible_agents)
        bearings = self._world.reset([self._seed])
        self._filters.reset([BatchedParticleFilter.owner_stream(self._seed, w) for w in range(self.cfg.num_jammers)])
        obs = self._observe(bearings)
        return obs, {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        deltas = np.zeros((1, self.cfg.num_jammers))
        for w, a in enumerate(self.possible_agents):
            if a in actions:
                deltas[0, w] = float(np.asarray(actions[a], dtype=np.float64).reshape(-1)[0])
        res = self._world.step(deltas)
        obs = self._observe(res.bearings)
        rewards = {a: float(res.rewards[0, w]) for w, a in enumerate(self.possible_agents)}
        truncated = bool(res.done[0])
        terms = {a: False for a in self.agents}
        truncs = {a: truncated for a in self.agents}
        infos = {a: {"jammed": res.jammed[0, w].copy(), "jammed_any": res.jammed_any[0].copy()}
                 for w, a in enumerate(self.possible_agents)}
        if truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        """Global state for a centralized critic/oracle: adversary positions and beams."""
        return np.concatenate([self._world.pos[0].ravel(), self._world.beams[0]]).astype(np.float32)
