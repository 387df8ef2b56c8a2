"""How well a run tracked its path: overshoot per corner, path errors, gain and torque extremes.

Definitions (docs/metrics.md):

overshoot at a corner
    For a polygonal path, at each vertex k where the direction changes from d_in to
    d_out and that the desired point reaches at t_k before the end of the run: the
    largest excursion of the end effector beyond the edge that starts there, measured
    along that edge's outward normal ν_k (the part of d_in normal to d_out; for the
    square, ν_k = d_in), over [t_k, t_{k+1}) (until the next corner, or the end of the
    run): ``max(0, max_t (p(t) − c_k) · ν_k)`` [m]. A closed path's last vertex counts as
    a corner when the run goes on past it.
    This is the headline; the other readings of "overshoot at each direction change"
    are reported beside it, per corner, over the same window: ``corner_distance`` (the
    largest distance from the path), ``corner_travel`` (the travel past the corner along
    the old direction d_in; equal to the headline at a right angle), ``corner_model_error``
    (the peak of ‖p_m − p‖, the position part of the note's e_y, Eq. 10) and
    ``reference_overshoot`` (the excursion beyond the reference model's own path,
    ``max(0, max_t (p − p_m) · ν_k)``). A corner whose side lasts
    less than the sample interval has no sample in its window and is not counted (a
    0.01 s square sampled at 100 Hz).
path error
    the distance from the end effector to the nearest point of the geometric path (not
    to the time-synchronised desired point), RMS and maximum over the samples [m]. It
    rewards an arm that does not move (it sits on the path), so it is always reported
    beside the time-synchronised errors and the coverage:
tracking error, model error
    ‖p − p_d(t)‖ and ‖p − p_m(t)‖, RMS and maximum over the samples [m].
path coverage
    the fraction of 200 points evenly spaced in time along one lap of the desired path
    that the end effector came within ``COVERAGE_FRACTION`` (1 %) of the path's extent of
    at some sample [-]: 1 for an arm that went all the way round, 1/200 for one that
    stayed on the note's start corner.
settling time of a side
    time after its corner until the path error stays below the settling band for the
    rest of the side [s] (None if it never does). The band is ``SETTLE_FRACTION`` (0.1 %)
    of the path's extent (the largest side of its bounding box): 12.6 mm on the note's
    square, 0.3 mm on a 0.3 m square.
gain activity
    for each family of logged gains (``Kp1, Kp2, ..`` and ``Kd1, ..``), the mean over its
    gains of the total variation per second, Σ|ΔK| / T over the samples [the gain's unit
    per s]: how much the adaptation moves the gains (0 for constant gains).
time saturated
    with actuator limits (:mod:`flexarm.disturbances`), the time during which a limit
    changes some joint's torque, |τ_cmd| > (1 − knee) τ_max [s] (None without limits).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from flexarm.trajectory import Polyline, Trajectory, separated

SETTLE_FRACTION = 1e-3  # of the path's extent: the settling band
COVERAGE_FRACTION = 1e-2  # of the path's extent: "came near" a point of the path
COVERAGE_POINTS = 200


class SampledRun(Protocol):
    """What :func:`evaluate` reads of a run: a :class:`flexarm.result.SimulationResult`."""

    @property
    def t(self) -> np.ndarray:
        """Sample times [s], (N,)."""

    @property
    def y_ref(self) -> np.ndarray:
        """Reference-model output [m, m/s], (N, 2m)."""

    @property
    def p_d(self) -> np.ndarray:
        """Desired position [m], (N, m)."""

    @property
    def tau(self) -> np.ndarray:
        """Motor torques [N·m], (N, n)."""

    @property
    def logs(self) -> Mapping[str, np.ndarray]:
        """The controller's logs by name."""

    @property
    def perturbations(self) -> Mapping[str, np.ndarray]:
        """The perturbation series by name."""

    @property
    def wall_time_s(self) -> float:
        """Wall-clock time of the run [s]."""

    @property
    def rhs_evaluations(self) -> int:
        """Right-hand-side evaluations."""

    @property
    def method(self) -> str:
        """The integration method that ran."""

    @property
    def method_reason(self) -> str:
        """Why that method."""

    @property
    def position(self) -> np.ndarray:
        """End-effector position [m], (N, m)."""


