"""Typed parameter declarations for the system's nodes (rcl_interfaces ParameterDescriptor).

rclpy enforces a descriptor's type and range when the parameter is declared or set: a bad value
given with ``-p name:=value`` is refused with a message that names the parameter. ``read_only``
parameters are fixed at start-up (rclpy refuses ``ros2 param set`` on them).
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

INT_MAX = 2 ** 31 - 1


class ParameterError(ValueError):
    """A start-up parameter of the wrong type, out of range, or not one of its choices; names it."""


def declare(node, name: str, default: Any, description: str, *, read_only: bool = True,
            low: Optional[float] = None, high: Optional[float] = None, choices: Optional[Sequence[str]] = None):
    """Declare ``name`` with the type of ``default`` and return its value. A value outside
    ``choices`` (strings) or the range raises ParameterError naming the parameter."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.exceptions import ParameterException

    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        desc.additional_constraints = "one of: " + ", ".join(choices)
    if low is not None or high is not None:
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise TypeError(f"a range needs a numeric parameter ({name})")
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(low if low is not None else -INT_MAX - 1),
                                               to_value=int(high if high is not None else INT_MAX), step=1)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(low if low is not None else -1e308),
                                                            to_value=float(high if high is not None else 1e308),
                                                            step=0.0)]
    try:
        value = node.declare_parameter(name, default, desc).value
    except ParameterException as err:  # type or range: rclpy's message names the parameter
        raise ParameterError(f"parameter '{name}': {err}") from None
    if choices and value not in choices:
        raise ParameterError(f"parameter '{name}' must be {' or '.join(choices)}, got '{value}'")
    return value
