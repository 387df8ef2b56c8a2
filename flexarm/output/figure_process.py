"""The tracking figure drawn by a second process, which gets ready while the run integrates.

``flexarm simulate`` ends with ``tracking.png``. Drawn in the command's own process, after
the run, the figure cost matplotlib's import and a first drawing that loads the fonts
and builds the mathtext parser, about a third of the command (docs/performance.md, "The
command line's second core"). The run needs no
matplotlib, so where a second core is free :class:`FigureProcess` starts a Python process when
the command starts. That process imports matplotlib and draws a throw-away tracking
figure with the same texts while the run integrates, then waits for the run on its
standard input. The command sends the result (:meth:`FigureProcess.draw`), writes
``metrics.json`` and ``timeseries.csv`` meanwhile, and waits for the figure
(:meth:`FigureProcess.wait`) before it commits its output folder.

The figure is the one :func:`flexarm.output.figures.plot_tracking` draws (the process
calls it; a test holds the two PNGs equal byte for byte). It is drawn in this process
instead where a second process would not pay: matplotlib's Agg backend is already
imported here (a notebook, a test session: there is no import to hide), or fewer than
two cores are free, one for the command and one for the second process (one core only,
or a busy machine). The environment
variable ``FLEXARM_FIGURE_PROCESS`` overrides the rule: ``1`` for a second process, ``0``
for none. Where the second process fails for any reason but the figure's own
:class:`~flexarm.errors.ExportError` (its interpreter does not start, an import fails,
no answer in time), the figure is drawn here.

The second process ignores Ctrl-C; the command stops it on every way out
(:meth:`FigureProcess.close`, before its staging folder is removed or committed). A
command killed with SIGKILL cannot: the second process then exits when its standard input
closes, which it reads once its warm-up is done, or, if the run
had been sent, once the figure is written into the dead command's staging folder.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path
from types import TracebackType
from typing import NoReturn

import numpy as np

from flexarm.errors import ExportError
from flexarm.result import SimulationResult

#: What the second process prints last: the figure is written, or why it is not.
_DONE = "done"
_ERROR = "error "
#: ``FLEXARM_FIGURE_PROCESS``: "1" a second process wherever one can start, "0" never;
#: unset, the rule of :func:`_pays`.
_VARIABLE = "FLEXARM_FIGURE_PROCESS"


def _cores() -> int:
    """How many cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _others_running() -> float:
    """How many other processes run now.

    Linux's count of runnable tasks (``/proc/loadavg``), less this process; elsewhere the
    1-minute load average. The instantaneous count, because the average lags: it stays
    near 1 for a minute after a job has ended.
    """
    try:
        with open("/proc/loadavg", encoding="ascii") as loadavg:
            return int(loadavg.read().split()[3].split("/")[0]) - 1
    except (OSError, IndexError, ValueError):  # pragma: no cover - not Linux
        return os.getloadavg()[0]


def _pays() -> bool:
    """Whether a second process would pay.

    It does where matplotlib's Agg backend is not imported here and two cores are free,
    one for this process and one for the second (with both cores of a 2-core machine busy,
    the second process's imports and warm-up slow the command down instead).
    """
    if "matplotlib.backends.backend_agg" in sys.modules:
        return False
    return _cores() - _others_running() >= 2


def _separate() -> bool:
    """Whether to draw in a second process: ``FLEXARM_FIGURE_PROCESS``, else :func:`_pays`.

    Raises:
        ExportError: the variable is set to anything but "0" or "1".
    """
    choice = os.environ.get(_VARIABLE, "")
    if choice not in ("", "0", "1"):
        raise ExportError(f"{_VARIABLE} must be 0 or 1 or unset, got {choice!r}")
    if not sys.executable or getattr(sys, "frozen", False):
        return False  # no interpreter to start (an embedded or frozen application)
    return choice == "1" or (choice == "" and _pays())


