"""``flexarm sweep-report``: robustness plots and summary tables of a sweep's results.

For each metric (default: corner overshoot and RMS path error), ``sweep_<metric>.png``:

* grid, one varied parameter: the metric against it, one line per controller;
* grid, two: one panel per controller, one line per value of the second parameter (up to
  :data:`MAX_LINES` values) or a heat map;
* random design (or a grid of three or more parameters): the metric against each varied
  parameter, one panel per parameter, every run as a dot and the mean ± one standard
  deviation of :data:`BINS` equal-width bins as a band, per controller.

Failed runs are crosses along the bottom edge at their parameter value. A controller has
the same colour in every plot (:data:`CONTROLLER_COLORS`). An :data:`Overlay` may draw more
on the axes: ``flexarm sweep-report`` passes the note's
(:func:`flexarm.reproduction.note.note_overlay`, which draws only for a sweep on the note's
own arm); this module knows nothing of the note.
``summary.csv`` has one row per run (parameters, status, scalar metrics, error);
``summary.md`` tabulates the metric per point and controller (grid) or its statistics per
controller (random), and lists the failures.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np

from flexarm.errors import ExportError
from flexarm.output.figures import new_figure
from flexarm.output.results import atomic_path
from flexarm.sweep.store import ResultStore, RunRecord

DEFAULT_METRICS = ("overshoot_m", "rms_path_error_m")
MAX_LINES = 6
BINS = 8
_LABELS = {
    "overshoot_m": "corner overshoot [m]",
    "rms_path_error_m": "RMS path error [m]",
    "max_path_error_m": "max path error [m]",
    "max_abs_torque_Nm": "max |τ| [N·m]",
    "wall_time_s": "integration wall time [s]",
    "rhs_evaluations": "right-hand-side evaluations",
    "Kp_min": "min K_p", "Kp_max": "max K_p", "Kd_min": "min K_d", "Kd_max": "max K_d",
}
#: The colour of each controller kind in every sweep plot, whatever the arm (matplotlib's
#: default cycle, fixed per controller so that one controller looks the same in every
#: plot; a convention of this report, not of the note).
CONTROLLER_COLORS = {"fuzzy": "C0", "pd": "C1", "spong": "C2", "passive": "C7"}
#: What an overlay draws on a sweep plot, called as ``overlay(axes, paths, metric,
#: controllers, definition, fuzzy_color)``: the axes, the parameter on each one's x axis,
#: the plotted metric, the controllers drawn there, the sweep's definition and the fuzzy
#: controller's colour (:func:`flexarm.reproduction.note.note_overlay`).
Overlay = Callable[[Sequence[Any], Sequence[str], str, Sequence[str], Mapping[str, Any],
                    "str | None"], None]


def _scalar(value: Any) -> TypeGuard[int | float]:
    return isinstance(value, int | float) and not isinstance(value, bool)


def metric_label(metric: str) -> str:
    """The axis label of a metric (its name where none is set)."""
    return _LABELS.get(metric, metric)


def _axis_label(path: str, units: dict[str, str]) -> str:
    unit = units.get(path, "")
    return f"{path} [{unit}]" if unit else path


def write_report(
    folder: Path, out: Path | None = None, metrics: Sequence[str] = DEFAULT_METRICS,
    overlay: Overlay | None = None,
) -> list[Path]:
    """Write the plots and summaries of the sweep in ``folder``; returns the files written.

    Args:
        folder: a folder written by :func:`flexarm.sweep.run_sweep`.
        out: where to write (default ``folder/report``).
        metrics: keys of :meth:`flexarm.metrics.Metrics.to_dict` to plot and tabulate.
        overlay: drawn on every plot (:data:`Overlay`), or None.

    Raises:
        ExportError: no results in ``folder``, no finished run, an unknown metric, or a
            file cannot be written.
    """
    folder = Path(folder)
    out = folder / "report" if out is None else Path(out)
    with ResultStore(folder, create=False) as store:
        definition = store.definition()
        records = store.records()
    if definition is None or not records:
        raise ExportError(f"{folder}: no finished runs to report yet")
    available = scalar_metric_names(records)
    for metric in metrics:
        if available and metric not in available:
            raise ExportError(
                f"unknown metric {metric!r}; available: {', '.join(sorted(available))}"
            )
    files = [_plot(metric, definition, records, out, overlay) for metric in metrics]
    files.append(_write_csv(definition, records, out / "summary.csv"))
    files.append(_write_markdown(definition, records, metrics, out / "summary.md"))
    return files


def swept_paths(definition: dict[str, Any]) -> list[str]:
    """The scenario paths a sweep's definition varies, in its order."""
    return [v["path"] for v in definition["variations"]]


