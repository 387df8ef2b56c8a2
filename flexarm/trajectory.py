"""Desired end-effector trajectories p_d(t), v_d(t): the note's square and its relatives.

A trajectory maps time t [s] to the desired task position p_d [m] and velocity v_d [m/s]
(the inputs u_m of Eq. 8). It also names its ``breakpoints`` (times where v_d jumps, so
the integrator restarts there instead of stepping across a discontinuity) and, for
polygonal paths, its ``corners`` (where metrics measure overshoot).

After its duration a trajectory holds its final point at rest.

Planar arms have a 2-D task (x, y for the note's arm): a square or circle is given by its
centre [x, y]. Spatial arms have a 3-D task: give a 3-D centre and, optionally, the
:class:`Plane` the path lies in (default the horizontal plane, axes x and y); the path
then runs counter-clockwise about the plane's normal u × v. Whether an arm can reach a
path is checked by :func:`flexarm.ik.check_reachable`.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from flexarm.errors import TrajectoryError

#: Largest magnitude of a coordinate [m], length [m] or duration [s]: far beyond any arm
#: (the URDF reader caps its numbers alike), and small enough that no product overflows.
LIMIT = 1e9
#: Shortest duration of a trajectory (one lap) [s]. Speeds are lengths over durations:
#: 5e-324 s (the smallest positive float) overflowed a square's velocities to inf with a
#: RuntimeWarning, and a 1e9 m circle in 1e-300 s sampled nan/inf velocities. A lap in
#: 1 ms is already ten times shorter than the simulator's 100 Hz sample interval and far
#: beyond any arm; it keeps the fastest path within the size limits (a circle of radius
#: LIMIT) at 6.3e12 m/s, finite with room for the products of the reference model.
MIN_DURATION = 1e-3
#: Times of a run closer than this many ulps of its duration are one instant
#: (:func:`separated`).
MIN_PIECE_ULPS = 16


def separated(a: float, b: float, duration: float) -> bool:
    """Whether times a <= b [s] of a run of ``duration`` s are two instants.

    They are when b comes more than 16 ulps of the duration (the coarsest spacing of the
    run's times) after a. Closer, the simulator integrates no piece between them (a
    switch of the path, such as a corner, merges into its neighbour) and the metrics do
    not count a corner that close to the run's end as reached (:mod:`flexarm.metrics`).
    """
    return bool(apart(np.asarray(a), np.asarray(b), duration))


def apart(a: np.ndarray, b: np.ndarray, duration: float) -> np.ndarray:
    """:func:`separated`, element-wise over arrays of times a <= b [s]."""
    return np.asarray(b - a > MIN_PIECE_ULPS * np.spacing(duration))


def _bounded(value: float | np.ndarray, what: str, unit: str) -> None:
    """A TrajectoryError if any entry of ``value`` exceeds :data:`LIMIT` in magnitude."""
    if np.any(np.abs(value) > LIMIT):
        raise TrajectoryError(f"{what} must be at most {LIMIT:g} {unit} in magnitude, "
                              f"got {np.ravel(value).tolist()}")


def _duration(value: object) -> float:
    """A trajectory's duration: a number in [:data:`MIN_DURATION`, :data:`LIMIT`] s."""
    duration = _number(value, "duration")
    if not (np.isfinite(duration) and duration > 0):
        raise TrajectoryError(f"duration must be > 0 s, got {value}")
    if duration < MIN_DURATION:
        raise TrajectoryError(
            f"duration must be at least {MIN_DURATION:g} s (speeds are lengths over it), "
            f"got {duration:g}"
        )
    _bounded(duration, "duration", "s")
    return duration


