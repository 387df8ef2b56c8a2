"""Inverse kinematics of the task position, by Pinocchio's closed-loop (CLIK) iteration.

Used for the default initial configuration (the arm at rest on the trajectory's first
point). Damped least squares on the task Jacobian, as in Pinocchio's inverse-kinematics
example, q ← q + J^T (J J^T + μ² I)^{-1} (p* − Ω(q)); the branch is the one the seed
selects.

Elbow branch: the default seed bends every joint after the first by +0.3 rad, so a planar
arm converges to the positive-elbow solution (q2 > 0 for the note's arm: the elbow on
the clockwise side of the line from base to tip). Pass another seed for the other branch.
"""

from __future__ import annotations

import numpy as np

from flexarm.arm import Arm
from flexarm.errors import TrajectoryError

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