def _varied(definition: dict[str, Any], records: list[RunRecord]) -> list[str]:
    """The parameters that take more than one value."""
    return [p for p in swept_paths(definition)
            if len({r.parameters.get(p) for r in records}) > 1]


def _value(record: RunRecord, metric: str) -> float:
    """The metric of a done run (NaN when absent, e.g. no corner reached)."""
    value = (record.metrics or {}).get(metric)
    return float(value) if _scalar(value) else math.nan


def _plot(metric: str, definition: dict[str, Any], records: list[RunRecord], out: Path,
          overlay: Overlay | None) -> Path:
    """Plot one metric to ``out/sweep_METRIC.png`` (:func:`sweep_figure`)."""
    fig = sweep_figure(metric, definition, records, overlay=overlay)
    png = out / f"sweep_{metric}.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    return png


def sweep_figure(metric: str, definition: dict[str, Any], records: list[RunRecord],
                 *, overlay: Overlay | None = None) -> Any:
    """One metric against the varied parameters, as a pyplot-free matplotlib ``Figure``.

    Args:
        metric: a key of :meth:`flexarm.metrics.Metrics.to_dict`.
        definition: the sweep's definition (:meth:`flexarm.sweep.ResultStore.definition`).
        records: its stored runs.
        overlay: drawn on the axes (:data:`Overlay`), or None.
    """
    def subplots(ncols: int, width: float, **kwargs: Any) -> tuple[Any, Any]:
        fig = new_figure(layout=None, figsize=(width, 4.2))
        return fig, fig.subplots(1, ncols, **kwargs)

    varied = _varied(definition, records)
    units = definition.get("units", {})
    controllers = list(definition["controllers"])
    random = definition["design"] == "random" or len(varied) > 2
    if random and varied:
        fig, axes = subplots(len(varied), 5.0 * len(varied) + 1, squeeze=False)
        for ax, path in zip(axes[0], varied, strict=True):
            _scatter_bands(ax, path, metric, controllers, records, units)
        if overlay is not None:
            overlay(axes[0], varied, metric, controllers, definition, CONTROLLER_COLORS["fuzzy"])
    elif len(varied) == 2 and len({r.parameters[varied[1]] for r in records}) > MAX_LINES:
        fig, axes = subplots(len(controllers), 5.0 * len(controllers) + 1, squeeze=False)
        for ax, c in zip(axes[0], controllers, strict=True):
            _heat_map(fig, ax, varied, metric, [r for r in records if r.controller == c], units)
            ax.set_title(c)
    elif len(varied) == 2:
        fig, axes = subplots(len(controllers), 5.0 * len(controllers) + 1, squeeze=False,
                             sharey=True)
        for ax, c in zip(axes[0], controllers, strict=True):
            _lines_by_second(ax, varied, metric, [r for r in records if r.controller == c],
                             units)
            ax.set_title(c)
        if overlay is not None:
            overlay(axes[0], varied[:1] * len(controllers), metric, [], definition, None)
    elif len(varied) == 1:
        fig = new_figure(layout=None, figsize=(7.0, 4.5))
        ax = fig.subplots()
        _lines(ax, varied[0], metric, controllers, records, units)
        if overlay is not None:
            overlay([ax], varied, metric, controllers, definition, CONTROLLER_COLORS["fuzzy"])
        axes = np.array([[ax]])
    else:
        fig = new_figure(layout=None, figsize=(5.0, 4.0))
        ax = fig.subplots()
        _bars(ax, metric, controllers, records)
        axes = np.array([[ax]])
    axes[0][0].set_ylabel(metric_label(metric))
    for ax in axes[0]:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle(_title(definition, metric), fontsize=10)
    fig.tight_layout()
    return fig


def _title(definition: dict[str, Any], metric: str) -> str:
    variations = ", ".join(v["text"] for v in definition["variations"]) or "no variation"
    design = (f"{definition['samples']} random samples, seed {definition['seed']}"
              if definition["design"] == "random" else "grid")
    duration = f", {definition['duration']:g} s runs" if definition.get("duration") else ""
    return (f"{metric_label(metric)}: scenario {definition['scenario']!r}, {variations} "
            f"({design}{duration})")


def _failed_marks(ax: Any, xs: list[float], color: str | tuple[float, ...], label: str | None,
                  row: int = 0) -> None:
    """Crosses along the bottom edge (one row per controller) at the failed runs' values."""
    if xs:
        ax.plot(xs, [0.02 + 0.035 * row] * len(xs), "x", color=color, ms=7, mew=2,
                transform=ax.get_xaxis_transform(), label=label, clip_on=False)


