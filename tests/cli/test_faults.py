"""Fault probes of the run commands (issue 18): each test repeats what was found by trying.

SIGTERM (what a batch scheduler or a container runtime sends first), a URDF whose mesh is
garbage, symbolic links as outputs, settings out of range, a trajectory shorter than the
sample interval, and the memory and progress of long runs.
"""

from __future__ import annotations

import importlib
import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexarm import shipped_urdf
from flexarm.cli import main
from flexarm.controllers import FuzzyAdaptiveController
from flexarm.errors import SimulationError, SimulationSettingsError
from flexarm.scenario import load_scenario
from flexarm.settings import MAX_SAMPLES
from flexarm.simulate import simulate
from tests.loopback import child_pids


def _cli(*argv: str, cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "flexarm.cli", *argv], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _terminate_when(proc: subprocess.Popen[str], ready, timeout: float = 120.0) -> str:
    """Send SIGTERM once ``ready()`` holds; stderr of the finished process."""
    try:
        deadline = time.monotonic() + timeout
        while not ready():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the command did not get there in time"
            time.sleep(0.01)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        proc.communicate()  # closes the pipes even when an assertion left them open
    return err


def _one_error_line(err: str, expected: str) -> None:
    """stderr has one ``error:`` line, the last, and no traceback (a progress bar may precede)."""
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("error:")]
    assert errors == [expected] and lines[-1] == expected, err
    assert "Traceback" not in err, err


@pytest.mark.slow
def test_sigterm_while_simulate_writes_leaves_out_as_it_was(tmp_path):
    """SIGTERM while the staging folder is being written: exit 143, no .partial left.

    Before, Python's default SIGTERM killed the process at once: exit -15, no ``error:``
    line, the staging folder left behind.
    """
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "previous.txt").write_text("previous results")
    proc = _cli("simulate", "--controller", "pd", "--duration", "600", "--out", "out",
                "--overwrite", cwd=tmp_path)
    err = _terminate_when(proc, lambda: any(tmp_path.glob(".out.*.partial/*")))
    assert proc.returncode == 143, err
    _one_error_line(err, "error: terminated")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no .partial, no .old
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["previous.txt"]


@pytest.mark.slow
def test_sigterm_while_animate_writes_leaves_no_temporary_file(tmp_path):
    """SIGTERM while the HTML page is being built: exit 143, no ``.tmp`` file left."""
    pytest.importorskip("meshcat")
    proc = _cli("animate", "--controller", "pd", "--duration", "600", "--fps", "60",
                "--out", "run.html", cwd=tmp_path)
    err = _terminate_when(proc, lambda: any(tmp_path.glob(".run.html.*.tmp")))
    assert proc.returncode == 143, err
    _one_error_line(err, "error: terminated")
    assert list(tmp_path.iterdir()) == []


def test_sigterm_during_the_run_exits_143(tmp_path, monkeypatch):
    """SIGTERM while integrating (before anything is written); the process that waits to
    draw the figure (flexarm.output.figure_process, forced on a busy or 1-core machine)
    is stopped with the command."""
    monkeypatch.setenv("FLEXARM_FIGURE_PROCESS", "1")
    proc = _cli("simulate", "--controller", "pd", "--duration", "3000", "--out", "out",
                cwd=tmp_path)
    start = time.monotonic()
    children: set[int] = set()

    def ready() -> bool:
        children.update(child_pids(proc.pid))
        return time.monotonic() - start > 4.0

    err = _terminate_when(proc, ready)
    assert proc.returncode == 143, err
    _one_error_line(err, "error: terminated")
    assert list(tmp_path.iterdir()) == []
    assert children, "no figure process was started"
    assert not any(Path(f"/proc/{pid}").exists() for pid in children)


