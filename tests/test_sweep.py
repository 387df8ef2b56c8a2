"""Sweeps: design, run ids, the results store, Dask execution (local and remote), resume, report."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from loopback import (  # noqa: E402
    CLI,
    child_pids,
    dask_command,
    kill_9_when,
    loopback,
    subprocess_env,
)

from flexarm.cli import main  # noqa: E402
from flexarm.controllers import CONTROLLERS  # noqa: E402
from flexarm.errors import ExportError, ScenarioError  # noqa: E402
from flexarm.load import shipped_urdf  # noqa: E402
from flexarm.reproduction.note import (  # noqa: E402
    NOTE_FUZZY_OVERSHOOT,
    is_note_arm,
    note_overlay,
)
from flexarm.scenario import Scenario, load_scenario  # noqa: E402
from flexarm.sweep import (  # noqa: E402
    ClusterError,
    Distribution,
    Grid,
    ResultStore,
    RunRecord,
    SweepSpec,
    check_path,
    numeric_parameters,
    parse_variation,
    run_sweep,
    timeseries_path,
    write_report,
)
from flexarm.sweep.runner import MAX_CHUNK, chunk_size, folder_lock  # noqa: E402
from flexarm.sweep.spec import source_path  # noqa: E402
from flexarm.sweep.worker import execute_run, execute_runs, payload  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _rows(folder: Path) -> list[tuple]:
    with sqlite3.connect(folder / "results.sqlite", timeout=30) as db:
        query = "SELECT id, status, attempts, finished_at FROM runs ORDER BY seq"
        return db.execute(query).fetchall()


def _rows_so_far(folder: Path) -> list[tuple]:
    """The rows of a sweep that may still be creating its store: none before the table."""
    try:
        return _rows(folder) if (folder / "results.sqlite").is_file() else []
    except sqlite3.OperationalError:  # the file exists, its schema is not written yet
        return []


def _spec(*vary: str, controllers=("fuzzy",), scenario="nominal", **kw) -> SweepSpec:
    return SweepSpec(load_scenario(scenario), tuple(controllers),
                     tuple(parse_variation(v) for v in vary), **kw)


# --- design -------------------------------------------------------------------------------


def test_range_has_count_values_both_ends_included():
    grid = parse_variation("joints.stiffness=100:1000:10")
    assert grid == Grid("joints.stiffness", 100.0, 1000.0, 10)
    assert grid.values == (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0, 900.0, 1000.0)
    # 12 significant digits: 0.1 steps are exact decimals, not 0.30000000000000004
    assert parse_variation("reference.zeta=0.1:0.5:5").values == (0.1, 0.2, 0.3, 0.4, 0.5)
    assert parse_variation("controller.kv=40").values == (40.0,)
    assert parse_variation("joints.stiffness=normal:500:50") == Distribution(
        "joints.stiffness", "normal", 500.0, 50.0)


@pytest.mark.parametrize("text, message", [
    ("joints.stiffness", "expected PATH=START:STOP:COUNT"),
    ("joints.stiffness=100:1000", "expected PATH=START:STOP:COUNT"),
    ("joints.stiffness=100:1000:0", "count must be >= 1"),
    ("joints.stiffness=100:1000:2.5", "COUNT must be an integer"),
    ("joints.stiffness=1e:1000:3", "'1e' is not a number"),
    ("joints.stiffness=gauss:1:2", "unknown distribution 'gauss'"),
    ("joints.stiffness=uniform:5:1", "LOW must be < HIGH"),
    ("joints.stiffness=normal:500:0", "STD must be > 0"),
    ("joints.stiffness=loguniform:0:10", "LOW must be > 0"),
    ("joints.stiffness=nan", "not a finite number"),
    ("joints.stiffness=100:1000:100000000", "100000000 values; a sweep holds at most 100000"),
])
def test_bad_vary_specs_are_errors(text, message):
    with pytest.raises(ScenarioError, match=message):
        parse_variation(text)


def test_grid_size_is_product_of_counts_times_controllers():
    spec = _spec("joints.stiffness=100:1000:4", "reference.omega_n=5:15:3",
                 controllers=("fuzzy", "pd"))
    runs = spec.runs()
    assert spec.size == len(runs) == 4 * 3 * 2
    assert len({r.id for r in runs}) == len(runs)
    points = {(r.controller, r.values["joints.stiffness"], r.values["reference.omega_n"])
              for r in runs}
    assert points == {(c, k, w) for c in ("fuzzy", "pd") for k in (100.0, 400.0, 700.0, 1000.0)
                      for w in (5.0, 10.0, 15.0)}
    run = next(r for r in runs if r.controller == "pd")
    # the note's PD gains; the nominal scenario's fuzzy K_v kept in its own table
    assert run.scenario["controller"] == {"kind": "pd", "fuzzy": {"kv": 35.0}}
    assert run.scenario["joints"]["stiffness"] == run.values["joints.stiffness"]


def test_run_ids_are_stable_and_depend_on_what_runs():
    a = _spec("joints.stiffness=100:1000:10", controllers=("fuzzy", "pd"), duration=20.0).runs()
    b = _spec("joints.stiffness=100:1000:10", controllers=("fuzzy", "pd"), duration=20.0).runs()
    assert [r.id for r in a] == [r.id for r in b]
    other = _spec("joints.stiffness=100:1000:10", controllers=("fuzzy", "pd"), duration=30.0)
    assert not {r.id for r in a} & {r.id for r in other.runs()}
    # the same point in a coarser grid is the same run
    coarse = _spec("joints.stiffness=100:1000:4", controllers=("fuzzy",), duration=20.0).runs()
    assert {r.id for r in coarse} <= {r.id for r in a}


def test_random_design_is_reproducible_from_the_seed():
    vary = ("joints.stiffness=uniform:100:1000", "reference.omega_n=lognormal:10:0.2",
            "reference.zeta=0.9")
    one = _spec(*vary, samples=50, seed=7, controllers=("fuzzy", "spong"))
    again = _spec(*vary, samples=50, seed=7, controllers=("fuzzy", "spong"))
    assert one.size == 100
    assert [r.id for r in one.runs()] == [r.id for r in again.runs()]
    assert one.points() != _spec(*vary, samples=50, seed=8).points()
    # a draw depends on the seed and its path only: order of --vary and a larger N keep it
    swapped = _spec(*reversed(vary), samples=80, seed=7)
    assert [dict(p) for p in swapped.points()[:50]] == [dict(p) for p in one.points()]
    k = [p[0][1] for p in one.points()]
    assert all(100 <= v <= 1000 for v in k) and len(set(k)) == 50
    # common random numbers: every controller sees the same plant at a sample
    runs = one.runs()
    assert all(runs[2 * i].values == runs[2 * i + 1].values for i in range(50))


def test_design_mixups_are_preflight_errors():
    with pytest.raises(ScenarioError, match="a distribution needs the random design"):
        _spec("joints.stiffness=normal:500:50")
    with pytest.raises(ScenarioError, match="uniform:100:1000"):
        _spec("joints.stiffness=100:1000:3", samples=10)
    with pytest.raises(ScenarioError, match="given more than once"):
        _spec("joints.stiffness=1:2:2", "joints.stiffness=3")
    with pytest.raises(ScenarioError, match="unknown controller 'lqr'"):
        _spec(controllers=("lqr",))
    with pytest.raises(ScenarioError, match="--samples needs at least one distribution"):
        _spec("joints.stiffness=300", samples=5)
    with pytest.raises(ScenarioError, match="the 3 values are not distinct"):
        _spec("joints.stiffness=300:300:3")
    # a design too large to hold is refused before it is built (it took minutes and GBs)
    with pytest.raises(ScenarioError, match=r"the sweep has 2000000 runs \(1000 x 1000 points x "
                                            r"2 controllers\); a sweep holds at most 100000"):
        _spec("joints.stiffness=100:1000:1000", "reference.zeta=0.5:1.5:1000",
              controllers=("fuzzy", "pd"))
    with pytest.raises(ScenarioError, match=r"--samples must be in 1\.\.100000, got 1000000"):
        _spec("joints.stiffness=uniform:100:1000", samples=1_000_000)


def test_wrong_path_lists_the_valid_ones():
    with pytest.raises(ScenarioError) as info:
        _spec("joints.stifness=100:1000:3", controllers=("fuzzy", "pd"))
    message = str(info.value)
    for valid in ("joints.stiffness", "joints.motor_inertia", "trajectory.side",
                  "reference.omega_n", "simulation.duration"):
        assert valid in message
    fuzzy_gains, pd_gains = message.split("controller gains: ")[1].split("; ")
    assert "controller.kv" in fuzzy_gains and fuzzy_gains.endswith("(fuzzy)")
    assert "controller.kp, controller.kd" in pd_gains and pd_gains.endswith("(pd)")
    assert "trajectory.radius" not in message  # a square does not read it
    assert "joints.model" not in message  # not a number
    with pytest.raises(ScenarioError, match="nonlinear joint model.*--scenario nonlinear"):
        _spec("joints.coulomb_friction=0:1:3")
    with pytest.raises(ScenarioError,
                       match="of the composite or pd controller.*--controllers composite,pd"):
        _spec("controller.kp=1000:3000:3", controllers=("fuzzy", "spong"))
    with pytest.raises(ScenarioError, match="of the pd controller, not of fuzzy"):
        _spec("controller.kp=1000:3000:3", controllers=("pd", "fuzzy"))
    with pytest.raises(ScenarioError, match=r"arm\.link1\.mass: not a numeric parameter.*"
                                            r"arm\.links\.link1\.mass, arm\.links\.link1\.length"):
        _spec("arm.link1.mass=1:2:2")
    with pytest.raises(ScenarioError, match="arm.links.link9.mass: not a numeric parameter"):
        _spec("arm.links.link9.mass=1:2:2")
    assert check_path("arm.links.link2.mass", load_scenario("nominal"), ["fuzzy"]) == "kg"
    assert check_path("joints.coulomb_friction", load_scenario("nonlinear"), ["fuzzy"]) == "N·m"
    assert numeric_parameters(load_scenario("nominal"), "pd")["controller.kp"] == "N·m/rad"


@pytest.mark.parametrize("argv, message", [
    (["--scheduler", "foo"], "argument --scheduler: expected tcp://HOST:PORT, got 'foo' "
                             "(missing port number"),
    (["--scheduler", "http://host:80"], "(scheme tcp, tls, ws, wss or ucx)"),
    (["--scheduler", "tcp://:8786"], "expected tcp://HOST:PORT, got 'tcp://:8786'"),
    (["--workers", "0"], "argument --workers: must be an integer >= 1, got '0'"),
    (["--workers", "two"], "argument --workers: must be an integer >= 1, got 'two'"),
])
def test_cluster_arguments_are_checked_before_anything_starts(tmp_path, capsys, argv, message):
    out = tmp_path / "s"
    assert main(["sweep", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: flexarm sweep: ") and message in err and err.count("\n") == 1
    assert not out.exists()


def test_preflight_error_from_the_cli_creates_nothing(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["sweep", "--vary", "joints.stifness=1:2:2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --vary joints.stifness: not a numeric parameter")
    assert "Traceback" not in err and not out.exists()
    assert main(["sweep", "--seed", "3", "--out", str(out)]) == 2
    assert "--seed needs --samples" in capsys.readouterr().err


# --- the worker task and the store ----------------------------------------------------------


def test_link_parameters_of_the_urdf_are_sweep_paths():
    """A payload sweep: arm.links.link2.mass lands in [arm.links.link2] of each run, and
    the worker's plant has that mass: M22 = m2 l2² + I_zz, the shipped 1e-6 kg·m² scaled
    by m2 / 1.5075 kg (an edit keeps the density shape)."""
    spec = _spec("arm.links.link2.mass=1:3:3", duration=1.0)
    runs = spec.runs()
    assert [r.scenario["arm"]["links"]["link2"]["mass"] for r in runs] == [1.0, 2.0, 3.0]
    for run in runs:
        plant = Scenario(run.scenario, source_path(run.source)).build_plant()
        m2 = run.values["arm.links.link2.mass"]
        M22 = plant.arm.mass_matrix(np.zeros(2))[1, 1]
        assert M22 == pytest.approx(m2 * 4.5**2 + 1e-6 * m2 / 1.5075, rel=1e-12)
    outcome = execute_run(payload(runs[2], keep_timeseries=False))
    assert outcome["status"] == "done", outcome["error"]
    assert len({r.id for r in runs}) == 3


def test_a_chunk_of_runs_is_each_run_alone():
    """execute_runs integrates a chunk together; each run's metrics do not depend on the
    chunk and are the single-run path's (bit for bit), and a run that fails (a value the
    scenario rejects, a divergence) fails alone."""
    spec = _spec("joints.stiffness=300:900:4", controllers=("fuzzy", "pd"), duration=2.0)
    tasks = [payload(r, keep_timeseries=True) for r in spec.runs()]
    bad = dict(tasks[1], id="bad", scenario={**tasks[1]["scenario"],
                                             "joints": {"stiffness": -1.0}})
    chunk = execute_runs(tasks + [bad])
    assert [o["id"] for o in chunk] == [t["id"] for t in tasks] + ["bad"]
    assert chunk[-1]["status"] == "failed" and chunk[-1]["error"].startswith("ScenarioError")
    for task, outcome in zip(tasks, chunk, strict=False):
        assert outcome["status"] == "done", outcome["error"]
        alone = execute_runs([task])[0]
        got, want = json.loads(outcome["metrics"]), json.loads(alone["metrics"])
        got.pop("wall_time_s"), want.pop("wall_time_s")  # the only number a chunk changes
        assert got == want
        np.testing.assert_array_equal(alone["timeseries"]["table"], outcome["timeseries"]["table"])
        single = json.loads(execute_run(task)["metrics"])
        single.pop("wall_time_s")
        assert got == single


#: Noise, a force that switches on, a random link torque and torque limits.
PERTURBED = {
    "noise": {"seed": 3, "bandwidth": 10.0, "position_rms": 1e-3, "velocity_rms": 1e-2},
    "disturbance": {"force": [0.0, -5.0], "force_time": 1.0, "torque_rms": 0.3, "seed": 4},
    "actuators": {"saturate": True, "limit": 30.0},
}


@pytest.mark.parametrize("kind", CONTROLLERS.names())
@pytest.mark.parametrize("perturbed", [False, True])
def test_a_scenario_gives_the_same_metrics_alone_and_inside_a_sweep(kind, perturbed):
    """flexarm simulate's path (Scenario.run, as tune runs a trial) and a sweep's chunk
    (execute_runs, the runs of other stiffnesses beside it) give the same metrics, bit for
    bit, for every registered law, with noise, disturbances and limits too; metrics.json
    names the integration method that ran and why."""
    data = {k: dict(v) if isinstance(v, dict) else v
            for k, v in load_scenario("nominal").with_controller(kind).data.items()}
    data["simulation"] = {"duration": 2.0}
    if perturbed:
        data.update(PERTURBED)
    tasks = []
    for k in (500.0, 350.0, 800.0, 620.0):
        scenario = {**data, "joints": {**data.get("joints", {}), "stiffness": k}}
        tasks.append({"id": f"k{k:g}", "scenario": scenario, "source": "builtin:nominal",
                      "keep_timeseries": False})
    _, alone = Scenario(tasks[0]["scenario"]).run()
    want = alone.to_dict()
    chunk = execute_runs(tasks)
    assert all(o["status"] == "done" for o in chunk), [o["error"] for o in chunk]
    got = json.loads(chunk[0]["metrics"])
    got.pop("wall_time_s"), want.pop("wall_time_s")
    assert json.loads(json.dumps(want)) == got
    assert got["integration_method"] in ("RK45", "LSODA")
    assert got["integration_reason"] == "controller"


def test_chunks_balance_over_the_threads():
    assert chunk_size(400, 2) == 100 and chunk_size(100, 2) == 50 and chunk_size(3, 2) == 2
    assert chunk_size(100, 1) == 100 and chunk_size(1000, 1) == 125 and chunk_size(1, 4) == 1
    for runs, threads in ((400, 2), (129, 2), (257, 2), (7, 3), (5000, 16)):
        size = chunk_size(runs, threads)
        chunks = -(-runs // size)
        assert size <= MAX_CHUNK and chunks % threads in (0, chunks)  # whole rounds, or fewer


def test_worker_records_unexpected_exceptions_without_raising():
    outcome = execute_run({"id": "x", "source": "builtin:nominal"})  # no scenario: KeyError
    assert outcome["status"] == "failed" and outcome["error"].startswith("KeyError")
    assert "Traceback" in outcome["traceback"] and outcome["elapsed_s"] >= 0
    chunk = execute_runs([{"id": "x", "source": "builtin:nominal"}])
    assert chunk[0]["status"] == "failed" and chunk[0]["error"].startswith("KeyError")
    assert "Traceback" in chunk[0]["traceback"]


def test_store_never_replaces_a_done_run_and_counts_attempts(tmp_path):
    def record(status, **kw):
        return RunRecord(id="r1", seq=0, controller="fuzzy", parameters={"a": 1.0},
                         status=status, metrics={"overshoot_m": 0.1} if status == "done" else None,
                         error=None if status == "done" else "SimulationError: boom", **kw)

    with ResultStore(tmp_path) as store:
        store.bind({"x": 1})
        store.record(record("failed"))
        store.record(record("failed"))
        assert store.records()[0].attempts == 2
        store.record(record("done"))
        store.record(record("failed"))  # e.g. a duplicate task: the done row stays
        (row,) = store.records()
        assert (row.status, row.attempts, row.metrics) == ("done", 3, {"overshoot_m": 0.1})
        with pytest.raises(ExportError, match="holds another sweep .*differs in x"):
            store.bind({"x": 2})
    with pytest.raises(ExportError, match="status must be one of"):
        record("running")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "results.sqlite").write_text("not a database")
    with pytest.raises(ExportError, match="is not a flexarm results store"):
        ResultStore(tmp_path / "bad")
    with pytest.raises(ExportError, match="no sweep results"):
        ResultStore(tmp_path / "empty", create=False)


def test_one_sweep_at_a_time_per_folder(tmp_path):
    with folder_lock(tmp_path), pytest.raises(ExportError, match="in use by another sweep"):
        run_sweep(_spec(duration=1.0), tmp_path, workers=1)


def test_missing_dask_says_how_to_repair_the_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ClusterError, match=r"dask\[distributed\] does not import .*it is a "
                                           r"dependency of flexarm: reinstall flexarm"):
        run_sweep(_spec(duration=1.0), tmp_path, workers=1)


# --- the report's overlays of the note ------------------------------------------------------


def _on_arm(arm: dict, scenario: str = "nominal") -> Scenario:
    """A built-in scenario with another ``[arm]`` table."""
    base = load_scenario(scenario)
    return Scenario({**base.data, "arm": arm}, base.source)


def test_only_the_note_arm_gets_the_notes_numbers(tmp_path):
    """The note's k = 200/500 lines and overshoot stars are about its arm: a sweep on
    the shipped URDF, unedited, without gravity, and not varying the arm."""
    stiffness = parse_variation("joints.stiffness=100:300:3")

    def note(scenario: Scenario, *vary) -> bool:
        spec = SweepSpec(scenario, ("fuzzy",), (stiffness, *(parse_variation(v) for v in vary)))
        return is_note_arm(spec.definition())

    assert note(load_scenario("nominal")) and note(load_scenario("nonlinear"))
    assert note(_on_arm({"urdf": str(shipped_urdf())}))
    assert note(_on_arm({"urdf": str(REPO / "urdf" / "two_link_planar.urdf")}))  # same file
    assert note(_on_arm({"gravity": False, "end_effector": "end_effector"}))
    # a scenario file whose relative arm.urdf is a copy of the note's URDF
    (tmp_path / "arm.urdf").write_bytes(shipped_urdf().read_bytes())
    (tmp_path / "mine.toml").write_text('[arm]\nurdf = "arm.urdf"\n')
    assert note(load_scenario(tmp_path / "mine.toml"))

    assert not note(_on_arm({"urdf": str(shipped_urdf("three_link_planar.urdf"))}))
    assert not note(_on_arm({"urdf": str(shipped_urdf("two_link_planar_rod.urdf"))}))
    assert not note(_on_arm({"links": {"link2": {"mass": 2.0}}}))
    assert not note(_on_arm({"links": {"link1": {"length": 0.425}}}))
    assert not note(load_scenario("nominal"), "arm.links.link2.mass=1:2:2")
    assert not note(_on_arm({"gravity": [0.0, -9.81, 0.0]}))
    assert not note(_on_arm({"end_effector": "link2"}))
    edited = tmp_path / "edited.urdf"
    edited.write_text(shipped_urdf().read_text().replace('value="1.5075"', 'value="2.0"', 1))
    assert not note(_on_arm({"urdf": str(edited)}))


@pytest.mark.parametrize("arm, drawn", [({}, True),
                                        ({"urdf": "three_link_planar.urdf"}, False)])
def test_sweep_report_draws_the_notes_numbers_only_on_its_arm(tmp_path, monkeypatch, arm,
                                                              drawn):
    """A stored fuzzy stiffness sweep over k = 100-300 N·m/rad (no cluster: records written
    directly): on the note's arm the plot has the note's two dashed lines and stars; on
    the three-link arm it has neither, and its axes stay on the swept range."""
    import flexarm.sweep.report as report

    if "urdf" in arm:
        arm = {"urdf": str(shipped_urdf(arm["urdf"]))}
    spec = SweepSpec(_on_arm(arm), ("fuzzy",), (parse_variation("joints.stiffness=100:300:3"),))
    with ResultStore(tmp_path) as store:
        store.bind(spec.definition())
        for run in spec.runs():
            store.record(RunRecord(id=run.id, seq=run.seq, controller=run.controller,
                                   parameters=run.values, status="done", error=None,
                                   metrics={"overshoot_m": 0.4, "rms_path_error_m": 0.1}))
    figures, draw = [], report.sweep_figure

    def kept(*args, **kwargs):  # keep the figure write_report draws, to look at it
        figures.append(draw(*args, **kwargs))
        return figures[-1]

    monkeypatch.setattr(report, "sweep_figure", kept)
    write_report(tmp_path, metrics=("overshoot_m",), overlay=note_overlay)
    monkeypatch.undo()
    (ax,) = figures[0].axes
    labels = [line.get_label() for line in ax.get_lines()]
    texts = [t.get_text() for t in ax.texts]
    assert ("note: fuzzy (Figs. 7, 10)" in labels) == drawn
    assert any("note: nominal, k = 500" in t for t in texts) == drawn
    assert (ax.get_xlim()[1] >= 500.0) == drawn
    assert (ax.get_ylim()[0] <= NOTE_FUZZY_OVERSHOOT[500.0]) == drawn
    # the generic report knows nothing of the note: without the overlay, no note mark
    with ResultStore(tmp_path, create=False) as store:
        (plain,) = report.sweep_figure("overshoot_m", store.definition(), store.records()).axes
    assert not plain.texts and "note: fuzzy (Figs. 7, 10)" not in [
        line.get_label() for line in plain.get_lines()]


# --- on a local cluster ---------------------------------------------------------------------


def test_local_sweep_records_failures_resumes_and_reports(tmp_path, capsys):
    out = tmp_path / "sweep"
    # k <= 0 is rejected by the scenario's validation, K_v = 0 diverges: both are failed runs
    argv = ["sweep", "--controllers", "fuzzy", "--vary", "joints.stiffness=-250:500:4",
            "--vary", "controller.kv=0:35:2", "--duration", "3", "--workers", "2",
            "--keep-timeseries", "--out", str(out)]
    assert main(argv) == 0
    assert "8 runs: 8 run now (2 done, 6 failed), 0 already done" in capsys.readouterr().out
    with ResultStore(out) as store:
        records = store.records()
    assert len(records) == 8 and [r.seq for r in records] == list(range(8))
    for r in records:
        k, kv = r.parameters["joints.stiffness"], r.parameters["controller.kv"]
        if k <= 0:
            assert r.status == "failed"
            assert r.error.startswith("ScenarioError") and "joints.stiffness must be > 0" in r.error
        elif kv == 0:
            assert r.status == "failed" and r.error.startswith("SimulationError: the run diverged")
        else:
            assert r.status == "done" and r.metrics["rms_path_error_m"] > 0
            assert r.error is None and "tcp://127.0.0.1:" in r.worker
        series = timeseries_path(out, r.id)
        assert series.is_file() == (r.status == "done")
    header = timeseries_path(out, records[-1].id).read_text().splitlines()[0].split(",")
    assert header[:3] == ["t", "q1", "q2"] and "Kp1" in header
    before = _rows(out)

    assert main(argv) == 0  # resume: nothing to do, failed runs kept
    assert "0 run now (0 done, 0 failed), 2 already done, 6 failed kept" in capsys.readouterr().out
    assert _rows(out) == before

    assert main([*argv, "--retry-failed"]) == 0
    after = {row[0]: row for row in _rows(out)}
    for run_id, status, _, finished in before:
        assert after[run_id][1] == status  # deterministic failures fail again
        assert after[run_id][2] == (2 if status == "failed" else 1)
        assert (after[run_id][3] == finished) == (status == "done")

    capsys.readouterr()
    assert main(["sweep-report", str(out)]) == 0
    report = out / "report"
    for name in ("sweep_overshoot_m.png", "sweep_rms_path_error_m.png"):
        assert (report / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = (report / "summary.md").read_text()
    assert "| joints.stiffness | controller.kv | fuzzy |" in summary
    assert "## Failed runs" in summary and "SimulationError: the run diverged" in summary
    lines = (report / "summary.csv").read_text().splitlines()
    assert len(lines) == 1 + 8 and lines[0].startswith("id,seq,controller,joints.stiffness,")
    assert main(["sweep-report", str(out), "--metric", "nope"]) == 2
    assert "unknown metric 'nope'; available:" in capsys.readouterr().err


def test_other_sweep_in_the_same_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "s"
    environment = dict(os.environ)
    assert main(["sweep", "--duration", "1", "--workers", "1", "--out", str(out)]) == 0
    # the local cluster's OMP_NUM_THREADS=1 etc. do not stay in the client's environment
    assert dict(os.environ) == environment
    assert main(["sweep", "--duration", "2", "--workers", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds another sweep (differs in duration: 1.0 there, 2.0 now)" in err


# --- on a cluster started by hand, on loopback ------------------------------------------------


@pytest.fixture
def loopback_cluster(tmp_path):
    """The address of a :func:`loopback.loopback` cluster."""
    with loopback(tmp_path) as (address, _):
        yield address


def test_sweep_on_an_existing_scheduler(tmp_path, loopback_cluster, capsys):
    out = tmp_path / "remote"
    assert main(["sweep", "--controllers", "fuzzy,pd,spong", "--vary",
                 "joints.stiffness=200:500:2", "--duration", "16", "--scheduler",
                 loopback_cluster, "--out", str(out)]) == 0
    assert "6 runs: 6 run now (6 done, 0 failed)" in capsys.readouterr().out
    with ResultStore(out) as store:
        records = store.records()
    assert [r.status for r in records] == ["done"] * 6
    # they ran in the two worker processes started above, not in this one
    pids = {r.worker.split()[2] for r in records}
    assert 1 <= len(pids) <= 2 and str(os.getpid()) not in pids
    assert all(len(r.metrics["overshoot_per_corner_m"]) == 1 for r in records)  # corner at 15 s
    # the scheduler is left running: a second client can still use it
    assert main(["sweep", "--controllers", "fuzzy", "--duration", "1", "--scheduler",
                 loopback_cluster, "--out", str(tmp_path / "again")]) == 0
    assert main(["sweep-report", str(out)]) == 0
    assert (out / "report" / "sweep_overshoot_m.png").is_file()


def test_unreachable_scheduler_is_an_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("flexarm.sweep.cluster.CONNECT_TIMEOUT_S", 1.0)
    assert main(["sweep", "--duration", "1", "--scheduler", "tcp://127.0.0.1:9",
                 "--out", str(tmp_path / "x")]) == 1  # a runtime failure (ClusterError)
    assert "cannot connect to the Dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err


# --- kill -9 in the middle, then resume ---------------------------------------------------------


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "zombie" not in (
        Path(f"/proc/{pid}/status").read_text().lower())


def test_kill_9_mid_sweep_loses_nothing_and_resume_completes(tmp_path):
    out = tmp_path / "killed"
    argv = ["sweep", "--controllers", "fuzzy,pd", "--vary", "joints.stiffness=100:1000:25",
            "--duration", "4", "--workers", "2", "--out", str(out)]
    children: set[int] = set()
    kill_9_when(argv, lambda: any(row[1] == "done" for row in _rows_so_far(out)), 60,
                "run finished", lambda pid: children.update(child_pids(pid)))
    partial = _rows(out)
    assert 1 <= len(partial) < 50, "the kill must land mid-sweep"
    # the local cluster's worker processes do not outlive the client
    deadline = time.monotonic() + 20
    while any(_alive(c) for c in children) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(_alive(c) for c in children)

    assert main(argv) == 0
    rows = _rows(out)
    ids = [r.id for r in _spec("joints.stiffness=100:1000:25", controllers=("fuzzy", "pd"),
                               duration=4.0).runs()]
    assert [r[0] for r in rows] == ids  # every run exactly once, in design order
    assert all(status == "done" and attempts == 1 for _, status, attempts, _ in rows)
    assert set(partial) <= set(rows)  # the runs stored before the kill were kept as they were


# --- fault probes (issue 18) -----------------------------------------------------------------


def _scheduler_http(dask_scheduler) -> tuple[str, int]:
    """Where the scheduler's HTTP server listens (run on the scheduler)."""
    return dask_scheduler.http_server.address, dask_scheduler.http_server.port


