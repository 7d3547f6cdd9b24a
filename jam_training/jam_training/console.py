"""Output of the `jam` commands: one JSON object on stdout (--json), or a table for people."""
from __future__ import annotations

import json
import sys

from jam_contract.records import json_safe


def print_json(result) -> None:
    print(json.dumps(json_safe(result)))


def emit(result: dict, as_json: bool, title: str) -> None:
    """``result`` as one JSON object, or as a metric/value table (nested dicts as dotted names)."""
    if as_json:
        print_json(result)
        return
    from rich.console import Console
    from rich.table import Table

    def rows(prefix, d):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from rows(f"{prefix}{k}.", v)
            else:
                yield f"{prefix}{k}", f"{v:,.3f}" if isinstance(v, float) else str(v)

    table_rows = list(rows("", result))
    console = Console()
    # widths chosen here, not by rich: it cuts names, or blanks values, in a narrow terminal. A name is
    # read whole while that leaves its value 12 columns (borders and padding take 7); past that both
    # fold. Long values (paths) fold, never cut.
    name_width = max([6] + [len(name) for name, _ in table_rows])
    value_width = max([5] + [len(value) for _, value in table_rows])
    name_width = max(6, min(name_width, console.width - 7 - min(12, value_width)))
    table = Table(title=title)
    table.add_column("metric", overflow="fold", width=name_width)
    table.add_column("value", justify="right", overflow="fold",
                     width=max(5, min(value_width, console.width - 7 - name_width)))
    for name, value in table_rows:
        table.add_row(name, value)
    console.print(table)


def note(prefix: str):
    """A progress callback printing ``prefix: message`` to stderr."""
    return lambda message: print(f"{prefix}: {message}", file=sys.stderr)


def err(*lines: str) -> None:
    for line in lines:
        print(line, file=sys.stderr, flush=True)


# The help of flags that many subcommands share, for those that give none of their own
COMMON_HELP = {
    "--json": "print exactly one JSON object on stdout instead of a table",
    "--no-progress": "no progress bar",
    "--seed": "run seed: episode k uses seed + k for every random stream (default: %(default)s)",
    "--seeds": "comma-separated seeds, one run each (default: %(default)s)",
    "--episodes": "episodes (default: %(default)s)",
    "--eval-episodes": "evaluation episodes per seed (default: %(default)s)",
    "--iterations": "record-train-swap iterations (default: %(default)s)",
    "--deterministic": "act with the policy mean instead of sampling",
    "--mode": "lockstep: every step waits for every agent's command; realtime: steps at --rate (default: %(default)s)",
    "--strategy": "what is trained (default: %(default)s)",
    "--scenario": "preset name or YAML file (default: %(default)s)",
    "--policy": "policy checkpoint file (.safetensors)",
}


def fill_common_help(parser) -> None:
    """Give every flag without a help text of its own the COMMON_HELP one, in every subcommand."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                fill_common_help(sub)
        elif action.help is None:
            action.help = next((COMMON_HELP[o] for o in action.option_strings if o in COMMON_HELP), None)
