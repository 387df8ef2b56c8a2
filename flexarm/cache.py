"""Where flexarm keeps what it can rebuild: a per-user cache folder, never its own package.

A library must not write into its installed package folder: pip's uninstall removes only
the files in the wheel's RECORD, and a folder left behind with only ``__pycache__`` in it
is a namespace package that hides a later editable install. numba's ``cache=True`` writes
its compiled kernels (``*.nbi``, ``*.nbc``) beside the source by default;
:func:`numba_cache` points them here instead.

The folder is ``platformdirs.user_cache_dir("flexarm")`` (``~/.cache/flexarm`` on Linux,
``$XDG_CACHE_HOME/flexarm`` where that is set), or the environment variable
``FLEXARM_CACHE_DIR``. Deleting it costs only a recompilation.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

#: The environment variable that moves the cache folder.
CACHE_VARIABLE = "FLEXARM_CACHE_DIR"


def cache_dir() -> Path:
    """The cache folder (not created): ``FLEXARM_CACHE_DIR``, or the platform's user cache."""
    chosen = os.environ.get(CACHE_VARIABLE)
    if chosen:
        return Path(chosen).expanduser()
    import platformdirs

    return Path(platformdirs.user_cache_dir("flexarm", appauthor=False))


@contextlib.contextmanager
def numba_cache() -> Iterator[Path]:
    """numba caches the functions compiled inside this block under ``cache_dir()/numba``.

    numba picks a function's cache folder when ``@njit(cache=True)`` decorates it, from
    ``numba.config.CACHE_DIR`` (its ``NUMBA_CACHE_DIR``) if set, else beside the source;
    the setting is changed only for the block, so that other numba code in the process keeps
    its own. A user's ``NUMBA_CACHE_DIR`` is respected. If the folder cannot be created, a
    fresh temporary folder takes its place, removed at a normal exit (compiled again in every
    process, but never written into the package).
    """
    from numba.core import config as numba_config

    config: Any = numba_config  # its settings are set from the environment at import
    previous = config.CACHE_DIR
    if previous:
        yield Path(previous)
        return
    folder = cache_dir() / "numba"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK):
            raise PermissionError(folder)
    except OSError:
        folder = Path(tempfile.mkdtemp(prefix="flexarm-numba-"))
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
    config.CACHE_DIR = str(folder)
    try:
        yield folder
    finally:
        config.CACHE_DIR = previous
