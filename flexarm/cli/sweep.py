"""The ``flexarm sweep`` and ``flexarm sweep-report`` sub-commands.

``flexarm sweep``         run (or resume) a grid or Monte-Carlo sweep on Dask into DIR
``flexarm sweep-report``  robustness plots and a CSV/Markdown summary of DIR

:func:`register` adds both to the ``flexarm`` parser; they follow its conventions (the
handler is ``args.run(args)``, errors are :class:`~flexarm.errors.FlexarmError`).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from flexarm.errors import ScenarioError
from flexarm.scenario import builtin_names

_VARY_HELP = (
    "a varied parameter by its dotted scenario path: PATH=START:STOP:COUNT (COUNT evenly "
    "spaced values, both ends included), PATH=VALUE, or with --samples a distribution "
    "PATH=uniform:LOW:HIGH, loguniform:LOW:HIGH, normal:MEAN:STD, lognormal:MEDIAN:SIGMA "
    "(repeat for several; docs/sweeps.md)"
)


def register(subparsers: Any) -> None:
    """Add ``sweep`` and ``sweep-report`` to the ``flexarm`` sub-command parsers."""
    sweep = subparsers.add_parser(
        "sweep", help="robustness sweep (grid or Monte-Carlo) on Dask, resumable",
        description="Run every combination of the varied parameters (or N random draws) "
                    "with every controller on a Dask cluster; results go to DIR/results.sqlite "
                    "as they arrive, and re-running the command resumes.",
    )
    sweep.add_argument("--scenario", default="nominal",
                       help=f"built-in scenario ({', '.join(builtin_names())}) or a TOML file "
                            "(default: nominal)")
    sweep.add_argument("--controllers", help="comma-separated controllers, e.g. fuzzy,pd,spong "
                                             "(default: the scenario's)")
    sweep.add_argument("--vary", action="append", default=[], metavar="PATH=SPEC", help=_VARY_HELP)
    sweep.add_argument("--samples", type=int, help="random design: number of points to draw")
    sweep.add_argument("--seed", type=int, help="seed of the random design (default 0)")
    sweep.add_argument("--duration", type=float, help="simulated time of every run [s]")
    sweep.add_argument("--out", type=Path, required=True, help="results folder (DIR)")
    add_cluster_options(sweep)
    sweep.add_argument("--retry-failed", action="store_true",
                       help="run again the runs stored as failed")
    sweep.add_argument("--keep-timeseries", action="store_true",
                       help="also write DIR/timeseries/<run id>.csv")
    sweep.set_defaults(run=_sweep)

    report = subparsers.add_parser(
        "sweep-report", help="robustness plots and summary tables of a sweep",
        description="Plot metrics against the varied parameters, per controller, and write "
                    "summary.csv and summary.md.",
    )
    report.add_argument("folder", type=Path, metavar="DIR",
                        help="a folder written by flexarm sweep")
    report.add_argument("--metric", action="append", dest="metrics", metavar="NAME",
                        help="a metric to plot (repeatable; default: overshoot_m and "
                             "rms_path_error_m; any key of metrics.json)")
    report.add_argument("--out", type=Path, help="where to write (default: DIR/report)")
    report.set_defaults(run=_report)


def add_cluster_options(parser: argparse.ArgumentParser) -> None:
    """``--workers N | --scheduler tcp://HOST:PORT`` (``flexarm sweep`` and ``flexarm tune``)."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=at_least_one,
                       help="local worker processes (default: one per core)")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", type=_scheduler_address,
                       help="run on an existing Dask cluster instead of a local one")


def at_least_one(text: str) -> int:
    """An argparse type: an integer >= 1 (``--workers``, ``--trials``)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _scheduler_address(text: str) -> str:
    """A Dask scheduler address, checked before a folder is made or a client started.

    (``distributed.Client`` refuses a malformed one only after its finaliser has waited
    and printed a traceback.)
    """
    try:
        from distributed.comm import registry
        from distributed.comm.addressing import parse_address, parse_host_port
    except ImportError:  # open_cluster names the missing extra
        return text
    expected = f"expected tcp://HOST:PORT, got {text!r}"
    try:
        scheme, location = parse_address(text, strict=False)
        host, port = parse_host_port(location)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{expected} ({exc})") from None
    if scheme not in registry.backends or scheme == "inproc" or not host or not 0 < port < 65536:
        raise argparse.ArgumentTypeError(f"{expected} (scheme tcp, tls, ws, wss or ucx)")
    return text


def _controllers(text: str | None, scenario: Any) -> tuple[str, ...]:
    if text is None:
        return (str(scenario.section("controller").get("kind", "fuzzy")),)
    return tuple(c.strip() for c in text.split(",") if c.strip())


@contextlib.contextmanager
def _dask_logging_quiet(debug: bool) -> Iterator[None]:
    """Keep Dask's own logging off stderr while a sweep runs (unless ``--debug``).

    When the scheduler dies mid-sweep, ``distributed.client`` logs 28 lines at ERROR
    level, two ``CancelledError`` tracebacks among them, before the sweep's own one-line
    ``error:`` (ClusterError) that says what happened and how to resume; a worker lost
    on a local cluster is reported the same way (a failed run, "the task was lost").
    So the ``distributed`` loggers show only CRITICAL records while the sweep runs and
    are restored after; ``--debug`` leaves them as configured.
    """
    try:  # importing it configures its loggers (distributed.client has its own level)
        import distributed  # noqa: F401
    except ImportError:  # open_cluster names the extra to install
        debug = True
    if debug:
        yield
        return

    loggers = [logging.getLogger("distributed")] + [
        logger for name, logger in logging.root.manager.loggerDict.items()
        if name.startswith("distributed.") and isinstance(logger, logging.Logger)
    ]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)


def _sweep(args: argparse.Namespace) -> None:
    from flexarm.scenario import load_scenario
    from flexarm.sweep.runner import run_sweep
    from flexarm.sweep.spec import SweepSpec
    from flexarm.sweep.variation import parse_variation

    if args.seed is not None and args.samples is None:
        raise ScenarioError("--seed needs --samples (the random design)")
    scenario = load_scenario(args.scenario)
    spec = SweepSpec(
        scenario=scenario,
        controllers=_controllers(args.controllers, scenario),
        variations=tuple(parse_variation(v) for v in args.vary),
        samples=args.samples,
        seed=0 if args.seed is None else args.seed,
        duration=args.duration,
    )
    # SIGTERM arrives as KeyboardInterrupt too (flexarm.cli.commands): the cluster is
    # shut down and the runs stored so far are kept
    with _dask_logging_quiet(getattr(args, "debug", False)):
        summary = run_sweep(
            spec, args.out, workers=args.workers, scheduler=args.scheduler,
            retry_failed=args.retry_failed, keep_timeseries=args.keep_timeseries,
            progress=True,
        )
    kept = f", {summary.skipped_failed} failed kept" if summary.skipped_failed else ""
    print(f"{summary.total} runs: {summary.ran} run now ({summary.done} done, {summary.failed} "
          f"failed), {summary.skipped_done} already done{kept} -> {args.out}")


def _report(args: argparse.Namespace) -> None:
    from flexarm.reproduction.note import note_overlay
    from flexarm.sweep.report import DEFAULT_METRICS, write_report

    files = write_report(args.folder, args.out, tuple(args.metrics or DEFAULT_METRICS),
                         overlay=note_overlay)
    print(f"sweep report: {', '.join(p.name for p in files)} -> {files[0].parent}")