def _lines(ax: Any, path: str, metric: str, controllers: list[str], records: list[RunRecord],
           units: dict[str, str]) -> None:
    for row, c in enumerate(controllers):
        mine = [r for r in records if r.controller == c]
        done = sorted((r.parameters[path], _value(r, metric)) for r in mine if r.status == "done")
        color = CONTROLLER_COLORS.get(c)
        if done:
            x, y = zip(*done, strict=True)
            ax.plot(x, y, "o-", color=color, label=c, ms=4)
        _failed_marks(ax, [r.parameters[path] for r in mine if r.status == "failed"],
                      color or "k", f"{c}: failed", row)
    ax.set_xlabel(_axis_label(path, units))


def _lines_by_second(ax: Any, varied: list[str], metric: str, records: list[RunRecord],
                     units: dict[str, str]) -> None:
    import matplotlib

    first, second = varied
    values = sorted({r.parameters[second] for r in records})
    cmap = matplotlib.colormaps["viridis"]
    for i, v in enumerate(values):
        color = cmap(i / max(1, len(values) - 1))
        mine = [r for r in records if r.parameters[second] == v]
        done = sorted((r.parameters[first], _value(r, metric)) for r in mine if r.status == "done")
        if done:
            x, y = zip(*done, strict=True)
            ax.plot(x, y, "o-", color=color, ms=3, label=f"{second} = {v:g}")
        _failed_marks(ax, [r.parameters[first] for r in mine if r.status == "failed"], color,
                      None)
    ax.set_xlabel(_axis_label(first, units))


def _heat_map(fig: Any, ax: Any, varied: list[str], metric: str, records: list[RunRecord],
              units: dict[str, str]) -> None:
    first, second = varied
    xs = sorted({r.parameters[first] for r in records})
    ys = sorted({r.parameters[second] for r in records})
    grid = np.full((len(ys), len(xs)), np.nan)
    for r in records:
        if r.status == "done":
            grid[ys.index(r.parameters[second]), xs.index(r.parameters[first])] = _value(r, metric)
    image = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(grid), shading="flat")
    fig.colorbar(image, ax=ax, label=metric_label(metric))
    failed = [(r.parameters[first], r.parameters[second]) for r in records if r.status == "failed"]
    if failed:
        ax.plot(*zip(*failed, strict=True), "x", color="red", ms=6, label="failed")
    ax.set_xlabel(_axis_label(first, units))
    ax.set_ylabel(_axis_label(second, units))


def _edges(values: list[float]) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _scatter_bands(ax: Any, path: str, metric: str, controllers: list[str],
                   records: list[RunRecord], units: dict[str, str]) -> None:
    all_x = [r.parameters[path] for r in records]
    edges = np.linspace(min(all_x), max(all_x), BINS + 1)
    for row, c in enumerate(controllers):
        color = CONTROLLER_COLORS.get(c)
        mine = [r for r in records if r.controller == c]
        done = [(r.parameters[path], _value(r, metric)) for r in mine if r.status == "done"]
        done = [(x, y) for x, y in done if math.isfinite(y)]
        if done:
            x, y = (np.array(a) for a in zip(*done, strict=True))
            ax.plot(x, y, ".", color=color, alpha=0.45, ms=5,
                    label=None if x.size >= 2 * BINS else c)
            centers, means, stds = [], [], []
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                inside = (x >= lo) & ((x < hi) | (hi == edges[-1]))
                if inside.sum() >= 2:
                    centers.append(x[inside].mean())
                    means.append(y[inside].mean())
                    stds.append(y[inside].std(ddof=1))
            if centers:
                m, s = np.array(means), np.array(stds)
                ax.plot(centers, m, "-", color=color, lw=2)
                ax.fill_between(centers, m - s, m + s, color=color, alpha=0.2,
                                label=f"{c}: runs, mean ± std")
        _failed_marks(ax, [r.parameters[path] for r in mine if r.status == "failed"],
                      color or "k", f"{c}: failed", row)
    ax.set_xlabel(_axis_label(path, units))


def _bars(ax: Any, metric: str, controllers: list[str], records: list[RunRecord]) -> None:
    for i, c in enumerate(controllers):
        values = [_value(r, metric) for r in records if r.controller == c and r.status == "done"]
        if values:
            ax.bar(i, float(np.nanmean(values)), color=CONTROLLER_COLORS.get(c), label=c)
    ax.set_xticks(range(len(controllers)), controllers)