def _number(value: object, what: str) -> float:
    """``value`` as a float; a TrajectoryError naming it if it is not one number."""
    if isinstance(value, bool | str | bytes):
        raise TrajectoryError(f"{what} must be a number, got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TrajectoryError(f"{what} must be a number, got {value!r}") from None


def _numbers(value: object, what: str) -> np.ndarray:
    """``value`` as a float array; a TrajectoryError naming it if it is not numbers."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{what} must be numbers, got {value!r}") from None


class Trajectory(Protocol):
    """What the simulator, the controllers and the metrics need from a trajectory."""

    @property
    def duration(self) -> float:
        """Time [s] to travel the path once."""
        ...

    @property
    def dim(self) -> int:
        """Number of task coordinates m."""
        ...

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times [s] in (0, duration] where the desired velocity is discontinuous."""
        ...

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired position p_d(t) [m] and velocity v_d(t) [m/s], each shape (m,)."""
        ...

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p_d and v_d at many times, each shape (N, m)."""
        ...

    def path_distance(self, p: np.ndarray) -> np.ndarray:
        """Distance [m] from each point of p, shape (N, m), to the geometric path."""
        ...


class Hold:
    """A trajectory that stays at one point: the run's start when no trajectory is given."""

    def __init__(self, point: np.ndarray) -> None:
        self.point = point
        self.dim = point.size
        self.duration = 0.0
        self.breakpoints: tuple[float, ...] = ()

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The point [m] and zero velocity [m/s] (copies)."""
        return self.point.copy(), np.zeros_like(self.point)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The point and zero velocity at many times, (N, m) each."""
        shape = (np.size(t), self.dim)
        return np.broadcast_to(self.point, shape).copy(), np.zeros(shape)

    def path_distance(self, p: np.ndarray) -> np.ndarray:
        """Distance [m] from each point of p (N, m) to the point."""
        return np.linalg.norm(np.atleast_2d(p) - self.point, axis=1)


@dataclass(frozen=True)
class Polyline:
    """Constant-speed travel through ``points`` in ``duration`` seconds.

    Attributes:
        points: vertices [m], shape (K, m), visited in order (K >= 2).
        duration: travel time [s] from the first vertex to the last.
    """

    points: np.ndarray
    duration: float
    _times: np.ndarray = field(init=False, repr=False, compare=False)
    _velocities: np.ndarray = field(init=False, repr=False, compare=False)
    _time_list: list[float] = field(init=False, repr=False, compare=False)
    _table: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pts = _numbers(self.points, "points")
        if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] < 1:
            raise TrajectoryError(f"points must have shape (K >= 2, m), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise TrajectoryError("points must be finite")
        _bounded(pts, "points", "m")
        object.__setattr__(self, "duration", _duration(self.duration))
        lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(lengths == 0):
            k = int(np.flatnonzero(lengths == 0)[0])
            raise TrajectoryError(f"points {k} and {k + 1} coincide: {pts[k].tolist()}")
        times = np.concatenate([[0.0], np.cumsum(lengths)]) * (self.duration / lengths.sum())
        # the last vertex at the duration itself: the product can fall an ulp short, and a
        # time between it and the duration found no side (__call__ indexed past the last)
        times[-1] = self.duration
        if np.any(np.diff(times) <= 0):  # a side too short to advance the cumulated time
            k = int(np.flatnonzero(np.diff(times) <= 0)[0])
            raise TrajectoryError(
                f"the side from point {k} to {k + 1} is {lengths[k]:.3g} m long, too short "
                f"against the path's {lengths.sum():.3g} m to be given any time"
            )
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "_times", times)
        object.__setattr__(self, "_velocities", np.diff(pts, axis=0) / np.diff(times)[:, None])
        object.__setattr__(self, "_time_list", times.tolist())
        # sample()'s table: times in [times[j − 1], times[j]) read row j, [start point p_k,
        # velocity v_k, start time t_k] of side k = j − 1; row 0 (before the start) and
        # row K (from the duration, times[-1], on) hold the first and last vertex at rest
        # (v = 0, so that p_k + (t − t_k) v_k is the vertex itself)
        rest = np.zeros((1, pts.shape[1]))
        object.__setattr__(self, "_table", np.hstack([
            np.vstack([pts[:1], pts[:-1], pts[-1:]]),
            np.vstack([rest, self._velocities, rest]),
            np.concatenate([[0.0], times])[:, None]]))

    @property
    def dim(self) -> int:
        """Number of task coordinates m."""
        return int(self.points.shape[1])

    @property
    def corner_times(self) -> np.ndarray:
        """Times [s] at which each vertex is reached, shape (K,)."""
        return self._times.copy()

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Every vertex after the first: the desired velocity jumps there."""
        return tuple(float(t) for t in self._times[1:])

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p_d(t) and v_d(t) for an array of times; shapes (N, m)."""
        t = np.asarray(t, dtype=float)
        # the arithmetic of __call__, element-wise: p = points[k] + (t − t_k) v_k, one
        # row of the tables per time (__post_init__); it runs in every right-hand side of
        # a batch (flexarm.loop), so it is one search, one gather and three operations
        m = self.points.shape[1]
        row = self._table[np.searchsorted(self._times, t, side="right")]
        v = row[:, m : 2 * m]
        return row[:, :m] + (t - row[:, 2 * m])[:, None] * v, v

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """p_d(t) [m] and v_d(t) [m/s] at one time.

        The scalar case of :meth:`sample` without array overhead: it runs in every
        right-hand side.
        """
        times = self._time_list
        if t < 0.0:
            return self.points[0].copy(), np.zeros(self.dim)
        if t >= self.duration:
            return self.points[-1].copy(), np.zeros(self.dim)
        k = bisect.bisect_right(times, t) - 1
        v = self._velocities[k]
        return self.points[k] + (t - times[k]) * v, v.copy()

    def path_distance(self, p: np.ndarray) -> np.ndarray:
        """Distance [m] from each point to the nearest point of the polyline.

        Per side a_k b_k: the foot a_k + s (b_k − a_k) with s = clip((p − a_k)·(b_k − a_k)
        / ‖b_k − a_k‖², 0, 1), the distance to it, the least over the sides. Side by side
        and coordinate by coordinate on (N,) columns (every run's metrics pay it, ~3.5×
        cheaper than on (N, sides, m) arrays): the same sums in the same order as
        ``np.sum`` and ``np.linalg.norm`` over the last axis, so the same bits (a test
        holds them to the (N, sides, m) formula).
        """
        p = np.atleast_2d(p)
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        length2 = np.sum(ab * ab, axis=1)
        m = p.shape[1]
        columns = [p[:, j] for j in range(m)]
        best: np.ndarray | None = None
        for k in range(len(a)):
            dot = (columns[0] - a[k, 0]) * ab[k, 0]
            for j in range(1, m):
                dot = dot + (columns[j] - a[k, j]) * ab[k, j]
            s = np.clip(dot / length2[k], 0.0, 1.0)
            e = columns[0] - (a[k, 0] + s * ab[k, 0])
            square_sum = e * e
            for j in range(1, m):
                e = columns[j] - (a[k, j] + s * ab[k, j])
                square_sum = square_sum + e * e
            distance = np.sqrt(square_sum)
            best = distance if best is None else np.minimum(best, distance)
        assert best is not None  # K >= 2 vertices: at least one side
        return best


