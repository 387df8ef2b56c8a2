"""flexarm benchmark: intervals, verdicts from intervals, an objective a stalled arm cannot
win, the quick command's outputs (every report number in results.json, best/ re-simulates)."""

from __future__ import annotations

import json
import math
import re
import sqlite3

import pytest

from flexarm.benchmark import plan, report, stats
from flexarm.benchmark.arms import arm_scenario, torque_limit
from flexarm.cli import main
from flexarm.errors import ScenarioError
from flexarm.scenario import Scenario, load_scenario
from flexarm.tuning.spec import Objective, TuneSpec
from flexarm.tuning.study import evaluate_trial

# --- statistics and verdicts ------------------------------------------------------------


def test_a_cell_is_the_mean_and_students_t_interval():
    c = stats.cell([0.001, 0.002, 0.003, None])
    assert c.failed == 1 and not c.ok
    assert c.mean == pytest.approx(0.002)
    # t(0.975, 2) = 4.302653, s = 0.001, n = 3
    assert (c.high - c.low) / 2 == pytest.approx(4.302653 * 0.001 / math.sqrt(3), rel=1e-6)
    assert stats.cell([None, None]).mean is None


def _cell(values):
    c = stats.cell(values)
    return {"values_m": list(values), "failed": c.failed, "mean_m": c.mean, "low_m": c.low,
            "high_m": c.high, "text": stats.interval_text(c), "beside": {}, "errors": []}


def test_verdicts_say_only_what_the_intervals_support():
    """Synthetic cells: separated lower, overlapping, separated higher, and failed draws."""
    conditions = ["nominal", "soft", "noise", "rate"]
    fuzzy = {"nominal": [0.010, 0.011, 0.012], "soft": [0.020, 0.030, 0.040],
             "noise": [0.050, 0.051, 0.052], "rate": [0.010, 0.010, 0.011]}
    pd = {"nominal": [0.030, 0.031, 0.032], "soft": [0.025, 0.035, 0.045],
          "noise": [0.020, 0.021, 0.022], "rate": [0.010, None, 0.011]}
    table = {"arm": {"fuzzy": {"tuned": {c: _cell(fuzzy[c]) for c in conditions}},
                     "pd": {"tuned": {c: _cell(pd[c]) for c in conditions}}}}
    [v] = report.verdicts(table, conditions)
    assert (v["a"], v["b"]) == ("fuzzy", "pd")
    orders = {r["condition"]: r["order"] for r in v["conditions"]}
    assert orders == {"nominal": "lower", "soft": "overlap", "noise": "higher", "rate": "failed"}
    texts = {r["condition"]: r["text"] for r in v["conditions"]}
    assert "fuzzy tracks better than pd" in texts["nominal"] and "separate" in texts["nominal"]
    assert "cannot be told apart" in texts["soft"] and "overlap" in texts["soft"]
    assert "fuzzy tracks worse than pd" in texts["noise"]
    assert "pd fails in 1 draw(s), fuzzy in none" in texts["rate"]
    assert v["summary"] == ("On arm, both tuned: fuzzy tracks better than pd on 1; fuzzy "
                            "tracks worse than pd on 1; they cannot be told apart on 1; failed "
                            "draws decide 1 of the 4 conditions.")
    # without any tuned gains nothing is claimed
    table["arm"]["pd"] = {"given": table["arm"]["pd"]["tuned"]}
    [v] = report.verdicts(table, conditions)
    assert v["summary"] == ("On arm, pd without tuned gains (no feasible trial in the tune): "
                            "no condition compares tuned fuzzy with tuned pd.")
    assert all(r["text"].endswith(": pd without tuned gains; no comparison.")
               for r in v["conditions"])


def test_the_leaderboard_marks_a_best_only_where_it_separates():
    conditions = ["nominal", "soft"]
    table = {"arm": {
        "fuzzy": {"tuned": {"nominal": _cell([0.010, 0.011, 0.012]),
                            "soft": _cell([0.020, 0.030, 0.040])}},
        "pd": {"tuned": {"nominal": _cell([0.030, 0.031, 0.032]),
                         "soft": _cell([0.025, 0.035, 0.045])}}}}
    rows = report.leaderboard(table, "arm", conditions)
    fuzzy_row = next(r for r in rows if r.startswith("| fuzzy"))
    assert fuzzy_row.count("**") == 2  # nominal only: soft overlaps
    assert "**11 ± 2.48**" in fuzzy_row


