"""Metrics on synthetic runs whose answers are known by construction."""

from __future__ import annotations

from types import MappingProxyType

import numpy as np
import pytest

from flexarm import SimulationResult, square
from flexarm.metrics import evaluate


def fake_result(t, position, logs=None):
    n = t.size
    zeros = np.zeros((n, 2))
    return SimulationResult(
        t=t,
        q=zeros,
        dq=zeros,
        qm=zeros,
        dqm=zeros,
        tau=np.ones((n, 2)) * [3.0, -4.0],
        y=np.hstack([position, zeros]),
        y_ref=np.zeros((n, 4)),
        p_d=position,
        v_d=zeros,
        z=np.zeros((n, 0)),
        logs=MappingProxyType(logs or {}),
        task_names=("x", "y"),
        controller="test",
        wall_time_s=0.5,
        rhs_evaluations=10,
    )


def test_exact_tracking_has_no_overshoot_and_no_error():
    sq = square()
    t = np.linspace(0, 60, 6001)
    metrics = evaluate(fake_result(t, sq.sample(t)[0]), sq)
    assert metrics.overshoot_per_corner_m == [0.0, 0.0, 0.0]
    assert metrics.corner_times_s == pytest.approx([15.0, 30.0, 45.0], abs=1e-12)
    assert metrics.rms_path_error_m == pytest.approx(0.0, abs=1e-12)
    assert metrics.settling_time_per_side_s == [0.0, 0.0, 0.0]
    assert metrics.max_abs_torque_Nm == 4.0


def test_overshoot_is_excursion_beyond_the_new_edge():
    sq = square()
    t = np.linspace(0, 60, 6001)
    p = sq.sample(t)[0]
    # after the corner at 15 s (6.3, 6.3) the arm should move along y = 6.3 towards -x;
    # push it 0.2 m beyond that edge (+y) with a decaying bump
    bump = 0.2 * np.exp(-((t - 16.0) ** 2)) * (t >= 15.0)
    p[:, 1] += bump
    # and 0.05 m beyond the left edge (-x) after the corner at 30 s
    p[:, 0] -= 0.05 * np.exp(-((t - 31.0) ** 2) * 4) * (t >= 30.0)
    metrics = evaluate(fake_result(t, p), sq)
    assert metrics.overshoot_per_corner_m[0] == pytest.approx(0.2, rel=1e-6)
    assert metrics.overshoot_per_corner_m[1] == pytest.approx(0.05, rel=1e-6)
    assert metrics.overshoot_per_corner_m[2] == 0.0
    assert metrics.overshoot_m == pytest.approx(0.2, rel=1e-6)
    assert metrics.max_path_error_m == pytest.approx(0.2, rel=1e-6)
    # the 0.2 m bump falls below 1 cm when exp(-(t-16)²) < 0.05: t = 16 + sqrt(ln 20)
    assert metrics.settling_time_per_side_s[0] == pytest.approx(1 + np.sqrt(np.log(20)), abs=0.011)


def test_gain_extremes_and_json():
    sq = square()
    t = np.linspace(0, 20, 201)
    logs = {
        "Kp1": np.linspace(5, 7, 201),
        "Kp2": np.full(201, 4.0),
        "Kd1": np.full(201, 6.0),
        "lambda1": np.zeros(201),
    }
    d = evaluate(fake_result(t, sq.sample(t)[0], logs), sq).to_dict()
    assert (d["Kp_min"], d["Kp_max"], d["Kd_min"], d["Kd_max"]) == (4.0, 7.0, 6.0, 6.0)
    for key in (
        "overshoot_m",
        "overshoot_per_corner_m",
        "rms_path_error_m",
        "max_path_error_m",
        "max_abs_torque_Nm",
        "wall_time_s",
        "rhs_evaluations",
    ):
        assert key in d
    assert d["corner_times_s"] == [15.0]