@dataclass(frozen=True)
class Plane:
    """An oriented plane of the 3-D task space, spanned by two orthonormal axes.

    The axes are orthonormalised on construction (v is made orthogonal to u, both unit):
    pass any two non-parallel in-plane directions. A square's first corner is at
    (+h, −h) in (u, v), and paths run counter-clockwise about the normal u × v.

    Attributes:
        u: first in-plane axis [-], world frame.
        v: second in-plane axis [-], world frame.
    """

    u: tuple[float, float, float] = (1.0, 0.0, 0.0)
    v: tuple[float, float, float] = (0.0, 1.0, 0.0)

    def __post_init__(self) -> None:
        u = _numbers(self.u, "plane axis u")
        v = _numbers(self.v, "plane axis v")
        if u.shape != (3,) or v.shape != (3,) or not np.all(np.isfinite(np.r_[u, v])):
            raise TrajectoryError(
                f"plane axes must be two finite 3-vectors, got u = {self.u}, v = {self.v}"
            )
        # directions only: each scaled to max |entry| = 1 first, so no norm overflows
        if np.max(np.abs(u)) < 1e-12:
            raise TrajectoryError(f"plane axis u must be non-zero, got {self.u}")
        u = u / np.max(np.abs(u))
        v = v / max(float(np.max(np.abs(v))), 1e-300)
        u = u / np.linalg.norm(u)
        v = v - (v @ u) * u
        if np.linalg.norm(v) < 1e-9:
            raise TrajectoryError(
                f"plane axes must not be parallel, got u = {self.u}, v = {self.v}"
            )
        v = v / np.linalg.norm(v)
        object.__setattr__(self, "u", tuple(float(x) for x in u))
        object.__setattr__(self, "v", tuple(float(x) for x in v))

    @classmethod
    def from_normal(cls, normal: tuple[float, float, float]) -> Plane:
        """The plane with this normal; u is world x projected on it (world y if x is normal).

        Args:
            normal: n [-], non-zero; paths run counter-clockwise about it.
        """
        n = _numbers(normal, "plane normal")
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.max(np.abs(n)) < 1e-12:
            raise TrajectoryError(f"plane normal must be a non-zero 3-vector, got {normal}")
        n = n / np.max(np.abs(n))  # a direction: scaled first, so its norm cannot overflow
        n = n / np.linalg.norm(n)
        ref = np.eye(3)[0] if abs(n[0]) < 0.9 else np.eye(3)[1]
        u = ref - (ref @ n) * n
        u = u / np.linalg.norm(u)
        return cls(tuple(u), tuple(np.cross(n, u)))

    @property
    def normal(self) -> np.ndarray:
        """The unit normal u × v [-]."""
        return np.cross(self.u, self.v)

    def embed(self, center: np.ndarray, ab: np.ndarray) -> np.ndarray:
        """World points center + a u + b v [m] of in-plane coordinates ab, shape (N, 2)."""
        return np.asarray(center) + ab[:, :1] * np.asarray(self.u) + ab[:, 1:2] * np.asarray(self.v)


