"""The tracking figure drawn by a second process, which gets ready while the run integrates.

``flexarm simulate`` ends with ``tracking.png``. Drawn in the command's own process, after
the run, the figure cost matplotlib's import (~0.3 s) and a first drawing that loads the
fonts and builds the mathtext parser (~0.3 s, against ~0.12 s for the same figure drawn
a second time): a third of the command's ~2 s (docs/performance.md). The run needs no
matplotlib and the machine has a second core, so :class:`FigureProcess` starts a Python
process when the command starts. That process imports matplotlib and draws a throw-away
tracking figure with the same texts while the run integrates, then waits for the run on
its standard input. The command sends the result (:meth:`FigureProcess.draw`), writes
``metrics.json`` and ``timeseries.csv`` meanwhile, and waits for the figure
(:meth:`FigureProcess.wait`) before it commits its output folder.

The figure is the one :func:`flexarm.output.figures.plot_tracking` draws (the process
calls it; a test holds the two PNGs equal pixel for pixel). It is drawn in this process
instead where a second process would not pay: matplotlib's Agg backend is already
imported here (a notebook, a test session: there is no import to hide), this process may
use one core only, or the second process cannot be started.

The second process ignores Ctrl-C (the command stops it on every way out,
:meth:`FigureProcess.close`) and exits when its standard input closes, so it does not
outlive a command that was killed.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from types import TracebackType

import numpy as np

from flexarm.errors import ExportError
from flexarm.simulate import SimulationResult

#: What the second process prints once the figure is written.
_DONE = b"done\n"


def _second_core() -> bool:
    """Whether this process may run on more than one core."""
    try:
        return len(os.sched_getaffinity(0)) > 1
    except AttributeError:  # pragma: no cover - not Linux
        return (os.cpu_count() or 1) > 1


class FigureProcess:
    """The process that draws ``flexarm simulate``'s tracking figure (a context manager).

    Start it before the run; :meth:`draw` once the run is done; :meth:`wait` before the
    output is committed. Without a second process (see the module's docstring)
    :meth:`draw` draws here and :meth:`wait` returns at once.
    """

    def __init__(self, separate: bool | None = None) -> None:
        """Start the second process.

        Args:
            separate: True for a second process, False to draw here, None (the default)
                for a second process unless matplotlib's Agg backend is imported here or
                this process may use one core only.
        """
        self._process: subprocess.Popen[bytes] | None = None
        if separate is None:
            separate = "matplotlib.backends.backend_agg" not in sys.modules and _second_core()
        if not separate:
            return
        # the process imports flexarm from its own path, else from where this one found it
        # (appended: a folder put first would shadow the standard library's modules)
        source = str(Path(__file__).resolve().parents[2])
        code = ("import sys; s = sys.argv[1]; s in sys.path or sys.path.append(s); "
                "from flexarm.output.figure_process import _serve; sys.exit(_serve())")
        # its errors go to a file: a pipe nobody reads until the end could fill and block it
        self._errors = tempfile.TemporaryFile()
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-c", code, source],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._errors)
        except OSError:  # drawn here
            self._errors.close()

    @property
    def separate(self) -> bool:
        """Whether the figure is drawn by a second process."""
        return self._process is not None

    def draw(self, result: SimulationResult, path: Path, title: str) -> None:
        """Have the tracking figure of ``result`` written to ``path`` (a PNG).

        Raises:
            ExportError: drawn here, and the figure cannot be written.
        """
        if self._process is None:
            from flexarm.output.figures import plot_tracking

            plot_tracking(result, path, title)
            return
        assert self._process.stdin is not None
        # the result without what does not pickle (the plant, the path, read-only mappings)
        sent = dataclasses.replace(result, plant=None, trajectory=None,
                                   logs=dict(result.logs), perturbations={})
        try:
            pickle.dump((sent, Path(path), title), self._process.stdin,
                        protocol=pickle.HIGHEST_PROTOCOL)
            self._process.stdin.close()
        except OSError:  # the process died: wait() says why
            pass

    def wait(self) -> None:
        """Wait until the figure is written.

        Raises:
            ExportError: the second process could not write it (its last line of error).
        """
        if self._process is None:
            return
        assert self._process.stdout is not None
        out = self._process.stdout.read()  # until the process ends
        self._process.wait()
        if self._process.returncode != 0 or out != _DONE:
            self._errors.seek(0)
            lines = self._errors.read().decode(errors="replace").strip().splitlines()
            reason = lines[-1] if lines else f"exit status {self._process.returncode}"
            raise ExportError(f"the tracking figure: {reason}")

    def close(self) -> None:
        """Stop the second process if it still runs (the command ends, whichever way)."""
        if self._process is None:
            return
        if self._process.poll() is None:
            self._process.kill()
            self._process.wait()
        for pipe in (self._process.stdin, self._process.stdout, self._errors):
            if pipe is not None:
                pipe.close()

    def __enter__(self) -> FigureProcess:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()


def _warm_up() -> None:
    """Draw a throw-away tracking figure: fonts, mathtext and the PNG writer get loaded.

    Two samples of the fuzzy controller's logs (K_p and K_d per axis) and two torques:
    every kind of text the real figure has, with the same legend entries for the note's
    arm. Nothing it caches changes the next figure (a test holds the figure equal, byte
    for byte, to the one :func:`~flexarm.output.figures.plot_tracking` writes in the
    calling process).
    """
    import io

    from flexarm.output.figures import _DPI, tracking_figure

    two = np.zeros((2, 2))
    names = ("Kp1", "Kp2", "Kd1", "Kd2")
    result = SimulationResult(
        t=np.array([0.0, 1.0]), q=two, dq=two, qm=two, dqm=two, tau=two,
        y=np.zeros((2, 4)), y_ref=np.zeros((2, 4)), p_d=two, v_d=two, z=np.zeros((2, 0)),
        logs={name: np.zeros(2) for name in names}, task_names=("x", "y"),
        controller="warm-up", wall_time_s=0.0, rhs_evaluations=0)
    tracking_figure(result, "warm-up").savefig(io.BytesIO(), format="png", dpi=_DPI)


def _serve() -> int:
    """The second process: warm up, read (result, path, title), write the figure."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the command stops this process
    _warm_up()
    try:
        result, path, title = pickle.load(sys.stdin.buffer)
    except EOFError:  # the command ended before its run did
        return 0
    from flexarm.output.figures import plot_tracking

    try:
        plot_tracking(result, path, title)
    except ExportError as exc:
        print(exc, file=sys.stderr)
        return 1
    sys.stdout.buffer.write(_DONE)
    sys.stdout.flush()
    # the figure is written and closed: the interpreter's teardown (~0.1 s with
    # matplotlib and Pinocchio loaded) would only keep the command waiting
    os._exit(0)