def test_the_console_script_exits_at_once_with_its_output_complete(tmp_path):
    """``flexarm simulate`` skips the interpreter's teardown (flexarm.cli.commands.console):
    its summary line still reaches a pipe whole, its files are complete, and the exit
    codes are those of :func:`main`."""
    proc = subprocess.run([sys.executable, "-m", "flexarm.cli", "simulate", "--duration", "1",
                           "--out", "out"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert re.fullmatch(r"fuzzy controller, nominal plant: overshoot n/a, RMS path error "
                        r"\S+ m, \d+ evaluations in \S+ s -> out\n", proc.stdout), proc.stdout
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["rhs_evaluations"] > 0
    assert (tmp_path / "out" / "timeseries.csv").read_text().count("\n") == 102
    assert (tmp_path / "out" / "tracking.png").read_bytes()[-8:] == b"IEND\xaeB`\x82"
    bad = subprocess.run([sys.executable, "-m", "flexarm.cli", "simulate", "--rtol", "0",
                          "--out", "x"], cwd=tmp_path, capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith("error: "), bad.stderr


# --- checks before writes ---------------------------------------------------------------------


def _bad_mesh_scenario(folder: Path) -> Path:
    """The note's arm with its base drawn by a mesh file that is garbage."""
    text = shipped_urdf("two_link_planar.urdf").read_text(encoding="utf-8")
    box = '<geometry><box size="0.8 0.8 0.2"/></geometry>'
    assert box in text
    (folder / "bad_mesh.urdf").write_text(
        text.replace(box, '<geometry><mesh filename="bad.stl"/></geometry>', 1),
        encoding="utf-8")
    (folder / "bad.stl").write_bytes(b"garbage, not a mesh\x00\x01" * 10)
    path = folder / "bad_mesh.toml"
    path.write_text('[arm]\nurdf = "bad_mesh.urdf"\n', encoding="utf-8")
    return path


@pytest.mark.parametrize("command", ["simulate", "animate"])
def test_a_bad_mesh_is_refused_before_the_run_and_before_any_write(tmp_path, capsys,
                                                                   monkeypatch, command):
    """Before, ``simulate --overwrite --html`` replaced --out, then failed on the mesh."""
    pytest.importorskip("meshcat")
    scenario = _bad_mesh_scenario(tmp_path)
    prev = tmp_path / "prev"
    prev.mkdir()
    (prev / "metrics.json").write_text("{}")
    (tmp_path / "h.html").write_text("previous animation")

    def no_run(*args, **kwargs):
        raise AssertionError("the run must not start")

    monkeypatch.setattr("flexarm.scenario.Scenario.run", no_run)
    argv = (["simulate", "--scenario", str(scenario), "--out", str(prev), "--html",
             str(tmp_path / "h.html")] if command == "simulate" else
            ["animate", "--scenario", str(scenario), "--out", str(tmp_path / "h.html")])
    assert main([*argv, "--overwrite"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: cannot write the animation") and "\n" not in err, err
    # the mesh loader's reason, without its C++ location
    assert "bad.stl" in err and "coal::" not in err and "assimp.cpp" not in err, err
    assert [p.name for p in prev.iterdir()] == ["metrics.json"]
    assert (tmp_path / "h.html").read_text() == "previous animation"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_failing_animation_after_the_run_leaves_out_as_it_was(tmp_path, capsys, monkeypatch):
    """What cannot be checked before the run: the animation is written before --out is."""
    pytest.importorskip("meshcat")
    prev = tmp_path / "prev"
    prev.mkdir()
    (prev / "metrics.json").write_text("{}")

    def full_disk(*args, **kwargs):
        from flexarm.errors import ExportError

        raise ExportError("cannot write the animation: disk full")

    monkeypatch.setattr("flexarm.output.animation.write_html", full_disk)
    assert main(["simulate", "--duration", "1", "--out", str(prev), "--overwrite", "--html",
                 str(tmp_path / "h.html")]) == 2
    assert "disk full" in capsys.readouterr().err
    assert [p.name for p in prev.iterdir()] == ["metrics.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["prev"]


def test_too_many_animation_frames_are_refused_before_the_run(tmp_path, capsys, monkeypatch):
    pytest.importorskip("meshcat")
    monkeypatch.setattr("flexarm.scenario.Scenario.run", None)  # would raise TypeError
    assert main(["animate", "--duration", "5000", "--fps", "30", "--out",
                 str(tmp_path / "a.html")]) == 2
    assert "150001 key frames; at most 100000" in capsys.readouterr().err
    # fps / speed beyond any float: OverflowError before (math.floor(inf))
    assert main(["animate", "--fps", "1e200", "--speed", "1e-200", "--out",
                 str(tmp_path / "a.html")]) == 2
    assert "is over 1.8e308 key frames; at most 100000" in capsys.readouterr().err


# --- symbolic links ---------------------------------------------------------------------------


def test_an_output_folder_that_is_a_symlink_is_followed(tmp_path, capsys):
    """Before, the link was replaced by a real folder and the target stayed empty."""
    target = tmp_path / "target"
    target.mkdir()
    link = tmp_path / "link"
    link.symlink_to(target, target_is_directory=True)
    assert main(["simulate", "--duration", "1", "--out", str(link)]) == 0
    assert link.is_symlink() and link.resolve() == target.resolve()
    assert sorted(p.name for p in target.iterdir()) == ["metrics.json", "timeseries.csv",
                                                        "tracking.png"]
    # a second run needs --overwrite, and replaces the target's content, keeping the link
    assert main(["simulate", "--duration", "1", "--out", str(link)]) == 2
    assert "is not empty" in capsys.readouterr().err
    assert main(["simulate", "--duration", "2", "--out", str(link), "--overwrite"]) == 0
    assert link.is_symlink()
    assert json.loads((target / "metrics.json").read_text())["rhs_evaluations"] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "target"]


def test_an_output_file_that_is_a_symlink_is_followed(tmp_path):
    from flexarm.output.results import write_json

    target = tmp_path / "real.json"
    target.write_text("{}")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_json({"a": 1}, link)
    assert link.is_symlink() and json.loads(target.read_text()) == {"a": 1}


# --- settings: bad input (exit 2), before integrating -----------------------------------------


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--rtol", "1e-20"], "rtol must be >= 2.22e-14"),
        (["--duration", "20000"], r"2000001 output samples; at most 1000000: ask for fewer, "
                                  r"at most 49\.99 Hz \(--sample-rate"),
        (["--duration", "20000", "--sample-rate", "50"], "1000001 output samples"),
        # duration x rate beyond any float: OverflowError before (int(round(inf)))
        (["--duration", "1e308"], r"1e\+308 s at sample_rate 100 Hz is over 1\.8e308 output "
                                  r"samples; at most 1000000"),
        (["--duration", "1", "--sample-rate", "1e300"], r"is 1e\+300 output samples"),
    ],
)
def test_settings_out_of_range_are_bad_input(tmp_path, capsys, argv, message):
    """Before, they exited 1 like a run that failed."""
    assert main(["simulate", *argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and err.count("\n") == 1, err
    assert not (tmp_path / "x").exists()


def test_settings_error_is_still_a_simulation_error():
    with pytest.raises(SimulationError, match="sample_rate must be > 0"):
        simulate(load_scenario("nominal").build_plant(), FuzzyAdaptiveController(),
                 sample_rate=-1.0)
    assert issubclass(SimulationSettingsError, SimulationError)


def test_the_sample_rate_option_sets_the_samples(tmp_path):
    assert main(["simulate", "--duration", "3", "--sample-rate", "10", "--out",
                 str(tmp_path / "x")]) == 0
    rows = (tmp_path / "x" / "timeseries.csv").read_text().splitlines()
    assert len(rows) == 1 + 31  # header, t = 0, 0.1, ..., 3


# --- a trajectory shorter than the sample interval --------------------------------------------


def test_a_tiny_trajectory_runs_and_is_evaluated(tmp_path, capsys):
    """A 0.01 s square in a 2 s run: its first corners fall between two samples.

    Before: "unexpected ValueError: zero-size array to reduction operation maximum"
    (metrics.py, _corners). The corners with no sample in their window are not counted;
    the closed square's last corner (reached at 0.01 s, window to the end) is.
    """
    scenario = tmp_path / "tiny.toml"
    scenario.write_text("[trajectory]\nduration = 0.01\nside = 1.0\ncenter = [6.0, 0.0]\n"
                        "[simulation]\nduration = 2.0\n", encoding="utf-8")
    assert main(["simulate", "--scenario", str(scenario), "--out", str(tmp_path / "o")]) == 0
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["corner_times_s"] == [pytest.approx(0.01)]
    # the arm cannot follow a 400 m/s square: it stays near its start, the first corner,
    # 1 m (one side) from the last one, and never crosses it outward
    assert 0.0 <= metrics["overshoot_m"] < 1e-3
    assert metrics["max_path_error_m"] < 0.6


# --- long runs: memory and progress -----------------------------------------------------------


def test_outputs_are_evaluated_chunk_by_chunk(monkeypatch):
    """The outputs of a run are the same whatever the chunk, and no chunk is larger."""
    scenario = load_scenario("nominal").with_values("simulation", duration=20.0)
    whole, _ = scenario.run()
    sizes = []
    original = FuzzyAdaptiveController.law

    def recording(self, obs, Z):
        sizes.append(np.size(obs.t))
        return original(self, obs, Z)

    monkeypatch.setattr(FuzzyAdaptiveController, "law", recording)
    monkeypatch.setattr(importlib.import_module("flexarm.loop"), "_SAMPLE_CHUNK", 700)
    chunked, _ = scenario.run()
    # the checks before integrating (one row; two stacked, check_stacking), one row per
    # right-hand side of the run alone, then the 2001 samples in chunks
    assert set(sizes[:-3]) == {1, 2} and sizes[-3:] == [700, 700, 601]
    for name in ("t", "q", "dq", "qm", "dqm", "tau", "y", "y_ref", "p_d", "v_d", "z"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name))
    for name, values in whole.logs.items():
        np.testing.assert_array_equal(chunked.logs[name], values)


def test_progress_reports_integration_then_sampling():
    calls = []
    scenario = load_scenario("nominal").with_values("simulation", duration=30.0)
    scenario.run(progress=lambda phase, t, duration: calls.append((phase, t, duration)))
    phases = [c[0] for c in calls]
    assert phases == sorted(phases, key=["integrating", "sampling"].index)  # in that order
    integrating = [t for phase, t, _ in calls if phase == "integrating"]
    assert integrating == sorted(integrating) and integrating[-1] == 30.0
    assert 15.0 in integrating  # the corner
    assert calls[-1] == ("sampling", 30.0, 30.0)


@pytest.mark.slow
def test_a_long_run_has_bounded_memory_and_a_progress_bar(tmp_path):
    """A 2 400 s run (240 001 samples) peaked at 858 MB; the outputs are now evaluated
    and written in chunks. Measured after: 314-318 MB (docs/simulation.md); the bound is
    the measured value with a margin for other numpy and matplotlib versions. The peak is
    the process's own (VmHWM): getrusage's ru_maxrss keeps, across exec, the peak of the
    process that spawned it (this test session's, 480 MB after the benchmark tests)."""
    code = ("import sys; from flexarm.cli import main; rc = main(sys.argv[1:]); "
            "print(next(line.split()[1] for line in open('/proc/self/status') "
            "if line.startswith('VmHWM:'))); sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code, "simulate", "--controller", "pd",
                           "--duration", "2400", "--out", str(tmp_path / "long")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    peak_mb = int(proc.stdout.strip().splitlines()[-1]) / 1024
    assert peak_mb < 450, peak_mb
    # the bar names the phase and the simulated time, and reached the end
    assert "simulate: integrating, t = " in proc.stderr
    assert "simulate: sampling, t = 2400.0 of 2400 s 100%" in proc.stderr
    assert MAX_SAMPLES == 1_000_000  # the bound docs/simulation.md states the memory for


def test_a_signal_between_the_renames_of_a_commit_waits_for_them(tmp_path, monkeypatch):
    """SIGTERM right after the previous --out was moved aside: the new one still lands."""
    import os

    from flexarm.cli.commands import _sigterm_raises
    from flexarm.errors import Terminated
    from flexarm.output.results import staged_output_dir

    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    rename = os.replace

    def rename_then_terminate(src, dst):
        rename(src, dst)
        os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(Terminated), _sigterm_raises():
        with staged_output_dir(out, overwrite=True) as stage:
            (stage / "new.txt").write_text("new")
            monkeypatch.setattr(os, "replace", rename_then_terminate)
    monkeypatch.undo()
    assert [p.name for p in out.iterdir()] == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no .partial, no .old