@dataclass(frozen=True, eq=False)
class Metrics(Mapping[str, Any]):
    """Scalar summary of one run (all lengths in m, torques in N·m, times in s).

    A read-only mapping of the names of ``metrics.json`` (:meth:`to_dict`):
    ``metrics["overshoot_m"]`` is ``metrics.overshoot_m``, and metrics equal a mapping
    (another run's, or the dict of a ``metrics.json``) with the same items.

    Attributes:
        overshoot_m: largest corner overshoot (None for paths without corners).
        overshoot_per_corner_m: overshoot at each corner reached, in order.
        corner_times_s: the time the desired point reached each of those corners.
        settling_time_per_side_s: settling time after each of those corners.
        corner_distance_m, corner_travel_m, corner_model_error_m, reference_overshoot_m:
            the other readings of the overshoot (module docstring), largest over the
            corners; ``*_per_corner_m`` each corner's.
        rms_path_error_m, max_path_error_m: path error statistics.
        rms_tracking_error_m, max_tracking_error_m: ‖p − p_d(t)‖ statistics.
        rms_model_error_m, max_model_error_m: ‖p − p_m(t)‖ statistics.
        path_coverage: fraction of the path the end effector came near [-].
        settle_band_m: the settling band used [m].
        max_abs_torque_Nm: largest |τ_i| over the run and the joints.
        wall_time_s: integration wall time.
        rhs_evaluations: right-hand-side evaluations.
        gain_extremes: min and max of every logged gain (``Kp_min``, ``Kd_max``, ...).
        gain_activity: total variation per second of every logged gain family
            (``Kp_activity``, ``Kd_activity``).
        time_saturated_s: time a torque limit acts (None without limits).
        integration_method, integration_reason: the method that integrated the run and
            why (:attr:`flexarm.result.SimulationResult.method_reason`), so that a number
            can be traced to how it was computed.
    """

    overshoot_m: float | None
    overshoot_per_corner_m: list[float]
    corner_times_s: list[float]
    settling_time_per_side_s: list[float | None]
    corner_distance_m: float | None
    corner_distance_per_corner_m: list[float]
    corner_travel_m: float | None
    corner_travel_per_corner_m: list[float]
    corner_model_error_m: float | None
    corner_model_error_per_corner_m: list[float]
    reference_overshoot_m: float | None
    reference_overshoot_per_corner_m: list[float]
    rms_path_error_m: float
    max_path_error_m: float
    rms_tracking_error_m: float
    max_tracking_error_m: float
    rms_model_error_m: float
    max_model_error_m: float
    path_coverage: float
    settle_band_m: float
    max_abs_torque_Nm: float
    wall_time_s: float
    rhs_evaluations: int
    gain_extremes: dict[str, float]
    gain_activity: dict[str, float] = field(default_factory=dict)
    time_saturated_s: float | None = None
    integration_method: str = ""
    integration_reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        """A flat, JSON-ready dict; the gain extremes and activities become top-level keys."""
        out = asdict(self)
        out.update(out.pop("gain_extremes"))
        out.update(out.pop("gain_activity"))
        return out

    def __getitem__(self, key: str) -> Any:
        return self.to_dict()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.to_dict())

    def __len__(self) -> int:
        return len(self.to_dict())


def evaluate(result: SampledRun, trajectory: Trajectory) -> Metrics:
    """Metrics of a run against the trajectory it tracked."""
    p = result.position
    m = p.shape[1]
    p_m = result.y_ref[:, :m]
    distance = trajectory.path_distance(p)
    # evenly in time over [0, T): a closed path's start is not counted twice
    lap = trajectory.sample(np.linspace(0.0, trajectory.duration, COVERAGE_POINTS,
                                        endpoint=False))[0]
    extent = float(np.max(np.ptp(lap, axis=0)))
    band = SETTLE_FRACTION * extent
    corners: list[_Corner] = []
    if isinstance(trajectory, Polyline):
        corners = _corners(result.t, p, p_m, distance, trajectory, band)
    tracking = np.linalg.norm(p - result.p_d, axis=1)
    model = np.linalg.norm(p - p_m, axis=1)
    near = _nearest(lap, p)

    def readings(i: int) -> tuple[float | None, list[float]]:
        values = [float(c[i]) for c in corners]  # type: ignore[arg-type]
        return max(values, default=None), values

    return Metrics(
        overshoot_m=readings(1)[0],
        overshoot_per_corner_m=readings(1)[1],
        corner_times_s=[c[0] for c in corners],
        settling_time_per_side_s=[c[2] for c in corners],
        corner_distance_m=readings(3)[0],
        corner_distance_per_corner_m=readings(3)[1],
        corner_travel_m=readings(4)[0],
        corner_travel_per_corner_m=readings(4)[1],
        corner_model_error_m=readings(5)[0],
        corner_model_error_per_corner_m=readings(5)[1],
        reference_overshoot_m=readings(6)[0],
        reference_overshoot_per_corner_m=readings(6)[1],
        rms_path_error_m=_rms(distance),
        max_path_error_m=float(np.max(distance)),
        rms_tracking_error_m=_rms(tracking),
        max_tracking_error_m=float(np.max(tracking)),
        rms_model_error_m=_rms(model),
        max_model_error_m=float(np.max(model)),
        path_coverage=float(np.mean(near <= COVERAGE_FRACTION * extent)),
        settle_band_m=band,
        max_abs_torque_Nm=float(np.max(np.abs(result.tau))),
        wall_time_s=result.wall_time_s,
        rhs_evaluations=result.rhs_evaluations,
        gain_extremes=_gain_extremes(result),
        gain_activity=_gain_activity(result),
        time_saturated_s=_time_saturated(result),
        integration_method=result.method,
        integration_reason=result.method_reason,
    )


