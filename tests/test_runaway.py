"""simulation.runaway_torque: a run whose commanded torque passes it stops as a divergence
does, alone in a batch, continuous or sampled; below it nothing changes, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm import FuzzyAdaptiveController, PDController, simulate, square
from flexarm.batch import Run, simulate_many
from flexarm.errors import ScenarioError, SimulationError, SimulationSettingsError
from flexarm.sampling import Control
from flexarm.scenario import Scenario, load_scenario
from flexarm.settings import SimulationSettings

DURATION = 2.0


@pytest.fixture(scope="module")
def free(nominal):
    return simulate(nominal, FuzzyAdaptiveController(), square(), duration=DURATION)


def test_a_run_below_its_bound_is_unchanged_and_one_that_passes_it_stops(nominal, free):
    peak = float(np.abs(free.tau).max())  # at the output samples
    assert 5.0 < peak < 1000.0
    above = simulate(nominal, FuzzyAdaptiveController(), square(), duration=DURATION,
                     runaway_torque=10 * peak)
    np.testing.assert_array_equal(above.q, free.q)
    assert above.rhs_evaluations == free.rhs_evaluations
    with pytest.raises(SimulationError) as info:
        simulate(nominal, FuzzyAdaptiveController(), square(), duration=DURATION,
                 runaway_torque=peak / 2)
    message = str(info.value)
    assert message.startswith("the run ran away (a commanded torque of ")
    assert f"simulation.runaway_torque = {peak / 2:g} N·m" in message and "q = [" in message
    # it stops at the first evaluation beyond the bound: before the first output sample
    # where the recorded torque is beyond it
    t_stop = float(message.split(" at t = ")[1].split(" s")[0])
    t_first = float(free.t[np.argmax(np.abs(free.tau).max(axis=1) > peak / 2)])
    assert t_stop <= t_first + 1e-2


def test_the_batch_stops_only_the_run_that_ran_away(nominal, free):
    def run(bound):
        return Run(nominal, FuzzyAdaptiveController(), square(),
                   SimulationSettings(duration=DURATION, runaway_torque=bound))

    peak = float(np.abs(free.tau).max())
    kept, away, unbounded = simulate_many([run(10 * peak), run(peak / 2), run(None)],
                                          progress=False)
    assert not away.ok and "ran away" in str(away.error)
    for outcome in (kept, unbounded):
        assert outcome.ok and outcome.batched
        np.testing.assert_array_equal(outcome.result.q, free.q)
        assert outcome.result.rhs_evaluations == free.rhs_evaluations


def test_a_sampled_run_is_checked_on_its_held_torque(nominal):
    control = Control(rate=500.0, delay=1e-3)
    free = simulate(nominal, PDController(), square(), duration=0.5, control=control)
    peak = float(np.abs(free.tau).max())
    with pytest.raises(SimulationError, match="ran away"):
        simulate(nominal, PDController(), square(), duration=0.5, control=control,
                 runaway_torque=peak / 2)


@pytest.mark.parametrize("value", [0, -5.0, float("inf"), float("nan"), "100"])
def test_a_bad_bound_is_a_settings_error(value):
    with pytest.raises(SimulationSettingsError, match="runaway_torque must be > 0 N·m"):
        SimulationSettings(runaway_torque=value)


def test_the_scenario_key_reaches_the_run_and_is_checked():
    data = {k: dict(v) if isinstance(v, dict) else v
            for k, v in load_scenario("nominal").data.items()}
    data["simulation"] = {"duration": 0.5, "runaway_torque": 1.0}
    with pytest.raises(SimulationError, match="runaway_torque = 1 N·m"):
        Scenario(data).run()
    data["simulation"] = {"runaway_torque": -1.0}
    with pytest.raises(ScenarioError, match="runaway_torque"):
        Scenario(data).to_run()
    data["simulation"] = {"duration": 0.5, "runaway_torque": 1e4, "engine": "mujoco"}
    data["control"] = {"rate": 500.0}
    with pytest.raises(SimulationSettingsError, match="check of flexarm's engine"):
        Scenario(data).run()
