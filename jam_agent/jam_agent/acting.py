"""What an agent acts with, without torch: the frozen actor (FrozenActor: weights as float64 arrays,
from a policy file or from a trainer's torch Actor), its forward pass with a fixed summation order,
per-owner action sampling (PolicyRunner) and the beam rule (apply_action).

An agent process imports no torch (about 1.6 s of start-up and 300 MB of memory per process); the
trainer's Actor (jam_agent.actor) freezes into the same FrozenActor, so a live agent and the
in-process batch act identically.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numba as nb
import numpy as np

from jam_sim.angles import BEAM_LIMIT
from jam_sim.config import PolicyConfig
from jam_sim.rng import STREAM_POLICY, normal, stream_seed

from .observation import InputFormat

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass(frozen=True, eq=False)  # arrays: compared and hashed by identity
class FrozenActor:
    """An actor's weights for acting: each layer's W^T (in, out) and bias as float64, tanh between
    layers; the log-std (a fixed value, or the last layer's second output), its bounds; the input
    normalization (mean, std) if the actor has one; and the input format it reads."""

    input_dim: int
    input_format: InputFormat
    weights: tuple  # of (in, out) float64 arrays
    biases: tuple  # of (out,) float64 arrays
    log_std_bounds: tuple[float, float]
    fixed_log_std: Optional[float]
    norm: Optional[tuple[np.ndarray, np.ndarray]]

    @classmethod
    def of(cls, actor) -> "FrozenActor":
        """``actor`` itself, or a torch Actor's current weights, frozen."""
        if isinstance(actor, FrozenActor):
            return actor
        from torch import nn  # a torch Actor brings torch: importing it here costs nothing

        if not isinstance(actor.body[-1], nn.Linear) or any(not isinstance(m, (nn.Linear, nn.Tanh)) for m in actor.body):
            raise TypeError("PolicyRunner supports Linear/Tanh actors only")
        state = {k: v.detach().cpu().numpy() for k, v in actor.state_dict().items()}
        return cls.from_state(state, actor.cfg, actor.input_dim, actor.input_format)

    @classmethod
    def from_state(cls, state: dict, cfg: PolicyConfig, input_dim: int, input_format: InputFormat) -> "FrozenActor":
        """From an Actor's state_dict as arrays (a policy file's "actor." tensors); ValueError naming
        what is missing, unexpected or of the wrong shape for the architecture ``cfg`` describes."""
        sizes = [int(input_dim), *map(int, cfg.actor_hidden), 1 if cfg.log_std_mode == "parameter" else 2]
        expected = {}
        for k, (d_in, d_out) in enumerate(zip(sizes, sizes[1:])):
            expected[f"body.{2 * k}.weight"], expected[f"body.{2 * k}.bias"] = (d_out, d_in), (d_out,)
        if cfg.log_std_mode == "parameter":
            expected["log_std"] = (1,)
        if cfg.input_normalization:
            expected["norm.mean"] = expected["norm.std"] = (int(input_dim),)
        problems = [f"missing {k}" for k in expected if k not in state]
        problems += [f"unexpected {k}" for k in state if k not in expected]
        problems += [f"{k} has shape {tuple(np.shape(state[k]))}, expected {shape}" for k, shape in expected.items()
                     if k in state and tuple(np.shape(state[k])) != shape]
        if problems:
            raise ValueError("; ".join(problems))
        # through float32, as the torch Actor's parameters hold them: the same weights from any file
        f64 = {k: np.asarray(v, dtype=np.float32).astype(np.float64) for k, v in state.items()}
        layers = range(len(sizes) - 1)
        return cls(int(input_dim), input_format,
                   tuple(np.ascontiguousarray(f64[f"body.{2 * k}.weight"].T) for k in layers),
                   tuple(np.ascontiguousarray(f64[f"body.{2 * k}.bias"]) for k in layers),
                   (float(cfg.log_std_min), float(cfg.log_std_max)),
                   float(f64["log_std"][0]) if "log_std" in f64 else None,
                   (f64["norm.mean"].copy(), f64["norm.std"].copy()) if cfg.input_normalization else None)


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

    def __init__(self, actor, num_owners: int, deterministic: bool = False):
        self.B = int(num_owners)
        self.set_actor(actor)
        self.deterministic = deterministic
        self.rng = np.zeros(self.B, dtype=np.uint64)
        self._noise = np.zeros(self.B)

    @staticmethod
    def owner_stream(seed: int, jammer: int) -> np.uint64:
        return stream_seed(seed, STREAM_POLICY, jammer)

    def set_actor(self, actor) -> None:
        """Freeze ``actor``'s current weights (a FrozenActor, or a torch Actor: float64 copies) for acting."""
        frozen = FrozenActor.of(actor)
        self.actor = frozen
        ws, bs = nb.typed.List(), nb.typed.List()
        for w, b in zip(frozen.weights, frozen.biases):
            ws.append(w)
            bs.append(b)
        self._weights, self._biases = ws, bs
        self._log_std_bounds = frozen.log_std_bounds
        self._fixed_log_std = frozen.fixed_log_std
        self._norm = frozen.norm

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