def _nearest(points: np.ndarray, p: np.ndarray) -> np.ndarray:
    """min_j ‖p_j − point_i‖ [m] for each of ``points`` (K, m) over the samples p (N, m).

    By a k-d tree of the samples (scipy's ``cKDTree``, exact nearest neighbours): memory
    linear in N (the (K, N) distance matrix of a long run is GBs) and cheaper than K norms
    over all samples (docs/performance.md). Its distances
    are the same bits as ``np.min(np.linalg.norm(p - point, axis=1))`` point by point (the
    same squares summed in the same order, then √; held by a test), whatever the tree's
    shape. The tree splits at the sliding midpoint without shrinking its boxes to the data
    (``balanced_tree=False, compact_nodes=False``): on a run's samples, which lie along a
    path, that is the faster tree (docs/performance.md, "The nearest samples").
    """
    from scipy.spatial import cKDTree  # imported where used: it is not light

    return cKDTree(p, balanced_tree=False, compact_nodes=False).query(points)[0]


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)))


#: (time, overshoot, settling time, distance, travel, model error, reference overshoot)
_Corner = tuple[float, float, float | None, float, float, float, float]


def _corners(
    t: np.ndarray, p: np.ndarray, p_m: np.ndarray, distance: np.ndarray, path: Polyline,
    band: float,
) -> list[_Corner]:
    """Every reading of the overshoot (module docstring) at each direction change reached."""
    pts, times = path.points, path.corner_times
    closed = np.allclose(pts[0], pts[-1])
    directions = np.diff(pts, axis=0)
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    out = []
    for k in range(1, len(pts)):
        if k < len(pts) - 1:
            d_in, d_out, t_next = directions[k - 1], directions[k], times[k + 1]
        elif closed:
            d_in, d_out, t_next = directions[-1], directions[0], np.inf
        else:
            continue
        if not separated(times[k], t[-1], t[-1]):  # at or after the end (to 16 ulps)
            continue
        normal = d_in - (d_in @ d_out) * d_out
        if np.linalg.norm(normal) < 1e-12:  # no direction change
            continue
        normal /= np.linalg.norm(normal)
        window = (t >= times[k]) & (t < t_next)
        if not window.any():  # the corner falls between two samples
            continue
        w_p, w_pm = p[window], p_m[window]
        overshoot = float(max(0.0, ((w_p - pts[k]) @ normal).max()))
        out.append((
            float(times[k]), overshoot, _settling(t[window], distance[window], band),
            float(distance[window].max()),
            float(max(0.0, ((w_p - pts[k]) @ d_in).max())),
            float(np.linalg.norm(w_pm - w_p, axis=1).max()),
            float(max(0.0, ((w_p - w_pm) @ normal).max())),
        ))
    return out


def _settling(t: np.ndarray, distance: np.ndarray, band: float) -> float | None:
    """Time from the window's start until the distance stays below ``band`` [m]."""
    outside = np.flatnonzero(distance >= band)
    if outside.size == 0:
        return 0.0
    if outside[-1] == distance.size - 1:
        return None
    return float(t[outside[-1] + 1] - t[0])


def _gain_extremes(result: SampledRun) -> dict[str, float]:
    """``<G>_min`` and ``<G>_max`` over all logged gains ``<G><i>`` (Kp1, Kp2 -> Kp_min ...)."""
    out: dict[str, float] = {}
    for prefix in ("Kp", "Kd"):
        series = [v for k, v in result.logs.items() if k.startswith(prefix) and k[2:].isdigit()]
        if series:
            stacked = np.concatenate(series)
            out[f"{prefix}_min"] = float(stacked.min())
            out[f"{prefix}_max"] = float(stacked.max())
    return out


def _gain_activity(result: SampledRun) -> dict[str, float]:
    """``<G>_activity``: mean over the gains ``<G><i>`` of Σ|ΔG| / T (module docstring)."""
    span = float(result.t[-1] - result.t[0]) if result.t.size > 1 else 0.0
    out: dict[str, float] = {}
    for prefix in ("Kp", "Kd"):
        series = [v for k, v in result.logs.items() if k.startswith(prefix) and k[2:].isdigit()]
        if series and span > 0:
            out[f"{prefix}_activity"] = float(np.mean(
                [np.abs(np.diff(v)).sum() for v in series]) / span)
    return out


def _time_saturated(result: SampledRun) -> float | None:
    """Time a torque limit acts [s]: the saturated samples times the sample spacing."""
    flags = result.perturbations.get("saturated")
    if flags is None or result.t.size < 2:
        return None
    return float(np.count_nonzero(flags) * (result.t[-1] - result.t[0]) / (result.t.size - 1))
