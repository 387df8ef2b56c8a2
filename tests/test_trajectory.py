"""The note's square and the other trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm import Circle, Polyline, square
from flexarm.errors import TrajectoryError
from flexarm.trajectory import Plane


def test_note_square_geometry():
    sq = square()
    assert sq.duration == 60.0
    np.testing.assert_allclose(sq(0.0)[0], [6.3, -6.3])  # lower-right corner
    np.testing.assert_allclose(sq(15.0)[0], [6.3, 6.3])  # counter-clockwise: up first
    np.testing.assert_allclose(sq(30.0)[0], [-6.3, 6.3])
    np.testing.assert_allclose(sq(45.0)[0], [-6.3, -6.3])
    np.testing.assert_allclose(sq(60.0)[0], [6.3, -6.3])
    np.testing.assert_allclose(sq.breakpoints, [15.0, 30.0, 45.0, 60.0])
    # 8.91 m from the base, inside the 9 m reach
    assert np.linalg.norm(sq(0.0)[0]) == pytest.approx(8.909545, abs=1e-6)


def test_constant_speed_and_rest_after_the_lap():
    sq = square()
    t = np.linspace(0, 59.99, 1000)
    _, v = sq.sample(t)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 12.6 / 15)
    np.testing.assert_array_equal(sq(75.0)[1], [0.0, 0.0])
    np.testing.assert_allclose(sq(75.0)[0], [6.3, -6.3])


def test_the_last_vertex_is_reached_at_the_duration_itself():
    """Found by the run fuzz: the scaled cumulated lengths ended an ulp short of the
    duration (0.031249999999999997 for 0.03125), and a time in between found no side:
    IndexError in every right-hand side there."""
    sq = square(side=0.01, center=(1.0, 0.03125), duration=0.03125)
    assert sq.corner_times[-1] == sq.duration == sq.breakpoints[-1]
    just_before = np.nextafter(sq.duration, 0.0)
    p, v = sq(just_before)
    p_s, v_s = sq.sample(np.array([just_before]))
    np.testing.assert_array_equal(p, p_s[0])
    np.testing.assert_array_equal(v, v_s[0])
    np.testing.assert_allclose(p, sq.points[-1], atol=1e-15)


def test_velocity_is_derivative_of_position():
    sq = square(side=2.0, center=(1.0, -0.5), duration=8.0)
    t = np.linspace(0.01, 7.99, 500)
    p, v = sq.sample(t)
    dt = 1e-6
    fd = (sq.sample(t + dt)[0] - sq.sample(t - dt)[0]) / (2 * dt)
    away = np.min(np.abs(t[:, None] - np.array(sq.breakpoints)[None]), axis=1) > 1e-3
    np.testing.assert_allclose(v[away], fd[away], atol=1e-6)
    np.testing.assert_allclose(sq(0.0)[0], [2.0, -1.5])


def test_path_distance():
    sq = square()
    pts = np.array([[6.3, 0.0], [7.3, 0.0], [0.0, 0.0], [7.3, 7.3]])
    np.testing.assert_allclose(sq.path_distance(pts), [0.0, 1.0, 6.3, np.hypot(1.0, 1.0)])


def _path_distance_on_arrays(path, p):
    """The (N, sides, m) formula Polyline.path_distance replaced (kept here to hold it)."""
    a, b = path.points[:-1], path.points[1:]
    ab = b - a
    rel = p[:, None, :] - a[None, :, :]
    s = np.clip(np.sum(rel * ab, axis=2) / np.sum(ab * ab, axis=1), 0.0, 1.0)
    nearest = a[None] + s[..., None] * ab[None]
    return np.min(np.linalg.norm(p[:, None, :] - nearest, axis=2), axis=1)


@pytest.mark.parametrize("m", [1, 2, 3])
def test_path_distance_side_by_side_is_the_array_formula_bit_for_bit(m):
    """Polyline.path_distance, side by side on columns, is the (N, sides, m) formula it
    replaced to the bit: on the square, an open path, a 1-D and a 3-D one, with points near
    the path (a run's samples), far from it and at its vertices."""
    rng = np.random.default_rng(m)
    paths = [Polyline(rng.normal(size=(k, m)) * 3.0, 10.0) for k in (2, 5)]
    if m == 2:
        paths.append(square())
    for path in paths:
        on = path.sample(np.linspace(0.0, path.duration, 2001))[0]
        for p in (on + rng.normal(size=on.shape) * 1e-3, rng.normal(size=(500, m)) * 50.0,
                  path.points.copy(), on[:1]):
            np.testing.assert_array_equal(path.path_distance(p), _path_distance_on_arrays(path, p))


def test_circle():
    c = Circle(radius=2.0, center=(1.0, 1.0), duration=10.0)
    t = np.linspace(0, 9.9, 100)
    p, v = c.sample(t)
    np.testing.assert_allclose(np.linalg.norm(p - [1.0, 1.0], axis=1), 2.0)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 2 * np.pi * 2.0 / 10.0)
    np.testing.assert_allclose(c.path_distance(np.array([[1.0, 1.0]])), [2.0])


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: square(side=0.0), "square side must be > 0 m, got 0"),
        (lambda: square(duration=0.0), "duration must be > 0 s, got 0"),
        (lambda: square(center=(1.0, 2.0, 3.0)), "square center must be"),
        (lambda: Polyline(np.array([[0.0, 0.0], [0.0, 0.0]]), 1.0), "points 0 and 1 coincide"),
        (lambda: Polyline(np.array([[0.0, 0.0]]), 1.0), r"points must have shape"),
        (lambda: Polyline(np.array([[0.0, np.nan], [1.0, 1.0]]), 1.0), "points must be finite"),
        (lambda: Circle(radius=-1.0), "circle radius must be > 0 m"),
        (lambda: Circle(radius=1.0, duration=float("inf")), "duration must be > 0 s"),
        # found by tests/test_errors.py::test_constructors_fuzz (were ValueError/overflow)
        (lambda: Polyline([[0.0, 0.0], [1.0]], 1.0), r"points must be numbers, got \[\[0.0"),
        (lambda: Polyline([[0.0, 0.0], [1.0, 1.0]], (1.0, 2.0)),
         r"duration must be a number, got \(1.0, 2.0\)"),
        (lambda: square(side=1e308), r"square side must be at most 1e\+09 m in magnitude"),
        (lambda: square(duration=1e308), r"duration must be at most 1e\+09 s in magnitude"),
        (lambda: Circle(radius="2"), "circle radius must be a number, got '2'"),
        (lambda: Plane((1.0, 0.0, 0.0), (1.0, "y", 0.0)), "plane axis v must be numbers"),
        # tiny positive durations: velocities overflowed (a RuntimeWarning, an error under
        # the suite's warnings-as-errors, which the constructors fuzz test could draw) or
        # were sampled as nan/inf
        (lambda: square(12.6, (0.0, 0.0), 5e-324),
         r"duration must be at least 0.001 s \(speeds are lengths over it\), got 4.94066e-324"),
        (lambda: Circle(1e9, (0.0, 0.0), 1e-300), "duration must be at least 0.001 s"),
        (lambda: Polyline([[0.0, 0.0], [1.0, 1.0]], 9.99e-4), "duration must be at least"),
        # a side too short to advance the cumulated time had a zero time step
        (lambda: Polyline([[1e9, 0.0], [-1e9, 0.0], [-1e9, 1e-8]], 1.0),
         "the side from point 1 to 2 is 1e-08 m long, too short"),
    ],
)
def test_bad_trajectories(build, message):
    with pytest.raises(TrajectoryError, match=message):
        build()


