"""The jamming scenarios as a BenchMARL task: any BenchMARL algorithm trains on ``JammingTorchEnv``.

    task = JammingTask.PAPER_2V2.get_task({"scenario": "paper_2v2"})   # + "overrides", "recipe"

The task is continuous-action, one agent group ("agents"), with the critic's global state as the
state (BenchMARL's centralized critics read it) and the jam flags as info. The all-jammed % (the
task's own metric, SPEC.md) is logged through BenchMARL's loggers from every collected batch and
every evaluation (``collection/all_jammed_pct``, ``eval/all_jammed_pct``).
"""
from __future__ import annotations

import copy
from typing import Callable, Dict, List, Optional

import torch
from benchmarl.environments.common import Task, TaskClass
from benchmarl.experiment.callback import Callback
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase

from jam_sim.config import ScenarioConfig, load_scenario

from .torchrl_env import JammingTorchEnv

GROUP = "agents"


def all_jammed_pct(batch: TensorDictBase) -> float:
    """% of (environment, step) pairs with every adversary jammed, from ("next", group, "info", "jammed_any")."""
    jammed_any = batch.get(("next", GROUP, "info", "jammed_any"))  # (..., W, M): the same for every jammer
    return float(jammed_any[..., 0, :].all(dim=-1).to(torch.float32).mean() * 100.0)


def task_scenario(config: Dict) -> ScenarioConfig:
    """The scenario a task config names: {"scenario": preset, "overrides": {field: value}, "recipe": name}."""
    unknown = set(config) - {"scenario", "overrides", "recipe"}
    if unknown:
        raise ValueError(f"unknown jamming task field(s) {sorted(unknown)}; use scenario, overrides, recipe")
    return load_scenario(config.get("scenario", "paper_2v2"), config.get("overrides") or None,
                         recipe=config.get("recipe"))


class JammingTaskClass(TaskClass):
    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: Optional[int],
                    device) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError("the jamming task has continuous actions (the beam change); "
                             "choose an algorithm that supports them, or prefer_continuous_actions")
        cfg = task_scenario(copy.deepcopy(self.config))
        return lambda: JammingTorchEnv(cfg, num_envs, seed=seed, group=GROUP, device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return env.cfg.world.episode_steps

    def group_map(self, env: EnvBase) -> Dict[str, List[str]]:
        return env.group_map

    def _observations(self, env: EnvBase) -> Composite:
        return env.full_observation_spec_unbatched.clone()

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = self._observations(env)
        del spec[(GROUP, "info")]
        for key in ("state", "episode_seed"):
            del spec[key]
        return spec

    def info_spec(self, env: EnvBase) -> Optional[Composite]:
        spec = self._observations(env)
        del spec[(GROUP, "observation")]
        for key in ("state", "episode_seed"):
            del spec[key]
        return spec

    def state_spec(self, env: EnvBase) -> Optional[Composite]:
        return Composite({"state": self._observations(env)["state"]})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Optional[Composite]:
        return None

    @staticmethod
    def env_name() -> str:
        return "jamming"

    @staticmethod
    def log_info(batch: TensorDictBase) -> Dict[str, float]:
        return {"collection/all_jammed_pct": all_jammed_pct(batch)}


class JammingTask(Task):
    """One member per scenario preset with its own number of adversaries."""

    PAPER_2V2 = None
    PAPER_2V3 = None
    PAPER_2V4 = None

    @staticmethod
    def associated_class():
        return JammingTaskClass

    @classmethod
    def for_scenario(cls, scenario: str, overrides: Optional[dict] = None, recipe: Optional[str] = None) -> TaskClass:
        """The task of any preset (members or not): {"scenario": ..., "overrides": ..., "recipe": ...}."""
        member = cls.__members__.get(scenario.upper(), cls.PAPER_2V2)
        task = member.get_task({"scenario": scenario, "overrides": dict(overrides or {}), "recipe": recipe})
        task.name = scenario.upper()
        return task


class LogAllJammedOnEvaluation(Callback):
    """BenchMARL's evaluation logs returns only; this adds the task's own metric to its loggers."""

    def on_evaluation_end(self, rollouts: List[TensorDictBase]):
        pct = sum(all_jammed_pct(r) for r in rollouts) / max(1, len(rollouts))
        self.experiment.logger.log({"eval/all_jammed_pct": pct}, step=self.experiment.n_iters_performed)
