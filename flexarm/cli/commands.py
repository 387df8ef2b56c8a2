"""The ``flexarm`` command line.

``flexarm simulate``      one run: ``metrics.json``, ``timeseries.csv``, ``tracking.png``
``flexarm animate``       one run as a self-contained HTML animation (meshcat)
``flexarm reproduce``     the note's Section V: 3 controllers x 3 plants, Figs. 2-18, report.md
``flexarm fuzzy-export``  the note's fuzzy system (type-1 or interval type-2) as data, with its
                          adaptation surface and curve
``flexarm keys``          every controller's, joint model's and reference model's scenario keys
``flexarm sweep``         a robustness study on Dask, results in SQLite, resumable
``flexarm sweep-report``  its plots and summary
``flexarm tune``          robust gain tuning over several plants on Dask (Optuna), resumable
``flexarm urdf show``     a URDF's joints, links, masses, lengths, inertias and chain
``flexarm urdf edit``     a copy of a URDF with link masses or lengths changed

Errors print one line, ``error: ...``, on stderr and exit with 2 for bad input (files,
values, command-line arguments) and 1 for runtime failures; ``--debug`` (before or after
the command) shows the traceback instead. An exception flexarm did not raise on purpose
is a bug: it too prints one line, naming its type, and exits with 1. Ctrl-C exits with
130 (``error: interrupted``), SIGTERM (what a batch scheduler or a container runtime
sends first) with 143 (``error: terminated``); both unwind the command, so that its
staging folders and temporary files are removed and a local cluster is shut down.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from flexarm import __version__
from flexarm.cli.benchmark import register as register_benchmark
from flexarm.cli.rates import register as register_rates
from flexarm.cli.sweep import register as register_sweep
from flexarm.cli.tune import register as register_tune
from flexarm.cli.urdf import register as register_urdf
from flexarm.controllers import CONTROLLERS
from flexarm.errors import (
    ClusterError,
    FlexarmError,
    SimulationError,
    SimulationSettingsError,
    Terminated,
)
from flexarm.scenario import Scenario, builtin_names, load_scenario
from flexarm.settings import ENGINES

if TYPE_CHECKING:
    from flexarm.arm import Arm
    from flexarm.result import SimulationResult

_RUNTIME_ERRORS = (SimulationError, ClusterError)
#: Exit codes of a command stopped by a signal: 128 + the signal's number, as a shell
#: reports a process killed by it.
EXIT_INTERRUPTED = 130  # SIGINT (Ctrl-C)
EXIT_TERMINATED = 143  # SIGTERM


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """While the block runs, SIGTERM raises :class:`Terminated` in the main thread.

    Python's default for SIGTERM is to die at once, with no ``finally`` run: a
    ``.NAME.*.partial`` staging folder or a ``.tmp`` file stayed behind. Once the first
    SIGTERM has been received, further ones are ignored until the block has unwound, so
    that a second ``kill`` cannot cut the cleanup short (SIGKILL still can).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum: int, frame: object) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise Terminated

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """The ``flexarm`` command with arguments ``argv`` (default: ``sys.argv[1:]``).

    Returns:
        The exit code.
    """
    return _command(argv)[0]


def console() -> NoReturn:
    """The ``flexarm`` console script (and ``python -m flexarm.cli``): :func:`main`, then exit.

    ``flexarm simulate`` and ``flexarm animate`` exit without the interpreter's teardown
    (``os._exit`` once standard output and error are flushed): their files are written
    and closed inside the command, they leave no thread, connection or temporary file
    for exit time, and the teardown of the modules they import is a tenth of the
    command's time (docs/performance.md, "No teardown after the output"). Every other
    command exits as usual: Dask, Optuna and SQLite have work to do at exit.
    """
    code, args = _command(None)
    if getattr(args, "exits_at_once", False):
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:  # None: started with the stream closed
                with contextlib.suppress(OSError, ValueError):  # a closed pipe or file
                    stream.flush()
        os._exit(code)
    sys.exit(code)


