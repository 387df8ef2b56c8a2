"""The constant-gain composite law (Eq. 11 with constant K_e) and the readings of the note."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm import CompositeController, FuzzyAdaptiveController, simulate, square
from flexarm.controllers import Observation
from flexarm.controllers.base import law_at
from flexarm.errors import ControllerError, ScenarioError
from flexarm.scenario import Scenario, load_scenario


def observation(arm, rng):
    q, dq = np.array([-0.9, 0.3]) + 0.1 * rng.standard_normal(2), rng.standard_normal(2)
    y_ref = np.concatenate([arm.forward_kinematics(q) + [0.05, -0.03], [0.2, -0.1]])
    return Observation(0.0, q, dq, q + 0.01, dq + 0.1, arm.terms(q, dq), y_ref,
                       np.zeros(4), y_ref[:2], y_ref[2:])


def test_the_fuzzy_law_is_eq_11_with_its_gains_of_the_moment(arm, nominal, rng):
    """One implementation of Eq. (11): the fuzzy torque equals the constant-gain law's
    with K_p, K_d set to the gains the fuzzy schedule gives at that error."""
    fuzzy = FuzzyAdaptiveController().bind(nominal, None)
    for _ in range(5):
        obs = observation(arm, rng)
        tau, _, logs = law_at(fuzzy, obs, np.zeros(0))
        kp, kd = logs[4:6], logs[6:8]
        constant = CompositeController(kp=tuple(kp), kd=tuple(kd)).bind(nominal, None)
        np.testing.assert_allclose(law_at(constant, obs, np.zeros(0))[0], tau, rtol=0, atol=1e-12)
        e = obs.error
        by_hand = obs.arm.J.T @ (kp * e[:2] + kd * e[2:]) + 35.0 * (obs.dq - obs.dqm)
        np.testing.assert_allclose(tau, by_hand, rtol=0, atol=1e-12)


def test_composite_runs_from_a_scenario_file_and_logs_its_gains(tmp_path):
    path = tmp_path / "composite.toml"
    path.write_text('[controller]\nkind = "composite"\nkp = 2.0\nkd = 45.0\n'
                    "[simulation]\nduration = 20.0\n", encoding="utf-8")
    from flexarm.scenario import load_scenario as load

    result, metrics = load(path).run()
    assert np.all(result.logs["Kp1"] == 2.0) and np.all(result.logs["Kd2"] == 45.0)
    assert (metrics.gain_extremes["Kp_min"], metrics.gain_extremes["Kd_max"]) == (2.0, 45.0)
    assert metrics.overshoot_m is not None and metrics.path_coverage > 0.2


def test_composite_gains_are_checked():
    with pytest.raises(ControllerError, match=r"composite.kd must be >= 0 N·s/m, got -1"):
        CompositeController(kd=-1.0)
    with pytest.raises(ScenarioError, match=r"controller.kp must be a number or one per task"):
        Scenario({"controller": {"kind": "composite", "kp": "stiff"}})


def test_the_set_readings_give_the_lambdas_at_zero_error_the_mission_quotes():
    """σ = 1/12 everywhere (with plain-sum areas, the laboratory code's rule) gives λ(0) near
    0.054 and 0.024 (MISSION's "The note, made precise"), our calibration 0.0519 / 0.0210."""
    zero = np.zeros(1)
    lam = {(sets, rule): FuzzyAdaptiveController(sets=sets, area_rule=rule).schedule.lambdas(
        zero, zero) for sets in ("calibrated", "sigma12") for rule in ("trapezoid", "sum")}
    assert float(lam["calibrated", "trapezoid"][0][0]) == pytest.approx(0.0519, abs=5e-5)
    assert float(lam["calibrated", "trapezoid"][1][0]) == pytest.approx(0.0210, abs=5e-5)
    assert float(lam["sigma12", "sum"][0][0]) == pytest.approx(0.054, abs=5e-4)
    assert float(lam["sigma12", "sum"][1][0]) == pytest.approx(0.024, abs=5e-4)
    with pytest.raises(ControllerError, match="not both"):
        FuzzyAdaptiveController(schedule=FuzzyAdaptiveController(sets="sigma12").schedule,
                                area_rule="sum")


def test_the_elbow_branch_of_the_start_is_a_setting(nominal):
    sq = square(duration=60.0)
    pos = simulate(nominal, FuzzyAdaptiveController(), sq, duration=0.5)
    neg = simulate(nominal, FuzzyAdaptiveController(), sq, duration=0.5, elbow="negative")
    assert pos.q[0, 1] > 0 > neg.q[0, 1]
    np.testing.assert_allclose(nominal.arm.forward_kinematics(neg.q[0]), [6.3, -6.3],
                               atol=1e-9)
    scenario = Scenario({"reference": {"form": "tracking"}, "simulation": {"elbow": "negative"}})
    assert scenario.simulation_settings().elbow == "negative"
    with pytest.raises(ScenarioError, match=r"simulation.elbow must be one of positive, negative"):
        Scenario({"simulation": {"elbow": "up"}})
    assert load_scenario("nominal").build_reference().form == "standard"
