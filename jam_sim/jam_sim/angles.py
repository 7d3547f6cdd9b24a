"""Angle helpers. Convention: radians, CCW from +x (REP 103); wrap() maps to (-pi, pi]."""
from __future__ import annotations

import math

import numba as nb
import numpy as np

PI = math.pi
TWO_PI = 2.0 * math.pi
BEAM_LIMIT = PI / 2.0  # |beam angle| <= this: the beam stays in the front half-plane (SPEC.md section 2)
BEARING_LIMIT = PI + 1e-9  # |bearing| above this is no wrapped angle (round-off allowed): the filter refuses it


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
