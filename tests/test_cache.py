"""flexarm writes nothing into its own package folder: numba's compiled kernels go to the
per-user cache folder (flexarm.cache), so that an uninstall or a switch between a plain and
an editable install leaves nothing behind (tests/test_packaging.py checks the installs)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import flexarm

PACKAGE = Path(flexarm.__file__).parent
#: Loads the compiled kernel (a first call compiles it or loads it from the cache) and
#: prints λ(0), where numba's setting stands afterwards, and the folder numba caches the
#: kernel in (its dispatcher's cache locator).
KERNEL = ("from flexarm.fuzzy import note_gain_schedule; from flexarm.fuzzy.tables import "
          "active_kernel, kernel_module; print(note_gain_schedule().lambdas([0.0], [0.0])"
          "[0][0]); assert active_kernel() == 'numba'; import numba.core.config as c; "
          "print(repr(c.CACHE_DIR)); print(kernel_module().run_scaled._cache._cache_path)")


def _numba_files(folder: Path) -> dict[Path, int]:
    """The numba cache files under ``folder`` and their modification times [ns]."""
    return {p: p.stat().st_mtime_ns for pattern in ("*.nbi", "*.nbc")
            for p in folder.rglob(pattern)}


def _kernel(tmp_path, **variables):
    env = {k: v for k, v in os.environ.items()
           if k not in ("FLEXARM_CACHE_DIR", "NUMBA_CACHE_DIR", "FLEXARM_FUZZY_KERNEL")}
    env.update(variables)
    proc = subprocess.run([sys.executable, "-c", KERNEL], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.splitlines()


def test_the_kernels_are_cached_in_the_user_cache_folder_not_the_package(tmp_path):
    before = _numba_files(PACKAGE)
    cache = tmp_path / "cache"
    lam, setting, used = _kernel(tmp_path, FLEXARM_CACHE_DIR=str(cache))
    assert Path(used).parent == cache / "numba"
    assert float(lam) == flexarm.fuzzy.note_gain_schedule().lambdas([0.0], [0.0])[0][0]
    assert setting == "''"  # numba's own setting is restored for other code
    cached = _numba_files(cache / "numba")
    assert {p.suffix for p in cached} == {".nbi", ".nbc"}
    assert _numba_files(PACKAGE) == before  # nothing new or rewritten beside the source
    _kernel(tmp_path, FLEXARM_CACHE_DIR=str(cache))  # a second process loads them
    assert _numba_files(cache / "numba") == cached


def test_the_platform_cache_folder_is_the_default(tmp_path):
    _kernel(tmp_path, XDG_CACHE_HOME=str(tmp_path / "xdg"))
    assert _numba_files(tmp_path / "xdg" / "flexarm" / "numba")


def test_numba_cache_dir_of_the_user_is_respected(tmp_path):
    _, setting, _ = _kernel(tmp_path, NUMBA_CACHE_DIR=str(tmp_path / "mine"),
                            FLEXARM_CACHE_DIR=str(tmp_path / "flexarm"))
    assert setting == repr(str(tmp_path / "mine"))
    assert _numba_files(tmp_path / "mine") and not (tmp_path / "flexarm").exists()


def test_a_cache_folder_that_cannot_be_made_falls_back_to_a_temporary_one(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    before = _numba_files(PACKAGE)
    _, _, used = _kernel(tmp_path, FLEXARM_CACHE_DIR=str(blocker / "cache"))  # no mkdir
    assert Path(used).parent.name.startswith("flexarm-numba-")  # a temporary folder
    assert not Path(used).parent.exists()  # removed at exit
    assert _numba_files(PACKAGE) == before
