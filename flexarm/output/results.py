"""Writing a run to disk: ``metrics.json`` and ``timeseries.csv``, never half-written.

Every file is written to a temporary file in its destination folder and renamed into
place, so an interrupted run leaves either the old file or the new one; an output folder
is built beside its destination and renamed into place whole
(:func:`staged_output_dir`), so it is never a mixture of two runs or a part of one.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from flexarm.errors import ExportError
from flexarm.result import SimulationResult


@contextlib.contextmanager
def _uninterrupted() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM back for the few renames that commit an output.

    The command line turns both into exceptions (flexarm.cli.commands); one raised between
    moving the previous ``out`` aside and renaming the new one onto it would leave neither.
    A signal received meanwhile is raised again as soon as the block ends.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda signum, frame: received.append(signum)) for s in held}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for signum in received:
            signal.raise_signal(signum)


def followed(path: Path) -> Path:
    """``path``, or where it points if it is a symbolic link (links of links followed).

    Renaming a finished file or folder onto a link would replace the link itself: the
    results would not go where the link points, and the link would be gone. So outputs
    are staged beside, and renamed onto, the link's target; the link stays.
    """
    path = Path(path)
    return Path(os.path.realpath(path)) if path.is_symlink() else path


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds.

    A ``path`` that is a symbolic link is written where it points (:func:`followed`).
    """
    path = followed(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
    except OSError as exc:
        raise ExportError(f"cannot write {path}: {exc}") from exc
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # a result to share; mkstemp creates files 0600
        with _uninterrupted():
            os.replace(tmp, path)
    except OSError as exc:
        raise ExportError(f"cannot write {path}: {exc}") from exc
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def check_output_dir(out: Path, overwrite: bool) -> None:
    """Refuse an output folder that would mix old and new results (no side effects).

    Raises:
        ExportError: ``out`` is a file, or a non-empty folder without ``overwrite``.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ExportError(f"{out} exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise ExportError(f"{out} exists and is not empty; choose another --out or --overwrite")


def check_output_file(path: Path, overwrite: bool) -> None:
    """Refuse to replace an existing file without ``overwrite`` (no side effects).

    Raises:
        ExportError: ``path`` is a folder, or exists without ``overwrite``.
    """
    path = Path(path)
    if path.is_dir():
        raise ExportError(f"{path} is a folder; give a file name")
    if path.exists() and not overwrite:
        raise ExportError(f"{path} exists; choose another file or --overwrite")


@contextlib.contextmanager
def staged_output_dir(out: Path, overwrite: bool) -> Iterator[Path]:
    """Yield an empty staging folder beside ``out``; on success it becomes ``out`` whole.

    Everything a command writes goes into the staging folder (a hidden
    ``.NAME.*.partial`` beside ``out``); only when the block succeeds is it renamed onto
    ``out`` (an existing ``out``, allowed by :func:`check_output_dir`, is moved aside
    first and removed after). So ``out`` is at any moment either what it was before or
    the complete new result, never a mixture or a part: a failure removes the staging
    folder, and a process killed outright (SIGKILL) leaves at most the hidden staging
    folder, which no later command reads. An ``out`` that is a symbolic link is
    followed: the results replace the folder it points to, and the link stays.

    Raises:
        ExportError: as :func:`check_output_dir`, or the folders cannot be created or
            renamed.
    """
    out = followed(out)
    check_output_dir(out, overwrite)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".partial"))
    except OSError as exc:
        raise ExportError(f"cannot create {out}: {exc}") from exc
    try:
        yield stage
        check_output_dir(out, overwrite)  # nothing appeared there meanwhile
        os.chmod(stage, 0o755)  # a result to share; mkdtemp creates folders 0700
        old = None
        with _uninterrupted():
            if out.exists():
                old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.",
                                            suffix=".old"))
                os.replace(out, old / out.name)
            try:
                os.replace(stage, out)
            except OSError:
                if old is not None:
                    os.replace(old / out.name, out)  # the previous results go back
                raise
            if old is not None:
                shutil.rmtree(old)
    except OSError as exc:
        raise ExportError(f"cannot write {out}: {exc}") from exc
    finally:
        if stage.exists():
            shutil.rmtree(stage)


def write_json(data: Any, path: Path) -> None:
    """Write ``data`` as indented JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def timeseries_columns(result: SimulationResult) -> dict[str, np.ndarray]:
    """The columns of ``timeseries.csv``, by name, in order.

    ``t``; ``q1..``, ``dq1..``, ``qm1..``, ``dqm1..``, ``tau1..``; the output ``x, y, vx,
    vy`` (task names); the reference-model output ``x_ref, .., vx_ref, ..``; the desired
    ``x_d, y_d``; then the controller's logged quantities; then, for a run with noise,
    disturbances or limits, its :attr:`~flexarm.result.SimulationResult.perturbations`
    (``tau_cmd1..``, ``saturated``, ``noise_q1..``).
    """
    cols: dict[str, np.ndarray] = {"t": result.t}
    for name, arr in (
        ("q", result.q),
        ("dq", result.dq),
        ("qm", result.qm),
        ("dqm", result.dqm),
        ("tau", result.tau),
    ):
        for j in range(arr.shape[1]):
            cols[f"{name}{j + 1}"] = arr[:, j]
    names = result.task_names
    output = list(names) + [f"v{a}" for a in names]
    for i, name in enumerate(output):
        cols[name] = result.y[:, i]
    for i, name in enumerate(output):
        cols[f"{name}_ref"] = result.y_ref[:, i]
    for i, name in enumerate(names):
        cols[f"{name}_d"] = result.p_d[:, i]
    cols.update(result.logs)
    cols.update(result.perturbations)
    return cols


#: Rows formatted at a time: a long run's table is never copied whole (a 2 400 s run,
#: 240 001 rows of 37 columns, would be a 71 MB copy before its 100 MB of text).
_CSV_ROWS = 10_000


def write_timeseries(result: SimulationResult, path: Path) -> None:
    """Write :func:`timeseries_columns` as CSV with a header row, atomically."""
    cols = timeseries_columns(result)
    _write_csv(list(cols), list(cols.values()), path)


def write_columns(names: list[str], table: np.ndarray, path: Path) -> None:
    """The CSV format of every time series: a header row, then rows of ``%.10g``."""
    table = np.asarray(table)
    _write_csv(names, [table[:, j] for j in range(table.shape[1])], path)


def _write_csv(names: list[str], columns: list[np.ndarray], path: Path) -> None:
    """``names`` as the header row, then the columns' rows, _CSV_ROWS at a time."""
    rows = len(columns[0]) if columns else 0
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as handle:
        handle.write(",".join(names) + "\n")
        for start in range(0, rows, _CSV_ROWS):
            block = np.column_stack([c[start : start + _CSV_ROWS] for c in columns])
            np.savetxt(handle, block, delimiter=",", fmt="%.10g")