class FigureProcess:
    """The process that draws ``flexarm simulate``'s tracking figure (a context manager).

    Start it before the run; :meth:`draw` once the run is done; :meth:`wait` before the
    output is committed; :meth:`close` (or the end of the ``with`` block) before the
    output folder is removed or committed. Without a second process (see the module's
    docstring) :meth:`draw` draws here and :meth:`wait` returns at once; where the second
    process fails for any reason but the figure's own :class:`ExportError` (it could not
    start its interpreter, import, or answer within :meth:`wait`'s time), :meth:`wait`
    draws here instead.
    """

    def __init__(self, separate: bool | None = None) -> None:
        """Start the second process.

        Args:
            separate: True for a second process, False to draw here, None (the default)
                for ``FLEXARM_FIGURE_PROCESS``'s choice or, unset, a second process
                unless matplotlib's Agg backend is imported here or fewer than two
                cores are free.

        Raises:
            ExportError: ``FLEXARM_FIGURE_PROCESS`` is not 0, 1 or unset.
        """
        self._process: subprocess.Popen[bytes] | None = None
        self._request: tuple[SimulationResult, Path, str] | None = None
        if not (_separate() if separate is None else separate):
            return
        # the process finds its modules where this one does: this process's sys.path (not
        # the working folder that ``-c`` would put first, nor the default path, where
        # another flexarm may be installed)
        code = ("import sys; sys.path[:] = sys.argv[1:]; "
                "from flexarm.output.figure_process import _serve; _serve()")
        # its standard error is not read: a failure other than the figure's ExportError
        # makes wait() draw here, which raises this process's own error if there is one
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-c", code, *sys.path], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        except (OSError, ValueError, TypeError):
            pass  # drawn here

    @property
    def separate(self) -> bool:
        """Whether the figure is drawn by a second process."""
        return self._process is not None

    def draw(self, result: SimulationResult, path: Path, title: str) -> None:
        """Have the tracking figure of ``result`` written to ``path`` (a PNG).

        Raises:
            ExportError: drawn here, and the figure cannot be written.
        """
        self._request = (result, Path(path), title)
        if self._process is None:
            _draw_here(result, Path(path), title)
            return
        assert self._process.stdin is not None
        # the result without what does not pickle (the plant, the path, read-only mappings)
        sent = dataclasses.replace(result, plant=None, trajectory=None,
                                   logs=dict(result.logs), perturbations={})
        try:  # flushed, not closed: wait()'s communicate closes it
            pickle.dump((sent, Path(path), title), self._process.stdin,
                        protocol=pickle.HIGHEST_PROTOCOL)
            self._process.stdin.flush()
        except OSError:  # the process died: wait() draws here
            pass

    def wait(self) -> None:
        """Wait until the figure is written.

        The second process has 60 s plus 0.1 ms per sample (a generous bound on drawing
        a million samples); past that, or if it died or answered anything but its
        protocol, it is stopped and the figure drawn here.

        Raises:
            ExportError: the figure cannot be written (the second process's reason, or
                this process's when drawn here).
        """
        if self._process is None or self._request is None:
            return
        result, path, title = self._request
        try:
            # communicate, not wait: wait(timeout) polls at growing intervals, which the
            # command spends idle after the figure is written; communicate returns when
            # the answer's end arrives
            raw = self._process.communicate(timeout=60.0 + 1e-4 * result.t.size)[0]
        except subprocess.TimeoutExpired:
            raw = b""
        answer = raw.decode(errors="replace").strip()
        last = answer.splitlines()[-1] if answer else ""
        if last == _DONE and self._process.returncode == 0:
            return
        if last.startswith(_ERROR):
            raise ExportError(last[len(_ERROR):])
        self.close()
        for stray in path.parent.glob(f".{path.name}.*.tmp"):  # of a process killed while
            stray.unlink(missing_ok=True)                     # writing (atomic_path)
        _draw_here(result, path, title)

    def close(self) -> None:
        """Stop the second process if it still runs (the command ends, whichever way)."""
        if self._process is None:
            return
        if self._process.poll() is None:
            self._process.kill()
            self._process.wait()
        for pipe in (self._process.stdin, self._process.stdout):
            if pipe is not None:
                pipe.close()

    def __enter__(self) -> FigureProcess:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()


def _draw_here(result: SimulationResult, path: Path, title: str) -> None:
    from flexarm.output.figures import plot_tracking

    plot_tracking(result, path, title)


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


def _serve() -> NoReturn:
    """The second process: warm up, read (result, path, title), write the figure.

    Its last line on standard output is ``done`` or ``error`` and the figure's
    :class:`ExportError`; then it exits at once (the interpreter's teardown, with
    matplotlib and Pinocchio loaded, would only keep the command waiting).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the command stops this process
    _warm_up()
    try:
        result, path, title = pickle.load(sys.stdin.buffer)
    except EOFError:  # the command ended before its run did
        os._exit(0)
    try:
        _draw_here(result, path, title)
        answer = _DONE
    except ExportError as exc:
        answer = f"{_ERROR}{exc}".replace("\n", " ")
    sys.stdout.write(f"\n{answer}\n")
    sys.stdout.flush()
    os._exit(0)