def _command(argv: Sequence[str] | None) -> tuple[int, argparse.Namespace | None]:
    """Run the command of ``argv``: its exit code, and its arguments (None if unparsed)."""
    try:
        parser = _parser()  # its choices read the registries, plugins included
    except FlexarmError as exc:  # a plugin that cannot be registered
        print(f"error: {exc}", file=sys.stderr)
        return 2, None
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2), already printed
        return (exc.code if isinstance(exc.code, int) else 2), None
    return _run(args), args


def _run(args: argparse.Namespace) -> int:
    """Run the parsed command: its exit code, every error turned into one line."""
    debug = getattr(args, "debug", False)
    try:
        with _sigterm_raises():
            args.run(args)
    except FlexarmError as exc:
        if debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        runtime = isinstance(exc, _RUNTIME_ERRORS) and not isinstance(exc, SimulationSettingsError)
        return 1 if runtime else 2
    except Terminated:
        print("error: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        if debug:
            raise
        print(
            f"error: unexpected {type(exc).__name__}: {exc} (a bug in flexarm; "
            "--debug shows the traceback)",
            file=sys.stderr,
        )
        return 1
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with flexarm's one-line errors, and ``--debug`` on every (sub)command.

    argparse prints the usage and ``prog: error: message``; flexarm's errors are one
    ``error:`` line naming the command, the argument and what is allowed.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.add_argument(
            "--debug",
            action="store_true",
            default=argparse.SUPPRESS,  # a subcommand's default must not reset the main one
            help="show the traceback of an error",
        )

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flexarm",
        description="Flexible-joint arms and the direct fuzzy adaptive composite controller.",
    )
    parser.add_argument("--version", action="version", version=f"flexarm {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("simulate", help="simulate one run and write its results")
    _run_options(sim)
    sim.add_argument("--out", type=Path, required=True, help="output folder")
    sim.add_argument(
        "--overwrite", action="store_true", help="replace an existing --out (and --html)"
    )
    sim.add_argument(
        "--html",
        type=Path,
        metavar="FILE.html",
        help="also write the run as a self-contained HTML animation (docs/animation.md)",
    )
    _animation_options(sim)
    sim.set_defaults(run=_simulate, exits_at_once=True)

    ani = sub.add_parser("animate", help="simulate one run and write it as an HTML animation")
    _run_options(ani)
    ani.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="FILE.html",
        help="the self-contained HTML file (docs/animation.md)",
    )
    ani.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    _animation_options(ani)
    ani.set_defaults(run=_animate, exits_at_once=True)

    rep = sub.add_parser("reproduce", help="the note's 3 controllers x 3 plants, figures, report")
    rep.add_argument("--out", type=Path, required=True, help="output folder")
    rep.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    rep.add_argument(
        "--no-sensitivity",
        action="store_true",
        help="skip the sensitivity study of the unprinted details",
    )
    rep.add_argument(
        "--beyond",
        action="store_true",
        help="also compare type-1 and type-2 fuzzy, MSAC, PD and Spong with sensor noise and "
        "a payload grab, and a Monte-Carlo on Dask (several minutes; docs/beyond.md)",
    )
    rep.set_defaults(run=_reproduce)

    fz = sub.add_parser("fuzzy-export", help="write the note's fuzzy system and its surfaces")
    fz.add_argument("--out", type=Path, required=True, help="output folder")
    fz.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    fz.add_argument("--adaptation", choices=("type1", "type2"), default="type1",
                    help="type1: the note's sets (default); type2: interval type-2 sets")
    fz.add_argument("--footprint", type=float, default=0.0,
                    help="type-2 footprint f in [0, 1): set widths σ (1 ± f) (default 0)")
    fz.add_argument("--type-reduction", choices=("km", "nie-tan"), default="km",
                    help="type-2 reduction: km (Karnik–Mendel, default) or nie-tan")
    fz.set_defaults(run=_fuzzy_export)

    keys = sub.add_parser("keys", help="every component's scenario keys (plugins included)")
    keys.add_argument("--update", type=Path, metavar="FILE.md",
                      help="rewrite the generated block of FILE.md (flexarm's own components)")
    keys.set_defaults(run=_keys)

    register_urdf(sub)
    register_sweep(sub)
    register_tune(sub)
    register_rates(sub)
    register_benchmark(sub)
    return parser


