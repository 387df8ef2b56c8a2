"""The benchmark's statistics: a Monte-Carlo cell's mean and 95 % interval, and the verdicts.

A cell (one controller on one condition of one arm) holds one value per draw, the RMS
tracking error ‖p − p_d(t)‖ [m]. Its interval is Student's t, mean ± t₀.₉₇₅,ₙ₋₁ s / √n
(the draws are independent; with the few draws a benchmark affords, a bootstrap's
percentiles would be too coarse). A draw that failed (diverged, left the workspace) has
no value: the cell then reports its failures and ranks after every cell without one.

Two cells are told apart only where their intervals do not overlap; every verdict of the
report is one of :func:`compare`'s answers (lower, higher, overlap, failed), worded by
:func:`verdict`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Cell:
    """A Monte-Carlo cell: its values [m], failed draws, mean and interval [m].

    Attributes:
        values: the draws that ran, in draw order.
        failed: draws that failed.
        mean: the values' mean (None without values).
        low, high: the 95 % t interval of the mean (equal to the mean for one value; None
            without values).
    """

    values: tuple[float, ...]
    failed: int
    mean: float | None
    low: float | None
    high: float | None

    @property
    def ok(self) -> bool:
        """Every draw ran, so the cell has an interval to compare."""
        return self.failed == 0 and self.mean is not None


def cell(values: Sequence[float | None]) -> Cell:
    """The cell of one value per draw (None for a failed draw)."""
    ran = tuple(float(v) for v in values if v is not None and math.isfinite(v))
    failed = len(values) - len(ran)
    if not ran:
        return Cell(ran, failed, None, None, None)
    mean = sum(ran) / len(ran)
    half = 0.0
    if len(ran) > 1:
        from scipy.stats import t

        sd = math.sqrt(sum((v - mean) ** 2 for v in ran) / (len(ran) - 1))
        half = float(t.ppf(0.5 + CONFIDENCE / 2, len(ran) - 1)) * sd / math.sqrt(len(ran))
    return Cell(ran, failed, mean, mean - half, mean + half)


Order = Literal["lower", "higher", "overlap", "failed"]


def compare(a: Cell, b: Cell) -> Order:
    """``a`` against ``b``: lower or higher (the intervals separate), overlap, or failed.

    ``failed``: one of them has failed draws and the other none, or both have (then no
    interval is compared; a cell that fails where the other does not is the worse one, and
    :func:`verdict` says so).
    """
    if not (a.ok and b.ok):
        return "failed"
    assert a.low is not None and a.high is not None and b.low is not None
    assert b.high is not None
    if a.high < b.low:
        return "lower"
    if a.low > b.high:
        return "higher"
    return "overlap"


def mm(value: float | None) -> str:
    """A length [m] in mm with three significant digits (the report's one format)."""
    return "-" if value is None else f"{value * 1e3:.3g}"


def interval_text(c: Cell) -> str:
    """``mean ± half-width`` in mm, or the failures (and the others' mean: no interval)."""
    if c.mean is None:
        return f"failed {c.failed}/{c.failed}"
    if c.failed:
        return f"failed {c.failed}/{c.failed + len(c.values)} ({mm(c.mean)} in the others)"
    assert c.low is not None and c.high is not None
    return f"{mm(c.mean)} ± {mm((c.high - c.low) / 2)}"


def verdict(a_name: str, a: Cell, b_name: str, b: Cell, where: str) -> str:
    """One sentence comparing ``a`` with ``b`` on ``where``, only as strong as the data."""
    order = compare(a, b)
    values = f"{interval_text(a)} mm against {interval_text(b)} mm"
    if order == "lower":
        return f"{where}: {a_name} tracks better than {b_name} ({values}; the intervals separate)."
    if order == "higher":
        return f"{where}: {a_name} tracks worse than {b_name} ({values}; the intervals separate)."
    if order == "overlap":
        return (f"{where}: {a_name} and {b_name} cannot be told apart ({values}; the "
                "intervals overlap).")
    if a.failed and not b.failed:
        return f"{where}: {a_name} fails in {a.failed} draw(s), {b_name} in none ({values})."
    if b.failed and not a.failed:
        return f"{where}: {b_name} fails in {b.failed} draw(s), {a_name} in none ({values})."
    return f"{where}: both fail in some draws ({values}); no comparison."


def tally(orders: Sequence[str]) -> dict[str, int]:
    """How many comparisons came out each way."""
    return {k: sum(o == k for o in orders) for k in ("lower", "higher", "overlap", "failed")}
