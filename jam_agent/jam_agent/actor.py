"""The shared actor (paper Fig. 2, Table II): MLP -> Gaussian mean and standard deviation.

The action is a real number added to the beam angle; the beam is then clipped to [-pi/2, pi/2]
(SPEC.md section 2). Log-probabilities are of the unclipped action, as PPO needs.
Acting is jam_agent.acting's (torch-free): the actor is frozen into float64 weights there, and
sampling noise comes from the jammer's own stream (jam_sim.rng), not torch's global generator, so a
live agent and the in-process batch draw identical actions. This module is what training needs.
"""
from __future__ import annotations

import math
from typing import Optional

import torch
from torch import nn

from jam_sim.config import PolicyConfig

from .acting import LOG_SQRT_2PI
from .observation import InputFormat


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
