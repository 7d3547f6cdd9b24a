"""A batched TorchRL env: E environments of a scenario stepped together by the project's core.

``BatchedWorld`` and every jammer's own particle filters (``ObservationBuilder``) step all E
environments at once; this class only moves arrays in and out of TensorDicts. For the same
episode seeds and actions it is bit-identical to E ``JammingParallelEnv``s (a test checks it), and
it shares that env's conventions (module docstring of ``jam_agent.env``): observations are the
project's actor inputs, the action is the beam change, the time limit is a truncation.

Keys (one agent group, ``"agents"`` by default, as BenchMARL and VMAS use):
  (group, "observation")  (E, W, D) float32        (group, "action")  (E, W, 1) float32
  (group, "reward")       (E, W, 1) float32        (group, "info", "jammed" | "jammed_any") (E, W, M) bool
  "state"                 (E, S) float32, the centralized critic's global state
  "episode_seed"          (E,) int64: the episode each environment plays (the project's numbering)
  "done", "terminated", "truncated"  (E, 1) bool; every environment ends at the same step, as a
      truncation (default) or, with ``time_limit="terminate"``, a termination.

Seeds: ``set_seed`` (or the constructor's ``seed``; None = OS entropy) seeds the env's generator;
each reset draws the next E episode seeds from it, unless the reset TensorDict carries
"episode_seed" (E,), which plays exactly those episodes (evaluation on common episodes).
"""
from __future__ import annotations

import math
from typing import Literal, Optional

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from jam_agent.env import SEED_BOUND, action_bound, state_bounds
from jam_agent.observation import InputFormat, ObservationBuilder, observation_bounds
from jam_sim.config import ScenarioConfig
from jam_sim.world import BatchedWorld, global_state


