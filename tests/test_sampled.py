"""The sampled-data loop ([control], [sensors]) and the stepping runtime.

Closed forms for the hold, the delay, the encoders and the velocity estimate; the
continuous law as the limit of a fast rate for every shipped law; the runtime's torques
as the simulation's, bit for bit; and the bad inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from flexarm import simulate
from flexarm.cli import main
from flexarm.controllers import CONTROLLERS
from flexarm.controllers.base import InstantController
from flexarm.errors import ScenarioError, SimulationSettingsError
from flexarm.runtime import ControllerRuntime
from flexarm.sampling import Control, Sensors, quantise
from flexarm.scenario import Scenario, load_scenario

SHIPPED = ("fuzzy", "composite", "msac", "pd", "spong", "passive")


@dataclass(frozen=True)
class Clock(InstantController):
    """A known torque τ(t) = a (sin ωt, cos ωt), logging what it measured (q, q̇, q_m)."""

    name: ClassVar[str] = "clock"

    def log_names(self, plant):
        n = plant.n
        return tuple(f"{what}{j + 1}" for what in ("q", "dq", "qm") for j in range(n))

    def instant(self, obs, z):
        tau = 0.5 * np.array([math.sin(7.0 * obs.t), math.cos(7.0 * obs.t)])
        return tau, (), np.concatenate([obs.q, obs.dq, obs.qm])


def _nominal(duration, **sections):
    base = load_scenario("nominal")
    data = {**base.data, "simulation": {"duration": duration}, **sections}
    return Scenario(data, base.source)


def _plant():
    return load_scenario("nominal").build_plant()


def test_the_delay_shifts_the_held_torque_by_exactly_its_value():
    rate, delay = 1000.0, 2.5e-3  # not a whole number of periods
    result = simulate(_plant(), Clock(), duration=0.05, sample_rate=8000.0,
                      control=Control(rate=rate, delay=delay))
    T = 1 / rate
    # the torque of the sample t_k = k T arrives at t_k + d and is held for one period
    t_k = np.floor((result.t - delay) / T + 1e-9) * T
    expected = np.where((result.t >= delay - 1e-12)[:, None],
                        0.5 * np.stack([np.sin(7.0 * t_k), np.cos(7.0 * t_k)], axis=1), 0.0)
    # away from the switching instants (a sample within 1e-9 s of one may sit either side)
    phase = (result.t - delay) / T - np.floor((result.t - delay) / T)
    clear = (phase > 1e-6) & (phase < 1 - 1e-6)
    assert clear.sum() > 300
    np.testing.assert_array_equal(result.tau[clear], expected[clear])
    assert np.all(result.tau[result.t < delay - 1e-9] == 0.0)  # nothing arrived yet


def test_a_zero_delay_applies_each_sample_at_once_and_holds_it():
    result = simulate(_plant(), Clock(), duration=0.02, sample_rate=1000.0,
                      control=Control(rate=250.0))
    # the last sample is the run's end, where no step is taken: it holds the one before
    t_k = np.floor(result.t[:-1] * 250.0 + 1e-9) * (1 / 250.0)
    np.testing.assert_array_equal(result.tau[:-1], 0.5 * np.stack([np.sin(7.0 * t_k),
                                                                  np.cos(7.0 * t_k)], axis=1))
    np.testing.assert_array_equal(result.tau[-1], result.tau[-2])


def test_a_torque_arriving_at_the_end_is_not_taken_and_the_record_holds_the_last():
    """An arrival within 16 ulps of the end (merged into the last cut) acts on nothing: the
    last sample keeps the torque held before it, as the integrated state does."""
    control = Control(rate=1000.0, delay=0.001999999999999995)  # the 9th arrives at the end
    result = simulate(_plant(), Clock(), duration=0.01, sample_rate=1000.0, control=control)
    assert np.all(result.tau[-1] == result.tau[-2]) and np.any(result.tau[-1] != 0)
    later = simulate(_plant(), Clock(), duration=0.01, sample_rate=1000.0,
                     control=Control(rate=1000.0, delay=1.9e-3))  # 0.1 ms before the end
    assert np.all(later.tau[-1] != later.tau[-2])


def test_the_encoders_read_whole_counts_below_the_angle():
    steps = Sensors(link_counts=4096.0, motor_counts=(1000.0, 2000.0)).encoders(2)
    x = np.array([0.3, -0.3, 1.0, 2.0, 0.7, -0.7, 5.0, 6.0])
    got = quantise(x, steps)
    delta = np.array([2 * np.pi / 4096] * 2 + [0, 0] + [2 * np.pi / 1000, 2 * np.pi / 2000]
                     + [0, 0])
    for i in range(8):
        if delta[i] == 0:
            assert got[i] == x[i]  # velocities and exact channels pass
        else:
            assert got[i] == delta[i] * math.floor(x[i] / delta[i])
            assert -delta[i] < got[i] - x[i] <= 0
    assert quantise(x, Sensors().encoders(2)) is x


def test_the_loop_reads_the_encoders_at_the_samples():
    rate, counts = 500.0, 1024.0
    result = simulate(_plant(), Clock(), duration=0.1, sample_rate=rate,
                      control=Control(rate=rate),
                      sensors=Sensors(link_counts=counts, motor_counts=2 * counts))
    assert np.array_equal(result.t, np.arange(result.t.size) * (1 / rate))  # samples on the cuts
    d_link, d_motor = 2 * np.pi / counts, np.pi / counts
    seen_q = np.stack([result.logs["q1"], result.logs["q2"]], axis=1)
    seen_qm = np.stack([result.logs["qm1"], result.logs["qm2"]], axis=1)
    np.testing.assert_array_equal(seen_q, d_link * np.floor(result.q / d_link))
    np.testing.assert_array_equal(seen_qm, d_motor * np.floor(result.qm / d_motor))
    assert np.abs(seen_q - result.q).max() > d_link / 10  # the quantisation is visible


def test_the_filtered_velocity_of_a_ramp_is_its_closed_form():
    rate, cutoff, slope = 1000.0, 50.0, 0.3
    runtime = ControllerRuntime(_plant(), Clock(), control=Control(rate=rate),
                                sensors=Sensors(velocity="filtered", velocity_cutoff=cutoff))
    q0 = np.array([-0.9, 0.3])
    runtime.reset(q0, q0)
    a = math.exp(-2 * math.pi * cutoff / rate)
    for k in range(40):
        t = k / rate
        q = q0 + slope * t
        runtime.step(t, np.concatenate([q, [np.nan, np.nan], q, [np.nan, np.nan]]))
        expected = slope * (1 - a**k)
        np.testing.assert_allclose(runtime.logs[2:4], expected, rtol=1e-9, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("kind", SHIPPED)
def test_a_fast_rate_converges_to_the_continuous_law_at_first_order(kind):
    """At 100 kHz every law's metrics are the continuous run's; the gap halves with T.

    Forward Euler of the controller's states and the hold are first order: the deviation
    from the continuous run is C T, so 50 kHz deviates twice as much as 100 kHz (within
    30 %). Both at rtol 1e-10, so that the integrators' error (at the default rtol, 1e-7
    rad: PD's LSODA) is far below that gap. The metrics agree to 1e-3 relative, or to
    v T = 0.2 m/s x 10 µs = 2e-6 m absolute (the reference held up to one period behind
    a path moving at up to 0.2 m/s; measured: 1.4e-6 m on the model error).
    """
    scenario = _nominal(0.05).with_controller(kind).with_values("simulation", rtol=1e-10,
                                                                atol=1e-12)
    continuous, metrics = scenario.run()
    gaps = {}
    for rate in (50_000.0, 100_000.0):
        sampled, sampled_metrics = Scenario({**scenario.data, "control": {"rate": rate}},
                                            scenario.source).run()
        gaps[rate] = np.abs(sampled.q - continuous.q).max()
    if kind == "passive":  # no torque: nothing for a hold to change, bit for bit
        assert gaps[50_000.0] == gaps[100_000.0] == 0.0
    else:
        assert 1.4 < gaps[50_000.0] / gaps[100_000.0] < 2.6, gaps
    for key, value in metrics.to_dict().items():
        other = sampled_metrics.to_dict()[key]
        if isinstance(value, float) and math.isfinite(value) and key.endswith("_m"):
            assert other == pytest.approx(value, rel=1e-3, abs=2e-6), key
        elif isinstance(value, float) and math.isfinite(value) and key != "wall_time_s":
            assert other == pytest.approx(value, rel=1e-3, abs=1e-9), key


def test_the_error_grows_as_the_rate_falls():
    scenario = _nominal(0.5)
    continuous, _ = scenario.run()
    gaps = []
    for rate in (4000.0, 1000.0, 250.0):
        sampled, _ = Scenario({**scenario.data, "control": {"rate": rate}},
                              scenario.source).run()
        gaps.append(np.abs(sampled.y[:, :2] - continuous.y[:, :2]).max())
    assert gaps[0] < gaps[1] < gaps[2], gaps
    assert gaps[2] / gaps[0] > 8  # first order: 16 x the period, ~16 x the gap


def test_the_runtime_gives_the_simulations_torques_bit_for_bit():
    """Replayed on the simulation's own states at the samples, the runtime's torques."""
    rate = 1000.0
    scenario = _nominal(0.2, control={"rate": rate}, simulation={"duration": 0.2,
                                                                  "sample_rate": rate},
                        sensors={"link_counts": 8192.0, "motor_counts": 4096.0,
                                 "velocity": "filtered", "velocity_cutoff": 120.0})
    result, _ = scenario.run()
    assert np.array_equal(result.t, np.arange(result.t.size) * (1 / rate))
    steps = Sensors(link_counts=8192.0, motor_counts=4096.0).encoders(2)
    runtime = ControllerRuntime.from_scenario(scenario)
    x = np.hstack([result.q, result.dq, result.qm, result.dqm])
    seen = quantise(x[0], steps)
    runtime.reset(seen[:2], seen[4:6], seen[2:4], seen[6:])
    torques = np.array([runtime.step(t, quantise(xk, steps))
                        for t, xk in zip(result.t[:-1], x[:-1], strict=True)])
    assert np.array_equal(torques, result.tau[:-1])


@pytest.mark.parametrize("delay", [4e-4, 1e-3])
def test_a_sample_inside_a_piece_reads_the_runs_own_state_there(delay):
    """With a delay the samples are not cuts: the controller reads the step's dense output,
    the state the run reports at t_k, bit for bit; only the arrivals restart the steps.
    A delay of one period puts each arrival within ulps of the next sample, either side:
    the sample is still read at its own time."""
    from flexarm.simulate import prepare

    rate = 1000.0
    scenario = _nominal(0.2, control={"rate": rate, "delay": delay},
                        simulation={"duration": 0.2, "sample_rate": rate})
    prepared = prepare(scenario.to_run())
    cuts, events = np.asarray(prepared.problem.cuts), prepared.problem.events
    np.testing.assert_allclose(cuts[1:-1], np.arange(cuts.size - 2) / rate + delay, rtol=1e-12)
    samples = prepared.sampler.times[1:]
    taken_at_cuts = samples[~np.isin(samples, events)]  # a few ulps after an arrival
    assert np.all(np.abs(taken_at_cuts[:, None] - cuts).min(axis=1) < 1e-17)
    assert events.size == 199 if delay == 4e-4 else 0 < events.size < 199  # 16 just before
    result, _ = scenario.run()
    # each piece between arrivals: f at its cut (the step size carried across) and a step
    # of six, a second step in a few (1 426 for 201 pieces at 0.4 ms; the first piece
    # probes its initial step, one evaluation more); a cut at every sample would double it
    pieces = cuts.size - 1
    assert pieces <= 202 and 7 * pieces < result.rhs_evaluations < 1.05 * 7 * pieces
    runtime = ControllerRuntime.from_scenario(scenario)
    x = np.hstack([result.q, result.dq, result.qm, result.dqm])
    runtime.reset(x[0, :2], x[0, 4:6], x[0, 2:4], x[0, 6:])
    torques = np.array([runtime.step(t, xk) for t, xk in zip(result.t[:-1], x[:-1],
                                                               strict=True)])
    # τ_k is held from its arrival a_k = t_k + d to the next (on or within ulps of a
    # sample with a delay of one period)
    arrivals = prepared.sampler.arrivals
    holder = np.searchsorted(arrivals, result.t[:-1], side="right") - 1
    held = holder >= 0
    assert held.sum() >= 198
    assert np.array_equal(torques[holder[held]], result.tau[:-1][held])


def test_a_sampled_run_under_another_method_takes_the_same_samples():
    """scipy's DOP853 piece by piece reads the samples inside the pieces from its dense
    output too: the same path as RK45's to the tolerances."""
    control = {"rate": 1000.0, "delay": 4e-4}
    rk45, _ = _nominal(0.2, control=control).run()
    dop853, _ = _nominal(0.2, control=control,
                         simulation={"duration": 0.2, "method": "DOP853"}).run()
    assert dop853.method == "DOP853"
    np.testing.assert_allclose(dop853.q, rk45.q, rtol=0, atol=1e-8)
    np.testing.assert_allclose(dop853.tau, rk45.tau, rtol=0, atol=1e-4)
    assert np.abs(rk45.tau[-1]).max() > 1.0  # the commands of the last samples arrived