def test_a_second_cluster_on_the_dashboard_port_does_not_disturb_a_sweep(tmp_path):
    """Another cluster (a second sweep, a Jupyter session) holds Dask's default 8787.

    Before, the local cluster asked for 8787 although ``dashboard_address=None`` (Dask's
    scheduler always serves HTTP, on ``dashboard_address or 8787``), and distributed's
    warning "Port 8787 is already in use" failed six sweep tests under warnings-as-errors.
    Now it asks the OS for a free port on 127.0.0.1 and serves no dashboard.
    """
    import urllib.request
    import warnings

    from flexarm.sweep.cluster import open_cluster

    info = tmp_path / "other.json"
    other = subprocess.Popen(
        [*dask_command("scheduler"), "--host", "127.0.0.1", "--port", "0", "--dashboard-address",
         "127.0.0.1:8787", "--scheduler-file", str(info)],
        env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not info.is_file() or not info.read_text().strip():
            assert other.poll() is None and time.monotonic() < deadline, "no second cluster"
            time.sleep(0.1)
        import socket

        with socket.socket() as probe:  # 8787 is held: by it, or by whoever had it already
            assert probe.connect_ex(("127.0.0.1", 8787)) == 0
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with open_cluster(workers=1) as connection:
                host, port = connection.client.run_on_scheduler(_scheduler_http)
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/sitemap.json") as page:
                    paths = json.load(page)["paths"]
                assert connection.client.submit(sum, [1, 2]).result() == 3
        assert host == "127.0.0.1" and port not in (0, 8787)
        assert "/status" not in paths  # no dashboard (nor its "install bokeh" page)
        assert "/health" in paths  # what a Dask scheduler always serves
    finally:
        other.terminate()
        other.wait(timeout=30)


def _read_only_copy(store_folder: Path, where: Path) -> Path:
    """A copy of a sweep folder on a read-only file system, or without write permission.

    As root, permissions do not stop writes: the copy is bind-mounted read-only (``mount
    --bind -o ro``, checked to refuse a write); without that capability the test is
    skipped. Other users get a copy whose files and folder are not writable.
    """
    import shutil

    copy = where / "archive"
    shutil.copytree(store_folder, copy)
    if os.geteuid() != 0:
        for path in copy.rglob("*"):
            path.chmod(0o444)
        copy.chmod(0o555)
        return copy
    mount = where / "ro"
    mount.mkdir()
    if subprocess.run(["mount", "--bind", "-o", "ro", str(copy), str(mount)],
                      capture_output=True).returncode != 0:
        pytest.skip("root without the right to mount: no read-only folder to test on")
    if subprocess.run(["touch", str(mount / "probe")], capture_output=True).returncode == 0:
        subprocess.run(["umount", str(mount)], check=False)
        pytest.skip("this mount does not honour -o ro")
    return mount


def _undo_read_only(path: Path) -> None:
    if path.name == "ro":
        if subprocess.run(["umount", str(path)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "--lazy", str(path)], check=False)  # still open: detach
    else:
        for p in [path, *path.rglob("*")]:
            p.chmod(0o755 if p.is_dir() else 0o644)


def _store_with_runs(folder: Path) -> list[str]:
    """A store of a 3-run sweep, as a sweep writes it (without running it); the run ids."""
    spec = _spec("joints.stiffness=100:300:3")
    with ResultStore(folder) as store:
        store.bind(spec.definition())
        for run in spec.runs():
            store.record(RunRecord(
                id=run.id, seq=run.seq, controller=run.controller, parameters=run.values,
                status="done", error=None,
                metrics={"overshoot_m": 0.4 + run.seq / 100, "rms_path_error_m": 0.01}))
    return [run.id for run in spec.runs()]


def test_a_finished_store_is_one_file_any_sqlite_reads(tmp_path):
    """Closed by its writer, the store leaves WAL mode: no -wal or -shm file is needed."""
    _store_with_runs(tmp_path / "s")
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == ["results.sqlite"]
    uri = f"file:{tmp_path / 's' / 'results.sqlite'}?mode=ro"
    with contextlib.closing(sqlite3.connect(uri, uri=True)) as db:
        assert db.execute("PRAGMA journal_mode").fetchone() == ("delete",)
        assert db.execute("SELECT count(*) FROM runs").fetchone() == (3,)


@pytest.mark.parametrize("left_in_wal", [False, True])
def test_a_read_only_store_can_be_read_and_reported(tmp_path, capsys, left_in_wal):
    """Before: "is not a flexarm results store: unable to open database file", even with
    --out elsewhere; the store was opened read-write and ran its schema transaction."""
    folder = tmp_path / "sweep"
    ids = _store_with_runs(folder)
    if left_in_wal:  # as a killed sweep or an older flexarm left it (checkpointed)
        with contextlib.closing(sqlite3.connect(folder / "results.sqlite")) as db:
            db.execute("PRAGMA journal_mode = WAL")
        assert sorted(p.name for p in folder.iterdir()) == ["results.sqlite"]
    ro = _read_only_copy(folder, tmp_path)
    try:
        before = {p.name: p.stat().st_mtime_ns for p in ro.iterdir()}
        with ResultStore(ro, create=False) as store:
            assert [r.id for r in store.records()] == ids
            assert store.definition()["controllers"] == ["fuzzy"]
            with pytest.raises(ExportError, match="cannot record run x"):
                store.record(RunRecord(id="x", seq=9, controller="fuzzy", parameters={},
                                       status="failed", metrics=None, error="E: e"))
        assert main(["sweep-report", str(ro), "--out", str(tmp_path / "report")]) == 0
        assert (tmp_path / "report" / "summary.csv").is_file()
        assert {p.name: p.stat().st_mtime_ns for p in ro.iterdir()} == before  # untouched
        # plain sqlite3 too, when the writer closed it; a WAL store on a read-only folder
        # needs the immutable open ResultStore falls back to
        with contextlib.closing(sqlite3.connect(
                f"{(ro / 'results.sqlite').as_uri()}?mode=ro", uri=True)) as db:
            if left_in_wal:
                with pytest.raises(sqlite3.OperationalError, match="unable to open"):
                    db.execute("SELECT count(*) FROM runs")
            else:
                assert db.execute("SELECT count(*) FROM runs").fetchone() == (3,)
    finally:
        _undo_read_only(ro)


def test_a_read_only_store_with_runs_only_in_its_wal_says_what_to_do(tmp_path):
    folder = tmp_path / "killed"
    folder.mkdir()
    db = sqlite3.connect(folder / "results.sqlite", isolation_level=None)
    db.execute("PRAGMA journal_mode = WAL")
    db.execute("PRAGMA wal_autocheckpoint = 0")
    db.execute("CREATE TABLE sweep (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
    db.execute("INSERT INTO sweep VALUES ('store_version', '1')")
    import shutil

    shutil.copytree(folder, tmp_path / "copy")  # while open: the runs are only in the WAL
    db.close()
    assert (tmp_path / "copy" / "results.sqlite-wal").stat().st_size > 0
    (tmp_path / "copy" / "results.sqlite-shm").unlink(missing_ok=True)
    ro = _read_only_copy(tmp_path / "copy", tmp_path)
    try:
        with pytest.raises(ExportError, match="copy the folder somewhere writable"):
            ResultStore(ro, create=False)
    finally:
        _undo_read_only(ro)


def test_a_full_disk_before_the_store_exists_leaves_nothing(tmp_path):
    """Before: "results.sqlite is not a flexarm results store: database or disk is full",
    a 4 kB store and a .lock left behind. The disk is made "full" by a file-size limit of
    0 bytes on the sweep's process (writes fail with EFBIG, SQLite's "disk I/O error")."""
    import resource

    def no_room() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))

    out = tmp_path / "full"
    proc = subprocess.run([sys.executable, "-c", CLI, "sweep", "--duration", "1", "--workers",
                           "1", "--out", str(out)], env=subprocess_env(), capture_output=True,
                          text=True, preexec_fn=no_room, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"error: cannot create {out / 'results.sqlite'}: disk I/O error"]
    assert not out.exists()


