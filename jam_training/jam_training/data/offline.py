"""Training on recorded rollouts: the bags of `jam up --record` (or of `jam loop`) read back into one
rollout batch, PPO updates with the centralized critic, and a policy file that the agents, `jam swap`
and `jam eval` load. It starts from a policy (its training checkpoint: critic and optimizer too, or
a bare policy file) or from a fresh actor."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

from jam_agent.checkpoint import CheckpointError, load_policy, read_metadata
from jam_agent.policies import default_policy_path
from jam_bag import BagError
from jam_sim.config import ConfigError, ScenarioConfig

from ..learning.mappo import Learner
from ..learning.train import load_learner, new_learner, save_learner, train_on_batch
from .dataset import read_rollouts


def starting_point(policy: Optional[str], recipe: Optional[str], scenario: str = "paper_2v2") -> tuple[str, Optional[str]]:
    """The policy a loop starts from (None: the shipped default; "": an untrained actor) and its
    recipe: without one given, go on training a policy with the recipe that made it."""
    policy = policy if policy is not None else str(default_policy_path(scenario) or "")
    if recipe is None and policy:
        try:
            recipe = read_metadata(policy).get("recipe")
        except CheckpointError as err:
            raise ConfigError(str(err)) from None
    return policy, recipe


def initial_learner(cfg: ScenarioConfig, policy: Optional[str], seed: int) -> Learner:
    """From a training checkpoint (critic + optimizer too), a bare policy, or a fresh actor."""
    learner = new_learner(cfg, "mappo", seed)
    if policy:
        ckpt = load_policy(policy, cfg)
        if ckpt.extra and ckpt.metadata.get("strategy", "mappo") == "mappo":
            return load_learner(Path(policy), cfg, "mappo", seed)
        try:
            learner.actors[0].load_state_dict(ckpt.actor.state_dict())
        except RuntimeError:
            raise CheckpointError(f"{policy} has another actor architecture than recipe '{cfg.training.recipe}' "
                                  f"(it was trained with recipe '{ckpt.metadata.get('recipe', 'paper')}': pass "
                                  "--recipe accordingly)") from None
        if ckpt.actor.input_format != learner.actors[0].input_format:
            raise CheckpointError(f"{policy} reads its input as {ckpt.actor.input_format}; recipe "
                                  f"'{cfg.training.recipe}' trains {learner.actors[0].input_format}")
        learner.episodes = int(ckpt.metadata.get("training_episodes", "0"))
        stats, norm = learner.actor_input_stats, learner.actors[0].norm
        if stats is not None:  # continue the policy's frozen input statistics, weighted by what made them
            stats.mean = norm.mean.double().numpy().copy()
            stats.var = norm.std.double().numpy().copy() ** 2
            stats.count = float(learner.episodes * cfg.world.episode_steps * cfg.num_jammers)
    return learner


def train_on_bags(cfg: ScenarioConfig, bags: list, policy: Optional[str], seed: int, out_dir,
                  updates: int = 1) -> dict:
    """``updates`` PPO updates on every complete episode in ``bags``, starting from ``policy``
    (initial_learner; its schedules, e.g. the best recipe's LR annealing, count afresh from it);
    writes <out>/policy.safetensors (a training checkpoint: agents load it, and a next call goes on
    from it) and <out>/offline.json. ConfigError when no bag holds a complete episode (the dataset
    report says why each was left out), or ``out`` is a `jam train` run. ``warnings``: the episodes
    were acted by another policy than the one training starts from (PPO's ratios are then against
    another policy's log-probabilities, clipped as ever), or deterministically (the policy mean:
    PPO's gradient cannot move the mean on them, only the std)."""
    out = Path(out_dir)
    if updates < 1:
        raise ConfigError("--updates must be at least 1")
    if (out / "done.json").exists() or (out / "checkpoint.safetensors").exists():
        raise ConfigError(f"{out} is a jam train run: give --bags training its own --out")
    missing = [str(b) for b in bags if not (Path(b).is_dir() or (Path(b).is_file() and Path(b).suffix == ".mcap"))]
    if missing:  # a bag's own .mcap file is read as jam bag info reads it
        raise ConfigError(f"no bag directory or .mcap file {', '.join(missing)}")
    try:
        learner = initial_learner(cfg, policy, seed)
        start_version = read_metadata(policy)["version"] if policy else None  # checked by initial_learner
        batch, report = read_rollouts([Path(b) for b in bags], cfg, learner.actors[0].input_dim,
                                      states=learner.critic_kind != "beliefs")
    except (CheckpointError, BagError) as err:  # a bad --policy, not a bag: the user's arguments
        raise ConfigError(str(err)) from None
    if batch.num_episodes == 0:
        raise ConfigError(f"no complete episode to train on in {', '.join(map(str, bags))} ({report.line()})")
    acted = sorted(set(batch.versions))
    warnings = []
    if acted != [start_version]:
        warnings.append(f"the episodes were acted by policy version(s) {', '.join(acted)}, training starts from "
                        f"{start_version or 'an untrained actor'}: PPO's ratios are against the recorded log-probabilities")
    elif _acted_deterministically(learner, batch):  # a forward pass over the batch: only where it can tell
        warnings.append("the episodes were acted deterministically (the policy mean): PPO cannot move the mean on "
                        "them, only the std; record with stochastic agents (jam up --action-mode stochastic)")
    started_at = learner.episodes
    stats = [train_on_batch(learner, batch, cfg, seed, started_at) for _ in range(updates)]
    learner.episodes = started_at + batch.num_episodes  # the same episodes, however many updates
    out.mkdir(parents=True, exist_ok=True)
    version = save_learner(out / "policy.safetensors", learner, cfg, "mappo", "belief", seed)
    result = {"policy": str(out / "policy.safetensors"), "version": version, "started_from": policy or "",
              "dataset": report.line(), "episodes": batch.num_episodes, "acted_with": acted, "updates": updates,
              **{f"data_{k}": v for k, v in batch.metrics().items()},
              **{k: stats[-1][k] for k in ("value_loss", "approx_kl", "explained_variance") if k in stats[-1]},
              "warnings": warnings}
    result = {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in result.items()}  # JSON
    (out / "offline.json").write_text(json.dumps(result, indent=1))
    return result


def _acted_deterministically(learner: Learner, batch) -> bool:
    """Every recorded action is the starting actor's mean for its recorded input (to 1e-4 rad: the
    agents' float64 actor and this float32 one differ by far less; a sampled action by about the std)."""
    import numpy as np
    import torch

    x = torch.from_numpy(np.ascontiguousarray(batch.inputs.reshape(-1, batch.inputs.shape[-1])))
    with torch.no_grad():
        mean = learner.actors[0](x)[0].double().numpy().reshape(batch.actions.shape)
    return bool(np.allclose(mean, batch.actions, rtol=0.0, atol=1e-4))
