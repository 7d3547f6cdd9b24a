"""Angle helpers. Convention: radians, CCW from +x (REP 103); wrap() maps to (-pi, pi]."""
from __future__ import annotations

import math

import numba as nb
import numpy as np

PI = math.pi
TWO_PI = 2.0 * math.pi


def wrap(a):
    """Wrap angles (scalar or array) to (-pi, pi]."""
    a = np.asarray(a, dtype=np.float64)
    w = np.mod(a + PI, TWO_PI) - PI  # in [-pi, pi)
    return np.where(w == -PI, PI, w)


@nb.njit(cache=True, inline="always")
def wrap_scalar(a):
    w = (a + PI) % TWO_PI - PI
    if w == -PI:
        return PI
    return w
