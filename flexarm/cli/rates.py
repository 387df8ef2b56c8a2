"""The ``flexarm rates`` sub-command: each shipped law at a control rate and delay.

:func:`register` adds it to the ``flexarm`` parser (:mod:`flexarm.reproduction.rates`
runs the study; docs/sampled.md shows its figure and table).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from flexarm.settings import ENGINES


def register(subparsers: Any) -> None:
    """Add ``rates`` to the ``flexarm`` sub-command parsers."""
    rates = subparsers.add_parser(
        "rates", help="every shipped law against control rate and delay (docs/sampled.md)",
        description="Run every shipped law on the nominal and soft plants at control rates "
                    "of 250 Hz to 8 kHz and delays of 0 to 5 ms (zero-order hold), beside "
                    "the continuous law; write rates.json, rates.md and rates.png.")
    rates.add_argument("--out", type=Path, required=True, help="output folder")
    rates.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    rates.add_argument("--quick", action="store_true",
                       help="two rates, one delay, the nominal plant, 1 s runs")
    rates.add_argument("--engine", choices=ENGINES, default="flexarm",
                       help="the sampled runs' engine (mujoco: several times faster at kHz rates, "
                            "the extra flexarm[mujoco])")
    rates.set_defaults(run=_rates)


def _rates(args: argparse.Namespace) -> None:
    from flexarm.output.results import check_output_dir, staged_output_dir
    from flexarm.reproduction.rates import run_study, write_study

    check_output_dir(args.out, args.overwrite)  # before the runs: fail fast
    study = run_study(quick=args.quick, engine=args.engine)
    with staged_output_dir(args.out, args.overwrite) as stage:
        write_study(study, stage)
    failing = sum(1 for r in study["runs"] if r["failed"])
    print(f"{len(study['runs'])} runs, {failing} failing -> {args.out / 'rates.md'}")
