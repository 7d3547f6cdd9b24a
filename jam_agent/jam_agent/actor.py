"""The shared actor (paper Fig. 2, Table II): MLP -> Gaussian mean and standard deviation.

The action is a real number added to the beam angle; the beam is then clipped to [-pi/2, pi/2]
(SPEC.md section 2). Log-probabilities are of the unclipped action, as PPO needs.
Sampling noise comes from the jammer's own stream (jam_sim.rng), not torch's global generator,
so a live agent and the in-process batch draw identical actions.
"""
from __future__ import annotations

import math
from typing import Optional

import numba as nb
import numpy as np
import torch
from torch import nn

from jam_sim.angles import BEAM_LIMIT
from jam_sim.config import PolicyConfig
from jam_sim.rng import STREAM_POLICY, normal, stream_seed

from .observation import InputFormat

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, activation=nn.Tanh) -> nn.Sequential:
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), activation()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


def orthogonal_init(body: nn.Sequential, output_gain: float) -> None:
    """Orthogonal weights and zero biases (the PPO implementation detail of Engstrom et al. 2020 and
    on-policy MAPPO): gain sqrt(2) for hidden layers, ``output_gain`` for the last."""
    linears = [m for m in body if isinstance(m, nn.Linear)]
    for i, m in enumerate(linears):
        nn.init.orthogonal_(m.weight, gain=output_gain if i == len(linears) - 1 else math.sqrt(2.0))
        nn.init.zeros_(m.bias)


