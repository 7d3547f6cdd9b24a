"""MAPPO with a centralized critic (and IPPO), paper section IV / Table II, plus the options of the
training recipes (jam_sim/jam_sim/presets/recipes/; ``paper`` is Table II as published).

MAPPO: one shared actor for all jammers; one joint critic whose target is the mean of the jammers'
returns (or the team reward); every jammer's policy gradient uses the joint advantage. IPPO: an
actor and a critic per jammer, each on its own input and its own reward. Episodes end at the time
limit; the value after the last step is 0 (the global-state critic sees the time left).

Options (each a config field, all off in the paper recipe): separate actor/critic optimizers with
their own clipping, value normalization (running mean/std of the returns, as on-policy MAPPO's
ValueNorm), Huber value loss, orthogonal init, state-independent log-std, input normalization,
the jammer's one-hot index, minibatch count, learning-rate annealing, an entropy schedule, the team
reward and a critic on the true global state.
"""
from __future__ import annotations

import json
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from typing import Optional

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from jam_agent.actor import Actor, InputNormalization, mlp, orthogonal_init
from jam_sim.config import PolicyConfig, TrainingConfig
from jam_sim.world import team_rewards

from .rollouts import RolloutBatch


class Critic(nn.Module):
    def __init__(self, input_dim: int, cfg: PolicyConfig = PolicyConfig()):
        super().__init__()
        self.input_dim = int(input_dim)
        self.norm = InputNormalization(self.input_dim) if cfg.input_normalization else None
        self.body = mlp(self.input_dim, tuple(cfg.critic_hidden), 1)
        if cfg.init == "orthogonal":
            orthogonal_init(self.body, output_gain=1.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x if self.norm is None else self.norm(x)).squeeze(-1)


class RunningMeanStd:
    """Exact running mean and variance over every sample seen (Chan et al.'s parallel update)."""

    def __init__(self, shape=()):
        self.mean = np.zeros(shape)
        self.var = np.ones(shape)
        self.count = 0.0

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).reshape(-1, *self.mean.shape)
        n, m, v = x.shape[0], x.mean(axis=0), x.var(axis=0)
        if n == 0:
            return
        total = self.count + n
        delta = m - self.mean
        self.var = (self.var * self.count + v * n + delta ** 2 * self.count * n / total) / total
        self.mean = self.mean + delta * n / total
        self.count = total

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(self.var, 1e-8))

    def tensors(self, prefix: str) -> dict[str, torch.Tensor]:
        return {f"{prefix}.mean": torch.from_numpy(np.atleast_1d(self.mean).copy()),
                f"{prefix}.var": torch.from_numpy(np.atleast_1d(self.var).copy()),
                f"{prefix}.count": torch.tensor([self.count], dtype=torch.float64)}

    def load(self, tensors: dict[str, torch.Tensor], prefix: str) -> None:
        if f"{prefix}.count" in tensors:
            self.mean = tensors[f"{prefix}.mean"].double().numpy().reshape(self.mean.shape).copy()
            self.var = tensors[f"{prefix}.var"].double().numpy().reshape(self.var.shape).copy()
            self.count = float(tensors[f"{prefix}.count"][0])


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


def explained_variance(values: np.ndarray, returns: np.ndarray) -> float:
    """1 - Var(returns - values) / Var(returns): 1 is a perfect critic, 0 no better than a constant."""
    var = float(np.var(returns))
    return float("nan") if var == 0 else 1.0 - float(np.var(returns - values)) / var


def critic_inputs(batch: RolloutBatch, kind: str) -> np.ndarray:
    """(N, T, C): all jammers' actor inputs (beliefs), the global state, or both concatenated."""
    if kind != "beliefs" and batch.states is None:
        raise ValueError(f"critic_input '{kind}' needs the global state, which this batch does not hold")
    if kind == "beliefs":
        return batch.critic_inputs()
    if kind == "global_state":
        return batch.states
    return np.concatenate([batch.critic_inputs(), batch.states], axis=-1)


def critic_input_dim(kind: str, actor_input_dim: int, num_jammers: int, state_dim: int) -> int:
    return {"beliefs": actor_input_dim * num_jammers, "global_state": state_dim,
            "both": actor_input_dim * num_jammers + state_dim}[kind]


def _grad_norm(params) -> torch.Tensor:
    grads = [p.grad for p in params if p.grad is not None]
    return torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads])) if grads \
        else torch.zeros(())


def _adam(groups) -> torch.optim.Optimizer:
    return torch.optim.Adam(groups, fused=True)  # fused CPU kernel: ~25 % less time per tiny gradient step