class JammingTorchEnv(EnvBase):
    batch_locked = True

    def __init__(self, cfg: ScenarioConfig, num_envs: int = 64, seed: Optional[int] = None,
                 observation: Literal["belief", "raw"] = "belief", group: str = "agents", device="cpu",
                 parallel_filters: bool = False, time_limit: Literal["truncate", "terminate"] = "truncate"):
        super().__init__(batch_size=torch.Size([int(num_envs)]), device=device)
        if time_limit not in ("truncate", "terminate"):
            raise ValueError(f"time_limit '{time_limit}': choose truncate or terminate")
        self.time_limit = time_limit
        self.cfg = cfg
        self.E, self.W, self.M = int(num_envs), cfg.num_jammers, cfg.num_adversaries
        self.group = group
        self.agent_names = [f"jammer_{w}" for w in range(self.W)]
        self.world = BatchedWorld(cfg, self.E)
        fmt = InputFormat.from_config(cfg)
        self.builder = ObservationBuilder(cfg, fmt, self.E, observation=observation, parallel_filters=parallel_filters)
        self._episode_seeds = np.random.default_rng(seed)
        self._t = None  # the step within the episode; None until the first reset
        self._make_specs(fmt, observation)

    @property
    def group_map(self) -> dict[str, list[str]]:
        return {self.group: list(self.agent_names)}

    def _make_specs(self, fmt: InputFormat, observation: str) -> None:
        E, W, M, dev = self.E, self.W, self.M, self.device
        low, high = observation_bounds(fmt, M, observation, math.pi)
        D = low.size
        s_low, s_high = state_bounds(self.cfg)
        bound = action_bound(self.cfg)

        def flag(shape):
            return Categorical(2, shape=shape, dtype=torch.bool, device=dev)

        self.observation_spec = Composite({
            self.group: Composite({
                "observation": Bounded(torch.from_numpy(np.broadcast_to(low, (E, W, D)).copy()),
                                       torch.from_numpy(np.broadcast_to(high, (E, W, D)).copy()),
                                       shape=(E, W, D), dtype=torch.float32, device=dev),
                "info": Composite({"jammed": flag((E, W, M)), "jammed_any": flag((E, W, M))}, shape=(E, W)),
            }, shape=(E, W)),
            "state": Bounded(torch.from_numpy(np.broadcast_to(s_low, (E, s_low.size)).copy()),
                             torch.from_numpy(np.broadcast_to(s_high, (E, s_low.size)).copy()),
                             shape=(E, s_low.size), dtype=torch.float32, device=dev),
            "episode_seed": Unbounded(shape=(E,), dtype=torch.int64, device=dev),
        }, shape=(E,))
        self.action_spec = Composite({self.group: Composite({
            "action": Bounded(-bound, bound, shape=(E, W, 1), dtype=torch.float32, device=dev)}, shape=(E, W))},
            shape=(E,))
        self.reward_spec = Composite({self.group: Composite({
            "reward": Unbounded(shape=(E, W, 1), dtype=torch.float32, device=dev)}, shape=(E, W))}, shape=(E,))
        self.done_spec = Composite({k: flag((E, 1)) for k in ("done", "terminated", "truncated")}, shape=(E,))

    # -- EnvBase -------------------------------------------------------------------------------------
    def _set_seed(self, seed: Optional[int]):
        self._episode_seeds = np.random.default_rng(seed)
        return seed

    def _reset(self, tensordict: Optional[TensorDictBase] = None, **kwargs) -> TensorDictBase:
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.E)
            if not bool(mask.all()):  # never happens in collection: every environment ends at one step
                raise ValueError("JammingTorchEnv resets all its environments together (they run in lockstep "
                                 f"and end at the same step); got a partial reset of {int(mask.sum())}/{self.E}")
        if tensordict is not None and "episode_seed" in tensordict.keys():
            seeds = tensordict.get("episode_seed").cpu().numpy().astype(np.int64).reshape(self.E)
        else:
            seeds = self._episode_seeds.integers(SEED_BOUND, size=self.E)
        bearings = self.world.reset(seeds)
        self.builder.reset(seeds)
        self._t = 0
        jammed = np.zeros((self.E, self.W, self.M), np.bool_)
        out = self._output(bearings, jammed, jammed)
        out.set("episode_seed", torch.from_numpy(seeds.copy()))
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._t is None:
            raise RuntimeError("step() called before reset(): call reset() first to start the episodes")
        actions = tensordict.get((self.group, "action")).detach().cpu().numpy().reshape(self.E, self.W)
        res = self.world.step(actions.astype(np.float64))
        self._t += 1
        jammed_any = np.broadcast_to(res.jammed_any[:, None, :], (self.E, self.W, self.M))
        out = self._output(res.bearings, res.jammed, jammed_any)
        agents = out.get(self.group)
        agents.set("reward", torch.from_numpy(res.rewards.astype(np.float32)[..., None]))
        done = torch.from_numpy(res.done.reshape(self.E, 1).copy())
        out.set("done", done)
        ends, never = (done.clone(), torch.zeros_like(done))
        out.set("truncated", ends if self.time_limit == "truncate" else never)
        out.set("terminated", never if self.time_limit == "truncate" else ends)
        out.set("episode_seed", torch.from_numpy(self.world.seeds.copy()))
        return out

    def _output(self, bearings, jammed, jammed_any) -> TensorDict:
        x = self.builder(bearings, self.world.beams)
        state = global_state(self.cfg, self.world.pos, self.world.beams, self._t)
        E, W = self.E, self.W
        agents = TensorDict({
            "observation": torch.from_numpy(x),
            "info": TensorDict({"jammed": torch.from_numpy(np.ascontiguousarray(jammed)),
                                "jammed_any": torch.from_numpy(np.ascontiguousarray(jammed_any))}, batch_size=(E, W)),
        }, batch_size=(E, W))
        false = torch.zeros((E, 1), dtype=torch.bool)
        return TensorDict({self.group: agents, "state": torch.from_numpy(state), "done": false,
                           "terminated": false.clone(), "truncated": false.clone()},
                          batch_size=(E,), device=self.device)
