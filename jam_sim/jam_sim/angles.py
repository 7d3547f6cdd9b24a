"""Angle helpers. Convention: radians, CCW from +x (REP 103); wrap() maps to (-pi, pi]."""
from __future__ import annotations

import numba as nb
import numpy as np

# the contract's constants (jam_contract.angles), here for the core's modules
from jam_contract.angles import BEAM_LIMIT, BEARING_LIMIT, PI, TWO_PI  # noqa: F401


def wrap(a):
    """Wrap angles (scalar or array) to (-pi, pi]."""
    a = np.asarray(a, dtype=np.float64)
    w = np.mod(a + PI, TWO_PI) - PI  # in [-pi, pi)
    w = np.where(w == -PI, PI, w)
    return np.where((a > -PI) & (a <= PI), a, w)  # exact identity inside the range, as wrap_scalar


@nb.njit(cache=True, inline="always")
def wrap_scalar(a):
    if -PI < a <= PI:  # identity inside the range: (a + pi) % 2pi - pi is not exact there
        return a
    w = (a + PI) % TWO_PI - PI
    if w == -PI:
        return PI
    return w