# --- the objective ------------------------------------------------------------------------


def _metrics(tracking, coverage, torque=10.0):
    return json.dumps({"rms_tracking_error_m": tracking, "path_coverage": coverage,
                       "max_abs_torque_Nm": torque})


def test_a_stalled_arm_cannot_win_the_benchmarks_objective():
    """A gain set that stops the arm (coverage 0.34) with a lower objective than one that
    goes round is infeasible, with the reason; the moving one wins."""
    base = plan.with_entry(load_scenario("nominal"), plan.entries(["fuzzy"])[0])
    spec = TuneSpec((base,), plan.tuned_ranges(plan.entries(["fuzzy"])[0], base),
                    Objective(plan.OBJECTIVE), "worst", torque_limit=100.0,
                    min_coverage=plan.MIN_COVERAGE)
    stalled = evaluate_trial(spec, [{"status": "done", "metrics": _metrics(0.05, 0.34)}])
    moving = evaluate_trial(spec, [{"status": "done", "metrics": _metrics(0.08, 0.99)}])
    strong = evaluate_trial(spec, [{"status": "done", "metrics": _metrics(0.01, 1.0, 500.0)}])
    assert stalled["value"] is None and "path coverage 0.34 < --min-coverage 0.98" in \
        stalled["reason"]
    assert strong["value"] is None and "peak torque 500 N·m > --torque-limit 100" in \
        strong["reason"]
    assert moving["reason"] is None and moving["value"] == 0.08
    # and a real stall: the passive law never moves the arm
    passive, metrics = base.with_controller("passive").with_values(
        "simulation", duration=15.0).run()
    assert metrics.path_coverage < 0.3
    judged = evaluate_trial(spec, [{"status": "done",
                                    "metrics": json.dumps(metrics.to_dict())}])
    assert judged["value"] is None and "path coverage" in judged["reason"]


# --- plan ----------------------------------------------------------------------------------


def test_every_law_is_searched_the_same_way_around_its_start():
    arm = arm_scenario("note")
    for entry in plan.entries():
        base = plan.with_entry(arm, entry)
        for r in plan.tuned_ranges(entry, base):
            assert r.log and r.high / r.low == pytest.approx(plan.RANGE_FACTOR ** 2)
    fuzzy = plan.entries(["fuzzy"])[0]
    ranges = {r.path: r for r in plan.tuned_ranges(fuzzy, plan.with_entry(arm, fuzzy))}
    assert math.sqrt(ranges["controller.kv"].low * ranges["controller.kv"].high) == \
        pytest.approx(35.0)  # the rule's start (the note's K_v on the note's arm)
    assert torque_limit(arm) == 1000.0  # the URDF's effort


def test_held_out_draws_are_the_same_for_every_controller():
    arm = arm_scenario("note")
    a = plan.condition_scenario(plan.with_entry(arm, plan.entries(["fuzzy"])[0]), "soft", 1, 0)
    b = plan.condition_scenario(plan.with_entry(arm, plan.entries(["pd"])[0]), "soft", 1, 0)
    assert a.section("joints") == b.section("joints")
    assert a.section("joints")["stiffness"][0] == pytest.approx(200.0, rel=0.4)
    train = plan.training_plants(arm, 0)
    assert train[1].section("joints") != a.section("joints")  # training draws differ


def test_every_arm_runs_away_at_ten_times_its_effort(tmp_path):
    """The benchmark's runs stop once a law commands 10 x the URDF's largest effort; a
    scenario file's own bound is kept."""
    from flexarm.benchmark.arms import RUNAWAY_FACTOR

    arm = arm_scenario("note")
    assert RUNAWAY_FACTOR == 10.0
    assert arm.to_run().settings.runaway_torque == 10 * torque_limit(arm) == 1e4
    own = tmp_path / "own.toml"
    own.write_text('name = "own"\n[simulation]\nrunaway_torque = 50.0\n')
    assert arm_scenario(str(own)).section("simulation")["runaway_torque"] == 50.0
    assert plan.condition_scenario(plan.with_entry(arm, plan.entries(["pd"])[0]), "rate", 0,
                                   0).to_run().settings.runaway_torque == 1e4


