"""PettingZoo ParallelEnv over the world and each jammer's own particle filters.

Observation of jammer w: exactly the input the project's MAPPO trains on for the same
configuration (``ObservationBuilder``, ``InputFormat.from_config``): [phi_w, encoded belief of
each adversary, (belief change), (one-hot jammer index)], or with ``observation="raw"``
[phi_w, noisy bearings] for the no-particle-filter baseline. The box is elementwise tight
(``observation_bounds``).

Action: the beam change delta in radians, added to phi_w, then the beam is clipped to
[-pi/2, pi/2]. From any beam angle every reachable beam lies within delta in [-pi, pi], so that box
(narrowed to the scenario's per-step slew limit, if it has one) is the tightest one that holds
for every state; a larger |delta| would act as the boundary.

Seeds: ``reset(seed=s)`` plays episode seed s (the project's episode numbering, as in ``jam eval``)
and reseeds the env's own generator from s; ``reset()`` draws the next episode seed from that
generator, which the constructor's ``seed`` (None: fresh OS entropy) seeds first. So copies given
different seeds, or none, see different episodes, and one seed reproduces a whole sequence.

Episode end: by default the time limit (``world.episode_steps``) is reported as truncation, with
``terminated`` always False: the world does not end there and the observation holds no clock, so a
learner that reads only observations should bootstrap its value at the limit. The project's own
trainer treats the limit as the end of the return instead (its objective is the return of exactly
``episode_steps`` steps, over which every metric is computed; the best recipe's critic sees the
fraction of the episode gone in ``state()``). ``time_limit="terminate"`` reports the limit as
termination, which reproduces that objective in any library; docs/marl.md says when to use which.
"""
from __future__ import annotations

import math
from typing import Literal, Optional

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from jam_sim.config import ScenarioConfig, load_scenario
from jam_sim.world import BatchedWorld, global_state, global_state_dim

from .observation import InputFormat, ObservationBuilder, observation_bounds

# Episode seeds drawn by reset() lie in [0, 2**31).  That range holds the evaluation seeds too
# (2e9 + 100,000 j + k, evaluation.evaluate): a drawn seed is one of the 400 used with 4 sets of 100
# episodes with a chance of about 2e-7.  Kept as it is so that the committed BenchMARL runs replay.
SEED_BOUND = 2 ** 31


def action_bound(cfg: ScenarioConfig) -> float:
    """|delta| beyond which an action acts as the boundary: pi, or the per-step slew limit."""
    return float(min(math.pi, cfg.beam.max_slew))


def state_bounds(cfg: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of ``global_state``: scaled positions and beams in [-1, 1], episode fraction in [0, 1]."""
    n = global_state_dim(cfg)
    low = np.full(n, -1.0, np.float32)
    low[-1] = 0.0
    return low, np.ones(n, np.float32)


def info_template(cfg: ScenarioConfig) -> dict[str, np.ndarray]:
    """The per-agent info of every reset and step: ``jammed`` (M,) this jammer's beam covers
    adversary i after the step; ``jammed_any`` (M,) any jammer's does. All False at reset."""
    return {"jammed": np.zeros(cfg.num_adversaries, dtype=np.bool_),
            "jammed_any": np.zeros(cfg.num_adversaries, dtype=np.bool_)}


class JammingParallelEnv(ParallelEnv):
    metadata = {"name": "jamming_v1", "render_modes": []}

    def __init__(self, cfg: Optional[ScenarioConfig] = None, observation: Literal["belief", "raw"] = "belief",
                 seed: Optional[int] = None, time_limit: Literal["truncate", "terminate"] = "truncate"):
        if time_limit not in ("truncate", "terminate"):
            raise ValueError(f"time_limit '{time_limit}': choose truncate or terminate")
        self.time_limit = time_limit
        self.cfg = cfg if cfg is not None else load_scenario()
        self.render_mode = None  # nothing to render: the project's plots come from `jam report`
        self.observation_mode = observation
        self.possible_agents = [f"jammer_{w}" for w in range(self.cfg.num_jammers)]
        self.agents: list[str] = []
        self._world = BatchedWorld(self.cfg, 1)
        fmt = InputFormat.from_config(self.cfg)
        self._builder = ObservationBuilder(self.cfg, fmt, 1, observation=observation)
        self._seeds = np.random.default_rng(seed)
        self.episode_seed: Optional[int] = None
        self._step = 0
        low, high = observation_bounds(fmt, self.cfg.num_adversaries, observation, math.pi)
        bound = action_bound(self.cfg)
        # one space object per agent (PettingZoo expects the same object on every call)
        self._observation_spaces = {a: spaces.Box(low, high, dtype=np.float32) for a in self.possible_agents}
        self._action_spaces = {a: spaces.Box(-bound, bound, shape=(1,), dtype=np.float32)
                               for a in self.possible_agents}
        self.state_space = spaces.Box(*state_bounds(self.cfg), dtype=np.float32)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def _observe(self, bearings: np.ndarray) -> dict[str, np.ndarray]:
        x = self._builder(bearings, self._world.beams)[0]
        return {a: x[w] for w, a in enumerate(self.possible_agents)}

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None:
            self.episode_seed = int(seed)
            self._seeds = np.random.default_rng(self.episode_seed)
        else:
            self.episode_seed = int(self._seeds.integers(SEED_BOUND))
        self.agents = list(self.possible_agents)
        self._step = 0
        bearings = self._world.reset([self.episode_seed])
        self._builder.reset([self.episode_seed])
        return self._observe(bearings), {a: info_template(self.cfg) for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        if self.episode_seed is None:
            raise RuntimeError("step() called before reset(): call reset() first to start an episode")
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        res = self._world.step(self._deltas(actions))
        self._step += 1
        obs = self._observe(res.bearings)
        rewards = {a: float(res.rewards[0, w]) for w, a in enumerate(self.possible_agents)}
        end = bool(res.done[0])
        terms = {a: end and self.time_limit == "terminate" for a in self.agents}
        truncs = {a: end and self.time_limit == "truncate" for a in self.agents}
        infos = {a: {"jammed": res.jammed[0, w].copy(), "jammed_any": res.jammed_any[0].copy()}
                 for w, a in enumerate(self.possible_agents)}
        if end:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def _deltas(self, actions: dict) -> np.ndarray:
        """(1, W) beam changes from one action per live agent, each one finite number (the action
        space's shape (1,)); anything else is a ValueError naming it: a diverging policy's NaN, or a
        missing or extra agent, would otherwise pass unseen as a held beam."""
        unknown, missing = sorted(set(actions) - set(self.agents)), [a for a in self.agents if a not in actions]
        if unknown or missing:
            raise ValueError(f"step() takes one action for each live agent {self.agents}: "
                             + "; ".join(p for p in (f"unknown {unknown}" if unknown else "",
                                                     f"missing {missing}" if missing else "") if p))
        deltas = np.zeros((1, self.cfg.num_jammers))
        for w, a in enumerate(self.possible_agents):
            value = np.asarray(actions[a], dtype=np.float64)
            if value.size != 1:
                raise ValueError(f"the action of {a} must be one number (shape (1,)), got shape {value.shape}")
            deltas[0, w] = delta = float(value.reshape(-1)[0])
            if not math.isfinite(delta):
                raise ValueError(f"the action of {a} is {delta}: not a finite beam change")
        return deltas

    def state(self) -> np.ndarray:
        """The global state the project's centralized critic sees (``jam_sim.world.global_state``):
        adversary positions and beams scaled to [-1, 1], and the fraction of the episode gone."""
        return global_state(self.cfg, self._world.pos[0], self._world.beams[0], self._step)
