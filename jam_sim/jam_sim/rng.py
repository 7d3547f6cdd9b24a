"""Counter-free splitmix64 streams, one uint64 of state each, usable inside numba kernels.

Why our own generator: every (environment, jammer) needs an independent stream so that a batch
of E environments reproduces E single runs, and so that a live agent process (which owns only its
own jammer's filters) draws exactly the numbers the in-process path draws. splitmix64 passes
BigCrush (Steele, Lea, Flood 2014) and needs one word of state.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

# Stream kinds: the spawn key of numpy's SeedSequence separates them.
STREAM_WORLD = 0  # adversary initial headings and motion, per environment
STREAM_SENSING = 1  # bearing noise, per environment
STREAM_FILTER = 2  # particle filter of one jammer, per (environment, jammer)
STREAM_POLICY = 3  # action sampling of one jammer, per (environment, jammer)

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MUL1 = np.uint64(0xBF58476D1CE4E5B9)
_MUL2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_S1 = np.uint64(1)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53


def stream_seed(seed: int, kind: int, index: int = 0) -> np.uint64:
    """The initial state of stream (kind, index) of a run seeded with ``seed``."""
    ss = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(kind), int(index)))
    return ss.generate_state(1, dtype=np.uint64)[0]


def stream_seeds(seeds, kind: int, count: int = 1) -> np.ndarray:
    """States shaped (len(seeds), count): stream (kind, j) of each environment seed."""
    seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
    out = np.empty((seeds.shape[0], count), dtype=np.uint64)
    for e, s in enumerate(seeds):
        for j in range(count):
            out[e, j] = stream_seed(int(s), kind, j)
    return out


@nb.njit(cache=True, inline="always")
def next_u64(state, k):
    """Advance state[k] and return the next 64 random bits."""
    s = state[k] + _GOLDEN
    state[k] = s
    z = s
    z = (z ^ (z >> _S30)) * _MUL1
    z = (z ^ (z >> _S27)) * _MUL2
    return z ^ (z >> _S31)


@nb.njit(cache=True, inline="always")
def uniform(state, k):
    """A float64 on [0, 1) from the top 53 bits."""
    return float(next_u64(state, k) >> _S11) * _INV53


@nb.njit(cache=True, inline="always")
def uniform_open(state, k):
    """A float64 on (0, 1], safe for log()."""
    return (float(next_u64(state, k) >> _S11) + 1.0) * _INV53


def _ziggurat_tables(n: int = 256, r: float = 3.6541528853610088, v: float = 0.00492867323399):
    """Layer edges x[0..n] and f(x) for the Marsaglia-Tsang (2000) ziggurat of N(0, 1).

    Layer i is the box [0, x[i]] x [f(x[i]), f(x[i+1])] of area v; layer 0 is the base strip of
    pseudo-width v / f(r) whose part beyond r is the tail.
    """
    f = lambda t: math.exp(-0.5 * t * t)  # noqa: E731
    x = np.zeros(n + 1)
    x[0], x[1] = v / f(r), r
    for i in range(1, n - 1):
        x[i + 1] = math.sqrt(-2.0 * math.log(v / x[i] + f(x[i])))
    x[n] = 0.0
    return x, np.exp(-0.5 * x * x)


_ZIG_X, _ZIG_F = _ziggurat_tables()
_ZIG_R = float(_ZIG_X[1])
_MASK8 = np.uint64(0xFF)
_S8 = np.uint64(8)
_INV55 = 1.0 / 36028797018963968.0  # 2**-55


@nb.njit(cache=True, inline="always")
def normal(state, k):
    """One N(0, 1) draw (ziggurat: one 64-bit word and a table look-up ~99% of the time)."""
    while True:
        bits = next_u64(state, k)
        i = int(bits & _MASK8)
        # 55 bits -> u in [-1, 1): the sign comes for free
        u = float(bits >> _S8 >> _S1) * _INV55 * 2.0 - 1.0
        x = u * _ZIG_X[i]
        if abs(x) < _ZIG_X[i + 1]:
            return x
        if i == 0:
            # tail beyond r (Marsaglia 1964)
            while True:
                a = -math.log(uniform_open(state, k)) / _ZIG_R
                b = -math.log(uniform_open(state, k))
                if b + b >= a * a:
                    break
            return _ZIG_R + a if u > 0 else -(_ZIG_R + a)
        fy = _ZIG_F[i] + uniform(state, k) * (_ZIG_F[i + 1] - _ZIG_F[i])
        if fy < math.exp(-0.5 * x * x):
            return x


@nb.njit(cache=True)
def fill_normal(state, k, out):
    """Fill ``out`` (1-D) with N(0, 1) draws from stream state[k]."""
    for i in range(out.shape[0]):
        out[i] = normal(state, k)