def test_evaluation_chunks_hold_alike_runs_the_costly_first():
    """Every run once; a chunk is one arm's, controller's and condition's runs (tuned and
    as given), at most EVALUATION_CHUNK; the 500 Hz condition's chunks go first."""
    from types import SimpleNamespace

    from flexarm.benchmark.runner import EVALUATION_CHUNK, evaluation_chunks

    runs, index = [], {}
    for arm in ("a", "b"):
        for label in ("fuzzy", "pd"):
            for variant in ("given", "tuned"):
                for condition in plan.CONDITIONS:
                    for draw in range(10):
                        run = SimpleNamespace(id=f"{arm}{label}{variant}{condition}{draw}")
                        runs.append(run)
                        index[run.id] = (arm, label, variant, condition, draw)
    chunks = evaluation_chunks(runs, index, threads=2)
    assert sorted(r.id for c in chunks for r in c) == sorted(r.id for r in runs)
    kinds = [{index[r.id][:2] + index[r.id][3:4] for r in c} for c in chunks]
    assert all(len(k) == 1 for k in kinds)
    assert all(len(c) <= EVALUATION_CHUNK for c in chunks)
    assert {len(c) for c in chunks} == {10}  # 20 runs a kind: two chunks of 10, not 16 + 4
    costly = [next(iter(k))[2] == "rate" for k in kinds]
    assert costly == sorted(costly, reverse=True) and sum(costly) == 8
    few = evaluation_chunks(runs[:8], index, threads=2)  # a rerun with 8 runs left
    assert [len(c) for c in few] == [4, 4]  # a chunk for each worker thread


def test_arm_start_seeds_the_inverse_kinematics():
    data = dict(load_scenario("nominal").data)
    data["arm"] = {"start": [0.1, 0.2, 0.3]}
    with pytest.raises(ScenarioError, match="arm.start has 3 angles, the arm has 2 joints"):
        Scenario(data).to_run()
    data["arm"] = {"start": [-0.9, -0.3]}
    run = Scenario(data).to_run()
    assert run.q0[1] < 0  # the other elbow, from its seed
    with pytest.raises(ScenarioError, match="arm.start must be a list of joint angles"):
        Scenario(dict(data, arm={"start": "up"}))