class InputNormalization(nn.Module):
    """(x - mean) / std with statistics kept as buffers: frozen into the policy file, set by the trainer."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


class Actor(nn.Module):
    """Actor input (..., input_dim) -> (mean, std) of the beam action, one per jammer.

    The input is [phi, belief of each adversary in ``encoding``] (or raw bearings), then, with
    ``cfg.jammer_index``, the one-hot index of the jammer among ``index_size``. The policy file
    records encoding, index size and the filters' process noise, so an agent builds exactly the input
    the policy was trained on.
    """

    def __init__(self, input_dim: int, cfg: PolicyConfig = PolicyConfig(), encoding: str = "paper",
                 index_size: int = 0, process_noise_std: Optional[float] = None):
        super().__init__()
        self.input_dim = int(input_dim)
        self.cfg = cfg
        self.encoding = encoding
        # the filters' p_p the policy was trained with (None: whatever the scenario says)
        self.process_noise_std = None if process_noise_std is None else float(process_noise_std)
        self.index_size = int(index_size) if cfg.jammer_index else 0
        self.adversary_order = cfg.adversary_order
        self.belief_velocity = cfg.belief_velocity
        state_std = cfg.log_std_mode == "state"
        self.norm = InputNormalization(self.input_dim) if cfg.input_normalization else None
        self.body = mlp(self.input_dim, tuple(cfg.actor_hidden), 2 if state_std else 1)
        if cfg.init == "orthogonal":
            orthogonal_init(self.body, output_gain=0.01)
        with torch.no_grad():  # small initial means, std = exp(log_std_init)
            last = self.body[-1]
            if cfg.init == "default":
                last.weight.mul_(0.01)
            last.bias.zero_()
            if state_std:
                last.bias[1] = cfg.log_std_init
        self.log_std = None if state_std else nn.Parameter(torch.full((1,), float(cfg.log_std_init)))

    @property
    def input_format(self) -> InputFormat:
        """Everything that decides how a team builds this actor's input from its filters."""
        return InputFormat(self.encoding, self.index_size, self.adversary_order, self.belief_velocity,
                           self.process_noise_std)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.body(x if self.norm is None else self.norm(x))
        mean = out[..., 0]
        log_std = out[..., 1] if self.log_std is None else self.log_std.expand_as(mean)
        log_std = log_std.clamp(self.cfg.log_std_min, self.cfg.log_std_max)
        return mean, log_std.exp()

    def mean_std(self, x: torch.Tensor) -> float:
        """The policy's standard deviation, averaged over the inputs ``x`` (no forward pass needed
        when it is a parameter: the update logs it every time, on the whole batch)."""
        if self.log_std is not None:
            return float(self.log_std.detach().clamp(self.cfg.log_std_min, self.cfg.log_std_max).exp().mean())
        with torch.no_grad():
            return float(self(x)[1].mean())

    def log_prob(self, x: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(log-probability of ``action``, entropy) under the current policy."""
        mean, std = self(x)
        z = (action - mean) / std
        logp = -0.5 * z * z - std.log() - LOG_SQRT_2PI
        entropy = 0.5 + LOG_SQRT_2PI + std.log()
        return logp, entropy


@nb.njit(cache=True)
def _mlp_forward(x, weights, biases, out):
    """Row-by-row MLP (tanh hidden layers) with a fixed summation order.

    Why not torch/BLAS here: their GEMM kernels pick blocking by batch size, so a row's result can
    differ in the last bit between a batch of 512 and a batch of 1. The live agent (batch 1) and
    the in-process batch must produce identical actions, so the frozen forward pass is explicit.
    The inner loop runs over output units (axpy form), which vectorises without reordering sums.
    """
    n_layers = len(weights)
    width = 1
    for k in range(n_layers):
        width = max(width, weights[k].shape[1])
    h = np.empty(width)
    g = np.empty(width)
    for b in range(x.shape[0]):
        d_in = x.shape[1]
        for i in range(d_in):
            h[i] = x[b, i]
        for k in range(n_layers):
            wk, bk = weights[k], biases[k]
            d_out = wk.shape[1]
            for j in range(d_out):
                g[j] = bk[j]
            for i in range(d_in):
                hi = h[i]
                for j in range(d_out):
                    g[j] += hi * wk[i, j]
            last = k == n_layers - 1
            for j in range(d_out):
                h[j] = g[j] if last else math.tanh(g[j])
            d_in = d_out
        for j in range(out.shape[1]):
            out[b, j] = h[j]


@nb.njit(cache=True)
def _draw_noise(rng, out):
    for b in range(out.shape[0]):
        out[b] = normal(rng, b)


class PolicyRunner:
    """Frozen actor for B owners (jammer x environment) with per-owner sampling streams."""

    def __init__(self, actor: Actor, num_owners: int, deterministic: bool = False):
        self.B = int(num_owners)
        self.set_actor(actor)
        self.deterministic = deterministic
        self.rng = np.zeros(self.B, dtype=np.uint64)
        self._noise = np.zeros(self.B)

    @staticmethod
    def owner_stream(seed: int, jammer: int) -> np.uint64:
        return stream_seed(seed, STREAM_POLICY, jammer)

    def set_actor(self, actor: Actor) -> None:
        """Freeze ``actor``'s current weights (float64 copies) for acting."""
        if not isinstance(actor.body[-1], nn.Linear) or any(
                not isinstance(m, (nn.Linear, nn.Tanh)) for m in actor.body):
            raise TypeError("PolicyRunner supports Linear/Tanh actors only")
        self.actor = actor.eval()
        ws, bs = nb.typed.List(), nb.typed.List()
        for m in actor.body:
            if isinstance(m, nn.Linear):
                ws.append(np.ascontiguousarray(m.weight.detach().double().numpy().T))
                bs.append(np.ascontiguousarray(m.bias.detach().double().numpy()))
        self._weights, self._biases = ws, bs
        self._log_std_bounds = (actor.cfg.log_std_min, actor.cfg.log_std_max)
        self._fixed_log_std = None if actor.log_std is None else float(actor.log_std.detach().double()[0])
        self._norm = None if actor.norm is None else (actor.norm.mean.detach().double().numpy().copy(),
                                                     actor.norm.std.detach().double().numpy().copy())

    def reset(self, streams) -> None:
        self.rng[:] = np.asarray(streams, dtype=np.uint64).reshape(-1)

    def forward(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean, std) of the frozen actor for inputs (B, D); batch-size independent to the bit."""
        x = np.ascontiguousarray(inputs, dtype=np.float64)
        if self._norm is not None:
            x = np.ascontiguousarray((x - self._norm[0]) / self._norm[1])
        out = np.empty((x.shape[0], 2 if self._fixed_log_std is None else 1))
        _mlp_forward(x, self._weights, self._biases, out)
        log_std = out[:, 1] if self._fixed_log_std is None else np.full(x.shape[0], self._fixed_log_std)
        return out[:, 0], np.exp(np.clip(log_std, *self._log_std_bounds))

    def act(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """inputs (B, D) -> (action, log_prob, mean, std), each (B,) float64.

        The noise is drawn even in deterministic mode, so that switching modes does not shift the
        random streams of later steps.
        """
        mean, std = self.forward(inputs)
        _draw_noise(self.rng, self._noise)
        z = np.zeros(self.B) if self.deterministic else self._noise
        action = mean + std * z
        log_prob = -0.5 * z * z - np.log(std) - LOG_SQRT_2PI
        return action, log_prob, mean, std


def apply_action(beam: np.ndarray, action: np.ndarray, max_slew: float = math.inf) -> np.ndarray:
    """New beam angle: beam + action (slew-limited), clipped to [-pi/2, pi/2]; NaN holds the beam."""
    if np.ndim(action) == 0 and np.ndim(beam) == 0:  # one agent's decision: the same rule in scalars
        a = 0.0 if math.isnan(action) else min(max(float(action), -max_slew), max_slew)
        return np.float64(min(max(float(beam) + a, -BEAM_LIMIT), BEAM_LIMIT))
    a = np.nan_to_num(np.asarray(action, dtype=np.float64), nan=0.0)
    a = np.clip(a, -max_slew, max_slew)
    return np.clip(np.asarray(beam, dtype=np.float64) + a, -BEAM_LIMIT, BEAM_LIMIT)
