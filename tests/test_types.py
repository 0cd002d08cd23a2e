"""The type checker over src/cbfinc, as CI runs it: ``python -m mypy`` with the repository's
[tool.mypy] settings (pyproject.toml). It is in the default suite so that CI (.ci/run runs the
default suite) fails on a type error; a cold run took 35 s here (a fresh clone, as in CI), a
run with the cache in .mypy_cache (git-ignored) under 1 s.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "pyproject.toml"


def _mypy(*args: str) -> subprocess.CompletedProcess[str]:
    if importlib.util.find_spec("mypy") is None:
        pytest.fail("mypy is not installed: it is in the test extra (pip install -e '.[test]')")
    return subprocess.run([sys.executable, "-m", "mypy", "--config-file", str(CONFIG), *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_mypy_finds_no_errors_in_the_package():
    run = _mypy()  # the files of [tool.mypy]: src/cbfinc
    assert run.returncode == 0, f"mypy found errors:\n{run.stdout}{run.stderr}"
    assert "no issues found" in run.stdout


def test_mypy_reports_a_misuse_of_the_package(tmp_path):
    """The settings really check (no module is skipped): a wrong type and the old name of the
    motion check's field are both reported."""
    bad = tmp_path / "misuse.py"
    bad.write_text(
        "from cbfinc.geometry.motion import MotionCheckSettings\n"
        "resolution: str = MotionCheckSettings().resolution\n"
        "old = MotionCheckSettings(method='discrete')\n"
    )
    run = _mypy(str(bad))
    assert run.returncode == 1, run.stdout + run.stderr
    assert 'misuse.py:2: error: Incompatible types in assignment (expression has type "float"' \
        in run.stdout
    assert 'misuse.py:3: error: Unexpected keyword argument "method"' in run.stdout
