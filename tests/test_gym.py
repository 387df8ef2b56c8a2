"""The Gymnasium environment: Gymnasium's checker, a random policy, and the note's law.

With a zero residual an episode is the scenario's sampled run (``flexarm simulate``)
bit for bit, with a delay, encoders, a filtered velocity and noise.
"""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import flexarm.gym  # noqa: E402,F401 - registers flexarm/ElasticArm-v0
from flexarm.errors import ControllerError, ScenarioError  # noqa: E402
from flexarm.gym import ENV_ID, ElasticArmEnv  # noqa: E402
from flexarm.scenario import Scenario, load_scenario  # noqa: E402
from flexarm.simulate import prepare  # noqa: E402


def _scenario(duration, **sections):
    base = load_scenario("nominal")
    return Scenario({**base.data, "simulation": {"duration": duration, "sample_rate": 1000.0},
                     "control": {"rate": 1000.0}, **sections}, base.source)


def test_gymnasiums_checker_passes():
    check_env(gymnasium.make(ENV_ID, scenario=_scenario(0.05)).unwrapped, skip_render_check=True)


def test_a_random_policy_runs_an_episode_to_its_end_or_its_failure():
    env = gymnasium.make(ENV_ID, scenario=_scenario(0.1), action="torque", initial_spread=0.05)
    env.action_space.seed(3)
    observation, info = env.reset(seed=3)
    assert env.observation_space.contains(observation) and info["t"] == 0.0
    steps, total, done = 0, 0.0, False
    while not done:
        observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += reward
        steps += 1
        done = terminated or truncated
    assert reward <= 0.0 and np.isfinite(total)
    assert truncated and steps == 100 and info["t"] == pytest.approx(0.1)


def test_a_zero_residual_is_the_scenarios_sampled_run_bit_for_bit():
    scenario = _scenario(0.3, control={"rate": 1000.0, "delay": 4e-4},
                         sensors={"link_counts": 16384.0, "motor_counts": 8192.0,
                                  "velocity": "filtered", "velocity_cutoff": 150.0},
                         noise={"position_rms": 1e-4, "velocity_rms": 1e-3, "seed": 7.0})
    env = ElasticArmEnv(scenario)
    observation, _ = env.reset(seed=7)
    assert observation.shape == (2 * 2 + 2 * 2,)  # positions only: the velocity is estimated
    states, torques = _zero_residual_episode(env)
    result, _ = scenario.run()
    x = np.hstack([result.q, result.dq, result.qm, result.dqm])
    assert np.array_equal(np.array(states), x[1:])
    # the command of step k reaches the motors 0.4 ms later: the run's torque at t_k + 1 ms
    assert np.array_equal(np.array(torques)[:-1], result.tau[1:-1])


@pytest.mark.parametrize("delay", [1e-3, 2.5e-3])
def test_a_zero_residual_is_the_run_with_a_delay_of_one_period_or_more(delay):
    """One period: each arrival within ulps of the next sample; 2.5 periods: the first
    piece holds two samples, and commands wait behind each other."""
    scenario = _scenario(0.03, control={"rate": 1000.0, "delay": delay})
    env = ElasticArmEnv(scenario)
    env.reset()
    states, torques = _zero_residual_episode(env)
    result, _ = scenario.run()
    assert np.array_equal(np.array(states), np.hstack([result.q, result.dq, result.qm,
                                                       result.dqm])[1:])
    # step k's command τ_k is held from its arrival t_k + d to the next
    arrivals = prepare(scenario.to_run()).sampler.arrivals
    holder = np.searchsorted(arrivals, result.t[:-1], side="right") - 1
    held = holder >= 0
    assert held.sum() >= 30 - 3
    assert np.array_equal(np.array(torques)[holder[held]], result.tau[:-1][held])


def _zero_residual_episode(env):
    """The plant's states at the observations and the torques of an episode to its end."""
    states, torques, done = [], [], False
    while not done:
        _, _, terminated, truncated, info = env.step(np.zeros(2))
        assert not terminated, info
        done = truncated
        states.append(env._x.copy())
        torques.append(info["tau"])
    return states, torques


def test_seeded_resets_repeat_and_differ():
    env = ElasticArmEnv(_scenario(0.05, noise={"position_rms": 1e-3}), initial_spread=0.1)
    first, _ = env.reset(seed=1)
    again, _ = env.reset(seed=1)
    other, _ = env.reset(seed=2)
    assert np.array_equal(first, again) and not np.array_equal(first, other)


def test_bad_environment_arguments():
    with pytest.raises(ScenarioError, match="action must be one of residual, torque"):
        ElasticArmEnv(_scenario(0.05), action="voltage")
    with pytest.raises(ScenarioError, match="effort_weight must be a finite number >= 0"):
        ElasticArmEnv(_scenario(0.05), effort_weight=-1.0)
    with pytest.raises(ScenarioError, match="torque_bound must be > 0"):
        ElasticArmEnv(_scenario(0.05), torque_bound=0.0)
    env = ElasticArmEnv(_scenario(0.05))
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2))
    env.reset(seed=0)
    for bad in (np.zeros(3), np.array([np.nan, 0.0])):
        with pytest.raises(ControllerError, match=r"the action is 2 finite numbers \(clipped"):
            env.step(bad)
    with pytest.raises(ScenarioError, match="integrates with RK45 between samples"):
        ElasticArmEnv(Scenario({**_scenario(0.05).data, "simulation": {"method": "LSODA"}}))
