"""Belief encodings: how (beam angle, circular mean, circular variance) become the actor's input."""
from __future__ import annotations

import numpy as np

from jam_sim.angles import TWO_PI, wrap

ENCODINGS = ("paper", "wrapped", "cossin", "relative")


def features_per_adversary(encoding: str) -> int:
    return 3 if encoding == "cossin" else 2


def input_dim(encoding: str, num_adversaries: int) -> int:
    return 1 + features_per_adversary(encoding) * num_adversaries


def encode(beam: np.ndarray, mean: np.ndarray, var: np.ndarray, encoding: str) -> np.ndarray:
    """beam (...,), mean/var (..., M) -> (..., input_dim) float32.

    paper: [phi, mean_1 in [0, 2pi), var_1, ...] (paper section III-B);
    wrapped: mean in (-pi, pi], which has no jump straight ahead of the jammer;
    cossin: [phi, cos mean_1, sin mean_1, var_1, ...], continuous everywhere;
    relative: [phi, wrap(mean_1 - phi), var_1, ...], each belief as seen from the beam: the beam
    action that centres adversary i is the i-th feature itself.
    """
    beam = np.asarray(beam, dtype=np.float64)
    mean = np.asarray(mean, dtype=np.float64)
    var = np.clip(np.asarray(var, dtype=np.float64), 0.0, 1.0)  # 1 - R, off [0, 1] only by rounding
    if encoding == "paper":
        feats = [np.mod(mean, TWO_PI), var]
    elif encoding == "wrapped":
        feats = [wrap(mean), var]
    elif encoding == "cossin":
        feats = [np.cos(mean), np.sin(mean), var]
    elif encoding == "relative":
        feats = [wrap(mean - beam[..., None]), var]
    else:
        raise ValueError(f"unknown belief encoding '{encoding}'; choose one of {ENCODINGS}")
    per_adv = np.stack(feats, axis=-1).reshape(*mean.shape[:-1], -1)
    out = np.concatenate([beam[..., None], per_adv], axis=-1)
    return out.astype(np.float32)
