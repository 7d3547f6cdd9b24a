"""MAPPO with a centralized critic (and IPPO), paper section IV / Table II.

MAPPO: one shared actor for all jammers; one joint critic over the concatenated belief inputs
of all jammers whose target is the mean of the jammers' individual returns; every jammer's
policy gradient uses the joint advantage. IPPO: an actor and a critic per jammer, each on its own
input and its own reward. Episodes end at the time limit; the value after the last step is 0.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from jam_agent.actor import Actor, mlp
from jam_sim.config import PolicyConfig, TrainingConfig

from .rollouts import RolloutBatch


class Critic(nn.Module):
    def __init__(self, input_dim: int, cfg: PolicyConfig = PolicyConfig()):
        super().__init__()
        self.input_dim = int(input_dim)
        self.body = mlp(self.input_dim, tuple(cfg.critic_hidden), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x).squeeze(-1)


def gae(rewards: np.ndarray, values: np.ndarray, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimation over the last axis (time); terminal after the last step.

    rewards, values: (..., T). Returns (advantages, returns), returns = advantages + values.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    T = rewards.shape[-1]
    adv = np.zeros_like(rewards)
    last = np.zeros(rewards.shape[:-1])
    for t in range(T - 1, -1, -1):
        next_v = values[..., t + 1] if t + 1 < T else 0.0
        delta = rewards[..., t] + gamma * next_v - values[..., t]
        last = delta + gamma * lam * last
        adv[..., t] = last
    return adv, adv + values


@dataclass
class Learner:
    """Actor(s), critic(s) and their optimizer: MAPPO (shared) or IPPO (per jammer)."""

    actors: list[Actor]
    critics: list[Critic]
    optimizer: torch.optim.Optimizer
    mode: str = "mappo"
    updates: int = 0
    episodes: int = 0
    history: list = field(default_factory=list)

    @classmethod
    def create(cls, mode: str, actor_input_dim: int, num_jammers: int, pcfg: PolicyConfig, tcfg: TrainingConfig,
               seed: int) -> "Learner":
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            if mode == "mappo":
                actors = [Actor(actor_input_dim, pcfg)]
                critics = [Critic(actor_input_dim * num_jammers, pcfg)]
            elif mode == "ippo":
                actors = [Actor(actor_input_dim, pcfg) for _ in range(num_jammers)]
                critics = [Critic(actor_input_dim, pcfg) for _ in range(num_jammers)]
            else:
                raise ValueError(f"unknown learner mode '{mode}' (mappo | ippo)")
        opt = torch.optim.Adam([
            {"params": [p for a in actors for p in a.parameters()], "lr": tcfg.actor_lr},
            {"params": [p for c in critics for p in c.parameters()], "lr": tcfg.critic_lr},
        ], fused=True)  # fused CPU kernel: ~25 % less time per tiny gradient step
        return cls(actors, critics, opt, mode)

    def acting(self):
        """What a JammerTeam acts with: the shared actor, or the list of per-jammer actors."""
        return self.actors[0] if self.mode == "mappo" else list(self.actors)

    def values(self, batch: RolloutBatch) -> np.ndarray:
        """(N, T) joint values (MAPPO) or (N, T, W) per-jammer values (IPPO)."""
        with torch.no_grad():
            if self.mode == "mappo":
                return self.critics[0](torch.from_numpy(batch.critic_inputs())).double().numpy()
            x = torch.from_numpy(batch.inputs)
            return torch.stack([c(x[:, :, w]) for w, c in enumerate(self.critics)], dim=-1).double().numpy()

    def _groups(self, batch: RolloutBatch, tcfg: TrainingConfig) -> list[tuple]:
        """The independent learners of this update, each with its samples as flat tensors.

        MAPPO: one learner (shared actor, joint critic) over every jammer's samples, all with the
        joint advantage. IPPO: one learner per jammer on its own samples and its own reward.
        """
        N, T, W, D = batch.inputs.shape
        values = self.values(batch)
        f32 = lambda v: torch.from_numpy(np.ascontiguousarray(v).reshape(-1)).float()  # noqa: E731
        if self.mode == "mappo":
            adv, ret = gae(batch.rewards.mean(axis=-1), values, tcfg.discount, tcfg.gae_lambda)  # (N, T)
            critic_x = np.repeat(batch.critic_inputs()[:, :, None, :], W, axis=2).reshape(-1, W * D)
            parts = [(0, batch.inputs.reshape(-1, D), critic_x, batch.actions, batch.log_probs,
                      np.repeat(adv[..., None], W, axis=-1), np.repeat(ret[..., None], W, axis=-1))]
        else:
            parts = []
            for w in range(W):
                adv, ret = gae(batch.rewards[:, :, w], values[:, :, w], tcfg.discount, tcfg.gae_lambda)
                x = batch.inputs[:, :, w].reshape(-1, D)
                parts.append((w, x, x, batch.actions[:, :, w], batch.log_probs[:, :, w], adv, ret))
        groups = []
        for k, x, cx, a, lp, adv, ret in parts:
            adv_t = f32(adv)
            if tcfg.normalize_advantages:
                adv_t = (adv_t - adv_t.mean()) / (adv_t.std() + 1e-8)
            params = list(self.actors[k].parameters()) + list(self.critics[k].parameters())
            groups.append((self.actors[k], self.critics[k], params, torch.from_numpy(np.ascontiguousarray(x)),
                           torch.from_numpy(np.ascontiguousarray(cx)), f32(a), f32(lp), adv_t, f32(ret)))
        return groups

    def update(self, batch: RolloutBatch, tcfg: TrainingConfig, generator: torch.Generator) -> dict:
        N = batch.inputs.shape[0]
        groups = self._groups(batch, tcfg)
        mb = tcfg.minibatch_size
        # running sums stay tensors: one conversion at the end instead of five per gradient step
        sums = torch.zeros(5)
        steps = 0
        for _ in range(tcfg.epochs):
            for actor, critic, params, x, critic_x, a, old_lp, adv_t, ret_t in groups:
                perm = torch.randperm(x.shape[0], generator=generator)
                # gather once per epoch; minibatches are then contiguous slices (views)
                xs, cxs, as_, lps, advs, rets = (t[perm] for t in (x, critic_x, a, old_lp, adv_t, ret_t))
                for start in range(0, x.shape[0], mb):
                    sl = slice(start, start + mb)
                    logp, ent = actor.log_prob(xs[sl], as_[sl])
                    v = critic(cxs[sl])
                    ratio = torch.exp(logp - lps[sl])
                    s1 = ratio * advs[sl]
                    s2 = torch.clamp(ratio, 1 - tcfg.clip, 1 + tcfg.clip) * advs[sl]
                    actor_loss = -torch.min(s1, s2).mean() - tcfg.entropy_coef * ent.mean()
                    value_loss = (v - rets[sl]).pow(2).mean()
                    loss = actor_loss + tcfg.value_coef * value_loss
                    self.optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    if tcfg.max_grad_norm is not None:
                        nn.utils.clip_grad_norm_(params, tcfg.max_grad_norm, foreach=True)
                    self.optimizer.step()  # parameters without a gradient (other learners) are skipped
                    with torch.no_grad():
                        sums += torch.stack([actor_loss, value_loss, ent.mean(), (lps[sl] - logp).mean(),
                                             ((ratio - 1).abs() > tcfg.clip).float().mean()])
                    steps += 1
        stats = dict(zip(("actor_loss", "value_loss", "entropy", "approx_kl", "clip_frac"),
                         (sums / max(steps, 1)).tolist()))
        self.updates += 1
        self.episodes += N
        stats["gradient_steps"] = steps
        return stats

    # -- checkpoint state ----------------------------------------------------------------------
    def state_tensors(self) -> dict[str, torch.Tensor]:
        """Critic(s), extra actors (IPPO) and optimizer state as flat tensors (safetensors)."""
        out: dict[str, torch.Tensor] = {}
        for i, c in enumerate(self.critics):
            for k, v in c.state_dict().items():
                out[f"critic{i}.{k}"] = v
        for i, a in enumerate(self.actors[1:], start=1):
            for k, v in a.state_dict().items():
                out[f"actor{i}.{k}"] = v
        params = [p for g in self.optimizer.param_groups for p in g["params"]]
        for i, p in enumerate(params):
            st = self.optimizer.state.get(p, {})
            for k in ("exp_avg", "exp_avg_sq"):
                if k in st:
                    out[f"optim.{i}.{k}"] = st[k]
            if "step" in st:
                out[f"optim.{i}.step"] = torch.as_tensor(st["step"], dtype=torch.float64).reshape(1)
        return out

    def load_state_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        for i, c in enumerate(self.critics):
            c.load_state_dict({k.split(".", 1)[1]: v for k, v in tensors.items() if k.startswith(f"critic{i}.")})
        for i, a in enumerate(self.actors[1:], start=1):
            a.load_state_dict({k.split(".", 1)[1]: v for k, v in tensors.items() if k.startswith(f"actor{i}.")})
        params = [p for g in self.optimizer.param_groups for p in g["params"]]
        for i, p in enumerate(params):
            if f"optim.{i}.exp_avg" in tensors:
                self.optimizer.state[p] = {
                    "step": tensors[f"optim.{i}.step"].reshape(()).float(),
                    "exp_avg": tensors[f"optim.{i}.exp_avg"].clone(),
                    "exp_avg_sq": tensors[f"optim.{i}.exp_avg_sq"].clone(),
                }
