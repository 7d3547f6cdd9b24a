"""Static checks: pyflakes and bugbear findings (unused imports, undefined names, loop-variable
closures, ...) fail the suite."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(ruff).exists():
        pytest.fail("ruff is pinned in requirements.txt; run scripts/setup.sh")
    out = subprocess.run([ruff, "check", "--output-format", "concise", "jam_sim", "jam_agent", "jam_bag",
                          "jam_training", "jam_interfaces", "tests"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
