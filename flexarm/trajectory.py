"""Desired end-effector trajectories p_d(t), v_d(t): the note's square and its relatives.

A trajectory maps time t [s] to the desired task position p_d [m] and velocity v_d [m/s]
(the inputs u_m of Eq. 8). It also names its ``breakpoints`` (times where v_d jumps, so
the integrator restarts there instead of stepping across a discontinuity) and, for
polygonal paths, its ``corners`` (where metrics measure overshoot).

After its duration a trajectory holds its final point at rest.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from flexarm.errors import TrajectoryError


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

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] < 1:
            raise TrajectoryError(f"points must have shape (K >= 2, m), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise TrajectoryError("points must be finite")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise TrajectoryError(f"duration must be > 0 s, got {self.duration}")
        lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(lengths == 0):
            k = int(np.flatnonzero(lengths == 0)[0])
            raise TrajectoryError(f"points {k} and {k + 1} coincide: {pts[k].tolist()}")
        times = np.concatenate([[0.0], np.cumsum(lengths)]) * (self.duration / lengths.sum())
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "_times", times)
        object.__setattr__(self, "_velocities", np.diff(pts, axis=0) / np.diff(times)[:, None])
        object.__setattr__(self, "_time_list", times.tolist())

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
        seg = np.clip(np.searchsorted(self._times, t, side="right") - 1, 0, len(self._times) - 2)
        t0, t1 = self._times[seg], self._times[seg + 1]
        a, b = self.points[seg], self.points[seg + 1]
        s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)[:, None]
        p = a + s * (b - a)
        moving = ((t >= 0.0) & (t < self.duration))[:, None]
        v = np.where(moving, (b - a) / (t1 - t0)[:, None], 0.0)
        return p, v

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
        """Distance [m] from each point to the nearest point of the polyline."""
        p = np.atleast_2d(p)
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        rel = p[:, None, :] - a[None, :, :]
        s = np.clip(np.sum(rel * ab, axis=2) / np.sum(ab * ab, axis=1), 0.0, 1.0)
        nearest = a[None] + s[..., None] * ab[None]
        return np.min(np.linalg.norm(p[:, None, :] - nearest, axis=2), axis=1)


def square(
    side: float = 12.6,
    center: tuple[float, float] = (0.0, 0.0),
    duration: float = 60.0,
) -> Polyline:
    """The note's square: counter-clockwise from the lower-right corner, constant speed.

    Args:
        side: edge length [m] (note: 12.6).
        center: centre [m] (note: the arm's base).
        duration: time for one lap [s] (note: 60, i.e. 15 s a side).
    """
    if not (np.isfinite(side) and side > 0):
        raise TrajectoryError(f"square side must be > 0 m, got {side}")
    h = side / 2.0
    c = np.asarray(center, dtype=float)
    if c.shape != (2,):
        raise TrajectoryError(f"square center must be [x, y] in m, got {list(np.ravel(c))}")
    corners = np.array([[h, -h], [h, h], [-h, h], [-h, -h], [h, -h]]) + c
    return Polyline(corners, duration)


@dataclass(frozen=True)
class Circle:
    """Constant-speed counter-clockwise circle in the task plane.

    Attributes:
        radius: r [m].
        center: centre [m], shape (2,).
        duration: time for one lap [s].
        start_angle: polar angle of the start point [rad].
    """

    radius: float
    center: tuple[float, float] = (0.0, 0.0)
    duration: float = 60.0
    start_angle: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise TrajectoryError(f"circle radius must be > 0 m, got {self.radius}")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise TrajectoryError(f"duration must be > 0 s, got {self.duration}")
        if np.asarray(self.center).shape != (2,):
            raise TrajectoryError(f"circle center must be [x, y] in m, got {self.center}")

    @property
    def dim(self) -> int:
        """Two task coordinates."""
        return 2

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """The desired velocity jumps to zero at the end of the lap."""
        return (float(self.duration),)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p_d(t) and v_d(t) for an array of times; shapes (N, 2)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        w = 2.0 * np.pi / self.duration
        phi = self.start_angle + w * t
        c = np.asarray(self.center, dtype=float)
        p = c + self.radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        moving = (t < self.duration)[:, None]
        v = np.where(moving, self.radius * w * np.stack([-np.sin(phi), np.cos(phi)], axis=1), 0.0)
        return p, v

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """p_d(t) [m] and v_d(t) [m/s] at one time."""
        p, v = self.sample(np.array([t]))
        return p[0], v[0]

    def path_distance(self, p: np.ndarray) -> np.ndarray:
        """Distance [m] from each point to the circle."""
        p = np.atleast_2d(p)
        return np.abs(np.linalg.norm(p - np.asarray(self.center), axis=1) - self.radius)