def scalar_metric_names(records: list[RunRecord]) -> list[str]:
    """The metrics the runs stored with a number (or None), in first-seen order."""
    keys: dict[str, None] = {}
    for r in records:
        for k, v in (r.metrics or {}).items():
            if _scalar(v) or v is None:
                keys[k] = None
    return list(keys)


def _write_csv(definition: dict[str, Any], records: list[RunRecord], path: Path) -> Path:
    paths = swept_paths(definition)
    metrics = scalar_metric_names(records)
    header = ["id", "seq", "controller", *paths, "status", *metrics, "elapsed_s", "attempts",
              "worker", "error"]
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for r in records:
            m = r.metrics or {}
            writer.writerow([r.id, r.seq, r.controller, *(r.parameters.get(p) for p in paths),
                             r.status, *(m.get(k, "") for k in metrics),
                             "" if r.elapsed_s is None else f"{r.elapsed_s:.3f}", r.attempts,
                             r.worker or "", (r.error or "").splitlines()[0] if r.error else ""])
    return path


def _fmt(value: float) -> str:
    return "–" if not math.isfinite(value) else f"{value:.4g}"


def _write_markdown(definition: dict[str, Any], records: list[RunRecord], metrics: Sequence[str],
                    path: Path) -> Path:
    paths = swept_paths(definition)
    controllers = list(definition["controllers"])
    done = sum(r.status == "done" for r in records)
    failed = len(records) - done
    variations = ", ".join(f"`{v['text']}`" for v in definition["variations"])
    lines = [
        f"# Sweep of scenario `{definition['scenario']}`",
        "",
        f"- controllers: {', '.join(controllers)}",
        f"- variations: {variations or 'none'}",
        f"- design: {definition['design']}"
        + (f", {definition['samples']} samples, seed {definition['seed']}"
           if definition["design"] == "random" else ""),
        f"- duration: {definition['duration']:g} s" if definition.get("duration")
        else "- duration: the scenario's",
        f"- runs stored: {len(records)} ({done} done, {failed} failed)",
        "",
    ]
    for metric in metrics:
        lines += [f"## {metric_label(metric)}", ""]
        if definition["design"] == "grid":
            lines += grid_table(metric, paths, controllers, records)
        else:
            lines += stats_table(metric, controllers, records)
        lines.append("")
    failures = [r for r in records if r.status == "failed"]
    if failures:
        lines += ["## Failed runs", "", "| controller | parameters | error |", "|---|---|---|"]
        for r in failures[:50]:
            params = ", ".join(f"{p} = {v:g}" for p, v in r.parameters.items())
            error = (r.error or "").splitlines()[0].replace("|", "\\|")
            lines.append(f"| {r.controller} | {params} | {error} |")
        if len(failures) > 50:
            lines.append(f"| … | {len(failures) - 50} more in summary.csv | |")
        lines.append("")
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines), encoding="utf-8")
    return path


def grid_table(metric: str, paths: list[str], controllers: list[str],
                records: list[RunRecord]) -> list[str]:
    """A grid sweep's metric per point and controller, as the lines of a Markdown table."""
    cells: dict[tuple[float, ...], dict[str, str]] = {}
    for r in records:
        point = tuple(r.parameters[p] for p in paths)
        cells.setdefault(point, {})[r.controller] = (
            _fmt(_value(r, metric)) if r.status == "done" else "failed")
    header = [*paths, *controllers] or ["controllers"]
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for point in sorted(cells):
        row = [f"{v:g}" for v in point] + [cells[point].get(c, "") for c in controllers]
        out.append("| " + " | ".join(row) + " |")
    return out


def stats_table(metric: str, controllers: list[str], records: list[RunRecord]) -> list[str]:
    """A random sweep's metric statistics per controller, as Markdown table lines."""
    out = ["| controller | done | failed | mean | std | min | 5 % | median | 95 % | max |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for c in controllers:
        mine = [r for r in records if r.controller == c]
        values = np.array([_value(r, metric) for r in mine if r.status == "done"])
        values = values[np.isfinite(values)]
        n_failed = sum(r.status == "failed" for r in mine)
        if values.size:
            p5, p50, p95 = np.percentile(values, [5, 50, 95])
            std = values.std(ddof=1) if values.size > 1 else math.nan
            stats = [values.mean(), std, values.min(), p5, p50, p95, values.max()]
        else:
            stats = [math.nan] * 7
        out.append(f"| {c} | {values.size} | {n_failed} | "
                   + " | ".join(_fmt(float(s)) for s in stats) + " |")
    return out
