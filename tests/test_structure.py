"""The shape of the code base: no module over 600 lines, no function over complexity 15 (ruff's C901,
mccabe), and the import layering of the packages and of jam_training's parts - checked on the
source (ast), without importing it.

Packages: jam_contract < jam_sim < jam_agent < jam_training, and jam_bag on jam_contract alone
(jam_interfaces, the generated messages, is below them all). jam_training's parts: see PARTS.
"""
from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Iterator, Optional

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 600
MAX_COMPLEXITY = 15
SKIP_DIRS = {".venv", "ros_ws", "build", "install", "log", "__pycache__", ".git"}

# package -> its source directory, and the project packages it may import
PACKAGES = {
    "jam_contract": ("jam_interfaces/jam_contract", set()),
    "jam_sim": ("jam_sim/jam_sim", {"jam_contract"}),
    "jam_agent": ("jam_agent/jam_agent", {"jam_contract", "jam_sim"}),
    "jam_bag": ("jam_bag/jam_bag", {"jam_contract"}),
    "jam_training": ("jam_training/jam_training", {"jam_contract", "jam_sim", "jam_agent", "jam_bag"}),
}
# a part of jam_training -> the parts it may import (its own modules always)
PARTS = {
    "strategies": set(),  # the strategy registry: plain data
    "console": set(),  # printing for the command line
    "learning": {"strategies"},
    "data": {"learning", "strategies"},
    "evaluation": {"learning", "data", "strategies"},
    "live": {"learning", "data", "strategies"},
    "experiments": {"learning", "data", "evaluation", "live", "strategies"},
    "marl": {"learning", "data", "evaluation", "experiments", "strategies"},
    "arguments": {"strategies", "console"},  # the jam command's flags
    "cli": {"arguments", "strategies", "console", "learning", "data", "evaluation", "live", "experiments", "marl"},
}


def python_files(*tops: str) -> Iterator[Path]:
    for top in tops:
        for path in sorted((ROOT / top).rglob("*.py")):
            if not SKIP_DIRS & set(path.relative_to(ROOT).parts):
                yield path


def project_files() -> list[Path]:
    return list(python_files(*sorted(p.name for p in ROOT.glob("jam_*") if p.is_dir()), "tests"))


