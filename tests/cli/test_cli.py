"""The command line and the scenario files: outputs, schema, every error path."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from flexarm.cli import main
from flexarm.errors import ExportError, ScenarioError, TrajectoryError, UrdfError
from flexarm.scenario import Scenario, builtin_names, load_scenario

EXPECTED_COLUMNS = [
    "t",
    "q1",
    "q2",
    "dq1",
    "dq2",
    "qm1",
    "qm2",
    "dqm1",
    "dqm2",
    "tau1",
    "tau2",
    "x",
    "y",
    "vx",
    "vy",
    "x_ref",
    "y_ref",
    "vx_ref",
    "vy_ref",
    "x_d",
    "y_d",
    "lambda1",
    "lambda2",
    "lambda3",
    "lambda4",
    "Kp1",
    "Kp2",
    "Kd1",
    "Kd2",
]


def test_simulate_writes_metrics_timeseries_and_figure(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        main(
            [
                "simulate",
                "--controller",
                "fuzzy",
                "--plant",
                "soft",
                "--duration",
                "16",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (
        "overshoot_m",
        "overshoot_per_corner_m",
        "rms_path_error_m",
        "max_path_error_m",
        "max_abs_torque_Nm",
        "wall_time_s",
        "rhs_evaluations",
        "Kp_min",
        "Kp_max",
        "Kd_min",
        "Kd_max",
    ):
        assert key in metrics
    assert len(metrics["overshoot_per_corner_m"]) == 1  # one corner (15 s) in 16 s
    with open(out / "timeseries.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == EXPECTED_COLUMNS
    assert len(rows) == 1 + 1601
    assert float(rows[-1][0]) == 16.0
    assert (out / "tracking.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "fuzzy controller, soft plant" in capsys.readouterr().out
    assert not list(out.glob(".*tmp"))  # nothing half-written left behind


def test_passive_run_has_no_gains(tmp_path):
    out = tmp_path / "p"
    assert main(["simulate", "--controller", "passive", "--duration", "1", "--out", str(out)]) == 0
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header == EXPECTED_COLUMNS[:21]
    assert "Kp_min" not in json.loads((out / "metrics.json").read_text())


def test_fuzzy_export_is_the_definition_the_controller_runs(tmp_path):
    from flexarm.fuzzy import load_fuzzy_export, note_gain_schedule

    assert main(["fuzzy-export", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "fuzzy.json").read_text())
    assert sorted(k for k in data if k.startswith("lambda")) == [
        "lambda1",
        "lambda2",
        "lambda3",
        "lambda4",
    ]
    assert len(data["lambda1"]["rules"]) == 81 and len(data["lambda3"]["rules"]) == 9
    assert data["lambda1"]["output_gain"] == 100 and data["lambda3"]["output_gain"] == 270
    assert data["lambda1"]["input_gains"] == [1.5, 0.1]
    assert (tmp_path / "surface.csv").read_text().startswith("u_pos,u_vel,lambda")
    assert (tmp_path / "curve.csv").read_text().startswith("u_vel,lambda")
    loaded, note = load_fuzzy_export(tmp_path / "fuzzy.json"), note_gain_schedule()
    e = np.array([0.1, -0.3]), np.array([2.0, -0.5])
    np.testing.assert_array_equal(loaded.lambdas(*e)[0], note.lambdas(*e)[0])
    np.testing.assert_array_equal(loaded.lambdas(*e)[1], note.lambdas(*e)[1])


def test_fuzzy_export_does_not_overwrite_an_edited_definition(tmp_path, capsys):
    out = tmp_path / "fz"
    assert main(["fuzzy-export", "--out", str(out)]) == 0
    (out / "fuzzy.json").write_text("{}  # edited by hand")
    assert main(["fuzzy-export", "--out", str(out)]) == 2
    assert "exists and is not empty; choose another --out or --overwrite" in capsys.readouterr().err
    assert (out / "fuzzy.json").read_text() == "{}  # edited by hand"
    assert main(["fuzzy-export", "--out", str(out), "--overwrite"]) == 0
    assert json.loads((out / "fuzzy.json").read_text())["format"]


def test_scenario_may_use_an_exported_fuzzy_system(tmp_path):
    assert main(["fuzzy-export", "--out", str(tmp_path)]) == 0
    scenario = tmp_path / "s.toml"
    scenario.write_text(
        '[controller]\nkind = "fuzzy"\nschedule = "fuzzy.json"\n[simulation]\nduration = 2.0\n'
    )
    assert main(["simulate", "--scenario", str(scenario), "--out", str(tmp_path / "o")]) == 0


def test_builtin_scenarios_are_the_notes_plants():
    assert set(builtin_names()) == {"nominal", "soft", "nonlinear", "note-calibrated"}
    assert load_scenario("nominal").build_plant().joints.stiffness.tolist() == [500.0, 500.0]
    assert load_scenario("soft").build_plant().joints.stiffness.tolist() == [200.0, 200.0]


BAD_SCENARIOS = [
    ("[joints]\nstiffness = -5.0\n", ScenarioError, "joints.stiffness must be > 0 N·m/rad, got -5"),
    ("[joints]\nstiffness = nan\n", ScenarioError, "joints.stiffness must be finite"),
    ("[joints]\nstiffnes = 5.0\n", ScenarioError,
     "unknown key joints.stiffnes; allowed: model, stiffness"),
    ('[joints]\nmodel = "rubber"\n', ScenarioError,
     "joints.model must be one of linear, nonlinear"),
    ("[joints]\nstiffness = [500.0, 500.0, 500.0]\n", ScenarioError,
     "expected a scalar or 2 values"),
    ('[joints]\nmotor_inertia = "heavy"\n', ScenarioError,
     "joints.motor_inertia must be a number or one per joint"),
    ('[arm]\nurdf = "missing.urdf"\n', UrdfError, "URDF file not found"),
    ('[trajectory]\nkind = "circle"\n', ScenarioError,
     "trajectory.radius is required for a circle"),
    ("[trajectory]\ncenter = [1.0]\n", ScenarioError, r"trajectory.center must be \[x, y\] in m"),
    ("[trajectory]\nduration = 0\n", ScenarioError, "trajectory.duration must be > 0"),
    ('[reference]\nform = "book"\n', ScenarioError,
     "reference.form must be one of standard, printed"),
    ('[controller]\nkind = "lqr"\n', ScenarioError,
     "controller.kind must be one of composite, fuzzy, msac, passive, pd, spong"),
    ("[controller]\nkv = -1.0\n", ScenarioError, "controller.kv must be >= 0"),
    ("[simulation]\nrtol = 0.0\n", ScenarioError, "simulation.rtol must be > 0"),
    ("[simulation]\nmin_step = 0\n", ScenarioError, "simulation.min_step must be > 0"),
    ("[simulation]\nsingularity_margin = -0.5\n", ScenarioError,
     "simulation.singularity_margin must be >= 0"),
    ("[trajectory]\nside = 19.0\n", TrajectoryError, r"point \[9.5, -9.5\] m is not reachable"),
    ("[trajectory]\nside = 12.727\n", TrajectoryError,
     "passes near a singular configuration at t = 0 s"),
    ('[simulation]\nmethod = "Euler"\n', ScenarioError, "simulation.method must be one of"),
    ("[simulation]\nduration = true\n", ScenarioError, "simulation.duration must be a number"),
    ('colour = "red"\n', ScenarioError, "unknown key 'colour'"),
    ('[joints]\nmodel = "nonlinear"\nfriction = 1\n', ScenarioError,
     "joints.friction must be true or false"),
    ('[joints]\nmodel = "nonlinear"\nwindup_stiffness = 900.0\n', ScenarioError,
     "windup_stiffness"),
    ('[joints]\nmodel = "linear"\nfriction = true\n', ScenarioError, "unknown key joints.friction"),
    ('[controller]\nkind = "pd"\nkp = -1.0\n', ScenarioError, "controller.kp must be > 0"),
    ('[controller]\nkind = "pd"\nkv = 3.0\n', ScenarioError,
     "unknown key controller.kv"),
    ('[controller]\nkind = "spong"\nadaptive = "yes"\n', ScenarioError,
     "controller.adaptive must be true"),
    ("joints = 5\n", ScenarioError, r"\[joints\] must be a table"),
    ("[joints\n", ScenarioError, "invalid TOML"),
    ("[arm.links.link2]\nmass = -1.0\n", ScenarioError, "arm.links.link2.mass must be > 0"),
    ("[arm.links.link2]\ncolour = 1\n", ScenarioError,
     "unknown key arm.links.link2.colour; allowed: mass, length"),
    ("[arm]\nlinks = 5\n", ScenarioError, "arm.links must be a table of links"),
    ("[arm.links.link9]\nmass = 1.0\n", UrdfError, "link9.mass: no link named 'link9'"),
]


@pytest.mark.parametrize(("text", "error", "message"), BAD_SCENARIOS)
def test_bad_scenario_files(tmp_path, capsys, text, error, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    argv = ["simulate", "--scenario", str(path), "--duration", "0.1", "--out", str(tmp_path / "o")]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ")
    assert len(err.strip().splitlines()) == 1
    assert re.search(message, err), err
    with pytest.raises(error, match=message):  # the class, seen through --debug
        main([*argv, "--debug"])
    assert not (tmp_path / "o").exists()


def test_missing_scenario_file(capsys, tmp_path):
    assert main(["simulate", "--scenario", str(tmp_path / "x.toml"), "--out", str(tmp_path)]) == 2
    assert "no scenario file" in capsys.readouterr().err


def test_scenario_that_is_a_folder_or_huge(capsys, tmp_path):
    with pytest.raises(ScenarioError, match="is a folder; give a scenario file"):
        load_scenario(tmp_path)
    huge = tmp_path / "log.toml"
    huge.write_text("# " + "x" * (1 << 20) + "\n")
    with pytest.raises(ScenarioError, match=r"log\.toml: 1048579 bytes; scenario files are "
                                            r"limited to 1048576 bytes"):
        load_scenario(huge)
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 200_000 + "\n")  # tomllib raised RecursionError
    with pytest.raises(ScenarioError, match=r"deep\.toml: invalid TOML: it nests too deeply"):
        load_scenario(deep)
    folder = tmp_path / "arm.toml"
    folder.write_text(f'[arm]\nurdf = "{tmp_path}"\n')
    with pytest.raises(UrdfError, match="is a folder; give a URDF file"):
        load_scenario(folder).build_plant()


def test_negative_tolerance_is_a_usage_error(tmp_path, capsys):
    assert main(["simulate", "--rtol", "-1", "--out", str(tmp_path)]) == 2
    assert "argument --rtol: must be a number > 0, got '-1'" in capsys.readouterr().err


def test_scenario_mapping_validation():
    with pytest.raises(ScenarioError, match="unknown key reference.omega"):
        Scenario({"reference": {"omega": 3.0}})


BAD_ARGUMENTS = [
    ([], "flexarm: the following arguments are required: COMMAND"),
    (["simulate"], "flexarm simulate: the following arguments are required: --out"),
    (["simulate", "--out", "o", "--fps", "-1"], "argument --fps: must be a number > 0, got '-1'"),
    (["simulate", "--out", "o", "--speed", "nan"], "argument --speed: must be a number > 0"),
    (["simulate", "--out", "o", "--duration", "abc"],
     "argument --duration: must be a number > 0, got 'abc'"),
    (["simulate", "--out", "o", "--duration", "inf"],
     "argument --duration: must be a number > 0, got 'inf'"),
    (["animate", "--out", "o.html", "--atol", "0"], "argument --atol: must be a number > 0"),
    (["simulate", "--out", "o", "--plant", "moon"], "argument --plant: invalid choice: 'moon'"),
    (["simulate", "--out", "o", "--controller", "lqr"], "argument --controller: invalid choice"),
    (["simulate", "--out", "o", "--plant", "soft", "--scenario", "s.toml"],
     "argument --scenario: not allowed with argument --plant"),
    (["simulate", "--out", "o", "--colour", "red"], "unrecognized arguments: --colour red"),
    (["fly"], "argument COMMAND: invalid choice: 'fly'"),
    (["urdf", "show"], "flexarm urdf show: the following arguments are required: file"),
    (["sweep", "--out", "o", "--workers", "two"], "argument --workers"),
]


@pytest.mark.parametrize(("argv", "message"), BAD_ARGUMENTS)
def test_bad_arguments_are_one_error_line(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("error: flexarm") and message in err, err
    assert err.rstrip().endswith("--help)")  # where to look


def test_help_still_exits_zero(capsys):
    assert main(["simulate", "--help"]) == 0
    assert "usage: flexarm simulate" in capsys.readouterr().out


def test_debug_after_the_command_shows_the_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[joints]\nstiffness = -1.0\n")
    with pytest.raises(ScenarioError, match="joints.stiffness must be > 0"):
        main(["simulate", "--scenario", str(bad), "--out", str(tmp_path / "o"), "--debug"])
    with pytest.raises(ScenarioError, match="joints.stiffness must be > 0"):
        main(["--debug", "simulate", "--scenario", str(bad), "--out", str(tmp_path / "o")])


def test_a_bug_is_one_line_without_debug(monkeypatch, capsys, tmp_path):
    """An exception flexarm did not raise on purpose: one line naming it, exit 1."""

    def broken(args):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr("flexarm.cli.commands._fuzzy_export", broken)
    assert main(["fuzzy-export", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err == ("error: unexpected ZeroDivisionError: float division by zero (a bug in "
                   "flexarm; --debug shows the traceback)\n")
    with pytest.raises(ZeroDivisionError):
        main(["fuzzy-export", "--out", str(tmp_path), "--debug"])


def test_console_script_runs_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[joints]\nstiffness = -1.0\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "flexarm.cli",
            "simulate",
            "--scenario",
            str(bad),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("error:") and "Traceback" not in proc.stderr


def test_existing_output_folder_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("previous results")
    args = ["simulate", "--duration", "0.5", "--out", str(out)]
    assert main(args) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert (out / "old.txt").exists()
    assert main([*args, "--overwrite"]) == 0
    assert not (out / "old.txt").exists() and (out / "metrics.json").exists()


def test_a_failed_simulate_leaves_the_output_folder_as_it_was(tmp_path, capsys, monkeypatch):
    """Outputs are staged beside --out and renamed into place only when all are written."""

    def broken(result, path, title):
        raise ExportError(f"cannot write {path}: disk full")

    monkeypatch.setattr("flexarm.output.figures.plot_tracking", broken)
    # drawn in this process, where the patch holds (the second process has its own test)
    monkeypatch.setenv("FLEXARM_FIGURE_PROCESS", "0")
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "0.5", "--out", str(out)]) == 2
    assert "disk full" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # no folder, no staging folder left
    out.mkdir()
    (out / "old.txt").write_text("previous results")
    assert main(["simulate", "--duration", "0.5", "--overwrite", "--out", str(out)]) == 2
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
    assert [p.name for p in out.iterdir()] == ["old.txt"]  # the old results, untouched


def test_output_folder_is_shared_readable(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "0.5", "--out", str(out)]) == 0
    assert out.stat().st_mode & 0o777 == 0o755
    assert {p.stat().st_mode & 0o777 for p in out.iterdir()} == {0o644}


def test_output_path_that_is_a_file_is_refused(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    assert main(["simulate", "--duration", "0.5", "--out", str(target)]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err


ISSUE_EXAMPLE = """\
[arm]
urdf = "three_link.urdf"
end_effector = "tool_tip"
[joints]
model = "linear"
stiffness = 300.0        # N·m/rad, scalar or one per joint
motor_inertia = 0.05     # kg·m²
[trajectory]
kind = "square"
side = 0.8               # m
center = [1.2, 0.0]      # m
duration = 20.0          # s
[controller]
kind = "fuzzy"
"""


def test_the_three_link_scenario_example_runs_as_written(tmp_path):
    """The n-DOF issue's scenario, verbatim, on the shipped three-link URDF beside it."""
    import shutil
    from pathlib import Path

    shutil.copy(Path(__file__).parents[2] / "urdf" / "three_link_planar.urdf",
                tmp_path / "three_link.urdf")
    (tmp_path / "scenario.toml").write_text(ISSUE_EXAMPLE)
    out = tmp_path / "out"
    assert main(["simulate", "--scenario", str(tmp_path / "scenario.toml"), "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["corner_times_s"] == pytest.approx([5.0, 10.0, 15.0])
    # it tracks its 0.8 m square: measured RMS 1.5 cm, overshoot 5 cm
    assert metrics["rms_path_error_m"] < 0.05
    assert metrics["overshoot_m"] < 0.1


def test_version_and_python_dash_m_flexarm(capsys):
    import flexarm
    from flexarm.cli.commands import _parser

    with pytest.raises(SystemExit) as exit_info:  # argparse's version action exits 0
        _parser().parse_args(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"flexarm {flexarm.__version__}"
    proc = subprocess.run([sys.executable, "-m", "flexarm", "--version"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == f"flexarm {flexarm.__version__}"