@pytest.mark.parametrize("kind", SHIPPED)
def test_a_sampled_run_is_the_same_alone_and_in_a_batch(kind):
    from flexarm.batch import Run, simulate_many

    scenario = _nominal(0.1, control={"rate": 2000.0, "delay": 7e-4}).with_controller(kind)
    alone, _ = scenario.run()
    runs = []
    for k in (500.0, 420.0, 610.0):
        s = Scenario({**scenario.data, "joints": {**scenario.section("joints"), "stiffness": k}},
                     scenario.source)
        runs.append(Run(s.build_plant(), s.build_controller(), s.build_trajectory(),
                        s.simulation_settings(), reference=s.build_reference(),
                        **s.perturbations(), **s.sampling()))
    outcomes = simulate_many(runs, progress=False)
    batched = outcomes[0].result
    assert batched is not None and outcomes[0].batched
    for name in ("q", "dq", "qm", "dqm", "tau", "z", "y_ref"):
        assert np.array_equal(getattr(alone, name), getattr(batched, name)), name


def test_a_sampled_scenario_runs_with_flexarm_simulate_a_sweep_and_a_tune(tmp_path):
    path = tmp_path / "rate.toml"
    path.write_text('[control]\nrate = 1000\ndelay = 1e-3\n[simulation]\nduration = 0.3\n')
    assert main(["simulate", "--scenario", str(path), "--out", str(tmp_path / "run")]) == 0
    import json

    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["integration_reason"] == "sampled"
    assert main(["sweep", "--scenario", str(path), "--vary", "control.rate=500:2000:2",
                 "--out", str(tmp_path / "sweep"), "--workers", "1"]) == 0
    assert main(["tune", "--scenario", str(path), "--param", "control.delay=0:0.002",
                 "--trials", "2", "--out", str(tmp_path / "tune"), "--workers", "1"]) == 0
    assert (tmp_path / "tune" / "best" / "rate.toml").exists()