# -- 1. module length ---------------------------------------------------------------------------
def test_no_module_is_over_600_lines():
    files = project_files()
    assert len(files) > 50  # the walk found the code base
    long = {str(f.relative_to(ROOT)): n for f in files if (n := len(f.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines (split them): {long}"


# -- 2. complexity --------------------------------------------------------------------------------
def test_no_function_is_over_complexity_15():
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(ruff).exists():
        pytest.fail("ruff is pinned in requirements.txt; run scripts/setup.sh")
    out = subprocess.run([ruff, "check", "--output-format", "concise", "--select", "C901", "--config",
                          f"lint.mccabe.max-complexity={MAX_COMPLEXITY}", "jam_sim", "jam_agent", "jam_bag",
                          "jam_training", "jam_interfaces", "tests"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


# -- 3. import layering ---------------------------------------------------------------------------
def module_name(path: Path) -> Optional[str]:
    """The dotted module name of a source file of one of PACKAGES, else None."""
    for package, (src, _) in PACKAGES.items():
        base = ROOT / src
        if path.is_relative_to(base):
            parts = [package, *path.relative_to(base).with_suffix("").parts]
            return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
    return None


def imports(source: str, module: str, is_package: bool) -> Iterator[tuple[int, str]]:
    """(line, absolute module) of every import in ``source``, functions' own imports included;
    ``from x import y`` gives x.y (y may be a module)."""
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for alias in node.names:
                yield node.lineno, f"{target}.{alias.name}" if alias.name != "*" else target


def part_of(module: str) -> Optional[str]:
    """The part of jam_training a module belongs to (None: the package itself or another package)."""
    parts = module.split(".")
    if parts[0] != "jam_training" or len(parts) < 2:
        return None
    return parts[1] if parts[1] in PARTS else None


def violations(source: str, module: str, is_package: bool = False) -> list[str]:
    """The imports of ``module`` (its source) that break the layering."""
    out = []
    own_package, own_part = module.split(".")[0], part_of(module)
    for line, target in imports(source, module, is_package):
        top = target.split(".")[0]
        if top not in PACKAGES or top == own_package and own_part is None:
            continue
        if top != own_package:
            if top not in PACKAGES[own_package][1]:
                out.append(f"{module}:{line} imports {target}: {own_package} may not import {top}")
            continue
        rest = target.split(".")[1:]
        if not rest:
            out.append(f"{module}:{line} imports {target}: import a part of jam_training, not the package")
            continue
        part = rest[0]
        if part not in PARTS:
            continue  # a name defined in jam_training/__init__.py
        if part != own_part and part not in PARTS[own_part]:
            out.append(f"{module}:{line} imports {target}: {own_part} may not import {part}")
    return out


def test_layering_checker_finds_upward_imports():
    """The check itself: an upward import, relative or absolute, in a function or not, is found."""
    learning = "from ..experiments.sweep import run_sweep\nfrom .mappo import Learner\n"
    assert violations(learning, "jam_training.learning.train") == [
        "jam_training.learning.train:1 imports jam_training.experiments.sweep.run_sweep: "
        "learning may not import experiments"]
    assert violations("def f():\n    import jam_training.cli\n", "jam_training.live.loop") == [
        "jam_training.live.loop:2 imports jam_training.cli: live may not import cli"]
    assert violations("from jam_training.evaluation import evaluate\n", "jam_agent.team")[0].endswith(
        "jam_agent may not import jam_training")
    assert violations("from . import swap\n", "jam_training.live", is_package=True) == []
    assert violations("from jam_sim.world import BatchedWorld\n", "jam_bag.reader") != []


def test_imports_follow_the_layering():
    checked, found = 0, []
    for path in python_files(*(src for src, _ in PACKAGES.values())):
        module = module_name(path)
        if module is None:
            continue
        checked += 1
        if module.startswith("jam_training.") and part_of(module) is None:
            found.append(f"{module}: not in a part of jam_training (add it to PARTS in tests/test_structure.py)")
        found += violations(path.read_text(), module, path.name == "__init__.py")
    assert checked > 40
    assert not found, "imports against the layering:\n" + "\n".join(found)


# -- the one strategy registry ----------------------------------------------------------------------
def test_the_registry_and_the_baseline_controllers_agree():
    from jam_agent.baselines import BASELINES as CONTROLLERS
    from jam_training.strategies import BASELINES, STRATEGIES, TRAINING_STRATEGIES

    assert set(BASELINES) == set(CONTROLLERS)
    for name in BASELINES:
        assert STRATEGIES[name].centralized == getattr(CONTROLLERS[name], "centralized", False), name
    assert TRAINING_STRATEGIES == ("mappo", "ippo", "nopf")
    assert {s.run_name for s in STRATEGIES.values() if s.trained} == set(TRAINING_STRATEGIES)


def test_the_numba_cache_key_covers_every_module_that_defines_kernels():
    """numba's disk cache checks only a kernel's own file: the cache directory is keyed by the
    modules with kernels (jam_sim.kernel_sources), which must list every one there is."""
    import jam_sim

    listed = {(p.parent.name, p.name) for p in jam_sim.kernel_sources()}  # source tree or install space
    with_kernels = {(pkg, p.name) for pkg in ("jam_sim", "jam_agent") for p in (ROOT / pkg / pkg).glob("*.py")
                    if "@nb.njit" in p.read_text() or "@numba.njit" in p.read_text()}
    assert with_kernels and with_kernels <= listed, sorted(with_kernels - listed)


def test_the_modules_kept_on_one_xdist_worker_are_those_with_a_module_fixture():
    """tests/conftest.py's SHARED_MODULE_FIXTURES is written by hand: a module that gains a module-scoped
    fixture must join it, or its tests set the fixture up on both workers."""
    import conftest

    with_one = {p.stem for p in (ROOT / "tests").glob("test_*.py")
                if re.search(r"@pytest\.fixture\(scope=\"module\"", p.read_text())}
    assert conftest.SHARED_MODULE_FIXTURES == with_one
