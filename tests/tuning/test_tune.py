"""flexarm tune: a short tune improves on its start, writes reproducible best/*.toml files,
resumes, refuses another definition, records infeasible trials; bad input is one error line."""

from __future__ import annotations

import csv
import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pytest.importorskip("optuna")

from loopback import loopback, subprocess_env  # noqa: E402

from flexarm.cli import main  # noqa: E402
from flexarm.errors import ExportError, ScenarioError  # noqa: E402
from flexarm.scenario import load_scenario  # noqa: E402
from flexarm.tuning import tune  # noqa: E402
from flexarm.tuning.report import trial_status  # noqa: E402
from flexarm.tuning.spec import make_spec, parse_objective  # noqa: E402
from flexarm.tuning.study import evaluate_trial, finished_trials, load_study  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
CLI = "import sys; from flexarm.cli import main; sys.exit(main(sys.argv[1:]))"
#: A short tune of the note's arm: 16 s reach the first corner (15 s), so the overshoot is
#: defined; about 0.3 s a run.
PARAMS = {"controller.output_gains.position": (50.0, 2000.0, "log"),
          "controller.kv": (10.0, 100.0, "log")}


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "nominal"
    result = tune(["nominal"], PARAMS, out=out, trials=6, duration=16.0, workers=1, seed=3)
    return out, result


def test_a_short_tune_improves_on_its_start(tuned):
    out, result = tuned
    trials = result.study.get_trials()
    assert len(finished_trials(result.study)) == 6 and result.ran == 6
    start = trials[0]
    assert start.user_attrs["origin"] == "start"
    # the rule's start on the note's arm is the note's gains, so it equals the baseline
    assert start.params == {"controller.output_gains.position": 100.0, "controller.kv": 35.0}
    assert start.value == result.baseline["nominal"]["value"]
    assert result.best_value < start.value
    assert result.best_value == min(t.value for t in trials if t.value is not None)


def test_best_toml_reproduces_the_recorded_value(tuned):
    out, result = tuned
    scenario = load_scenario(out / "best" / "nominal.toml")
    assert scenario.section("simulation")["duration"] == 16.0
    for path, value in result.best_params.items():
        section, *keys = path.split(".")
        node = scenario.section(section)
        for k in keys:
            node = node[k]
        assert node == pytest.approx(value, rel=1e-11)
    metrics = scenario.run()[1]
    # the same code on the same numbers in another process: equal to rounding
    assert metrics.rms_path_error_m == pytest.approx(result.best_value, rel=1e-9)
    assert result.best_scenarios[0].run()[1].rms_path_error_m == pytest.approx(
        result.best_value, rel=1e-9)


