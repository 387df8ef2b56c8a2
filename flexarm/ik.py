"""Inverse kinematics of the task position, by Pinocchio's closed-loop (CLIK) iteration.

Used for the default initial configuration (the arm at rest on the trajectory's first
point). Damped least squares on the task Jacobian, as in Pinocchio's inverse-kinematics
example, q ← q + J^T (J J^T + μ² I)^{-1} (p* − Ω(q)); the branch is the one the seed
selects.

:func:`check_reachable` runs it along a whole trajectory before a simulation, so a path
that leaves the workspace fails at once with the time and point where it does.

Elbow branch: the default seed bends every joint after the first by +0.3 rad, so a planar
arm converges to the positive-elbow solution (q2 > 0 for the note's arm: the elbow on
the clockwise side of the line from base to tip). Pass another seed for the other branch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from flexarm.arm import Arm
from flexarm.errors import TrajectoryError

if TYPE_CHECKING:
    from flexarm.trajectory import Trajectory

_TOL = 1e-12  # m: position residual accepted
_DAMPING = 1e-6
_MAX_ITER = 500


def default_seed(arm: Arm, target: np.ndarray) -> np.ndarray:
    """A seed pointing joint 1 at the target with a +0.3 rad bend in the other joints."""
    q = np.full(arm.nq, 0.3)
    if arm.task.dim == 2:
        q[0] = np.arctan2(target[1], target[0]) - 0.15 * (arm.nq - 1)
    return q


def solve_ik(arm: Arm, target: np.ndarray, seed: np.ndarray | None = None) -> np.ndarray:
    """Joint positions q [rad] with Ω(q) = target [m].

    Args:
        arm: the arm.
        target: end-effector task position [m], shape (m,).
        seed: starting configuration [rad]; default :func:`default_seed`.

    Raises:
        TrajectoryError: the point is not reached to 1e-9 m (outside the workspace or too
            close to a singular configuration); the message names the point.
    """
    target = np.asarray(target, dtype=float)
    q = default_seed(arm, target) if seed is None else np.array(seed, dtype=float)
    for _ in range(_MAX_ITER):
        err = target - arm.forward_kinematics(q)
        if np.linalg.norm(err) < _TOL:
            return q
        J = arm.jacobian(q)
        step = J.T @ np.linalg.solve(J @ J.T + _DAMPING * np.eye(J.shape[0]), err)
        q = q + step
    residual = float(np.linalg.norm(target - arm.forward_kinematics(q)))
    if residual > 1e-9:
        raise TrajectoryError(
            f"point {np.round(target, 6).tolist()} m is not reachable by the arm "
            f"(inverse kinematics stopped {residual:.3g} m away)"
        )
    return q


def reach_bound(arm: Arm) -> tuple[np.ndarray, float]:
    """A ball that holds the whole workspace: its centre [m] (task coordinates) and radius [m].

    The centre is the origin of the first joint (fixed in the world); the radius is the
    sum of the distances between consecutive joint origins plus the distance from the
    last joint moving the end effector to the end-effector frame, so
    ‖Ω(q) − centre‖ <= radius for every q (triangle inequality; the projection on the
    task rows of a planar arm only shortens distances). For the note's arm: the base and
    l1 + l2 = 9 m.
    """
    model = arm.model
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    frame = model.frames[model.getFrameId(arm.end_effector)]
    last = int(frame.parentJoint)
    radius = sum(float(np.linalg.norm(model.jointPlacements[j].translation))
                 for j in range(2, last + 1))
    radius += float(np.linalg.norm(frame.placement.translation))
    centre = np.asarray(data.oMi[1].translation)[list(arm.task.rows)].copy()
    return centre, radius


def check_reachable(
    arm: Arm, trajectory: Trajectory, samples: int = 200, seed: np.ndarray | None = None
) -> np.ndarray:
    """Check that the arm can follow the trajectory; the joint positions along it.

    Two stages: every point of a dense sampling (10 x ``samples``, plus the breakpoints:
    the square's corners) must lie inside the :func:`reach_bound` ball, then inverse
    kinematics must reach ``samples`` evenly spaced points and the breakpoints, each
    seeded with the previous solution (so the arm follows one branch along the path;
    the default seed is tried again where that fails). Reaching a point does not prove a
    controller can track it, but a point no configuration reaches certainly cannot be.

    Args:
        arm: the arm.
        trajectory: the desired path; its dimension must be the arm's task dimension.
        samples: number of evenly spaced times in [0, duration] for the IK stage (>= 2).
        seed: starting configuration of the first point [rad]; default
            :func:`default_seed`.

    Returns:
        Joint positions [rad] at the IK sample times (sorted, breakpoints included),
        shape (N, n).

    Raises:
        TrajectoryError: a wrong dimension or sample count, or a point out of reach; the
            message names the time and the point.
    """
    if not (isinstance(samples, int | np.integer) and samples >= 2):
        raise TrajectoryError(f"samples must be an integer >= 2, got {samples!r}")
    if trajectory.dim != arm.task.dim:
        raise TrajectoryError(
            f"the trajectory has {trajectory.dim} coordinates but the arm's task has "
            f"{arm.task.dim} ({', '.join(arm.task.names)})"
        )
    duration = float(trajectory.duration)
    corners = [b for b in trajectory.breakpoints if 0.0 <= b <= duration]
    centre, radius = reach_bound(arm)
    dense = np.union1d(np.linspace(0.0, duration, 10 * samples), corners)
    points, _ = trajectory.sample(dense)
    distance = np.linalg.norm(points - centre, axis=1)
    worst = int(np.argmax(distance))
    if distance[worst] > radius:
        raise TrajectoryError(
            f"the trajectory leaves the workspace at t = {dense[worst]:.6g} s: point "
            f"{np.round(points[worst], 6).tolist()} m is not reachable: it is "
            f"{distance[worst]:.6g} m from the arm's base {np.round(centre, 6).tolist()} m, "
            f"beyond its reach of {radius:.6g} m"
        )
    times = np.union1d(np.linspace(0.0, duration, samples), corners)
    points, _ = trajectory.sample(times)
    q = seed
    solutions = []
    for t, p in zip(times, points, strict=True):
        try:
            q = solve_ik(arm, p, q)
        except TrajectoryError:
            try:
                q = solve_ik(arm, p)
            except TrajectoryError as exc:
                raise TrajectoryError(f"the trajectory leaves the workspace at t = {t:.6g} s: "
                                      f"{exc}") from None
        solutions.append(q)
    return np.array(solutions)
