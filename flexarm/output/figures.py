"""Figures in the style of the note, Figs. 2-18.

Membership sets (Figs. 2-4), the adaptation surface and curve (Figs. 5-6), paths (Figs. 7,
10, 13, 16-18), gains (Figs. 8, 11, 14) and torques (Figs. 9, 12, 15).

Figures are :class:`matplotlib.figure.Figure` objects made without pyplot: no backend is
chosen, no global figure list grows, nothing needs a display, and a notebook's own backend
is left alone (``flexarm.plot`` returns :func:`tracking_figure`, which Jupyter
shows inline). Every figure file is written atomically.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from flexarm.errors import ExportError, missing_dependency
from flexarm.output.results import atomic_path
from flexarm.result import SimulationResult

_DPI = 110


def new_figure(
    layout: Literal["constrained", "tight"] | None = "constrained", **kwargs: Any
) -> Any:
    """A pyplot-free :class:`matplotlib.figure.Figure` that a notebook displays as a PNG.

    Jupyter shows a ``Figure`` inline only once pyplot has set up its inline backend; this
    one also has ``_repr_png_``, so a figure returned by ``flexarm.plot(result)`` shows without
    pyplot, and a notebook that did import pyplot shows it once, as usual.

    Args:
        layout: the figure's layout engine (``"constrained"``, ``"tight"`` or None).
        **kwargs: as for ``Figure`` (``figsize``).
    """
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - matplotlib is a core dependency
        raise ExportError(f"figures: {missing_dependency('matplotlib', exc)}") from exc

    class NotebookFigure(Figure):
        def _repr_png_(self) -> bytes:
            buffer = io.BytesIO()
            self.savefig(buffer, format="png", dpi=_DPI)
            return buffer.getvalue()

    return NotebookFigure(layout=layout, **kwargs)


def _save(fig: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=_DPI, format="png")


def _gain_names(result: SimulationResult) -> list[str]:
    return [k for k in result.logs if k[:2] in ("Kp", "Kd") and k[2:].isdigit()]


def draw_path(
    ax: Any, runs: Sequence[tuple[str, SimulationResult]], zoom_corner: np.ndarray | None = None
) -> None:
    """Desired path and each run's end-effector path; optionally a zoomed inset at a corner."""
    first = runs[0][1]
    ax.plot(first.p_d[:, 0], first.p_d[:, 1], "k--", lw=1.0, label="desired")
    for i, (label, r) in enumerate(runs):
        ax.plot(r.position[:, 0], r.position[:, 1], color=f"C{i}", lw=1.2, label=label)
    ax.set_xlabel(f"{first.task_names[0]} [m]")
    ax.set_ylabel(f"{first.task_names[1]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="center", fontsize=8)
    if zoom_corner is not None:
        inset = ax.inset_axes([0.58, 0.58, 0.38, 0.38])
        inset.plot(first.p_d[:, 0], first.p_d[:, 1], "k--", lw=1.0)
        for i, (_, r) in enumerate(runs):
            inset.plot(r.position[:, 0], r.position[:, 1], color=f"C{i}", lw=1.2)
        half = 0.6
        inset.set_xlim(zoom_corner[0] - 2 * half, zoom_corner[0] + half / 2)
        inset.set_ylim(zoom_corner[1] - half, zoom_corner[1] + half)
        inset.set_title(f"corner ({zoom_corner[0]:g}, {zoom_corner[1]:g}) m", fontsize=7)
        inset.tick_params(labelsize=6)
        inset.grid(alpha=0.3)


def draw_gains(ax: Any, result: SimulationResult) -> None:
    """The adaptive gains K_p and K_d against time."""
    for name in _gain_names(result):
        ax.plot(result.t, result.logs[name], lw=1.0, label=f"$K_{{{name[1]},{name[2:]}}}$")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("gain [N/m (K_p), N·s/m (K_d)]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def draw_torques(ax: Any, result: SimulationResult) -> None:
    """The motor torques against time."""
    for j in range(result.tau.shape[1]):
        ax.plot(result.t, result.tau[:, j], lw=1.0, label=f"$\\tau_{j + 1}$")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("torque [N·m]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def plot_tracking(result: SimulationResult, path: Path, title: str) -> None:
    """Write :func:`tracking_figure` as a PNG (``tracking.png`` of ``flexarm simulate``)."""
    _save(tracking_figure(result, title), path)


#: The tracking figure's margins and the gap between its panels [in]. Constrained layout
#: gave the note's runs left 0.55, gaps 0.58, bottom 0.48 and top 0.51 in; these leave
#: room for tick labels two characters wider (torques of thousands of N·m). Fixed,
#: because constrained layout measures every text of the figure twice before drawing
#: it, a share of ``flexarm simulate`` worth saving (docs/performance.md); a test
#: holds the panels near where constrained layout puts them, nothing clipped or crossing.
TRACKING_MARGINS_IN = MappingProxyType(
    {"left": 0.72, "right": 0.12, "bottom": 0.5, "top": 0.58, "gap": 0.9})


def plot(result: SimulationResult, title: str | None = None) -> Any:
    """The tracking figure of ``flexarm simulate`` (path, gains, torques), a ``Figure``.

    Also ``flexarm.plot(result)``; the title defaults to the controller's name.
    """
    return tracking_figure(result, title or f"{result.controller} controller")


def tracking_figure(result: SimulationResult, title: str) -> Any:
    """Path, gains (if logged) and torques of one run side by side (a ``Figure``)."""
    gains = bool(_gain_names(result))
    ncols = 3 if gains else 2
    width, height = 5.2 * ncols, 4.8
    fig = new_figure(layout=None, figsize=(width, height))
    m = TRACKING_MARGINS_IN
    panel = (width - m["left"] - m["right"] - m["gap"] * (ncols - 1)) / ncols
    axes = fig.subplots(1, ncols, gridspec_kw={
        "left": m["left"] / width, "right": 1 - m["right"] / width,
        "bottom": m["bottom"] / height, "top": 1 - m["top"] / height,
        "wspace": m["gap"] / panel})
    draw_path(axes[0], [("end effector", result)])
    axes[0].set_title("trajectory")
    if gains:
        draw_gains(axes[1], result)
        axes[1].set_title("control gains")
    draw_torques(axes[-1], result)
    axes[-1].set_title("control input torque")
    fig.suptitle(title)
    return fig


def plot_paths(
    runs: Sequence[tuple[str, SimulationResult]],
    path: Path,
    title: str,
    zoom_corner: np.ndarray | None = None,
) -> None:
    """One path figure (the note's Figs. 7, 10, 13, 16-18)."""
    fig = new_figure(figsize=(6.4, 6.0))
    ax = fig.subplots()
    draw_path(ax, runs, zoom_corner)
    ax.set_title(title)
    _save(fig, path)


def plot_gains(result: SimulationResult, path: Path, title: str) -> None:
    """One gain-history figure (the note's Figs. 8, 11, 14)."""
    _one_panel(draw_gains, result, path, title)


def plot_torques(result: SimulationResult, path: Path, title: str) -> None:
    """One torque figure (the note's Figs. 9, 12, 15)."""
    _one_panel(draw_torques, result, path, title)


def _one_panel(
    draw: Callable[[Any, SimulationResult], None], result: SimulationResult, path: Path, title: str
) -> None:
    fig = new_figure(figsize=(7.0, 4.2))
    ax = fig.subplots()
    draw(ax, result)
    ax.set_title(title)
    _save(fig, path)


def plot_membership(
    sets: Sequence[Any], universe: tuple[float, float], path: Path, title: str, xlabel: str
) -> None:
    """Membership functions of one linguistic variable (the note's Figs. 2-4)."""
    x = np.linspace(universe[0], universe[1], 801)
    fig = new_figure(figsize=(7.0, 3.6))
    ax = fig.subplots()
    for i, s in enumerate(sets):
        ax.plot(x, s(x), lw=1.3, color=f"C{i % 10}")
        peak = x[int(np.argmax(s(x)))]
        ax.text(peak, 1.03, s.name, ha="center", fontsize=7)
    ax.set_xlim(*universe)
    ax.set_ylim(0, 1.12)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("membership μ [-]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    _save(fig, path)


def plot_surface(
    u_pos: np.ndarray, u_vel: np.ndarray, lam: np.ndarray, path: Path, title: str
) -> None:
    """The adaptation surface λ1(u1, u3) (the note's Fig. 5)."""
    fig = new_figure(figsize=(7.0, 5.6))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(u_pos, u_vel, lam, cmap="viridis", linewidth=0, antialiased=True)
    ax.set_xlabel("$u_1$ (position error, normalised)")
    ax.set_ylabel("$u_3$ (velocity error, normalised)")
    ax.set_zlabel(r"$\lambda_1$ [-]")
    ax.set_title(title)
    _save(fig, path)


def plot_curve(u_vel: np.ndarray, lam: np.ndarray, path: Path, title: str) -> None:
    """The adaptation curve λ3(u3) (the note's Fig. 6)."""
    fig = new_figure(figsize=(7.0, 4.2))
    ax = fig.subplots()
    ax.plot(u_vel, lam, lw=1.5)
    ax.set_xlabel("$u_3$ (velocity error, normalised) [-]")
    ax.set_ylabel(r"$\lambda_3$ [-]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    _save(fig, path)


def plot_effects(effects: Mapping[str, Mapping[str, Mapping[str, float]]], path: Path,
                 title: str, ylabel: str) -> None:
    """Main effects of a factorial study: one group of bars per factor, one bar per level.

    Args:
        effects: series name (e.g. a plant) -> factor -> level -> effect.
        path: the PNG to write.
        title: the figure's title.
        ylabel: what an effect is, with its unit.
    """
    series = list(effects)
    factors = list(next(iter(effects.values())))
    labels = [(f, level) for f in factors for level in effects[series[0]][f]]
    x = np.arange(len(labels), dtype=float)
    width = 0.8 / len(series)
    fig = new_figure(figsize=(8.0, 4.2))
    ax = fig.subplots()
    for i, name in enumerate(series):
        values = [effects[name][f][level] for f, level in labels]
        ax.bar(x + (i - (len(series) - 1) / 2) * width, values, width, label=name)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(x, [f"{f}:\n{level}" for f, level in labels], fontsize=7)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    _save(fig, path)


def plot_gain_map(
    kp: Sequence[float], kd: Sequence[float], values: Mapping[str, np.ndarray],
    levels: Mapping[str, float], boxes: Mapping[str, tuple[float, float, float, float]],
    path: Path, title: str, label: str,
) -> None:
    """A metric over a K_p × K_d grid, one panel per series, NaN cells (failed runs) grey.

    Args:
        kp: the K_p values [N/m] (rows of each array).
        kd: the K_d values [N·s/m] (columns).
        values: series name -> array (len(kp), len(kd)) of the metric.
        levels: series name -> the value drawn as a contour (e.g. a published number).
        boxes: series name -> (kp_min, kp_max, kd_min, kd_max) drawn as a rectangle (e.g.
            the range an adaptive law's gains took).
        path: the PNG to write.
        title: the figure's title.
        label: the metric's name and unit (colour bar).
    """
    from matplotlib.patches import Rectangle

    names = list(values)
    fig = new_figure(figsize=(5.2 * len(names), 4.4))
    axes = fig.subplots(1, len(names), squeeze=False)
    finite = np.concatenate([v[np.isfinite(v)] for v in values.values()])
    vmax = float(np.percentile(finite, 95)) if finite.size else 1.0
    X, Y = np.meshgrid(np.asarray(kd), np.asarray(kp))
    for ax, name in zip(axes[0], names, strict=True):
        data = np.ma.masked_invalid(values[name])
        ax.set_facecolor("0.75")  # failed (diverged) runs
        mesh = ax.pcolormesh(X, Y, data, shading="nearest", cmap="viridis", vmin=0.0,
                             vmax=vmax)
        if name in levels and np.isfinite(values[name]).sum() > 3:
            contour = ax.contour(X, Y, data, levels=[levels[name]], colors="w",
                                 linewidths=1.5)
            ax.clabel(contour, fmt=lambda v: f"{v:g} m", fontsize=8)
        if name in boxes:
            p0, p1, d0, d1 = boxes[name]
            ax.add_patch(Rectangle((d0, p0), d1 - d0, p1 - p0, fill=False, ec="r", lw=1.5,
                                   label="fuzzy gains"))
            ax.legend(fontsize=8, loc="upper right")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("K_d [N·s/m]")
        ax.set_ylabel("K_p [N/m]")
        ax.set_title(name)
        fig.colorbar(mesh, ax=ax, label=label)
    fig.suptitle(title)
    _save(fig, path)