def test_losing_the_scheduler_mid_sweep_is_one_error_line(tmp_path):
    """Before: 28 lines of distributed.client ERROR logging and two CancelledError
    tracebacks before the error line (or an "unexpected CommClosedError")."""
    out = tmp_path / "lost"
    # more runs than 2 threads x MAX_CHUNK: two rounds of chunks, so that the kill lands
    # while the second round runs (with one round, every run is stored at once, at the end)
    runs = 3 * MAX_CHUNK
    with loopback(tmp_path) as (address, procs):
        proc = subprocess.Popen(
            [sys.executable, "-c", CLI, "sweep", "--vary", f"joints.stiffness=100:1000:{runs}",
             "--duration", "8", "--scheduler", address, "--out", str(out)],
            env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 120
            while not _rows_so_far(out):
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < deadline, "no run finished"
                time.sleep(0.05)
            procs[0].send_signal(signal.SIGKILL)  # the scheduler dies
            _, err = proc.communicate(timeout=120)
        finally:
            proc.kill()
            proc.communicate()  # closes the pipes even when an assertion left them open
    assert proc.returncode == 1, err
    lines = [line for line in err.replace("\r", "\n").splitlines()
             if line.strip() and not line.startswith("sweep:")]  # the plan and the bar
    assert len(lines) == 1 and lines[0].startswith(f"error: lost the scheduler at {address}")
    assert "resume" in lines[0] and "distributed" not in err and "Traceback" not in err
    assert 1 <= len(_rows(out)) < runs


def test_local_workers_run_without_the_profiler():
    """Dask's statistical profiler kept a profile per second for 1000 s: each worker's
    memory grew by ~70 kB/s over a 600-run sweep (docs/sweeps.md)."""
    import dask

    from flexarm.sweep.cluster import open_cluster

    def callbacks(dask_worker) -> list[str]:
        return sorted(dask_worker.periodic_callbacks)

    with open_cluster(workers=1) as connection:
        names = list(connection.client.run(callbacks).values())
    assert len(names) == 1 and "heartbeat" in names[0], names
    assert not [n for n in names[0] if n.startswith("profile")], names
    assert dask.config.get("distributed.worker.profile.enabled")  # this process: untouched