BAD = [
    ("[control]\nrate = 0\n", "control.rate must be > 0 Hz"),
    ("[control]\nrate = -5\n", "control.rate must be > 0 Hz"),
    ("[control]\ndelay = -1e-3\n", "control.delay must be >= 0 s"),
    ("[control]\ndelay = 0.5\n[simulation]\nduration = 0.2\n",
     r"control.delay must be shorter than the run \(0.2 s\), got 0.5 s"),
    ("[control]\n[sensors]\nlink_counts = 0\n", "sensors.link_counts must be > 0"),
    ("[control]\n[sensors]\nmotor_counts = [100, -1]\n", r"sensors.motor_counts \(joint 2\) "
                                                          "must be > 0"),
    ('[control]\nrate = 1000\n[sensors]\nvelocity = "filtered"\nvelocity_cutoff = 600\n',
     r"sensors.velocity_cutoff must be below the Nyquist frequency control.rate / 2 = 500 Hz"),
    ('[control]\n[sensors]\nvelocity = "guess"\n', "sensors.velocity must be one of ideal, "
                                                   "filtered"),
    ("[sensors]\nlink_counts = 100\n", r"\[sensors\] needs \[control\]"),
    ("[control]\n[sensors]\nlink_counts = 0.5\n", "sensors.link_counts must be >= 1 count"),
    ("[control]\n[sensors]\nvelocity_cutoff = 50\n",
     'sensors.velocity_cutoff is the filtered velocity\'s: give velocity = "filtered"'),
    ("[control]\nrate = 1e9\n", r"control.rate 1e\+09 Hz over 0.2 s is 2e\+08 samples of the "
                                 r"controller; at most 1e\+07"),
]