def _actor_loss(actor, x, a, old_log_prob, adv, clip: float, entropy_coef: float):
    """PPO's clipped surrogate with the entropy bonus: (log_prob, entropy, ratio, loss)."""
    logp, ent = actor.log_prob(x, a)
    ratio = torch.exp(logp - old_log_prob)
    return logp, ent, ratio, -_surrogate(ratio, adv, clip).mean() - entropy_coef * ent.mean()


def _surrogate(ratio, adv, clip: float) -> torch.Tensor:
    """PPO's clipped surrogate of each sample."""
    return torch.min(ratio * adv, torch.clamp(ratio, 1 - clip, 1 + clip) * adv)


def _clipped_surrogate(actor, x, a, old_log_prob, adv, clip: float) -> torch.Tensor:
    """The clipped surrogate of each sample under the actor as it is now."""
    return _surrogate(torch.exp(actor.log_prob(x, a)[0] - old_log_prob), adv, clip)


def _without_gradients(forward, *args):
    with torch.no_grad():  # no_grad is per thread: the pool's thread needs its own
        return forward(*args)


def _value_loss(critic, cx, ret, tcfg: TrainingConfig) -> torch.Tensor:
    v = critic(cx)
    if tcfg.value_loss == "huber":
        return F.huber_loss(v, ret, delta=tcfg.huber_delta)
    return (v - ret).pow(2).mean()


def _value_backward(critic, cx, ret, tcfg: TrainingConfig) -> torch.Tensor:
    """The value loss, after the backward of value_coef times it (as the joint loss weights it)."""
    loss = _value_loss(critic, cx, ret, tcfg)
    (tcfg.value_coef * loss).backward()
    return loss


