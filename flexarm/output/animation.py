"""Self-contained HTML animations of a run: the arm moving along its path, in meshcat.

:func:`write_html` turns a :class:`~flexarm.result.SimulationResult` into one HTML file
that opens offline in any browser and plays with meshcat's animation controls (play,
pause, reset, time scrubber, playback rate). The scene (:mod:`flexarm.output.scene`) shows

* the arm's visual geometry from its URDF, placed by Pinocchio (``buildGeomFromUrdf`` and
  :class:`pinocchio.visualize.MeshcatVisualizer`); a URDF without visuals gets a fallback
  drawn from the kinematic chain (cylinders between successive joint origins, a disc at
  each joint, a sphere at the end effector);
* the desired path (green) and the end-effector trace (black) as lines, and the desired
  point p_d(t) as a moving green ball;
* the joint elasticity: a thin red pointer per joint at the motor-side angle, drawn
  beside the link at q with the deflection exaggerated, at angle q + s (q_m − q); the
  scale s is printed in the legend (the note's nominal arm deflects by 0.015 rad at the
  95th percentile, 0.07 rad at most).

Size: one key frame per ``1/fps`` s of playback (``speed`` simulated seconds per playback
second), only moving objects animated, floats packed in single precision (≈ 7 digits:
sub-millimetre on a 10 m arm). The note's 60 s run at 30 fps is about 2 MB.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexarm.arm import Arm
from flexarm.errors import ExportError
from flexarm.output.offline import import_meshcat
from flexarm.output.results import atomic_path
from flexarm.output.scene import scene_html, visual_model
from flexarm.result import SimulationResult

#: Target of the automatic deflection scale: the 95th percentile of |q_m − q| is drawn
#: at about this angle [rad] (≈ 14°), on a 1-2-5 scale of whole factors >= 1.
DEFLECTION_TARGET = 0.25

#: At ~0.7 kB per key frame (docs/animation.md) this is a 70 MB page, about what a
#: browser still plays smoothly; the limit stops a mistyped fps from filling memory.
MAX_FRAMES = 100_000


@dataclass(frozen=True)
class AnimationInfo:
    """What :func:`write_html` wrote.

    Attributes:
        path: the HTML file.
        frames: number of key frames.
        fps: key frames per second of playback [1/s].
        speed: simulated seconds per second of playback.
        duration_s: playback length [s].
        deflection_scale: the factor s of the motor pointers, drawn at q + s (q_m − q).
        fallback_geometry: True if the URDF had no visuals and the chain was drawn instead.
        size_bytes: size of the file [bytes].
    """

    path: Path
    frames: int
    fps: float
    speed: float
    duration_s: float
    deflection_scale: float
    fallback_geometry: bool
    size_bytes: int


def write_html(
    result: SimulationResult,
    arm: Arm,
    path: str | Path,
    fps: float = 30.0,
    speed: float = 1.0,
    *,
    deflection_scale: float | None = None,
    title: str | None = None,
) -> AnimationInfo:
    """Write a self-contained HTML animation of a run (meshcat, offline, no server).

    Args:
        result: the simulated run; ``result.q`` and ``result.qm`` must have ``arm.nq``
            columns.
        arm: the arm that was simulated (its URDF supplies the geometry).
        path: the HTML file to write (atomically; parent folders are created).
        fps: key frames per second of playback [1/s], > 0; the run is resampled to it.
        speed: simulated seconds per second of playback, > 0 (2.0 plays twice as fast).
        deflection_scale: factor s of the motor pointers, drawn at q + s (q_m − q); > 0.
            ``None`` picks a 1-2-5 factor that draws the 95th percentile of the
            deflection at about :data:`DEFLECTION_TARGET` rad.
        title: first line of the legend; default names the controller and the run length.

    Returns:
        What was written (frames, the deflection scale used, the file size).

    Raises:
        ExportError: meshcat does not import (a broken install), a bad
            argument, a result that does not fit the arm, a URDF whose visuals cannot be
            loaded, or a file that cannot be written; the message names the file.
    """
    path = Path(path)
    where = f"cannot write the animation {path}"
    page, frames, fps, speed, scale, fallback = _page(
        result, arm, fps, speed, deflection_scale, title, where
    )
    with atomic_path(path) as tmp:
        try:
            tmp.write_text(page, encoding="utf-8")
        except OSError as exc:
            raise ExportError(f"{where}: {exc}") from exc
    return AnimationInfo(
        path=path,
        frames=frames,
        fps=fps,
        speed=speed,
        duration_s=(frames - 1) / fps,
        deflection_scale=scale,
        fallback_geometry=fallback,
        size_bytes=path.stat().st_size,
    )


def html_page(
    result: SimulationResult,
    arm: Arm,
    fps: float = 30.0,
    speed: float = 1.0,
    *,
    deflection_scale: float | None = None,
    title: str | None = None,
) -> str:
    """The page :func:`write_html` writes, as a string (for a notebook's inline display).

    Arguments and errors as for :func:`write_html` (the messages say "cannot build the
    animation" instead of naming a file).
    """
    page, *_ = _page(result, arm, fps, speed, deflection_scale, title,
                     "cannot build the animation")
    return page


def _page(
    result: SimulationResult,
    arm: Arm,
    fps: float,
    speed: float,
    deflection_scale: float | None,
    title: str | None,
    where: str,
) -> tuple[str, int, float, float, float, bool]:
    """(page, frames, fps, speed, deflection scale, fallback geometry) of a run."""
    fps = _positive(fps, "fps", "frames/s", where)
    speed = _positive(speed, "speed", "simulated s per playback s", where)
    if deflection_scale is not None:
        deflection_scale = _positive(deflection_scale, "deflection_scale", "(a factor)", where)
    times, q, qm, p_d = _resample(result, arm, fps, speed, where)
    modules = import_meshcat(where)
    scale = deflection_scale_for(qm - q) if deflection_scale is None else deflection_scale
    page, fallback = scene_html(modules, arm, result, times, q, qm, p_d, fps, speed, scale,
                                title, where)
    return page, len(times), fps, speed, scale, fallback


def check_animation(
    arm: Arm, path: str | Path, duration: float, fps: float = 30.0, speed: float = 1.0
) -> None:
    """Everything :func:`write_html` would refuse that is known before the run.

    ``fps`` and ``speed`` in range, the key frames of a ``duration`` s run within
    :data:`MAX_FRAMES`, meshcat importable, and the URDF's visuals (meshes included)
    loadable: a command that simulates and then animates calls this first, so that a bad
    mesh is refused before the run and before any output is written or replaced.

    Raises:
        ExportError: as :func:`write_html`, naming the file.
    """
    where = f"cannot write the animation {Path(path)}"
    fps = _positive(fps, "fps", "frames/s", where)
    speed = _positive(speed, "speed", "simulated s per playback s", where)
    _check_frames(duration, fps, speed, where)
    import_meshcat(where)
    visual_model(arm, where)


def _frame_count(span: float, fps: float, speed: float) -> float:
    """How many key frames :func:`frame_times` gives over ``span`` s.

    Both ends and every ``speed / fps`` s; infinite where the count is beyond any float
    (a span of 1e10 s at an fps / speed of 1e300).
    """
    step = speed / fps
    frames = span / step + 1e-9 if step > 0 else math.inf
    return math.floor(frames) + 1 if math.isfinite(frames) else math.inf


def _check_frames(span: float, fps: float, speed: float, where: str) -> None:
    """The key frames of ``span`` s within :data:`MAX_FRAMES`.

    Raises:
        ExportError: too many key frames.
    """
    frames = _frame_count(span, fps, speed)
    if frames > MAX_FRAMES:
        count = (f"{frames}" if frames < 1e15 else
                 f"{frames:.3g}" if math.isfinite(frames) else "over 1.8e308")
        raise ExportError(
            f"{where}: {span:g} s at fps = {fps:g} and speed = {speed:g} is {count} key "
            f"frames; at most {MAX_FRAMES} (lower fps or raise speed)")


def frame_times(t: np.ndarray, fps: float, speed: float) -> np.ndarray:
    """Simulated times [s] of the key frames: from t[0] every ``speed / fps`` s up to t[-1]."""
    step = speed / fps
    return t[0] + step * np.arange(int(_frame_count(t[-1] - t[0], fps, speed)))


def deflection_scale_for(deflection: np.ndarray) -> float:
    """The automatic factor s of the motor pointers (see :data:`DEFLECTION_TARGET`).

    Args:
        deflection: joint deflections q_m − q [rad], any shape.

    Returns:
        The largest of 1, 2, 5, 10, 20, 50, ... that draws the 95th percentile of
        |q_m − q| at no more than :data:`DEFLECTION_TARGET` rad; 1 for a rigid run.
    """
    typical = float(np.percentile(np.abs(deflection), 95)) if deflection.size else 0.0
    if typical * 1e6 <= DEFLECTION_TARGET:
        return 1.0
    wanted = DEFLECTION_TARGET / typical
    scale = 1.0
    for decade in range(7):
        for mantissa in (1, 2, 5):
            candidate = mantissa * 10.0**decade
            if candidate <= wanted:
                scale = candidate
    return scale


# --------------------------------------------------------------------------- checks


def _positive(value: Any, name: str, unit: str, where: str) -> float:
    """``value`` as a float, if it is a finite number > 0 (not a string)."""
    number = math.nan
    if not isinstance(value, (str, bytes)):
        try:
            number = float(value)
        except (TypeError, ValueError):
            pass
    if not (math.isfinite(number) and number > 0):
        raise ExportError(f"{where}: {name} must be a finite number > 0 {unit}, got {value!r}")
    return number


def _resample(
    result: SimulationResult, arm: Arm, fps: float, speed: float, where: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """q, q_m and p_d linearly interpolated at :func:`frame_times`."""
    t = np.asarray(result.t, dtype=float)
    n, m = arm.nq, arm.task.dim
    arrays = {"q": result.q, "qm": result.qm, "p_d": result.p_d}
    widths = {"q": n, "qm": n, "p_d": m}
    if t.ndim != 1 or t.size == 0:
        raise ExportError(f"{where}: the result has no samples (t has shape {t.shape})")
    if not (np.isfinite(t).all() and np.all(np.diff(t) > 0)):
        raise ExportError(f"{where}: the result's times t must be finite and increase strictly")
    for name, arr in arrays.items():
        arr = np.asarray(arr)
        if arr.shape != (t.size, widths[name]):
            raise ExportError(
                f"{where}: result.{name} has shape {arr.shape}, expected ({t.size}, "
                f"{widths[name]}) for this arm ({n} joints, task {', '.join(arm.task.names)})"
            )
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            raise ExportError(
                f"{where}: result.{name} is not finite at t = {t[np.argmax(bad)]:g} s"
            )
    _check_frames(t[-1] - t[0], fps, speed, where)
    times = frame_times(t, fps, speed)

    def interp(arr: np.ndarray) -> np.ndarray:
        arr = np.asarray(arr, dtype=float)
        return np.column_stack([np.interp(times, t, arr[:, j]) for j in range(arr.shape[1])])

    return times, interp(result.q), interp(result.qm), interp(result.p_d)
