"""Results in a notebook: concise summaries, inline animations, figures and tables.

A :class:`~flexarm.result.SimulationResult` evaluated in a Jupyter cell shows a table of
its headline numbers (:meth:`~flexarm.result.SimulationResult.summary`) and its animation
(:func:`result_html`, registered with IPython's HTML formatter when ``flexarm`` is imported
in IPython: the result is data and does not import its display). :func:`show`, and
:func:`to_pandas` beside it, are also ``flexarm.show`` and ``flexarm.to_pandas``.

**The inline animation** is the page ``flexarm animate`` writes
(:func:`flexarm.output.animation.html_page`: meshcat's viewer script inlined, the scene
embedded), put in an ``<iframe srcdoc="...">``. Why an iframe with ``srcdoc``: the page
needs no file and no server, so it works offline, in a notebook saved with its outputs
and in a static HTML export of the notebook; the iframe keeps the page's global
``viewer``, its styles and its event handlers apart from the notebook's own page and
from the other animations of the same notebook. The notebook's output holds the page
HTML-escaped (about 1.1 times its size): the note's 60 s run at the default 15 frames
per second is about 1.5 MB (30 fps, as ``flexarm animate`` writes, about 2 MB).
"""

from __future__ import annotations

import html
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from flexarm.errors import ExportError, FlexarmError

if TYPE_CHECKING:
    from flexarm.result import SimulationResult

#: Frames per second of playback of an inline animation (``flexarm animate`` writes 30:
#: half keeps a notebook with several animations light, and still plays smoothly).
INLINE_FPS = 15.0
#: Height of the inline animation's frame [CSS px]; the width is the cell's.
INLINE_HEIGHT = 480


@dataclass(frozen=True)
class InlineHTML:
    """HTML that a notebook displays inline (``_repr_html_``), such as an animation.

    Attributes:
        html: the HTML fragment.
    """

    html: str

    def _repr_html_(self) -> str:
        return self.html

    def __repr__(self) -> str:
        """Its size: the fragment itself is shown by a notebook, not printed."""
        return f"InlineHTML({len(self.html)} characters; a notebook displays it)"


def iframe(page: str, height: int = INLINE_HEIGHT, title: str = "flexarm animation") -> str:
    """An ``<iframe srcdoc>`` holding a whole HTML page (escaped), as wide as its cell.

    Args:
        page: a complete HTML document.
        height: the frame's height [CSS px], > 0.
        title: the frame's accessible title.

    Raises:
        ExportError: ``height`` is not a positive whole number.
    """
    if isinstance(height, bool) or not isinstance(height, (int, np.integer)) or height <= 0:
        raise ExportError(f"the inline frame's height must be a whole number > 0 px, "
                          f"got {height!r}")
    return (f'<iframe class="flexarm-animation" title="{html.escape(title)}" '
            f'srcdoc="{html.escape(page, quote=True)}" '
            f'style="width: 100%; height: {int(height)}px; border: 0;"></iframe>')


def show(result: SimulationResult, fps: float = INLINE_FPS, speed: float = 1.0,
         height: int = INLINE_HEIGHT) -> InlineHTML:
    """The run's self-contained animation, displayed inline by a notebook.

    Args:
        result: a run of :func:`flexarm.simulate` (it knows its plant, hence its arm).
        fps: key frames per second of playback [1/s], > 0.
        speed: simulated seconds per second of playback, > 0.
        height: the frame's height [CSS px].

    Raises:
        ExportError: the result does not know its arm (not made by ``simulate``), or a
            bad argument (as :func:`flexarm.output.animation.write_html`).
    """
    from flexarm.output.animation import html_page

    if result.plant is None:
        raise ExportError("this result does not know its arm (it was not made by "
                          "flexarm.simulate); use flexarm.output.animation.write_html("
                          "result, arm, path)")
    page = html_page(result, result.plant.arm, fps, speed, title=_title(result))
    return InlineHTML(iframe(page, height))


def to_pandas(result: SimulationResult) -> Any:
    """The time series of ``timeseries.csv`` as a ``pandas.DataFrame`` indexed by ``t`` [s].

    Raises:
        ExportError: pandas is not installed (``pip install pandas``).
    """
    try:
        import pandas as pd
    except ImportError as exc:
        raise ExportError(f"to_pandas needs pandas, which flexarm does not require ({exc}): "
                          "pip install pandas") from exc
    from flexarm.output.results import timeseries_columns

    columns = timeseries_columns(result)
    t = columns.pop("t")
    return pd.DataFrame(columns, index=pd.Index(t, name="t"))


def _title(result: SimulationResult) -> str:
    arm = f" on {result.plant.arm.model.name}" if result.plant is not None else ""
    return f"{result.controller} controller{arm}"


def result_html(result: SimulationResult, fps: float = INLINE_FPS,
                height: int = INLINE_HEIGHT) -> str:
    """The summary as an HTML table, then the inline animation (when the arm is known).

    An animation that cannot be built (a result not made by ``simulate``, meshcat
    missing) is replaced by a line saying why: a notebook's display must not raise.
    """
    cells = "".join(f"<tr><th style='text-align: left'>{html.escape(k)}</th>"
                    f"<td style='text-align: left'>{html.escape(v)}</td></tr>"
                    for k, v in result.summary())
    table = f"<table class='flexarm-result'><caption>SimulationResult</caption>{cells}</table>"
    try:
        animation = show(result, fps=fps, height=height).html
    except FlexarmError as exc:
        animation = f"<p><em>no animation: {html.escape(str(exc))}</em></p>"
    return f"<div class='flexarm'>{table}{animation}</div>"
