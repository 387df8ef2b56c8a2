"""The ``flexarm benchmark`` sub-command: every law tuned alike, judged on held-out draws.

:func:`register` adds it to the ``flexarm`` parser (docs/benchmark.md); bad options are
one ``error:`` line and exit 2, before any folder is written or cluster started.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from flexarm.cli.sweep import add_cluster_options, at_least_one


def register(subparsers: Any) -> None:
    """Add ``benchmark`` to the ``flexarm`` sub-command parsers."""
    bench = subparsers.add_parser(
        "benchmark", help="tune every controller alike and compare them on held-out "
                          "conditions with 95 %% intervals",
        description="For each arm and controller: tune with the same budget, seed, "
                    "objective (RMS tracking error, worst over training plants, coverage >= "
                    "0.98, URDF torque limit) and search ranges; then evaluate tuned and "
                    "printed gains on held-out conditions (soft, nonlinear, noise, payload, "
                    "limits, 500 Hz with 1 ms delay), each a Monte-Carlo of draws. Writes "
                    "DIR/report.md, index.html, results.json and best/; running the same "
                    "command again resumes.")
    bench.add_argument("--arm", action="append", dest="arms", metavar="NAME|FILE",
                       help="note, three-link, ur5, panda or a scenario file (repeat; "
                            "default all four, --quick: note)")
    bench.add_argument("--controllers", metavar="A,B,...",
                       help="comma-separated controllers (default every law and fuzzy-type2)")
    bench.add_argument("--budget", type=at_least_one, metavar="TRIALS",
                       help="trials of every tune (default 32, --quick 4)")
    bench.add_argument("--draws", type=at_least_one, metavar="N",
                       help="draws of every held-out condition, at least 2 (default 4, "
                       "--quick 2)")
    bench.add_argument("--quick", action="store_true",
                       help="small budget and draws on the note's arm (CI, a first look)")
    bench.add_argument("--seed", type=int, default=0,
                       help="the tunes' sampler seed and the joints' draws' (default 0; the "
                       "noise seed is the draw's number)")
    bench.add_argument("--out", type=Path, required=True, help="the benchmark's folder (DIR)")
    add_cluster_options(bench)
    bench.set_defaults(run=_benchmark)


def _benchmark(args: argparse.Namespace) -> None:
    from flexarm.benchmark.runner import make_spec, run_benchmark

    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()] \
        if args.controllers else None
    spec = make_spec(args.arms, controllers, args.budget, args.draws, args.quick, args.seed)
    run_benchmark(spec, args.out, workers=args.workers, scheduler=args.scheduler)
    print(f"benchmark -> {args.out / 'report.md'}, {args.out / 'index.html'}")
