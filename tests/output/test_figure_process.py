"""The tracking figure drawn by a second process (flexarm.output.figure_process).

The second process must write the figure :func:`plot_tracking` writes here, report its
errors as one line, and never outlive the command; the rule that decides whether a
second process is used is tested on its own.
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


def test_the_second_process_writes_the_figure_drawn_here(result, tmp_path):
    """The same PNG, byte for byte, as plot_tracking in this process (pixels checked too,
    so that a difference in metadata alone would still say what differs)."""
    here, there = tmp_path / "here.png", tmp_path / "there.png"
    plot_tracking(result, here, "fuzzy controller, nominal plant")
    with FigureProcess(separate=True) as figure:
        assert figure.separate
        figure.draw(result, there, "fuzzy controller, nominal plant")
        figure.wait()
    assert np.array_equal(matplotlib.image.imread(here), matplotlib.image.imread(there))
    assert here.read_bytes() == there.read_bytes()


def test_a_run_without_gains_is_drawn_alike(tmp_path):
    """Two panels (PD logs no gains), not the warm-up's three."""
    scenario = load_scenario("nominal").with_values("simulation", duration=2.0)
    result = simulate(scenario.build_plant(), PDController(), scenario.build_trajectory(),
                      duration=2.0)
    here, there = tmp_path / "here.png", tmp_path / "there.png"
    plot_tracking(result, here, "pd")
    with FigureProcess(separate=True) as figure:
        figure.draw(result, there, "pd")
        figure.wait()
    assert here.read_bytes() == there.read_bytes()
    assert matplotlib.image.imread(there).shape[1] < 1300  # two panels of 5.2 in at 110 dpi


def test_an_error_of_the_second_process_is_one_export_error(result, tmp_path):
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o500)
    if os.access(folder, os.W_OK):  # root writes anywhere
        folder.chmod(0o700)
        (tmp_path / "file").write_text("")
        target = tmp_path / "file" / "tracking.png"  # a folder that is a file
    else:
        target = folder / "tracking.png"
    with FigureProcess(separate=True) as figure:
        figure.draw(result, target, "t")
        with pytest.raises(ExportError, match=r"^the tracking figure: cannot write .*tracking"):
            figure.wait()
    assert not target.exists()


def test_the_second_process_ends_with_the_command(result):
    """Closed before the run was sent (the run failed): the process is stopped and reaped."""
    figure = FigureProcess(separate=True)
    pids = child_pids(os.getpid())
    assert pids
    figure.close()
    assert not child_pids(os.getpid()) & pids


def test_the_second_process_exits_when_the_command_is_killed(tmp_path):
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


def test_the_figure_is_drawn_here_where_a_second_process_would_not_pay(monkeypatch):
    """matplotlib's Agg backend imported here (this test session) or one core only."""
    import matplotlib.backends.backend_agg  # noqa: F401

    assert not FigureProcess().separate
    monkeypatch.delitem(sys.modules, "matplotlib.backends.backend_agg")
    monkeypatch.setattr(figure_process, "_second_core", lambda: False)
    assert not FigureProcess().separate
    monkeypatch.setattr(figure_process, "_second_core", lambda: True)
    with FigureProcess() as figure:
        assert figure.separate
