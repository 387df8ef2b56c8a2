"""The tracking figure drawn by a second process (flexarm.output.figure_process).

The second process must write the figure :func:`plot_tracking` writes here, report the
figure's errors as one ExportError, leave the figure to this process when it fails
otherwise, and never outlive the command; the rule that decides whether a second process
is used is tested on its own.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import matplotlib.image
import numpy as np
import pytest

from flexarm.controllers import PDController
from flexarm.errors import ExportError
from flexarm.output import figure_process
from flexarm.output.figure_process import FigureProcess
from flexarm.output.figures import plot_tracking
from flexarm.scenario import load_scenario
from flexarm.simulate import simulate
from tests.loopback import child_pids


@pytest.fixture(scope="module")
def result():
    return load_scenario("nominal").with_values("simulation", duration=8.0).run()[0]


def _drawn_there(result, path, title) -> bool:
    with FigureProcess(separate=True) as figure:
        assert figure.separate
        figure.draw(result, path, title)
        figure.wait()
        return figure._process is not None and figure._process.returncode == 0


def test_the_second_process_writes_the_figure_drawn_here(result, tmp_path):
    """The same PNG, byte for byte, as plot_tracking in this process (pixels checked too,
    so that a difference in metadata alone would still say what differs)."""
    here, there = tmp_path / "here.png", tmp_path / "there.png"
    plot_tracking(result, here, "fuzzy controller, nominal plant")
    assert _drawn_there(result, there, "fuzzy controller, nominal plant")
    assert np.array_equal(matplotlib.image.imread(here), matplotlib.image.imread(there))
    assert here.read_bytes() == there.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["here.png", "there.png"]


def test_a_run_without_gains_is_drawn_alike(tmp_path):
    """Two panels (PD logs no gains), not the warm-up's three."""
    scenario = load_scenario("nominal").with_values("simulation", duration=2.0)
    result = simulate(scenario.build_plant(), PDController(), scenario.build_trajectory(),
                      duration=2.0)
    here, there = tmp_path / "here.png", tmp_path / "there.png"
    plot_tracking(result, here, "pd")
    assert _drawn_there(result, there, "pd")
    assert here.read_bytes() == there.read_bytes()
    assert matplotlib.image.imread(there).shape[1] < 1300  # two panels of 5.2 in at 110 dpi


def test_the_figures_error_in_the_second_process_is_one_export_error(result, tmp_path):
    (tmp_path / "file").write_text("")
    target = tmp_path / "file" / "tracking.png"  # a folder that is a file
    with FigureProcess(separate=True) as figure:
        figure.draw(result, target, "t")
        with pytest.raises(ExportError, match=r"^cannot write .*file/tracking\.png: "):
            figure.wait()
    assert (tmp_path / "file").read_text() == ""


def test_a_second_process_that_fails_otherwise_leaves_the_figure_to_this_one(
        result, tmp_path, monkeypatch):
    """An interpreter that exits at once without a word (/bin/true in place of Python):
    the figure is drawn here, the same bytes."""
    here, there = tmp_path / "here.png", tmp_path / "there.png"
    plot_tracking(result, here, "t")
    monkeypatch.setattr(sys, "executable", "/bin/true")
    with FigureProcess(separate=True) as figure:
        assert figure.separate
        figure.draw(result, there, "t")
        figure.wait()
    assert here.read_bytes() == there.read_bytes()


def test_the_second_process_ends_with_the_command():
    """Closed before the run was sent (the run failed): the process is stopped and reaped."""
    figure = FigureProcess(separate=True)
    pid = figure._process.pid  # only its own: another test's process may still be ending
    assert pid in child_pids(os.getpid())
    figure.close()
    assert pid not in child_pids(os.getpid())


def test_the_second_process_exits_when_the_command_is_killed():
    """SIGKILL leaves the command no way out: the process sees its input close, and exits."""
    code = ("from flexarm.output.figure_process import FigureProcess; import sys, time; "
            "f = FigureProcess(separate=True); print(f._process.pid, flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        child = int(proc.stdout.readline())
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 60
        while _alive(child):
            assert time.monotonic() < deadline, "the figure process outlived the command"
            time.sleep(0.05)
    finally:
        proc.kill()
        proc.communicate()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split()[2] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False


def test_the_rule_and_the_variable(monkeypatch):
    """A second process where matplotlib's Agg backend is not imported and two cores are
    free (one for the command, one for it); FLEXARM_FIGURE_PROCESS overrides the rule."""
    import matplotlib.backends.backend_agg  # noqa: F401

    monkeypatch.delenv("FLEXARM_FIGURE_PROCESS", raising=False)
    monkeypatch.setattr(figure_process, "_cores", lambda: 2)
    monkeypatch.setattr(figure_process, "_others_running", lambda: 0)
    assert not figure_process._separate()  # imported here: no import to hide
    monkeypatch.delitem(sys.modules, "matplotlib.backends.backend_agg")
    assert figure_process._separate()
    monkeypatch.setattr(figure_process, "_others_running", lambda: 1)
    assert not figure_process._separate()  # one core busy with another job
    monkeypatch.setattr(figure_process, "_cores", lambda: 1)
    monkeypatch.setattr(figure_process, "_others_running", lambda: 0)
    assert not figure_process._separate()  # one core
    monkeypatch.setenv("FLEXARM_FIGURE_PROCESS", "1")
    assert figure_process._separate()
    monkeypatch.setenv("FLEXARM_FIGURE_PROCESS", "0")
    monkeypatch.setattr(figure_process, "_cores", lambda: 2)
    assert not figure_process._separate()
    monkeypatch.setenv("FLEXARM_FIGURE_PROCESS", "yes")
    with pytest.raises(ExportError, match="FLEXARM_FIGURE_PROCESS must be 0 or 1 or unset, "
                                          "got 'yes'"):
        FigureProcess()
    monkeypatch.setenv("FLEXARM_FIGURE_PROCESS", "1")
    monkeypatch.setattr(sys, "executable", "")
    assert not figure_process._separate()  # no interpreter to start


def test_a_busy_process_is_counted():
    """A process spinning on a core is another runnable one (``/proc/loadavg``'s count is
    instantaneous, so the most of a few readings)."""
    spin = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)
        readings = []
        for _ in range(20):
            readings.append(figure_process._others_running())
            time.sleep(0.01)
        assert max(readings) >= 1, readings
    finally:
        spin.kill()
        spin.wait()