def test_outputs_list_every_trial(tuned):
    out, result = tuned
    with (out / "trials.csv").open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["number"]) for r in rows] == list(range(6))
    assert {r["status"] for r in rows} <= {"complete", "infeasible"}
    for row, trial in zip(rows, result.study.get_trials(), strict=True):
        if row["status"] == "complete":
            assert float(row["value"]) == trial.value
            assert float(row["nominal.rms_path_error_m"]) == trial.value
        else:
            assert row["reason"] and not row["value"]
    report = (out / "report.md").read_text(encoding="utf-8")
    assert f"best: trial {result.best_trial}" in report and "scaling rule" in report
    for name in ("history.png", "importance.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rerun_with_the_same_definition_runs_nothing_and_another_is_refused(tuned):
    out, result = tuned
    again = tune(["nominal"], PARAMS, out=out, trials=6, duration=16.0, workers=1, seed=3)
    assert again.ran == 0 and again.best_value == result.best_value  # no cluster started
    with pytest.raises(ExportError, match="holds another tune .*duration: 16.0 there, 17.0 now"):
        tune(["nominal"], PARAMS, out=out, trials=6, duration=17.0, workers=1, seed=3)
    with pytest.raises(ExportError, match="holds another tune .*params"):
        tune(["nominal"], {"controller.kv": (10.0, 100.0)}, out=out, trials=6, duration=16.0,
             workers=1, seed=3)


def test_a_tune_on_an_existing_scheduler_is_the_local_tune(tuned, tmp_path, capsys):
    """``--scheduler``: the same trials on a scheduler and two workers in other processes.

    The same points whatever the number in flight: trial 0 is the rule's start and the
    next ones come from TPE's seeded random start-up (its first 10 trials), which does
    not depend on the results told; so this holds for at most 10 trials.
    """
    out, result = tuned
    remote = tmp_path / "remote"
    with loopback(tmp_path) as (address, _):
        argv = ["tune", "--param", "controller.output_gains.position=50:2000:log", "--param",
                "controller.kv=10:100:log", "--trials", "3", "--duration", "16", "--seed",
                "3", "--scheduler", address, "--out", str(remote)]
        assert main(argv) == 0, capsys.readouterr().err
    study = load_study(remote)
    there = finished_trials(study)
    assert len(there) == 3
    here = {t.number: t for t in result.study.get_trials()}
    for trial in there:
        assert trial.params == here[trial.number].params
        assert trial.value == pytest.approx(here[trial.number].value, rel=1e-9)
    assert (remote / "best" / "nominal.toml").is_file()


def _outcome(metrics=None, error=None):
    if metrics is None:
        return {"status": "failed", "metrics": None, "error": error}
    return {"status": "done", "metrics": json.dumps(metrics), "error": None}


def test_a_trials_value_and_its_infeasible_reasons():
    spec = make_spec(["nominal", "soft"], PARAMS, torque_limit=50.0)
    good = {"rms_path_error_m": 0.1, "max_abs_torque_Nm": 20.0, "overshoot_m": 0.3}
    worse = dict(good, rms_path_error_m=0.3)
    assert evaluate_trial(spec, [_outcome(good), _outcome(worse)])["value"] == 0.3
    mean = make_spec(["nominal", "soft"], PARAMS, aggregate="mean")
    assert evaluate_trial(mean, [_outcome(good), _outcome(worse)])["value"] == pytest.approx(0.2)
    judged = evaluate_trial(spec, [_outcome(error="SimulationError: diverged at t = 3 s"),
                                   _outcome(dict(good, max_abs_torque_Nm=80.0))])
    assert judged["value"] is None
    assert judged["reason"] == ("nominal: SimulationError: diverged at t = 3 s; soft: peak "
                                "torque 80 N·m > --torque-limit 50 N·m")
    # a stalled arm (coverage 0.655: the three-link tune's own best, docs/tuning.md) is
    # feasible without the floor and infeasible with it
    stalled = dict(good, path_coverage=0.655)
    assert evaluate_trial(spec, [_outcome(good), _outcome(stalled)])["value"] == 0.1
    floor = make_spec(["nominal", "soft"], PARAMS, min_coverage=0.98)
    judged = evaluate_trial(floor, [_outcome(dict(good, path_coverage=0.98)), _outcome(stalled)])
    assert judged["value"] is None
    assert judged["reason"] == "soft: path coverage 0.655 < --min-coverage 0.98"
    # a study made before the floor existed keeps its definition (it resumes)
    assert "min_coverage" not in spec.definition()
    assert floor.definition()["min_coverage"] == 0.98
    corner = make_spec(["nominal"], PARAMS, objective="overshoot_m")
    assert evaluate_trial(corner, [_outcome(dict(good, overshoot_m=None))])["reason"] == \
        "nominal: overshoot_m is undefined (no corner reached)"


def test_target_objective_is_the_rms_of_relative_errors():
    objective = parse_objective("target:overshoot_m=0.089,rms_path_error_m=0.02")
    assert objective.value({"overshoot_m": 0.089, "rms_path_error_m": 0.02}) == 0.0
    assert objective.value({"overshoot_m": 0.089 * 1.3, "rms_path_error_m": 0.02 * 0.6}) == \
        pytest.approx(((0.3**2 + 0.4**2) / 2) ** 0.5)
    assert objective.text() == "target:overshoot_m=0.089,rms_path_error_m=0.02"


@pytest.mark.parametrize("argv, message", [
    (["--param", "controller.bogus=1:2"], "error: --param controller.bogus: not a numeric "
                                          "parameter of scenario 'nominal'"),
    (["--param", "joints.coulomb_friction=0:1"], "a parameter of the nonlinear joint model"),
    (["--param", "controller.kp=1:10"], "a parameter of the composite or pd controller, not of "
                                        "fuzzy; tune it with --controller composite,pd"),
    (["--param", "controller.kv=5:1"], "error: --param controller.kv=5:1: LOW must be < HIGH"),
    (["--param", "controller.kv=0:10:log"], "a log range needs LOW > 0, got 0"),
    (["--param", "controller.kv=1:nan"], "'nan' is not a finite number"),
    (["--param", "controller.kv"], "expected PATH=LOW:HIGH or PATH=LOW:HIGH:log"),
    (["--param", "controller.kv=1:2:lin"], "the third field must be 'log'"),
    (["--param", "controller.kv=1:2", "--param", "controller.kv=3:4"], "given more than once"),
    ([], "error: --param: give at least one parameter to tune"),
    (["--param", "controller.kv=1:2", "--objective", "rms"], "error: --objective rms: unknown "
                                                              "metric 'rms'; choose from"),
    (["--param", "controller.kv=1:2", "--objective", "target:overshoot_m"],
     "expected target:METRIC=VALUE"),
    (["--param", "controller.kv=1:2", "--objective", "target:overshoot_m=0"],
     "must not be 0"),
    (["--param", "controller.kv=1:2", "--aggregate", "max"], "invalid choice: 'max'"),
    (["--param", "controller.kv=1:2", "--torque-limit", "0"], "--torque-limit must be > 0"),
    (["--param", "controller.kv=1:2", "--min-coverage", "1.5"], "--min-coverage must be in"),
    (["--param", "controller.kv=1:2", "--trials", "0"], "--trials: must be an integer >= 1"),
    (["--param", "controller.kv=1:2", "--scenario", "nominal", "--scenario", "nominal"],
     "two scenarios are named 'nominal'"),
])
def test_bad_input_is_one_error_line_exit_2(tmp_path, capsys, argv, message):
    out = tmp_path / "t"
    assert main(["tune", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err
    assert not out.exists()


def test_library_params_are_checked_like_the_command_line():
    with pytest.raises(ScenarioError, match="expected PATH: \\(LOW, HIGH\\[, 'log'\\]\\)"):
        make_spec(["nominal"], {"controller.kv": (1.0,)})
    with pytest.raises(ScenarioError, match="the third entry must be 'log'"):
        make_spec(["nominal"], {"controller.kv": (1.0, 2.0, "lin")})
    spec = make_spec(["nominal"], ["controller.kv=1:2:log"], controller="spong")
    assert spec.bases[0].section("controller")["kind"] == "spong"


# --- Ctrl-C and kill -9, then resume -----------------------------------------------------------


def _finished(out: Path) -> int:
    """Finished trials (complete or failed) in the journal, read as text (no lock taken)."""
    try:
        lines = (out / "study.journal").read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:  # not created yet
        return 0
    # Optuna's journal operation 6 sets a trial's state: 1 COMPLETE, 2 PRUNED, 3 FAIL
    states = [json.loads(line) for line in lines if line.endswith("}")]
    return sum(1 for op in states if op.get("op_code") == 6 and op.get("state") in (1, 3))


def _run_until(argv: list[str], out: Path, count: int, sig: int) -> int:
    """Start the tune, wait for ``count`` finished trials, send ``sig``; the exit code."""
    proc = subprocess.Popen([sys.executable, "-c", CLI, *argv], env=subprocess_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 90
        while _finished(out) < count:
            assert proc.poll() is None, "the tune ended before it could be interrupted"
            assert time.monotonic() < deadline, f"{count} trials did not finish in 90 s"
            time.sleep(0.05)
        proc.send_signal(sig)
        return proc.wait(timeout=60)
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.slow
def test_ctrl_c_and_kill_9_then_resume_keep_every_finished_trial_once(tmp_path):
    out = tmp_path / "resume"
    argv = ["tune", "--param", "controller.output_gains.position=50:2000:log", "--param",
            "controller.kv=10:100:log", "--duration", "3", "--workers", "1", "--out", str(out)]
    assert _run_until([*argv, "--trials", "500"], out, 3, signal.SIGINT) == 130
    study = load_study(out)
    assert not [t for t in study.get_trials() if t.state.name == "RUNNING"]  # marked at Ctrl-C
    # SIGTERM (a batch scheduler's stop) unwinds the same way, exit 143
    assert _run_until([*argv, "--trials", "500"], out, _finished(out) + 2, signal.SIGTERM) == 143
    study = load_study(out)
    assert not [t for t in study.get_trials() if t.state.name == "RUNNING"]
    first = len(finished_trials(study))
    assert _run_until([*argv, "--trials", "500"], out, first + 3, signal.SIGKILL) == -9
    target = _finished(out) + 2
    assert main([*argv, "--trials", str(target)]) == 0
    study = load_study(out)
    done = finished_trials(study)
    assert len(done) == target
    interrupted = [t for t in study.get_trials() if trial_status(t) == "interrupted"]
    assert interrupted  # Ctrl-C stopped trials in flight (kill -9 perhaps too)
    # every finished trial once: no parameter set was told twice, each interrupted one with
    # parameters was queued again (a trial killed between ask and its first suggest has
    # none, and nothing to re-run; the queued ones are WAITING or ran)
    points = [tuple(sorted(t.params.items())) for t in done]
    assert len(set(points)) == len(points)
    reruns = {t.user_attrs.get("rerun_of") for t in study.get_trials()}
    assert all(t.number in reruns for t in interrupted if t.params)
    with (out / "trials.csv").open(encoding="utf-8") as handle:
        rows = [r for r in csv.DictReader(handle) if r["status"] in ("complete", "infeasible")]
    assert len(rows) == target


def test_infeasible_reasons_are_whole_and_grouped_by_kind():
    from types import SimpleNamespace

    from flexarm.tuning.report import infeasible_reasons

    def failed(reason):
        return SimpleNamespace(state=SimpleNamespace(name="FAIL"),
                               user_attrs={"infeasible_reason": reason})

    long = ("nominal: EvaluationBudgetError: the run needed more than 20000 right-hand-side "
            "evaluations (simulation.max_evaluations) at t = {} s of 60 s, state [1.0, 2.0]; "
            "raise the budget or shorten the run")
    kinds = infeasible_reasons([failed(long.format(3.25)), failed(long.format(12.5)),
                                failed("soft: peak torque 80 N·m > --torque-limit 50 N·m")])
    assert kinds[0] == (long.replace("20000", "#").replace("60", "#").format("#")
                        .replace("[1.0, 2.0]", "[...]"), 2)
    assert kinds[0][0].endswith("raise the budget or shorten the run")  # not cut
    assert kinds[1] == ("soft: peak torque # N·m > --torque-limit # N·m", 1)


def test_the_progress_bar_ends_on_the_final_counts(tmp_path, capfd, monkeypatch):
    monkeypatch.setenv("TQDM_MININTERVAL", "0")  # tqdm draws at every update
    tune(["nominal"], PARAMS, out=tmp_path / "t", trials=2, duration=1.0, workers=1,
         torque_limit=1e-9)  # every trial infeasible: the count must reach 2 on the last line
    err = capfd.readouterr().err
    bars = [line for line in err.replace("\r", "\n").splitlines()
            if line.startswith("tune: ") and ("trial/s" in line or "s/trial" in line)]
    full = [line for line in bars if "2/2" in line]  # every line drawn at 100 %
    assert full and all(re.search(r"infeasible 2\b", line) for line in full), bars


def test_a_stopped_and_resumed_tune_asks_the_points_of_an_unstopped_one(tmp_path, monkeypatch):
    """Batches are seeded by their position and asked after the batch two back is told
    (flexarm.tuning.runner): a stop in the middle and a resume change no point."""
    from flexarm.tuning import runner

    options = dict(duration=3.0, workers=1, seed=5, batch=3, progress=False)
    whole = tune(["nominal"], PARAMS, out=tmp_path / "whole", trials=9, **options)
    wait = runner._Batch.wait
    calls = []

    def stop_at_the_second(self, connection, received):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return wait(self, connection, received)

    monkeypatch.setattr(runner._Batch, "wait", stop_at_the_second)
    with pytest.raises(KeyboardInterrupt):
        tune(["nominal"], PARAMS, out=tmp_path / "stopped", trials=9, **options)
    monkeypatch.setattr(runner._Batch, "wait", wait)
    stopped = load_study(tmp_path / "stopped")
    assert len(finished_trials(stopped)) == 3  # the first batch; the second was in flight
    resumed = tune(["nominal"], PARAMS, out=tmp_path / "stopped", trials=9, **options)

    def points(study):
        return [(tuple(sorted(t.params.items())), t.value) for t in finished_trials(study)]

    assert points(resumed.study) == points(whole.study)
    assert resumed.best_params == whole.best_params


def test_a_trial_that_breaks_a_constraint_teaches_the_sampler_but_never_wins(tmp_path):
    """Told complete with its value and its violation (Optuna's constrained TPE ranks it
    behind every feasible trial), listed infeasible, never the best."""
    result = tune(["nominal"], PARAMS, out=tmp_path / "c", trials=2, duration=16.0,
                  workers=1, min_coverage=0.98, progress=False)  # 16 s of a 60 s lap
    trials = result.study.get_trials()
    assert [t.state.name for t in trials] == ["COMPLETE", "COMPLETE"]
    for t in trials:
        assert t.constraints["coverage"] > 0.98 - 16.0 / 60.0 - 0.05
        assert trial_status(t) == "infeasible" and "path coverage" in \
            t.user_attrs["infeasible_reason"]
    assert result.best_params is None and result.best_value is None


def test_a_folder_of_an_older_flexarms_store_is_refused(tmp_path):
    """A study.sqlite folder (before the journal store) is never started over silently."""
    (tmp_path / "study.sqlite").write_bytes(b"")
    for create in (False, True):
        with pytest.raises(ExportError, match="study.sqlite is the store of an older flexarm"):
            load_study(tmp_path, create=create)
    assert not (tmp_path / "study.journal").exists()


def test_parameter_importance_is_over_the_feasible_trials_only():
    """Infeasible trials are complete with their value (for the sampler); the importance
    must not count them: here only x matters among the feasible ones, only y among the
    infeasible."""
    import numpy as np
    import optuna

    from flexarm.tuning.report import importances

    space = {"x": optuna.distributions.FloatDistribution(0, 1),
             "y": optuna.distributions.FloatDistribution(0, 1)}
    study = optuna.create_study(direction="minimize")
    rng = np.random.default_rng(0)
    for k in range(40):
        x, y = rng.random(2)
        infeasible = k % 2 == 1
        study.add_trial(optuna.trial.create_trial(
            params={"x": x, "y": y}, distributions=space,
            value=-100 * y if infeasible else x,
            user_attrs={"infeasible_reason": "coverage"} if infeasible else {}))
    found = importances(study)
    assert isinstance(found, dict) and found["x"] > 0.9 > found["y"]