@pytest.mark.parametrize(("argv", "message"), [
    (["--arm", "kuka"], "--arm 'kuka': choose one of note, three-link, ur5, panda"),
    (["--draws", "1"], "--draws must be >= 2"),
    (["--controllers", "fuzzy,lqr"], "--controllers: unknown lqr"),
])
def test_bad_input_is_one_error_line_exit_2(tmp_path, capsys, argv, message):
    out = tmp_path / "b"
    assert main(["benchmark", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err, err
    assert not out.exists()


# --- the command -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("benchmark") / "quick"
    argv = ["benchmark", "--quick", "--controllers", "spong,fuzzy", "--workers", "2",
            "--out", str(out)]
    assert main(argv) == 0
    return out, argv


@pytest.mark.slow
def test_quick_benchmark_writes_every_output(quick):
    out, _ = quick
    for name in ("report.md", "index.html", "results.json", "best"):
        assert (out / name).exists(), name
    results = json.loads((out / "results.json").read_text())
    assert set(results["cells"]["note"]) == {"fuzzy", "spong"}
    assert len(results["cells"]["note"]["spong"]["given"]) == len(plan.CONDITIONS)
    page = (out / "index.html").read_text()
    assert "data:image/png;base64," in page and "http" not in page.replace(
        "http://www.w3.org", "")  # offline


def _leaves(node):
    if isinstance(node, dict):
        for v in node.values():
            yield from _leaves(v)
    elif isinstance(node, list):
        for v in node:
            yield from _leaves(v)
    elif isinstance(node, int | float) and not isinstance(node, bool):
        yield float(node)


def _printed_from(text, values):
    """``text`` is one of ``values`` (or one in mm) printed to its significant digits."""
    digits = len(text.lstrip("-").split("e")[0].replace(".", "").lstrip("0")) or 1
    target = float(text)
    return any(float(f"{v * scale:.{digits}g}") == target
               for v in values for scale in (1.0, 1e3))


@pytest.mark.slow
def test_every_number_of_the_report_is_in_results_json(quick):
    out, _ = quick
    text = (out / "report.md").read_text()
    values = set(_leaves(json.loads((out / "results.json").read_text())))
    tables = [line for line in text.splitlines() if line.startswith("| ")]
    numbers = [n for line in tables
               for n in re.findall(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", line)]
    assert len(numbers) > 50
    missing = [n for n in numbers if not _printed_from(n, values)]
    assert not missing, missing[:20]


@pytest.mark.slow
def test_every_tuned_scenario_resimulates_to_its_recorded_value(quick):
    out, _ = quick
    results = json.loads((out / "results.json").read_text())
    files = sorted((out / "best").glob("*.toml"))
    tuned = [t for t in results["tunes"] if t["gains"]]
    assert len(files) == len(tuned) >= 1  # spong's start is feasible on the note's arm
    for t in tuned:
        scenario = load_scenario(out / "best" / f"{t['arm']}-{t['label']}.toml")
        recorded = t["training"][f"{t['arm']}-train-0"]["metrics"][plan.OBJECTIVE]
        _, metrics = scenario.run()
        assert metrics.rms_tracking_error_m == pytest.approx(recorded, rel=1e-9)


@pytest.mark.slow
def test_a_rerun_resumes_and_writes_the_same_report(quick):
    out, argv = quick
    before = (out / "report.md").read_text()
    assert main(argv) == 0
    assert (out / "report.md").read_text() == before
    cells = json.loads((out / "results.json").read_text())["cells"]["note"]
    # a subset of the controllers reuses their stores (the same settings); other settings
    # are refused
    assert main(["benchmark", "--quick", "--controllers", "spong", "--out", str(out)]) == 0
    subset = json.loads((out / "results.json").read_text())["cells"]["note"]
    assert subset == {"spong": cells["spong"]}
    assert main(["benchmark", "--quick", "--draws", "3", "--out", str(out)]) == 2
    assert main(argv) == 0 and (out / "report.md").read_text() == before


def _short_arm(folder, controller="passive"):
    """The note's arm on a 10 s, 3 m square: the benchmark's code at a sixth of the cost."""
    arm = folder / "short.toml"
    arm.write_text('name = "short"\n[joints]\nmodel = "linear"\nstiffness = 500.0\n'
                   'motor_inertia = 1.0\n[trajectory]\nkind = "square"\nside = 3.0\n'
                   'center = [0.0, 0.0]\nduration = 10.0\n[controller]\n'
                   f'kind = "{controller}"\n')
    return arm


@pytest.mark.slow
def test_a_benchmark_on_a_scheduler_gives_the_local_numbers(tmp_path):
    """The same cells on an existing Dask scheduler and two workers in other processes
    as on a local cluster (the passive law: no tune, every condition)."""
    from loopback import loopback

    argv = ["benchmark", "--arm", str(_short_arm(tmp_path)), "--controllers", "passive",
            "--draws", "2"]
    assert main([*argv, "--workers", "1", "--out", str(tmp_path / "local")]) == 0
    with loopback(tmp_path) as (address, _):
        assert main([*argv, "--scheduler", address, "--out", str(tmp_path / "remote")]) == 0
    here = json.loads((tmp_path / "local" / "results.json").read_text())["cells"]
    there = json.loads((tmp_path / "remote" / "results.json").read_text())["cells"]
    assert there == here and len(here["short"]["passive"]["given"]) == len(plan.CONDITIONS)


def _stored_runs(folder):
    """The evaluation runs a benchmark has stored so far under ``folder`` (none yet: 0)."""
    count = 0
    for path in folder.glob("evaluation/*/*/results.sqlite"):
        try:
            with sqlite3.connect(path, timeout=30) as db:
                count += db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
        except sqlite3.OperationalError:  # its schema is not written yet
            pass
    return count


@pytest.mark.slow
def test_kill_9_mid_evaluation_then_a_rerun_writes_the_report_of_an_uninterrupted_one(
        tmp_path):
    from loopback import kill_9_when

    argv = ["benchmark", "--arm", str(_short_arm(tmp_path, "spong")), "--controllers",
            "spong", "--budget", "2", "--draws", "2", "--workers", "2"]
    assert main([*argv, "--out", str(tmp_path / "whole")]) == 0
    out = tmp_path / "killed"
    kill_9_when([*argv, "--out", str(out)], lambda: _stored_runs(out) > 0, 600,
                "evaluation run stored")
    partial = _stored_runs(out)
    assert 1 <= partial < 2 * len(plan.CONDITIONS) * 2, "the kill must land mid-evaluation"
    assert not (out / "report.md").exists()
    assert main([*argv, "--out", str(out)]) == 0
    assert (out / "report.md").read_text() == (tmp_path / "whole" / "report.md").read_text()
    whole = json.loads((tmp_path / "whole" / "results.json").read_text())
    resumed = json.loads((out / "results.json").read_text())
    assert resumed["cells"] == whole["cells"] and resumed["tunes"] == whole["tunes"]
