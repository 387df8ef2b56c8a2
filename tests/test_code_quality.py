"""The tree stays lint-clean (ruff) and type-clean (mypy), as configured in pyproject.toml.

Both tools are in the ``test`` extra.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, check=False
    )


def test_ruff_finds_nothing():
    proc = _run("ruff", "check", "--no-cache", "flexarm", "tests", "benchmarks", "examples")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_mypy_finds_nothing(tmp_path):
    proc = _run("mypy", "--cache-dir", str(tmp_path / "mypy"), "flexarm")
    assert proc.returncode == 0, proc.stdout + proc.stderr
