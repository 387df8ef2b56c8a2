"""Metrics on synthetic runs whose answers are known by construction."""

from __future__ import annotations

from types import MappingProxyType

import numpy as np
import pytest

from flexarm import SimulationResult, square
from flexarm.metrics import evaluate


def fake_result(t, position, logs=None, desired=None, model=None):
    """A run whose end effector is at ``position``; the desired point and the reference
    model's position default to it (exact tracking)."""
    n = t.size
    zeros = np.zeros((n, 2))
    desired = position if desired is None else desired
    model = desired if model is None else model
    return SimulationResult(
        t=t,
        q=zeros,
        dq=zeros,
        qm=zeros,
        dqm=zeros,
        tau=np.ones((n, 2)) * [3.0, -4.0],
        y=np.hstack([position, zeros]),
        y_ref=np.hstack([model, zeros]),
        p_d=desired,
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
    assert metrics.rms_tracking_error_m == metrics.max_model_error_m == 0.0
    assert metrics.path_coverage == 1.0
    assert metrics.settle_band_m == pytest.approx(12.6e-3)  # 0.1 % of the 12.6 m side


def test_a_corner_ulps_before_the_end_is_not_reached():
    """The square's third corner is at 44.99999999999999 s: a 45 s run (or 15 s plus an
    ulp for the first corner at 15 s) ends on it, and its one sample there read an
    overshoot of 0 (with settling None); now such a corner is not reached, as at 45 s
    sharp, and one 0.01 s before the end still is."""
    sq = square()
    corner = sq.corner_times[3]
    assert 0 < 45.0 - corner <= np.spacing(45.0)
    for end, reached in ((45.0, 2), (np.nextafter(15.0, 16.0), 0), (45.01, 3)):
        t = np.linspace(0.0, end, round(end * 100) + 1)  # simulate's samples at 100 Hz
        metrics = evaluate(fake_result(t, sq.sample(t)[0]), sq)
        assert len(metrics.overshoot_per_corner_m) == reached, end


def test_an_arm_that_does_not_move_scores_no_path_error_but_no_tracking_either():
    """The geometric path error rewards sitting still; the time-synchronised errors and
    the coverage do not."""
    sq = square()
    t = np.linspace(0, 60, 6001)
    desired = sq.sample(t)[0]
    still = np.broadcast_to(desired[0], desired.shape).copy()
    metrics = evaluate(fake_result(t, still, desired=desired), sq)
    assert metrics.overshoot_m == 0.0 and metrics.rms_path_error_m == pytest.approx(0.0)
    # the desired point runs round the square: the RMS distance to a fixed corner of a
    # 12.6 m square over a lap is sqrt(2/3 a² + a²/3·...) -> numerically 11.50 m
    square_rms = float(np.sqrt(np.mean(np.sum((desired - desired[0]) ** 2, axis=1))))
    assert metrics.rms_tracking_error_m == pytest.approx(square_rms, rel=1e-12)
    assert metrics.rms_tracking_error_m > 10.0
    assert metrics.max_tracking_error_m == pytest.approx(12.6 * np.sqrt(2), rel=1e-6)
    # only the start of the lap is within 1 % of the extent (0.126 m)
    assert metrics.path_coverage == pytest.approx(1 / 200)


@pytest.mark.parametrize("m", [1, 2, 3])
def test_nearest_distances_are_the_norms_bit_for_bit(m):
    """The coverage's nearest distances (a k-d tree) are the least of the norms, point by
    point, to the bit; with one sample and with samples far apart in scale."""
    from flexarm.metrics import _nearest

    rng = np.random.default_rng(m)
    for count, scale in ((1, 1.0), (2001, 1e-3), (2001, 10.0), (500, 1e3)):
        p = rng.normal(size=(count, m)) * scale
        points = rng.normal(size=(200, m)) * scale
        want = np.array([np.min(np.linalg.norm(p - point, axis=1)) for point in points])
        np.testing.assert_array_equal(_nearest(points, p), want)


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
    metrics = evaluate(fake_result(t, p, desired=sq.sample(t)[0]), sq)
    assert metrics.overshoot_per_corner_m[0] == pytest.approx(0.2, rel=1e-6)
    assert metrics.overshoot_per_corner_m[1] == pytest.approx(0.05, rel=1e-6)
    assert metrics.overshoot_per_corner_m[2] == 0.0
    assert metrics.overshoot_m == pytest.approx(0.2, rel=1e-6)
    assert metrics.max_path_error_m == pytest.approx(0.2, rel=1e-6)
    # the 0.2 m bump falls below the 12.6 mm band when exp(-(t-16)²) < 0.063
    assert metrics.settling_time_per_side_s[0] == pytest.approx(
        1 + np.sqrt(np.log(0.2 / 12.6e-3)), abs=0.011)
    # at a right angle of the square every reading of "overshoot" sees the same bump
    for reading in (metrics.corner_distance_per_corner_m, metrics.corner_travel_per_corner_m,
                    metrics.corner_model_error_per_corner_m,
                    metrics.reference_overshoot_per_corner_m):
        assert reading == pytest.approx([0.2, 0.05, 0.0], rel=1e-6, abs=1e-9)


def test_the_readings_differ_where_they_should():
    """Pushed inside the square (−y) after the first corner, the arm has no overshoot
    but a distance from the path; a reference model that itself overshoots by 0.1 m turns
    a 0.2 m overshoot into a 0.1 m excursion beyond the model's path."""
    sq = square()
    t = np.linspace(0, 60, 6001)
    desired = sq.sample(t)[0]
    bump = np.exp(-((t - 16.0) ** 2)) * (t >= 15.0) * (t < 30.0)
    inside = desired.copy()
    inside[:, 1] -= 0.2 * bump
    m = evaluate(fake_result(t, inside, desired=desired), sq)
    assert m.overshoot_per_corner_m[0] == 0.0 and m.corner_travel_per_corner_m[0] == 0.0
    assert m.corner_distance_per_corner_m[0] == pytest.approx(0.2, rel=1e-6)
    assert m.corner_model_error_per_corner_m[0] == pytest.approx(0.2, rel=1e-6)
    outside, model = desired.copy(), desired.copy()
    outside[:, 1] += 0.2 * bump
    model[:, 1] += 0.1 * bump
    m = evaluate(fake_result(t, outside, desired=desired, model=model), sq)
    assert m.overshoot_per_corner_m[0] == pytest.approx(0.2, rel=1e-6)
    assert m.reference_overshoot_per_corner_m[0] == pytest.approx(0.1, rel=1e-6)
    assert m.corner_model_error_per_corner_m[0] == pytest.approx(0.1, rel=1e-6)
    assert m.max_tracking_error_m == pytest.approx(0.2, rel=1e-6)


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