def _keys(args: argparse.Namespace) -> None:
    from flexarm.keys import keys_markdown, update_keys_doc

    if args.update is None:
        print(keys_markdown(), end="")
    elif update_keys_doc(args.update):
        print(f"-> {args.update}")


def _run_options(parser: argparse.ArgumentParser) -> None:
    """What one run is: the scenario (built-in plant or file) and its overrides."""
    parser.add_argument("--controller", choices=CONTROLLERS.names(), help="default: the scenario's")
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--plant",
        choices=builtin_names(),
        default=None,
        help="a built-in scenario of the note (default: nominal)",
    )
    source.add_argument("--scenario", type=Path, help="a scenario TOML file (docs/scenarios.md)")
    parser.add_argument("--duration", type=_positive, help="simulated time [s] (default: one lap)")
    parser.add_argument("--rtol", type=_positive, help="relative tolerance of the integrator")
    parser.add_argument("--atol", type=_positive, help="absolute tolerance of the integrator")
    parser.add_argument(
        "--sample-rate",
        type=_positive,
        metavar="HZ",
        help="output samples per simulated second (default: 100; fewer for long runs)",
    )
    parser.add_argument(
        "--engine", choices=ENGINES,
        help="flexarm (default) or mujoco: the plant stepped by MuJoCo, the controller at "
             "[control]'s rate (the extra flexarm[mujoco])")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def _animation_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--fps",
        type=_positive,
        default=30.0,
        help="animation key frames per second of playback (default: 30)",
    )
    parser.add_argument(
        "--speed",
        type=_positive,
        default=1.0,
        help="simulated seconds per second of playback (default: 1)",
    )


def _scenario(args: argparse.Namespace) -> Scenario:
    """The scenario of --plant / --scenario with the command line's overrides."""
    scenario = load_scenario(
        args.scenario if args.scenario is not None else args.plant or "nominal"
    )
    if args.controller is not None:
        scenario = scenario.with_controller(args.controller)
    return scenario.with_values(
        "simulation", duration=args.duration, rtol=args.rtol, atol=args.atol,
        sample_rate=args.sample_rate, engine=args.engine,
    )


def _write_animation(
    args: argparse.Namespace, arm: Arm, result: SimulationResult, path: Path, title: str
) -> None:
    from flexarm.output.animation import write_html

    info = write_html(result, arm, path, fps=args.fps, speed=args.speed, title=title)
    print(
        f"animation: {info.frames} frames at {info.fps:g} fps ({info.duration_s:g} s), "
        f"{info.size_bytes / 1e6:.2f} MB, joint deflection drawn x{info.deflection_scale:g} "
        f"-> {info.path}"
    )


def _check_animation(args: argparse.Namespace, scenario: Scenario, path: Path) -> Arm:
    """Refuse before the run what the animation would refuse after it (meshes included)."""
    from flexarm.output.animation import check_animation
    from flexarm.output.results import check_output_file

    check_output_file(path, args.overwrite)
    arm = scenario.build_plant().arm
    duration = scenario.simulation_settings().duration
    if duration is None:
        duration = scenario.build_trajectory().duration
    check_animation(arm, path, duration, fps=args.fps, speed=args.speed)
    return arm


def _animate(args: argparse.Namespace) -> None:
    scenario = _scenario(args)
    arm = _check_animation(args, scenario, args.out)  # before the run: fail fast
    with _progress_bar() as progress:
        result, _ = scenario.run(progress=progress)
    _write_animation(
        args, arm, result, args.out, f"{result.controller} controller, {scenario.name} plant"
    )