@dataclass
class Learner:
    """Actor(s), critic(s) and their optimizer(s): MAPPO (shared) or IPPO (per jammer)."""

    actors: list[Actor]
    critics: list[Critic]
    optimizers: list[torch.optim.Optimizer]
    mode: str = "mappo"
    critic_kind: str = "beliefs"
    updates: int = 0
    episodes: int = 0
    history: list = field(default_factory=list)
    value_norm: RunningMeanStd = field(default_factory=RunningMeanStd)
    actor_input_stats: RunningMeanStd = None
    critic_input_stats: RunningMeanStd = None
    # critic and actor of a minibatch on two threads (a run alone on the machine: jam train --threads)
    parallel_update: bool = False
    _threads: Optional[ThreadPoolExecutor] = field(default=None, repr=False)

    def _pool(self) -> ThreadPoolExecutor:
        if self._threads is None:
            self._threads = ThreadPoolExecutor(1, thread_name_prefix="critic")
        return self._threads

    def _by_halves(self, forward, *rows: torch.Tensor) -> torch.Tensor:
        """``forward(*rows)`` without gradients; with parallel_update, the first half of the rows on
        the second thread: the same numbers, row by row (a row's forward does not depend on the
        others'; test_recipes's threads test checks the runs are bit-identical either way)."""
        if not self.parallel_update or rows[0].shape[0] < 2:
            return forward(*rows)
        cut = rows[0].shape[0] // 2
        first = self._pool().submit(_without_gradients, forward, *(r[:cut] for r in rows))
        second = forward(*(r[cut:] for r in rows))
        return torch.cat([first.result(), second])

    @classmethod
    def create(cls, mode: str, actor_input_dim: int, num_jammers: int, pcfg: PolicyConfig, tcfg: TrainingConfig,
               seed: int, encoding: str = "paper", state_dim: int = 0,
               process_noise_std: Optional[float] = None) -> "Learner":
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            if mode == "mappo":
                actors = [Actor(actor_input_dim, pcfg, encoding, num_jammers, process_noise_std)]
                critics = [Critic(critic_input_dim(pcfg.critic_input, actor_input_dim, num_jammers, state_dim), pcfg)]
            elif mode == "ippo":
                actors = [Actor(actor_input_dim, pcfg, encoding, num_jammers, process_noise_std)
                          for _ in range(num_jammers)]
                critics = [Critic(actor_input_dim, pcfg) for _ in range(num_jammers)]
            else:
                raise ValueError(f"unknown learner mode '{mode}' (mappo | ippo)")
        actor_params = [p for a in actors for p in a.parameters()]
        critic_params = [p for c in critics for p in c.parameters()]
        if tcfg.separate_optimizers:
            opts = [_adam([{"params": actor_params, "lr": tcfg.actor_lr}]),
                    _adam([{"params": critic_params, "lr": tcfg.critic_lr}])]
        else:
            opts = [_adam([{"params": actor_params, "lr": tcfg.actor_lr},
                           {"params": critic_params, "lr": tcfg.critic_lr}])]
        learner = cls(actors, critics, opts, mode, pcfg.critic_input if mode == "mappo" else "beliefs")
        if pcfg.input_normalization:
            learner.actor_input_stats = RunningMeanStd((actor_input_dim,))
            learner.critic_input_stats = RunningMeanStd((critics[0].input_dim,))
        return learner

    @property
    def optimizer(self) -> torch.optim.Optimizer:
        """The (first) optimizer; with separate optimizers, the actor's."""
        return self.optimizers[0]

    def acting(self):
        """What a JammerTeam acts with: the shared actor, or the list of per-jammer actors."""
        return self.actors[0] if self.mode == "mappo" else list(self.actors)

    def _critic_x(self, batch: RolloutBatch) -> np.ndarray:
        return critic_inputs(batch, self.critic_kind)

    def values(self, batch: RolloutBatch, tcfg: TrainingConfig | None = None) -> np.ndarray:
        """(N, T) joint values (MAPPO) or (N, T, W) per-jammer values (IPPO), in return units."""
        with torch.no_grad():
            if self.mode == "mappo":
                cx = torch.from_numpy(np.ascontiguousarray(self._critic_x(batch)))
                v = self._by_halves(self.critics[0], cx).double().numpy()
            else:
                x = torch.from_numpy(batch.inputs)
                v = torch.stack([c(x[:, :, w]) for w, c in enumerate(self.critics)], dim=-1).double().numpy()
        if tcfg is not None and tcfg.value_normalization:
            v = v * self.value_norm.std + self.value_norm.mean
        return v

    @staticmethod
    def training_rewards(batch: RolloutBatch, tcfg: TrainingConfig) -> np.ndarray:
        """(N, T, W): what the learner optimises (the recorded rewards, or the team reward)."""
        if tcfg.train_reward in ("team", "team_all_jammed"):
            return team_rewards(batch.jammed, batch.num_jammers, all_jammed_bonus=tcfg.train_reward == "team_all_jammed")
        return batch.rewards

    def _groups(self, batch: RolloutBatch, tcfg: TrainingConfig) -> tuple[list[tuple], dict]:
        """The independent learners of this update, each with its samples as flat tensors.

        MAPPO: one learner (shared actor, joint critic) over every jammer's samples, all with the
        joint advantage. IPPO: one learner per jammer on its own samples and its own reward.
        """
        N, T, W, D = batch.inputs.shape
        values = self.values(batch, tcfg)
        rewards = self.training_rewards(batch, tcfg)
        f32 = lambda v: torch.from_numpy(np.ascontiguousarray(v).reshape(-1)).float()  # noqa: E731
        if self.mode == "mappo":
            adv, ret = gae(rewards.mean(axis=-1), values, tcfg.discount, tcfg.gae_lambda)  # (N, T)
            cx = self._critic_x(batch)
            critic_x = np.repeat(cx[:, :, None, :], W, axis=2).reshape(-1, cx.shape[-1])
            parts = [(0, batch.inputs.reshape(-1, D), critic_x, batch.actions, batch.log_probs,
                      np.repeat(adv[..., None], W, axis=-1), np.repeat(ret[..., None], W, axis=-1))]
            diag = {"explained_variance": explained_variance(values, ret)}
        else:
            parts = []
            evs = []
            for w in range(W):
                adv, ret = gae(rewards[:, :, w], values[:, :, w], tcfg.discount, tcfg.gae_lambda)
                x = batch.inputs[:, :, w].reshape(-1, D)
                parts.append((w, x, x, batch.actions[:, :, w], batch.log_probs[:, :, w], adv, ret))
                evs.append(explained_variance(values[:, :, w], ret))
            diag = {"explained_variance": float(np.mean(evs))}
        if tcfg.value_normalization:  # the targets of this update are standardised by stats including them
            self.value_norm.update(np.concatenate([p[6].reshape(-1) for p in parts]))
        groups = []
        for k, x, cx, a, lp, adv, ret in parts:
            adv_t = f32(adv)
            if tcfg.normalize_advantages:
                adv_t = (adv_t - adv_t.mean()) / (adv_t.std() + 1e-8)
            ret_t = f32((ret - self.value_norm.mean) / self.value_norm.std) if tcfg.value_normalization else f32(ret)
            groups.append((self.actors[k], self.critics[k], torch.from_numpy(np.ascontiguousarray(x)),
                           torch.from_numpy(np.ascontiguousarray(cx)), f32(a), f32(lp), adv_t, ret_t))
        with torch.no_grad():
            diag["policy_std"] = float(np.mean([actor.mean_std(x) for actor, _, x, *_ in groups]))
        return groups, diag

    def _schedule(self, tcfg: TrainingConfig, progress: float) -> float:
        """Set this update's learning rates; returns its entropy coefficient. progress in [0, 1)."""
        frac = max(0.0, 1.0 - progress) if tcfg.lr_annealing else 1.0
        lrs = [tcfg.actor_lr, tcfg.critic_lr]
        groups = [g for opt in self.optimizers for g in opt.param_groups]
        if tcfg.lr_annealing:
            for g, lr in zip(groups, lrs):
                g["lr"] = lr * frac
        if tcfg.entropy_coef_final is None:
            return tcfg.entropy_coef
        return tcfg.entropy_coef + (tcfg.entropy_coef_final - tcfg.entropy_coef) * min(max(progress, 0.0), 1.0)

    def _minibatch_size(self, n: int, tcfg: TrainingConfig) -> int:
        return math.ceil(n / tcfg.num_minibatches) if tcfg.num_minibatches else tcfg.minibatch_size

    def update_input_stats(self, batch: RolloutBatch) -> None:
        """After the update, so that the next batch is collected and trained with the same statistics."""
        if self.actor_input_stats is None:
            return
        self.actor_input_stats.update(batch.inputs.reshape(-1, batch.inputs.shape[-1]))
        cx = batch.inputs[:, :, 0] if self.mode == "ippo" else self._critic_x(batch)
        self.critic_input_stats.update(cx.reshape(-1, cx.shape[-1]))
        with torch.no_grad():
            for a in self.actors:
                a.norm.mean.copy_(torch.from_numpy(self.actor_input_stats.mean))
                a.norm.std.copy_(torch.from_numpy(self.actor_input_stats.std))
            for c in self.critics:
                c.norm.mean.copy_(torch.from_numpy(self.critic_input_stats.mean))
                c.norm.std.copy_(torch.from_numpy(self.critic_input_stats.std))

    def update(self, batch: RolloutBatch, tcfg: TrainingConfig, generator: torch.Generator,
               progress: float = 0.0) -> dict:
        """One PPO update on ``batch``; ``progress`` (episodes done / total) drives the schedules."""
        N = batch.inputs.shape[0]
        groups, diag = self._groups(batch, tcfg)
        entropy_coef = self._schedule(tcfg, progress)
        separate = len(self.optimizers) == 2
        # running sums stay tensors: one conversion at the end instead of seven per gradient step
        sums = torch.zeros(7)
        steps = 0
        for _ in range(tcfg.epochs):
            for actor, critic, x, critic_x, a, old_lp, adv_t, ret_t in groups:
                actor_params, critic_params = list(actor.parameters()), list(critic.parameters())
                mb = self._minibatch_size(x.shape[0], tcfg)
                perm = torch.randperm(x.shape[0], generator=generator)
                # gather once per epoch; minibatches are then contiguous slices (views)
                xs, cxs, as_, lps, advs, rets = (t[perm] for t in (x, critic_x, a, old_lp, adv_t, ret_t))
                for start in range(0, x.shape[0], mb):
                    sl = slice(start, start + mb)
                    for opt in self.optimizers:
                        opt.zero_grad(set_to_none=True)
                    actor_args = (actor, xs[sl], as_[sl], lps[sl], advs[sl], tcfg.clip, entropy_coef)
                    if self.parallel_update:
                        # the two networks share nothing: the critic's forward and backward on a second
                        # thread; each op on one thread as before, so the gradients are bit-identical
                        critic_done = self._pool().submit(_value_backward, critic, cxs[sl], rets[sl], tcfg)
                        logp, ent, ratio, actor_loss = _actor_loss(*actor_args)
                        actor_loss.backward()
                        value_loss = critic_done.result()
                    else:
                        logp, ent, ratio, actor_loss = _actor_loss(*actor_args)
                        value_loss = _value_loss(critic, cxs[sl], rets[sl], tcfg)
                        (actor_loss + tcfg.value_coef * value_loss).backward()
                    with torch.no_grad():
                        actor_norm, critic_norm = _grad_norm(actor_params), _grad_norm(critic_params)
                    if separate:
                        if tcfg.actor_max_grad_norm is not None:
                            nn.utils.clip_grad_norm_(actor_params, tcfg.actor_max_grad_norm, foreach=True)
                        if tcfg.critic_max_grad_norm is not None:
                            nn.utils.clip_grad_norm_(critic_params, tcfg.critic_max_grad_norm, foreach=True)
                    elif tcfg.max_grad_norm is not None:  # the paper recipe: one clip over both networks
                        nn.utils.clip_grad_norm_(actor_params + critic_params, tcfg.max_grad_norm, foreach=True)
                    for opt in self.optimizers:
                        opt.step()  # parameters without a gradient (other learners) are skipped
                    with torch.no_grad():
                        sums += torch.stack([actor_loss, value_loss, ent.mean(), (lps[sl] - logp).mean(),
                                             ((ratio - 1).abs() > tcfg.clip).float().mean(), actor_norm, critic_norm])
                    steps += 1
        stats = dict(zip(("actor_loss", "value_loss", "entropy", "approx_kl", "clip_frac", "actor_grad_norm",
                          "critic_grad_norm"), (sums / max(steps, 1)).tolist()))
        with torch.no_grad():  # the clipped surrogate on this batch after the update (0 before it)
            gains = [self._by_halves(partial(_clipped_surrogate, actor, clip=tcfg.clip), x, a, old_lp, adv_t).mean().item()
                     for actor, _, x, _, a, old_lp, adv_t, _ in groups]
            stats["surrogate_gain"] = float(np.mean(gains))
        self.update_input_stats(batch)
        self.updates += 1
        self.episodes += N
        stats.update(diag, gradient_steps=steps)
        return stats

    # -- checkpoint state ----------------------------------------------------------------------
    def state_tensors(self) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
        """Critic(s), extra actors (IPPO), running statistics and torch's own optimizer state_dicts,
        as flat tensors (safetensors) plus the JSON metadata that rebuilds the optimizer state."""
        out: dict[str, torch.Tensor] = {}
        for i, c in enumerate(self.critics):
            for k, v in c.state_dict().items():
                out[f"critic{i}.{k}"] = v
        for i, a in enumerate(self.actors[1:], start=1):
            for k, v in a.state_dict().items():
                out[f"actor{i}.{k}"] = v
        out.update(self.value_norm.tensors("valuenorm"))
        if self.actor_input_stats is not None:
            out.update(self.actor_input_stats.tensors("actorstats"))
            out.update(self.critic_input_stats.tensors("criticstats"))
        layout = []
        for j, opt in enumerate(self.optimizers):
            sd = opt.state_dict()
            for idx, st in sd["state"].items():
                for name, v in st.items():
                    out[f"optim{j}.{idx}.{name}"] = torch.as_tensor(v).reshape(-1) if torch.is_tensor(v) \
                        else torch.tensor([float(v)], dtype=torch.float64)
            layout.append({"param_groups": sd["param_groups"],
                           "state": {str(idx): sorted(st) for idx, st in sd["state"].items()}})
        return out, {"optimizer_state": json.dumps(layout)}

    def load_state_tensors(self, tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> None:
        for i, c in enumerate(self.critics):
            c.load_state_dict({k.split(".", 1)[1]: v for k, v in tensors.items() if k.startswith(f"critic{i}.")})
        for i, a in enumerate(self.actors[1:], start=1):
            a.load_state_dict({k.split(".", 1)[1]: v for k, v in tensors.items() if k.startswith(f"actor{i}.")})
        self.value_norm.load(tensors, "valuenorm")
        if self.actor_input_stats is not None:
            self.actor_input_stats.load(tensors, "actorstats")
            self.critic_input_stats.load(tensors, "criticstats")
        layout = json.loads(metadata.get("optimizer_state", "[]"))
        if len(layout) != len(self.optimizers):
            raise ValueError(f"checkpoint holds {len(layout)} optimizer state(s), this recipe has {len(self.optimizers)}")
        for j, (opt, lay) in enumerate(zip(self.optimizers, layout)):
            state = {}
            for idx, names in lay["state"].items():
                state[int(idx)] = {}
                for name in names:
                    t = tensors[f"optim{j}.{idx}.{name}"]
                    state[int(idx)][name] = t.reshape(()) if name == "step" else t.reshape(
                        self._param_shape(opt, int(idx)))
            opt.load_state_dict({"state": state, "param_groups": lay["param_groups"]})

    @staticmethod
    def _param_shape(opt: torch.optim.Optimizer, idx: int) -> torch.Size:
        params = [p for g in opt.param_groups for p in g["params"]]
        return params[idx].shape
