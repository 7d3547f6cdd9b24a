"""Batched particle filters on the circle (SPEC.md section 4, paper section III-B).

One filter per (owner, adversary); an owner is one jammer in one environment and has its own
random stream, so the in-process batch and a live agent process draw the same numbers.
Per step: predict (p += N(0, p_p^2)), update with the approximate wrapped Gaussian in log space
(never NaN, never all-zero), summary (weighted circular mean and variance 1 - R), resample.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from jam_sim.angles import BEARING_LIMIT, TWO_PI
from jam_sim.config import FilterConfig
from jam_sim.rng import STREAM_FILTER, normal, stream_seed, uniform

INV_TWO_PI = 1.0 / TWO_PI
RESAMPLERS = {"multinomial": 0, "systematic": 1, "stratified": 2}


@nb.njit(cache=True, fastmath=False)
def _init_kernel(parts, rng):
    B, M, N = parts.shape
    for b in range(B):
        for m in range(M):
            for j in range(N):
                parts[b, m, j] = TWO_PI * uniform(rng, b)


@nb.njit(cache=True, inline="always")
def _resample_one(src, dst, w, inv_total, cdf, guide, rng, b, method):
    """Draw len(src) particles from src with probabilities w * inv_total (w need not be normalised).

    The CDF is kept scaled to [0, N], so that positions k + U compare without divisions.
    """
    N = src.shape[0]
    scale = inv_total * N
    acc = 0.0
    for j in range(N):
        acc += w[j]
        cdf[j] = acc * scale
    cdf[N - 1] = N * (1.0 + 1e-12)  # guard against round-off at the top
    if method == 0:
        # multinomial: i.i.d. uniforms through a guide table (Chen's index search), O(1) expected
        j = 0
        for k in range(N):
            while cdf[j] <= k:
                j += 1
            guide[k] = j
        for k in range(N):
            x = uniform(rng, b) * N
            j = guide[int(x)]
            while cdf[j] <= x:
                j += 1
            dst[k] = src[j]
    else:
        # systematic (one offset) or stratified (one offset per stratum): sorted positions
        u0 = uniform(rng, b)
        j = 0
        for k in range(N):
            x = k + (u0 if method == 1 else uniform(rng, b))
            while cdf[j] <= x:
                j += 1
            dst[k] = src[j]


# fastmath without reassociation and contraction: the sums keep their order, so a kernel gives the
# same numbers wherever LLVM put it (inlined in the serial or the parallel kernel, compiled now or
# loaded from numba's cache); with them, the last bits differed and so did the trajectories. No
# slower here: without SVML the loop is scalar cos / sin / exp calls either way (jam bench core).
_NO_REORDERING = {"nnan", "ninf", "nsz", "arcp", "afn"}


@nb.njit(cache=True, fastmath=_NO_REORDERING)
def _filter_one(parts, tmp, cdf, guide, rng, b, psi, missing, pp, inv2r):
    """Predict + update one filter in place; returns (circular mean, circular variance, 1 / sum of
    weights); the unnormalised weights are left in tmp.

    ``missing`` is decided by the caller: fastmath here may assume that no value is NaN.
    """
    N = parts.shape[0]
    for j in range(N):
        p = parts[j] + pp * normal(rng, b)
        parts[j] = p - TWO_PI * math.floor(p * INV_TWO_PI)
    C = 0.0
    S = 0.0
    if missing:  # no bearing this step: predict only, weights stay uniform
        for j in range(N):
            tmp[j] = 1.0
            C += math.cos(parts[j])
            S += math.sin(parts[j])
        return math.atan2(S, C), 1.0 - math.sqrt(C * C + S * S) / N, 1.0 / N
    maxlw = -1e300
    for j in range(N):
        d = psi - parts[j]
        d -= TWO_PI * math.floor(d * INV_TWO_PI + 0.5)  # L(x): wrapped difference
        lw = -d * d * inv2r
        tmp[j] = lw
        if lw > maxlw:
            maxlw = lw
    total = 0.0
    for j in range(N):
        # the largest term is exp(0) = 1, so the sum is >= 1: never all-zero, never NaN
        wj = math.exp(tmp[j] - maxlw)
        tmp[j] = wj
        total += wj
        C += wj * math.cos(parts[j])
        S += wj * math.sin(parts[j])
    inv = 1.0 / total
    return math.atan2(S, C), 1.0 - math.sqrt(C * C + S * S) * inv, inv


@nb.njit(cache=True, inline="always")
def _step_owner(parts, scratch, tmp, cdf, guide, bearings, rng, b, pp, inv2r, method, out_mean, out_var):
    """Every filter of owner b: predict, update, summary, resample."""
    for m in range(parts.shape[1]):
        psi = bearings[b, m]
        mean, var, inv = _filter_one(parts[b, m], tmp, cdf, guide, rng, b, psi, np.isnan(psi), pp, inv2r)
        out_mean[b, m] = mean
        out_var[b, m] = var
        _resample_one(parts[b, m], scratch, tmp, inv, cdf, guide, rng, b, method)
        parts[b, m, :] = scratch


@nb.njit(cache=True)
def _step_kernel(parts, scratch, bearings, rng, pp, pm, method, out_mean, out_var):
    N = parts.shape[2]
    tmp, cdf, guide = np.empty(N), np.empty(N), np.empty(N, dtype=np.int64)
    inv2r = 1.0 / (2.0 * pm * pm) if pm > 0 else 1e12
    for b in range(parts.shape[0]):
        _step_owner(parts, scratch, tmp, cdf, guide, bearings, rng, b, pp, inv2r, method, out_mean, out_var)


@nb.njit(cache=True, parallel=True)
def _step_kernel_parallel(parts, bearings, rng, pp, pm, method, out_mean, out_var):
    N = parts.shape[2]
    inv2r = 1.0 / (2.0 * pm * pm) if pm > 0 else 1e12
    for b in nb.prange(parts.shape[0]):
        scratch, tmp, cdf, guide = np.empty(N), np.empty(N), np.empty(N), np.empty(N, dtype=np.int64)
        _step_owner(parts, scratch, tmp, cdf, guide, bearings, rng, b, pp, inv2r, method, out_mean, out_var)


@nb.njit(cache=True)
def _estimate_kernel(parts, bearings, rng, pp, pm, out_mean, out_var, out_weights):
    """Predict + update without resampling (tests inspect weights); advances the same streams."""
    B, M, N = parts.shape
    cdf = np.empty(N)
    guide = np.empty(N, dtype=np.int64)
    inv2r = 1.0 / (2.0 * pm * pm) if pm > 0 else 1e12
    for b in range(B):
        for m in range(M):
            psi = bearings[b, m]
            mean, var, inv = _filter_one(parts[b, m], out_weights[b, m], cdf, guide, rng, b, psi, np.isnan(psi),
                                         pp, inv2r)
            out_weights[b, m] *= inv
            out_mean[b, m] = mean
            out_var[b, m] = var


class BatchedParticleFilter:
    """B owners x M adversaries x N particles. Owner b draws from its own stream rng[b]."""

    def __init__(self, num_owners: int, num_adversaries: int, cfg: FilterConfig, bearing_noise_std: float,
                 parallel: bool = False):
        self.B, self.M, self.N = int(num_owners), int(num_adversaries), int(cfg.num_particles)
        self.cfg = cfg
        self.process_noise_std = float(cfg.process_noise_std)
        self.bearing_noise_std = float(bearing_noise_std)
        self.method = RESAMPLERS[cfg.resampling]
        self.parallel = parallel
        self.particles = np.zeros((self.B, self.M, self.N))
        self._scratch = np.empty(self.N)
        self.rng = np.zeros(self.B, dtype=np.uint64)

    @staticmethod
    def owner_stream(seed: int, jammer: int) -> np.uint64:
        """The stream of jammer ``jammer`` in the environment seeded with ``seed``."""
        return stream_seed(seed, STREAM_FILTER, jammer)

    def reset(self, streams) -> None:
        """Uniform particles on [0, 2pi) drawn from each owner's stream (shape (B,) uint64)."""
        streams = np.asarray(streams, dtype=np.uint64).reshape(-1)
        if streams.shape[0] != self.B:
            raise ValueError(f"expected {self.B} stream states, got {streams.shape[0]}")
        self.rng[:] = streams
        _init_kernel(self.particles, self.rng)

    def _check(self, bearings) -> np.ndarray:
        bearings = np.asarray(bearings, dtype=np.float64)
        if bearings.shape != (self.B, self.M):
            raise ValueError(f"bearings must have shape {(self.B, self.M)}, got {bearings.shape}")
        if np.isinf(bearings).any():
            raise ValueError("bearings must be finite or NaN (missing)")
        # a bearing is an angle wrapped to (-pi, pi]: one far outside (1e300) would overflow the
        # likelihood to all-zero weights; the check is one pass over B x M numbers
        if (np.abs(bearings) > BEARING_LIMIT).any():
            worst = float(np.nanmax(np.abs(bearings)))
            raise ValueError(f"bearings must be angles in (-pi, pi] or NaN (missing); got one of magnitude {worst:g}")
        return bearings

    def step(self, bearings) -> tuple[np.ndarray, np.ndarray]:
        """One filter step with bearings (B, M) (NaN = missing). Returns circular (mean, variance)."""
        bearings = self._check(bearings)
        mean = np.empty((self.B, self.M))
        var = np.empty((self.B, self.M))
        pp, pm = self.process_noise_std, self.bearing_noise_std
        if self.parallel:
            _step_kernel_parallel(self.particles, bearings, self.rng, pp, pm, self.method, mean, var)
        else:
            _step_kernel(self.particles, self._scratch, bearings, self.rng, pp, pm, self.method, mean, var)
        return mean, var

    def predict_update(self, bearings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predict and update only (no resampling): (mean, variance, weights (B, M, N))."""
        bearings = self._check(bearings)
        mean = np.empty((self.B, self.M))
        var = np.empty((self.B, self.M))
        weights = np.empty((self.B, self.M, self.N))
        _estimate_kernel(self.particles, bearings, self.rng, self.process_noise_std, self.bearing_noise_std,
                         mean, var, weights)
        return mean, var, weights
