"""Benchmarks measured in one run on this machine: fuzzy engine and the note's nominal run.

Prints ratios, never asserts a time (machines here are shared and noisy)::

    python benchmarks/run.py [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from fuzzy_bench import bench_fuzzy

from flexarm import (
    FlexibleJointArm,
    FuzzyAdaptiveController,
    LinearJoints,
    load_arm,
    simulate,
    square,
)


def bench_nominal(repeat: int = 3) -> dict[str, float]:
    """Wall time of the note's nominal 60 s fuzzy run (best of ``repeat``), and its path
    agreement with a tight-tolerance run."""
    plant = FlexibleJointArm(load_arm(), LinearJoints(500.0, 1.0))
    walls, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = simulate(plant, FuzzyAdaptiveController(), square())
        walls.append(time.perf_counter() - start)
    tight = simulate(
        plant, FuzzyAdaptiveController(), square(), rtol=1e-9, atol=1e-11, method="DOP853"
    )
    gap = float(np.max(np.linalg.norm(result.position - tight.position, axis=1)))
    wall = min(walls)
    return {
        "nominal_wall_s": wall,
        "nominal_realtime_factor": 60.0 / wall,
        "nominal_rhs_evaluations": result.rhs_evaluations,
        "wall_per_evaluation_us": result.wall_time_s / result.rhs_evaluations * 1e6,
        "path_gap_vs_tight_m": gap,
        "tight_rhs_evaluations": tight.rhs_evaluations,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="also write the numbers to this file")
    args = parser.parse_args()
    fuzzy = bench_fuzzy()
    nominal = bench_nominal()
    print(
        f"fuzzy step (4 lambdas): fast {fuzzy['fast_us']:.1f} us, literal "
        f"{fuzzy['literal_us']:.0f} us -> {fuzzy['speedup']:.0f}x faster"
    )
    print(
        f"nominal 60 s fuzzy run: {nominal['nominal_wall_s']:.2f} s wall "
        f"(real-time factor {nominal['nominal_realtime_factor']:.0f}), "
        f"{nominal['nominal_rhs_evaluations']} evaluations "
        f"(~{nominal['wall_per_evaluation_us']:.0f} us of wall each, sampling included); "
        "path within "
        f"{nominal['path_gap_vs_tight_m'] * 1e3:.3f} mm of a rtol 1e-9 DOP853 run"
    )
    if args.json:
        numbers = {
            "fuzzy_eval_us": fuzzy["fast_us"],
            "fuzzy_literal_us": fuzzy["literal_us"],
            **nominal,
        }
        args.json.write_text(json.dumps(numbers, indent=2) + "\n")


if __name__ == "__main__":
    main()
