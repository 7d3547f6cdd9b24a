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
    from rclpy.exceptions import InvalidParameterTypeException, ParameterException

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
        wrong_type = isinstance(err, InvalidParameterTypeException)  # not a range error: rate:=0.0 is a float
        hint = " (a floating-point parameter: write e.g. 1.0, not 1)" if wrong_type and isinstance(default, float) else ""
        raise ParameterError(f"parameter '{name}': {err}{hint}") from None
    if choices and value not in choices:
        raise ParameterError(f"parameter '{name}' must be {' or '.join(choices)}, got '{value}'")
    return value


def refuse_unknown_parameters(node) -> None:
    """ParameterError naming each parameter given to ``node`` (-p, a params file) that it does not
    declare, with the closest declared names: rclpy ignores such a value, so a misspelt
    ``-p polcy_path:=...`` would otherwise start the node silently with its default. Call it after
    the node has declared all its parameters."""
    import difflib

    given = getattr(node, "_parameter_overrides", {})  # rclpy keeps no public list of the overrides
    unknown = sorted(n for n in given if not node.has_parameter(n) and not n.startswith("qos_overrides."))
    if unknown:
        known = sorted(node.list_parameters([], 0).names)  # depth 0: every declared name

        def named(n: str) -> str:
            near = difflib.get_close_matches(n, known, n=2)
            return f"'{n}'" + (f" (did you mean {' or '.join(near)}?)" if near else "")

        raise ParameterError(f"unknown parameter(s) {'; '.join(map(named, unknown))}; "
                             f"{node.get_name()} takes: {', '.join(known)}")
