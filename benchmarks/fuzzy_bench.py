"""Cost of one control step of the note's fuzzy adaptation: all four lambdas (Sec. IV).

Compares the fast engine (``FuzzyGainSchedule.lambdas``) with the literal rule-by-rule,
point-by-point algorithm of ``tests/fuzzy_literal.py``. Run::

    PYTHONPATH=. python benchmarks/fuzzy_bench.py
"""

from __future__ import annotations

import sys
import timeit
from pathlib import Path

import numpy as np

from flexarm.fuzzy import note_gain_schedule

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fuzzy_literal  # noqa: E402


def bench_fuzzy(repeat: int = 7) -> dict[str, float]:
    """Microseconds per control step (lambda1..lambda4) of the fast and the literal engine.

    Each figure is the best of ``repeat`` timing runs, over errors typical of a run
    (centimetres, decimetres per second) on the note's two task axes.
    """
    schedule = note_gain_schedule()
    rng = np.random.default_rng(0)
    steps = [(rng.normal(0.0, 0.05, 2), rng.normal(0.0, 0.5, 2)) for _ in range(64)]

    def fast() -> None:
        for e_pos, e_vel in steps:
            schedule.lambdas(e_pos, e_vel)

    def literal() -> None:
        for e_pos, e_vel in steps[:4]:
            fuzzy_literal.lambdas(schedule, e_pos, e_vel)

    fast_us = min(timeit.repeat(fast, number=20, repeat=repeat)) / (20 * len(steps)) * 1e6
    literal_us = min(timeit.repeat(literal, number=1, repeat=max(1, repeat // 2))) / 4 * 1e6
    return {"fast_us": fast_us, "literal_us": literal_us, "speedup": literal_us / fast_us}


if __name__ == "__main__":
    result = bench_fuzzy()
    print(f"fast engine : {result['fast_us']:9.1f} us per control step (4 lambdas)")
    print(f"literal     : {result['literal_us']:9.1f} us per control step")
    print(f"speed-up    : {result['speedup']:9.0f} x")
