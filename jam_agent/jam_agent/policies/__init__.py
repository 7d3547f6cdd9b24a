"""The shipped default policies, one per scenario: ``default_<scenario name>.safetensors``, trained
by this project's own trainer (jam train) and made the default by ``jam ship`` (see this README).

The files are looked up beside this module, i.e. where jam_agent is imported from: the colcon
install space for the nodes and ``jam``. ``jam ship`` writes to the repository's source tree
(:func:`source_policy_dir`); scripts/setup.sh (colcon build) installs the files from there.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Optional, Union

POLICY_DIR = Path(__file__).resolve().parent
DEFAULT_SCENARIO = "paper_2v2"
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")  # a scenario name that is safe as part of a file name


def _name(scenario) -> str:
    return str(getattr(scenario, "name", scenario))  # a ScenarioConfig, or its name


def default_policy_name(scenario) -> str:
    """The file name of ``scenario``'s shipped default (a ScenarioConfig or a scenario name);
    ValueError for a name that cannot be part of a file name."""
    name = _name(scenario)
    if not _NAME.fullmatch(name):
        raise ValueError(f"scenario name {name!r} cannot name a policy file (letters, digits, _ . - only)")
    return f"default_{name}.safetensors"


def default_policy_path(scenario: Union[str, object] = DEFAULT_SCENARIO) -> Optional[Path]:
    """The shipped default policy of ``scenario`` (a ScenarioConfig or a scenario name), None when
    none is shipped for it."""
    try:
        path = POLICY_DIR / default_policy_name(scenario)
    except ValueError:
        return None
    return path if path.is_file() else None


def _is_checkout(root: Path) -> bool:
    return (root / "jam_agent" / "setup.py").is_file() and (root / "jam_agent/jam_agent/policies").is_dir()


def repository_root(start: Optional[Path] = None) -> Optional[Path]:
    """The checkout holding jam_agent's sources (jam_agent/setup.py, jam_agent/jam_agent/policies/):
    $JAM_ROOT (env.sh exports it), else the first such ancestor of ``start`` (default: this module,
    in the source tree or in the checkout's colcon install space ros_ws/install/...), else of the
    venv env.sh activates ($VIRTUAL_ENV = <root>/.venv). None when there is none."""
    if os.environ.get("JAM_ROOT") and _is_checkout(Path(os.environ["JAM_ROOT"])):
        return Path(os.environ["JAM_ROOT"]).resolve()
    starts = [Path(start) if start is not None else POLICY_DIR]
    if os.environ.get("VIRTUAL_ENV"):
        starts.append(Path(os.environ["VIRTUAL_ENV"]))
    for s in starts:
        for root in Path(s).resolve().parents:
            if _is_checkout(root):
                return root
    return None


def source_policy_dir(start: Optional[Path] = None) -> Optional[Path]:
    """jam_agent/jam_agent/policies/ of the repository's source tree: where ``jam ship`` writes."""
    root = repository_root(start)
    return None if root is None else root / "jam_agent" / "jam_agent" / "policies"


def no_default_warning(scenario) -> str:
    """What an agent or ``jam eval`` says when ``scenario`` has no shipped default."""
    name = _name(scenario)
    return (f"no shipped default policy for scenario '{name}' ({POLICY_DIR / f'default_{name}.safetensors'}): "
            f"using an untrained seeded actor; give --policy (jam up, jam eval) or policy_path (agent node), e.g. "
            f"a trained run's results/runs/{name}/mappo_best/seed<k>/policy.safetensors, or ship one as the "
            f"default with `jam ship --scenario {name} --policy FILE`")
