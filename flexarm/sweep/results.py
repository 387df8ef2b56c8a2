"""A sweep's stored results as one object: tables, figures, pandas, notebook display.

``flexarm.sweep.load_results("runs/k")`` reads ``runs/k/results.sqlite`` (the table layout
is in docs/sweeps.md, "Reading the results"), and in a notebook displays what
``flexarm sweep-report`` writes: the summary table of each metric and its plot. The
object is a snapshot: a sweep that is still running adds runs only to a new one.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexarm.errors import ExportError
from flexarm.sweep.report import (
    DEFAULT_METRICS,
    Overlay,
    grid_table,
    metric_label,
    scalar_metric_names,
    stats_table,
    sweep_figure,
    swept_paths,
)
from flexarm.sweep.store import ResultStore, RunRecord


@dataclass(frozen=True)
class SweepResults:
    """The runs of one sweep folder, as stored.

    Attributes:
        folder: the sweep's folder.
        definition: what the sweep is (controllers, variations, design), as stored.
        records: every stored run, in design order.
        overlay: drawn on every figure (:data:`flexarm.sweep.report.Overlay`; the note's
            marks are :func:`flexarm.reproduction.note.note_overlay`), or None.
    """

    folder: Path
    definition: dict[str, Any]
    records: tuple[RunRecord, ...]
    overlay: Overlay | None = field(default=None, repr=False, compare=False)

    @property
    def done(self) -> int:
        """Runs that succeeded."""
        return sum(r.status == "done" for r in self.records)

    @property
    def failed(self) -> int:
        """Runs that failed (their errors are in :attr:`records`)."""
        return len(self.records) - self.done

    @property
    def metric_names(self) -> list[str]:
        """The scalar metrics the runs stored (``overshoot_m``, ``rms_path_error_m``, ...)."""
        return scalar_metric_names(list(self.records))

    def table(self, metric: str = "overshoot_m") -> list[list[str]]:
        """One metric as rows of text, header first (the tables of ``summary.md``).

        A grid design has one row per grid point, a random design the statistics of
        each controller.

        Raises:
            ExportError: the runs stored no such metric.
        """
        self._check(metric)
        paths, controllers = swept_paths(self.definition), list(self.definition["controllers"])
        if self.definition["design"] == "grid":
            lines = grid_table(metric, paths, controllers, list(self.records))
        else:
            lines = stats_table(metric, controllers, list(self.records))
        return [[cell.strip() for cell in line.strip("|").split("|")]
                for i, line in enumerate(lines) if i != 1]  # line 1: the markdown rule

    def figure(self, metric: str = "overshoot_m") -> Any:
        """The plot of ``sweep-report`` for one metric, a matplotlib ``Figure``.

        Raises:
            ExportError: the runs stored no such metric.
        """
        self._check(metric)
        return sweep_figure(metric, self.definition, list(self.records), overlay=self.overlay)

    def to_pandas(self) -> Any:
        """One row per run, as a ``pandas.DataFrame`` (the columns of ``summary.csv``).

        Columns: id, seq, controller, the varied parameters by path, status, the scalar
        metrics, elapsed_s, attempts, error.

        Raises:
            ExportError: pandas is not installed (``pip install pandas``).
        """
        try:
            import pandas as pd
        except ImportError as exc:
            raise ExportError(f"to_pandas needs pandas, which flexarm does not require "
                              f"({exc}): pip install pandas") from exc
        paths, metrics = swept_paths(self.definition), self.metric_names
        rows = []
        for r in self.records:
            m = r.metrics or {}
            rows.append({"id": r.id, "seq": r.seq, "controller": r.controller,
                         **{p: r.parameters.get(p) for p in paths}, "status": r.status,
                         **{k: m.get(k) for k in metrics}, "elapsed_s": r.elapsed_s,
                         "attempts": r.attempts, "error": r.error})
        columns = ["id", "seq", "controller", *paths, "status", *metrics, "elapsed_s",
                   "attempts", "error"]
        return pd.DataFrame(rows, columns=columns)

    def __repr__(self) -> str:
        """Folder, design, run counts."""
        variations = ", ".join(v["text"] for v in self.definition["variations"]) or "none"
        return (f"SweepResults({str(self.folder)!r}: scenario {self.definition['scenario']}, "
                f"controllers {', '.join(self.definition['controllers'])}, "
                f"{self.definition['design']} design over {variations}; "
                f"{len(self.records)} runs stored, {self.done} done, {self.failed} failed)")

    def _repr_html_(self) -> str:
        """The tables and plots of the default metrics, as ``sweep-report`` writes them."""
        parts = [f"<p><b>{html.escape(repr(self))}</b></p>"]
        for metric in self._display_metrics():
            header, *rows = self.table(metric)
            head = "".join(f"<th>{html.escape(c)}</th>" for c in header)
            body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row)
                           + "</tr>" for row in rows)
            buffer = io.BytesIO()
            self.figure(metric).savefig(buffer, format="png", dpi=80)
            png = base64.b64encode(buffer.getvalue()).decode("ascii")
            parts.append(f"<h4>{html.escape(metric_label(metric))}</h4>"
                         f"<table><tr>{head}</tr>{body}</table>"
                         f'<img alt="{html.escape(metric)}" src="data:image/png;base64,{png}">')
        return "<div class='flexarm-sweep'>" + "".join(parts) + "</div>"

    def _display_metrics(self) -> Sequence[str]:
        available = self.metric_names
        return [m for m in DEFAULT_METRICS if m in available]

    def _check(self, metric: str) -> None:
        available = self.metric_names
        if metric not in available:
            raise ExportError(f"{self.folder}: no metric {metric!r} stored; available: "
                              f"{', '.join(sorted(available)) or 'none (no run is done)'}")


def load_results(folder: str | Path, overlay: Overlay | None = None) -> SweepResults:
    """The stored runs of a sweep folder (``flexarm sweep --out FOLDER``).

    ``overlay`` is drawn on its figures (``flexarm.reproduction.note.note_overlay``: the
    note's numbers, on a sweep of the note's arm, as ``flexarm sweep-report`` draws them).

    Raises:
        ExportError: the folder holds no sweep results, or no sweep definition yet.
    """
    folder = Path(folder)
    with ResultStore(folder, create=False) as store:
        definition = store.definition()
        records = tuple(store.records())
    if definition is None:
        raise ExportError(f"{folder}: the results store holds no sweep definition")
    return SweepResults(folder, definition, records, overlay)