def _task_center(center: tuple[float, ...], plane: Plane | None, what: str) -> np.ndarray:
    """The centre as an array: [x, y] for a planar path, [x, y, z] with a plane."""
    c = _numbers(center, f"{what} center")
    size = 2 if plane is None else 3
    if c.shape != (size,) or not np.all(np.isfinite(c)):
        expected = "[x, y] in m (or [x, y, z] with a plane)" if plane is None else (
            "[x, y, z] in m for a path in a plane"
        )
        raise TrajectoryError(f"{what} center must be {expected}, got {np.ravel(c).tolist()}")
    _bounded(c, f"{what} center", "m")
    return c


def square(
    side: float = 12.6,
    center: tuple[float, ...] = (0.0, 0.0),
    duration: float = 60.0,
    plane: Plane | None = None,
) -> Polyline:
    """The note's square: counter-clockwise from the lower-right corner, constant speed.

    Args:
        side: edge length [m] (note: 12.6).
        center: centre [m] (note: the arm's base); [x, y] for a planar arm, [x, y, z]
            with ``plane`` for a spatial one.
        duration: time for one lap [s] (note: 60, i.e. 15 s a side).
        plane: the plane of a square in 3-D (``Plane()`` is the horizontal x-y plane);
            corners at centre + (±h) u + (±h) v. None: a planar (2-D) square.
    """
    side = _number(side, "square side")
    if not (np.isfinite(side) and side > 0):
        raise TrajectoryError(f"square side must be > 0 m, got {side}")
    _bounded(side, "square side", "m")
    h = side / 2.0
    c = _task_center(center, plane, "square")
    corners = np.array([[h, -h], [h, h], [-h, h], [-h, -h], [h, -h]])
    if plane is not None:
        return Polyline(plane.embed(c, corners), duration)
    return Polyline(corners + c, duration)


@dataclass(frozen=True)
class Circle:
    """Constant-speed counter-clockwise circle in the task plane, or in a plane in 3-D.

    Attributes:
        radius: r [m].
        center: centre [m], [x, y] for a planar arm or [x, y, z] with ``plane``.
        duration: time for one lap [s].
        start_angle: polar angle of the start point [rad], from the x (or u) axis.
        plane: the plane of a circle in 3-D (``Plane()`` is the horizontal x-y plane),
            counter-clockwise about its normal; None: a planar (2-D) circle.
    """

    radius: float
    center: tuple[float, ...] = (0.0, 0.0)
    duration: float = 60.0
    start_angle: float = 0.0
    plane: Plane | None = None

    def __post_init__(self) -> None:
        for name in ("radius", "start_angle"):
            object.__setattr__(self, name, _number(getattr(self, name), f"circle {name}"))
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise TrajectoryError(f"circle radius must be > 0 m, got {self.radius}")
        object.__setattr__(self, "duration", _duration(self.duration))
        if not np.isfinite(self.start_angle):
            raise TrajectoryError(f"circle start_angle must be finite, got {self.start_angle}")
        _bounded(self.radius, "circle radius", "m")
        _bounded(self.start_angle, "circle start_angle", "rad")
        _task_center(self.center, self.plane, "circle")

    @property
    def dim(self) -> int:
        """Task coordinates: 2, or 3 for a circle in a 3-D plane."""
        return len(self.center)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """The desired velocity jumps to zero at the end of the lap."""
        return (float(self.duration),)

    def _embed(self, origin: np.ndarray, ab: np.ndarray) -> np.ndarray:
        """Task points origin + ab (2-D) or origin + a u + b v (in the plane)."""
        return origin + ab if self.plane is None else self.plane.embed(origin, ab)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p_d(t) and v_d(t) for an array of times; shapes (N, m)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        w = 2.0 * np.pi / self.duration
        phi = self.start_angle + w * t
        c = np.asarray(self.center, dtype=float)
        p = self._embed(c, self.radius * np.stack([np.cos(phi), np.sin(phi)], axis=1))
        moving = (t < self.duration)[:, None]
        dv = self.radius * w * np.stack([-np.sin(phi), np.cos(phi)], axis=1)
        return p, np.where(moving, self._embed(np.zeros_like(c), dv), 0.0)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """p_d(t) [m] and v_d(t) [m/s] at one time."""
        p, v = self.sample(np.array([t]))
        return p[0], v[0]

    def path_distance(self, p: np.ndarray) -> np.ndarray:
        """Distance [m] from each point to the circle (in 3-D: out-of-plane part included)."""
        d = np.atleast_2d(p) - np.asarray(self.center, dtype=float)
        if self.plane is None:
            return np.abs(np.linalg.norm(d, axis=1) - self.radius)
        off = d @ self.plane.normal
        in_plane = np.linalg.norm(d - off[:, None] * self.plane.normal, axis=1)
        return np.hypot(off, in_plane - self.radius)