def test_plane_axes_of_any_finite_size_are_directions():
    """1e308-sized axes overflowed the norm (found by the constructors fuzz test)."""
    plane = Plane((1e308, 0.0, 0.0), (1e308, 1e308, 0.0))
    np.testing.assert_allclose(plane.u, (1.0, 0.0, 0.0))
    np.testing.assert_allclose(plane.v, (0.0, 1.0, 0.0))
    np.testing.assert_allclose(Plane.from_normal((0.0, 0.0, 1e308)).normal, (0.0, 0.0, 1.0))


def test_the_shortest_trajectories_have_finite_velocities():
    """At the duration limit, the largest paths still sample finite, exact speeds."""
    import warnings

    from flexarm.trajectory import LIMIT, MIN_DURATION

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow on the way
        circle = Circle(LIMIT, (0.0, 0.0), MIN_DURATION)
        t = np.linspace(0.0, MIN_DURATION, 7)[:-1]
        _, v = circle.sample(t)
        np.testing.assert_allclose(np.linalg.norm(v, axis=1),
                                   2 * np.pi * LIMIT / MIN_DURATION, rtol=1e-12)
        sq = square(LIMIT, (0.0, 0.0), MIN_DURATION)
        _, v = sq.sample(t)
        np.testing.assert_allclose(np.linalg.norm(v, axis=1),
                                   4 * LIMIT / MIN_DURATION, rtol=1e-12)