@pytest.mark.parametrize(("text", "message"), BAD)
def test_bad_control_and_sensor_keys_are_one_error_line(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "o"
    code = main(["simulate", "--scenario", str(path), "--duration", "0.2", "--out", str(out)]
                if "duration" not in text else
                ["simulate", "--scenario", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1, err
    assert __import__("re").search(message, err), err
    assert not out.exists()


def test_the_api_refuses_sensors_without_a_rate_and_a_late_delay():
    with pytest.raises(SimulationSettingsError, match=r"\[sensors\] needs \[control\]"):
        simulate(_plant(), Clock(), duration=0.1, sensors=Sensors())
    with pytest.raises(SimulationSettingsError, match="control.delay must be shorter"):
        simulate(_plant(), Clock(), duration=0.1, control=Control(delay=0.1))
    with pytest.raises(ScenarioError, match="velocity_cutoff must be below"):
        ControllerRuntime(_plant(), Clock(), control=Control(rate=100.0),
                          sensors=Sensors(velocity="filtered", velocity_cutoff=50.0))


def test_every_shipped_law_steps_in_the_runtime():
    for kind in SHIPPED:
        assert kind in CONTROLLERS.names()
        runtime = ControllerRuntime.from_scenario(load_scenario("nominal").with_controller(kind))
        with pytest.raises(Exception, match="before reset"):
            runtime.step(0.0, np.zeros(8))
        runtime.reset(np.zeros(2), np.zeros(2))
        with pytest.raises(Exception, match=r"the measurement is \[q, dq, qm, dqm\], 8 numbers"):
            runtime.step(0.0, np.zeros(5))
        with pytest.raises(Exception, match=r"the measurement is \[q, dq, qm, dqm\], 8 numbers"):
            runtime.step(0.0, "abc")
        with pytest.raises(Exception, match="t must be a finite time"):
            runtime.step(float("nan"), np.zeros(8))
        with pytest.raises(Exception, match="the measurement at t = 0 s is not finite"):
            runtime.step(0.0, np.full(8, np.nan))
        q = np.array([-0.9272952180016122, 0.2837941092083278])
        runtime.reset(q, q)
        tau = runtime.step(0.0, np.concatenate([q, [0, 0], q, [0, 0]]))
        assert tau.shape == (2,) and np.all(np.isfinite(tau))
