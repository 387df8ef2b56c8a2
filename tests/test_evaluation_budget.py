"""simulation.max_evaluations: a run's budget of right-hand-side evaluations, honoured by
simulate(), per run by the batch integrator, and recorded by the sweep's worker (a failed
run) and the tune (an infeasible trial, with the budget as its reason)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexarm import FuzzyAdaptiveController, InstantController, PassiveController, simulate, square
from flexarm.batch import Run, simulate_many
from flexarm.errors import (
    EvaluationBudgetError,
    ScenarioError,
    SimulationError,
    SimulationSettingsError,
)
from flexarm.scenario import Scenario, load_scenario
from flexarm.settings import SimulationSettings

#: 2 s of the note's nominal fuzzy run: a few hundred evaluations (measured), ~0.5 s.
DURATION = 2.0


class Relay(InstantController):
    """τ = −50 sign(q̇_m) (+5 N·m on joint 1): ~1.1e-7 s per evaluation (test_simulate.py)."""

    def instant(self, obs, z):
        return -50.0 * np.sign(obs.dqm) + np.array([5.0, 0.0]), (), ()


@pytest.fixture(scope="module")
def free(nominal):
    """The run without a budget, and how many evaluations it used."""
    return simulate(nominal, FuzzyAdaptiveController(), square(), duration=DURATION)


def test_a_run_within_its_budget_is_unchanged_and_one_more_is_refused(nominal, free):
    used = free.rhs_evaluations
    assert 100 < used < 10_000  # below the first step-size window: the budget alone decides
    exact = simulate(nominal, FuzzyAdaptiveController(), square(), duration=DURATION,
                     max_evaluations=used)
    assert exact.rhs_evaluations == used
    np.testing.assert_array_equal(exact.q, free.q)
    np.testing.assert_array_equal(exact.tau, free.tau)
    with pytest.raises(EvaluationBudgetError) as info:
        simulate(nominal, FuzzyAdaptiveController(), square(), duration=DURATION,
                 max_evaluations=used - 1)
    message = str(info.value)
    assert message.startswith(f"the run exceeded its budget of max_evaluations = {used - 1} "
                              "right-hand-side evaluations (simulation.max_evaluations) at t = ")
    assert "q = [" in message and "dqm = [" in message


def test_the_budget_and_the_step_size_windows_both_apply(nominal):
    """Past the first 10 000-evaluation window the budget still stops the run, and a
    budget beyond the window leaves the collapse test in charge."""
    with pytest.raises(EvaluationBudgetError, match="max_evaluations = 15000 "):
        simulate(nominal, Relay(), square(), duration=0.01, min_step=1e-8, max_evaluations=15_000)
    with pytest.raises(SimulationError, match="step size collapsed") as info:
        simulate(nominal, Relay(), square(), duration=0.5, max_evaluations=1_000_000)
    assert not isinstance(info.value, EvaluationBudgetError)


@pytest.mark.parametrize("value", [0, -5, 1.5, True, float("inf"), float("nan"), "100"])
def test_a_bad_budget_is_a_settings_error(nominal, value):
    with pytest.raises(SimulationSettingsError, match="max_evaluations must be an integer >= 1"):
        simulate(nominal, PassiveController(), square(), duration=0.1, max_evaluations=value)


def test_an_integral_float_is_a_budget(nominal, free):
    """TOML's 2e5 and a sweep's numbers are floats."""
    r = simulate(nominal, FuzzyAdaptiveController(), square(), duration=DURATION,
                 max_evaluations=float(free.rhs_evaluations))
    assert r.rhs_evaluations == free.rhs_evaluations


def test_the_batch_honours_each_runs_budget_alone(nominal, free):
    """Three runs in one batch: without a budget, with one it stays within, with one it
    exceeds. Only the last fails, with the message simulate() gives; the others are what
    they are alone in a batch, bit for bit."""
    def run(budget):
        return Run(nominal, FuzzyAdaptiveController(), square(),
                   SimulationSettings(duration=DURATION, max_evaluations=budget))

    alone = simulate_many([run(None)])[0]
    assert alone.ok and alone.batched
    used = alone.result.rhs_evaluations
    assert used == free.rhs_evaluations  # simulate() alone is a batch of one
    within, unbudgeted, over = simulate_many([run(used), run(None), run(used - 1)])
    for outcome in (within, unbudgeted):
        assert outcome.ok and outcome.batched
        np.testing.assert_array_equal(outcome.result.q, alone.result.q)
        assert outcome.result.rhs_evaluations == used
    assert not over.ok and isinstance(over.error, EvaluationBudgetError)
    assert str(over.error).startswith(f"the run exceeded its budget of max_evaluations = "
                                      f"{used - 1} right-hand-side evaluations")


def _budgeted(budget) -> Scenario:
    data = {k: dict(v) if isinstance(v, dict) else v
            for k, v in load_scenario("nominal").data.items()}
    data["name"] = f"budget-{budget}"
    data["simulation"] = {"duration": DURATION, "max_evaluations": budget}
    return Scenario(data)


def test_the_scenario_key_reaches_simulate_and_is_checked():
    assert _budgeted(50).simulation_settings().max_evaluations == 50
    assert load_scenario("nominal").simulation_settings().max_evaluations is None
    with pytest.raises(EvaluationBudgetError, match="max_evaluations = 50 "):
        _budgeted(50).run()
    with pytest.raises(ScenarioError, match=r"simulation.max_evaluations must be > 0"):
        _budgeted(-1)
    # refused when the scenario loads, naming the key, not when a run starts
    with pytest.raises(ScenarioError, match=r"simulation.max_evaluations must be a whole "
                                            r"number >= 1, got 1.5"):
        _budgeted(1.5)
    assert _budgeted(2e5).simulation_settings().max_evaluations == 2e5  # TOML's 2e5


def test_the_sweep_worker_records_a_run_over_budget_as_failed():
    """Both worker paths (one run, a chunk through the batch) fail the run over budget
    with the reason, and let the run within budget through."""
    pytest.importorskip("distributed")
    from flexarm.sweep.worker import execute_run, execute_runs

    over = {"id": "over", "scenario": _budgeted(50).data, "source": "builtin:nominal"}
    fine = {"id": "fine", "scenario": _budgeted(100_000).data, "source": "builtin:nominal"}
    single = execute_run(over)
    assert single["status"] == "failed" and single["metrics"] is None
    assert single["error"].startswith("EvaluationBudgetError: the run exceeded its budget of "
                                      "max_evaluations = 50 ")
    chunk = execute_runs([over, fine])
    assert chunk[0]["status"] == "failed"
    assert chunk[0]["error"].startswith("EvaluationBudgetError: the run exceeded its budget")
    assert chunk[1]["status"] == "done", chunk[1]["error"]
    assert json.loads(chunk[1]["metrics"])["rms_path_error_m"] > 0


def test_a_tune_trial_over_budget_is_infeasible_with_the_budget_as_reason():
    pytest.importorskip("optuna")
    pytest.importorskip("distributed")
    from flexarm.sweep.worker import execute_run
    from flexarm.tuning.spec import make_spec
    from flexarm.tuning.study import evaluate_trial

    spec = make_spec([_budgeted(50), _budgeted(100_000)],
                     {"controller.kv": (10.0, 100.0, "log")})
    outcomes = [execute_run({"id": str(i), "scenario": s.data, "source": "builtin:nominal"})
                for i, s in enumerate(spec.bases)]
    judged = evaluate_trial(spec, outcomes)
    assert judged["value"] is None
    assert judged["reason"].startswith(f"{spec.bases[0].name}: EvaluationBudgetError: the run "
                                       "exceeded its budget of max_evaluations = 50 ")


@pytest.mark.parametrize("budget, code, message", [
    (50, 1, "error: the run exceeded its budget of max_evaluations = 50 right-hand-side "
            "evaluations (simulation.max_evaluations) at t = "),
    (1.5, 2, "error: {path}: simulation.max_evaluations must be a whole number >= 1, "
             "got 1.5"),
])
def test_the_command_line_says_why_in_one_line(tmp_path, capsys, budget, code, message):
    """A run over budget is a runtime failure (exit 1), a bad budget bad input (exit 2)."""
    from flexarm.cli import main

    path = tmp_path / "budget.toml"
    path.write_text(f"[simulation]\nduration = 2.0\nmax_evaluations = {budget}\n")
    assert main(["simulate", "--scenario", str(path), "--out", str(tmp_path / "o")]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(message.format(path=path)), err
