"""The ``flexarm tune`` sub-command: robust parameter tuning over several plants (docs/tuning.md).

:func:`register` adds it to the ``flexarm`` parser; it follows the parser's conventions
(the handler is ``args.run(args)``, errors are :class:`~flexarm.errors.FlexarmError`, a
bad ``--param``, range or objective is one ``error:`` line and exit 2, before any folder
is written or cluster started).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from flexarm.cli.sweep import add_cluster_options, at_least_one
from flexarm.controllers import CONTROLLERS
from flexarm.scenario import builtin_names


def register(subparsers: Any) -> None:
    """Add ``tune`` to the ``flexarm`` sub-command parsers."""
    tune = subparsers.add_parser(
        "tune", help="tune gains robustly over several plants (Optuna on Dask, resumable)",
        description="Search the given parameter ranges for the values that minimise an "
                    "objective, judged on every --scenario at once (worst or mean); trials "
                    "run on Dask in batches, the study is DIR/study.journal, and running the "
                    "same command again continues it. Writes DIR/best/NAME.toml, trials.csv, "
                    "report.md, history.png and importance.png.",
    )
    tune.add_argument("--scenario", action="append", dest="scenarios", metavar="S",
                      help=f"a built-in scenario ({', '.join(builtin_names())}) or a TOML file; "
                           "repeat for several plants (default: nominal)")
    tune.add_argument("--param", action="append", dest="params", default=[],
                      metavar="PATH=LOW:HIGH[:log]",
                      help="a tuned parameter by its dotted scenario path and its range "
                           "(repeat; e.g. controller.output_gains.position=50:5000:log)")
    tune.add_argument("--objective", metavar="METRIC",
                      help="a metric of metrics.json to minimise (default rms_path_error_m), "
                           "or target:METRIC=VALUE[,METRIC=VALUE...] (inverse calibration)")
    tune.add_argument("--aggregate", choices=("worst", "mean"), default="worst",
                      help="a trial's value over the scenarios (default worst)")
    tune.add_argument("--torque-limit", type=float, metavar="N·m",
                      help="a run whose peak |τ| exceeds this makes the trial infeasible")
    tune.add_argument("--min-coverage", type=float, metavar="FRACTION",
                      help="a run whose path_coverage is below this makes the trial "
                           "infeasible (e.g. 0.98 with an overshoot objective)")
    tune.add_argument("--trials", type=at_least_one, default=50,
                      help="finished trials the study should have (default 50)")
    tune.add_argument("--duration", type=float, help="simulated time of every run [s]")
    tune.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    tune.add_argument("--controller", choices=CONTROLLERS.names(),
                      help="run every scenario with this controller (default: each one's)")
    tune.add_argument("--sampler", choices=("tpe", "random"), default="tpe",
                      help="Optuna's multivariate TPE (default) or random search")
    tune.add_argument("--out", type=Path, required=True, help="the tune's folder (DIR)")
    add_cluster_options(tune)
    tune.set_defaults(run=_tune)


def _tune(args: argparse.Namespace) -> None:
    from flexarm.tuning.runner import run_tune
    from flexarm.tuning.spec import make_spec

    spec = make_spec(args.scenarios or ["nominal"], args.params, objective=args.objective,
                     aggregate=args.aggregate, torque_limit=args.torque_limit,
                     min_coverage=args.min_coverage,
                     duration=args.duration, controller=args.controller, seed=args.seed,
                     sampler=args.sampler)
    # Ctrl-C and SIGTERM are deferred to a point between two tells (tuning.runner)
    result = run_tune(spec, args.out, args.trials, workers=args.workers,
                      scheduler=args.scheduler, progress=True)
    best = "no feasible trial" if result.best_params is None else (
        f"best {result.best_value:.6g} (trial {result.best_trial}): "
        + ", ".join(f"{k} = {v:.6g}" for k, v in result.best_params.items()))
    print(f"{result.finished} trials ({result.ran} run now); {best} -> {args.out}")
