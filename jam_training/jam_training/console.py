"""Output of the `jam` commands: one JSON object on stdout (--json), or a table for people."""
from __future__ import annotations

import json
import math
import sys


def json_safe(obj):
    """``obj`` with every non-finite float as None (JSON has no NaN or infinity)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def print_json(result) -> None:
    print(json.dumps(json_safe(result)))


def emit(result: dict, as_json: bool, title: str) -> None:
    """``result`` as one JSON object, or as a metric/value table (nested dicts as dotted names)."""
    if as_json:
        print_json(result)
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    table.add_column("metric", no_wrap=True)  # a name is read whole: only the value may fold
    table.add_column("value", justify="right", overflow="fold")  # long paths wrap, never cut

    def rows(prefix, d):
        for k, v in d.items():
            if isinstance(v, dict):
                rows(f"{prefix}{k}.", v)
            else:
                table.add_row(f"{prefix}{k}", f"{v:,.3f}" if isinstance(v, float) else str(v))
    rows("", result)
    Console().print(table)


def note(prefix: str):
    """A progress callback printing ``prefix: message`` to stderr."""
    return lambda message: print(f"{prefix}: {message}", file=sys.stderr)


def err(*lines: str) -> None:
    for line in lines:
        print(line, file=sys.stderr, flush=True)