def _simulate(args: argparse.Namespace) -> None:
    from flexarm.output.figure_process import FigureProcess
    from flexarm.output.results import (
        check_output_dir,
        staged_output_dir,
        write_json,
        write_timeseries,
    )

    scenario = _scenario(args)
    out: Path = args.out
    check_output_dir(out, args.overwrite)  # before the run: fail fast
    arm = None if args.html is None else _check_animation(args, scenario, args.html)
    # started before the run: it gets matplotlib ready meanwhile (flexarm.output.figure_process)
    with FigureProcess() as figure:
        with _progress_bar() as progress:
            result, metrics = scenario.run(progress=progress)
        title = f"{result.controller} controller, {scenario.name} plant"
        with staged_output_dir(out, args.overwrite) as stage:
            try:
                figure.draw(result, stage / "tracking.png", title)
                write_json(metrics.to_dict(), stage / "metrics.json")
                write_timeseries(result, stage / "timeseries.csv")
                figure.wait()
            finally:  # stopped before the staging folder is removed or committed
                figure.close()
            if arm is not None:
                # inside the staging block: an animation that fails leaves --out as it was
                _write_animation(args, arm, result, args.html, title)
    overshoot = "n/a" if metrics.overshoot_m is None else f"{metrics.overshoot_m:.4f} m"
    print(
        f"{title}: overshoot {overshoot}, RMS path error {metrics.rms_path_error_m:.4f} m, "
        f"{result.rhs_evaluations} evaluations in {result.wall_time_s:.2f} s -> {out}"
    )


@contextlib.contextmanager
def _progress_bar() -> Iterator[Callable[[str, float, float], None]]:
    """A progress callback for :func:`flexarm.simulate.simulate`: a tqdm bar on stderr.

    The bar runs through the integration, then through the evaluation of the outputs at
    the samples (each half of the bar), showing the phase, the simulated time reached
    and tqdm's estimate of the time left. It appears only once the run has taken 2 s
    (tqdm's ``delay``), so the note's 0.4 s runs print nothing while a 2 400 s run says
    how long it will take; it is closed (its line ended) however the run ends, so that
    an ``error:`` line stays a line of its own.
    """
    from tqdm import tqdm

    bar = tqdm(total=2.0, desc="simulate", file=sys.stderr, delay=2.0,
               bar_format="{desc} {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]")

    def update(phase: str, t: float, duration: float) -> None:
        done = min(t, duration) / duration
        bar.set_description_str(f"simulate: {phase}, t = {t:.1f} of {duration:g} s",
                                refresh=False)
        bar.update((done if phase == "integrating" else 1.0 + done) - bar.n)

    try:
        yield update
    finally:
        bar.close()


def _reproduce(args: argparse.Namespace) -> None:
    from tqdm import tqdm

    from flexarm.reproduction.reproduce import reproduce

    def progress(jobs: Sequence[Any], desc: str) -> Iterable[Any]:
        return tqdm(jobs, desc=desc, unit="run", file=sys.stderr)

    claims = reproduce(
        args.out, overwrite=args.overwrite, sensitivity=not args.no_sensitivity, progress=progress,
        beyond=args.beyond,
    )
    agree = sum(c.agrees for c in claims)
    print(f"{agree} of {len(claims)} claims of the note agree -> {args.out / 'report.md'}")


def _fuzzy_export(args: argparse.Namespace) -> None:
    from flexarm.controllers import FuzzyAdaptiveController
    from flexarm.fuzzy import write_fuzzy_export
    from flexarm.output.results import staged_output_dir

    # the schedule the controller runs with these settings (errors before any writing)
    schedule = FuzzyAdaptiveController(adaptation=args.adaptation, footprint=args.footprint,
                                       type_reduction=args.type_reduction).schedule
    # refused over an existing folder: it may hold a fuzzy.json the user has edited
    with staged_output_dir(args.out, args.overwrite) as stage:
        write_fuzzy_export(schedule, stage)
    kind = "interval type-2 " if args.adaptation == "type2" else ""
    print(f"{kind}fuzzy system, adaptation surface and curve -> {args.out}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
