"""Every example of README.md and docs/*.md runs as written, so that none can rot.

How a block runs, and the few changes made to it (small budgets, installs left to CI), are
in tests/doc_examples.py. The README's library snippet also runs as a script in a fresh
environment (tests/test_packaging.py).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from doc_examples import KINDS, PAGES, ROOT, blocks, free_port, shell_script, small

RUNNABLE = [page for page in PAGES if any(b.kind in KINDS[:-1] for b in blocks(page))]
#: Entries of the checkout a reader's clone has (linked into each page's folder).
CLONE = ("README.md", "pyproject.toml", "mkdocs.yml", "flexarm", "urdf", "docs", "examples",
         "benchmarks", "CHANGELOG.md")


def test_every_block_names_its_kind():
    untagged = [b.id for page in PAGES for b in blocks(page) if b.kind not in KINDS]
    assert not untagged, f"fenced blocks without one of {KINDS}: {untagged}"


def test_the_small_budget_changes_only_budgets():
    assert small("flexarm tune --scenario a.toml --trials 200 --out x") == \
        "flexarm tune --scenario a.toml --trials 2 --out x --duration 1"
    assert small("flexarm sweep --vary joints.stiffness=100:1000:10 --out r --duration 5") \
        == "flexarm sweep --vary joints.stiffness=100:1000:2 --out r --duration 5"
    assert small("x = f(trials=30, out='a')") == "x = f(trials=2, out='a')"
    assert small("flexarm simulate --out out/n") == "flexarm simulate --out out/n"


def _clone(folder: Path) -> None:
    """A folder that looks like a clone: the checkout's entries linked in, ``tests`` copied
    (a script there may write beside itself), ``.venv`` the environment of this test."""
    folder.mkdir()
    for name in CLONE:
        (folder / name).symlink_to(ROOT / name)
    shutil.copytree(ROOT / "tests", folder / "tests",
                    ignore=shutil.ignore_patterns("__pycache__"))
    (folder / ".venv").symlink_to(Path(sys.prefix))


def _run(args: list[str], cwd: Path, what: str, timeout: float = 900) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    proc = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=env, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, (f"{what}: exit {proc.returncode}\n--- stdout\n"
                                  f"{proc.stdout[-4000:]}\n--- stderr\n{proc.stderr[-4000:]}")


@pytest.mark.slow
@pytest.mark.parametrize("page", RUNNABLE, ids=[str(p.relative_to(ROOT)) for p in RUNNABLE])
def test_the_examples_of_a_page_run_in_order(page, tmp_path):
    folder = tmp_path / "clone"
    _clone(folder)
    for n, block in enumerate(blocks(page)):
        if block.kind in ("bash", "sh"):
            script, _ = shell_script(block.text, free_port())
            path = folder / f"block{n}.sh"
            path.write_text(script)
            _run(["bash", str(path)], folder, block.id)
        elif block.kind == "python":
            path = folder / f"block{n}.py"
            path.write_text(small(block.text))
            _run([sys.executable, str(path)], folder, block.id)
        elif block.kind == "toml" and re.search(r"^\[project", block.text, re.M):
            tomllib.loads(block.text)  # a package's configuration: it parses
        elif block.kind == "toml":
            path = folder / f"block{n}.toml"
            path.write_text(block.text)
            _run([sys.executable, "-m", "flexarm", "simulate", "--scenario", str(path),
                  "--duration", "0.5", "--out", str(folder / "out" / f"block{n}")],
                 folder, block.id)
