"""The rigid link side of the arm, from a URDF through Pinocchio.

Pinocchio supplies everything on the link side of Eq. (1) and the output map of
Eqs. (3)-(5): the inertia matrix M(q) (CRBA), the centrifugal-Coriolis matrix C(q, q̇),
the gravity torque g(q) (zero unless switched on), the end-effector Jacobian J(q) and the
forward kinematics Ω(q). Motors and springs are not part of the Pinocchio model (they
live in :mod:`flexarm.joints`); in particular the motor inertia is *not* put in
``model.armature``, which would add it to the link inertia.

An :class:`Arm` is built from a URDF by :func:`flexarm.load.load_arm`; :class:`ArmTerms`
are the link-side terms of one right-hand-side evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

_AXIS_ROWS = {0: (1, 2), 1: (0, 2), 2: (0, 1)}  # rotation axis -> task rows of a planar arm
_PARALLEL_TOL = 1e-9


@dataclass(frozen=True)
class TaskSpace:
    """Which rows of the world-frame linear Jacobian form the task.

    Attributes:
        rows: indices into (x, y, z) of the task coordinates; (0, 1) for the note's arm.
        names: their names, e.g. ``("x", "y")``.
    """

    rows: tuple[int, ...]
    names: tuple[str, ...]

    @property
    def dim(self) -> int:
        """Number of task coordinates m."""
        return len(self.rows)


class Arm:
    """A serial revolute arm backed by a Pinocchio model.

    Use :func:`flexarm.load.load_arm` to build one. All methods take link-side joint positions
    ``q`` [rad] and velocities ``dq`` [rad/s] as arrays of shape (nq,).

    Attributes:
        model: the Pinocchio model (``model.gravity`` zero unless loaded with gravity).
        urdf: the URDF file it was built from.
        end_effector: name of the end-effector frame.
        task: the task space (planar arms: the plane normal to their parallel axes).
        joint_names: names of the actuated joints, base to tip.
        package_dirs: folders ``package://`` mesh paths were resolved against.
        urdf_xml: the URDF text Pinocchio parsed: the checked file with continuous joints
            as revolute ones and every mesh path replaced by the absolute path it resolved
            to (build visuals from this, ``pin.buildGeomFromUrdfString``, not from the file).
    """

    def __init__(
        self,
        model: pin.Model,
        urdf: Path,
        end_effector: str,
        *,
        package_dirs: tuple[Path, ...] = (),
        urdf_xml: str | None = None,
    ) -> None:
        self.model = model
        self.urdf = urdf
        self.end_effector = end_effector
        self.package_dirs = tuple(package_dirs)
        self.urdf_xml = urdf_xml
        self._data = model.createData()
        self.frame_id = model.getFrameId(end_effector)
        """Pinocchio's id of the end-effector frame."""
        self.joint_names = tuple(model.names[1:])
        self.task = _task_space(model, self._data)
        self._rows = np.array(self.task.rows)
        self._lower = np.tril_indices(model.nq, -1)

    def __repr__(self) -> str:
        """Name, joints, end effector, task space, gravity and the URDF file."""
        gravity = "gravity " + str(self.gravity.tolist()) if self.has_gravity else "no gravity"
        return (f"Arm({self.model.name!r}, {self.nq} joints ({', '.join(self.joint_names)}), "
                f"end effector {self.end_effector!r}, task ({', '.join(self.task.names)}), "
                f"{gravity}, urdf={str(self.urdf)!r})")

    @property
    def nq(self) -> int:
        """Number of joints n."""
        return int(self.model.nq)

    @property
    def gravity(self) -> np.ndarray:
        """Gravity acceleration of the model [m/s²], world frame, shape (3,)."""
        return np.array(self.model.gravity.linear)

    @property
    def has_gravity(self) -> bool:
        """True when gravity is switched on (any non-zero component)."""
        return bool(np.any(self.model.gravity.linear != 0.0))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Link inertia matrix M(q) of Eq. (1) [kg·m²], by Pinocchio's CRBA."""
        pin.crba(self.model, self._data, q)
        return self._symmetric(self._data.M)

    def _symmetric(self, M: np.ndarray) -> np.ndarray:
        """A copy of CRBA's M with the lower triangle mirrored from the upper one.

        Pinocchio's CRBA guarantees only the upper triangle (the Python binding of some
        versions mirrors it, others do not).
        """
        M = M.copy()
        M[self._lower] = M.T[self._lower]
        return M

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Centrifugal-Coriolis matrix C(q, q̇) of Eq. (1) [kg·m²/s].

        Pinocchio's ``computeCoriolisMatrix`` uses the Christoffel factorisation, so
        Ṁ − 2C is skew-symmetric.
        """
        return pin.computeCoriolisMatrix(self.model, self._data, q, dq).copy()

    def nonlinear_effects(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, q̇) q̇ + g(q) [N·m], by Pinocchio's RNEA (g = 0 without gravity)."""
        return pin.nonLinearEffects(self.model, self._data, q, dq).copy()

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque g(q) = ∂V/∂q [N·m], shape (n,); zeros without gravity.

        The sign is that of Eq. (1) with gravity: M q̈ + C q̇ + g(q) − k δ = 0, so a
        controller compensates it by adding +g(q) to its torque.
        """
        if not self.has_gravity:
            return np.zeros(self.nq)
        return pin.computeGeneralizedGravity(self.model, self._data, q).copy()

    def potential_energy(self, q: np.ndarray) -> float:
        """Gravity potential energy of the links V_g(q) = −Σᵢ mᵢ gᵀ cᵢ(q) [J]; 0 without gravity.

        cᵢ(q) [m] is the world position of link i's centre of mass, so V_g is zero when the
        centres of mass lie in the plane through the world origin normal to g (the base
        frame of a URDF arm). Its gradient is :meth:`gravity_torque`, ∂V_g/∂q = g(q), so
        V_g is the potential of the gravity term of Eq. (1). By Pinocchio's
        ``computePotentialEnergy``.
        """
        if not self.has_gravity:
            return 0.0
        return float(pin.computePotentialEnergy(self.model, self._data, q))

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        """End-effector task position Ω(q) of Eq. (4) [m], shape (m,)."""
        pin.forwardKinematics(self.model, self._data, q)
        placement = pin.updateFramePlacement(self.model, self._data, self.frame_id)
        return placement.translation[self._rows].copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Task Jacobian J(q) of Eq. (3) [m/rad], shape (m, nq), rows in the world frame."""
        J = pin.computeFrameJacobian(
            self.model, self._data, q, self.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        # Pinocchio returns a 1-D (6,) array for a single joint: keep the (6, n) shape.
        return np.reshape(J, (6, self.model.nv))[self._rows].copy()

    def terms(self, q: np.ndarray, dq: np.ndarray) -> ArmTerms:
        """Everything one right-hand-side evaluation needs, from one Pinocchio pass.

        ``computeAllTerms`` fills M, C q̇, the joint Jacobians and the kinematics at once;
        this is the same arithmetic as the single-purpose methods above (a test holds them
        equal) at a fraction of the Python overhead. It runs in every right-hand side of a
        simulation, so it makes no avoidable temporary (docs/performance.md).
        """
        model, data, rows = self.model, self._data, self._rows
        pin.computeAllTerms(model, data, q, dq)
        M = data.M.copy()
        _mirror_upper(M, self._lower)
        placement = pin.updateFramePlacement(model, data, self.frame_id)
        # a single joint's Jacobian comes back 1-D: keep the (6, n) shape
        J = pin.getFrameJacobian(model, data, self.frame_id, _LOCAL_WORLD_ALIGNED)
        J = J.reshape(6, -1)[rows]
        # fancy indexing copies: nothing returned aliases Pinocchio's data
        return ArmTerms(M, data.nle.copy(), J, placement.translation[rows], J.dot(dq))


_LOCAL_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED  # for Arm.terms


def _mirror_upper(M: np.ndarray, lower: tuple[np.ndarray, np.ndarray]) -> None:
    """Copy the upper triangle of M onto its lower one, in place (for :meth:`Arm.terms`).

    ``lower`` holds the strictly-lower indices; for n = 2 one scalar copy is several times
    cheaper than the fancy indexing.
    """
    if M.shape[0] == 2:
        M[1, 0] = M[0, 1]
    elif M.shape[0] > 2:
        M[lower] = M.T[lower]


@dataclass(frozen=True)
class ArmTerms:
    """Link-side quantities at one (q, q̇).

    Attributes:
        M: inertia matrix M(q) [kg·m²], (n, n).
        h: C(q, q̇) q̇ + g(q) [N·m], (n,) (g = 0 without gravity).
        J: task Jacobian [m/rad], (m, n).
        position: end-effector task position [m], (m,).
        velocity: end-effector task velocity J q̇ [m/s], (m,).
    """

    M: np.ndarray
    h: np.ndarray
    J: np.ndarray
    position: np.ndarray
    velocity: np.ndarray


def _task_space(model: pin.Model, data: pin.Data) -> TaskSpace:
    """Task rows: the plane normal to the joint axes when they are all parallel to x, y or z.

    The world-frame joint axes are the angular rows of the joint Jacobian at the neutral
    configuration; any other arm gets the 3-D end-effector position.
    """
    J = pin.computeJointJacobians(model, data, pin.neutral(model))
    axes = np.reshape(J, (6, model.nv))[3:].T  # a single joint's Jacobian comes back 1-D
    first = axes[0] / np.linalg.norm(axes[0])
    parallel = all(np.linalg.norm(np.cross(first, a)) < _PARALLEL_TOL for a in axes)
    dominant = int(np.argmax(np.abs(first)))
    rows: tuple[int, ...] = (0, 1, 2)
    if parallel and abs(abs(first[dominant]) - 1.0) < _PARALLEL_TOL:
        rows = _AXIS_ROWS[dominant]
    return TaskSpace(rows=rows, names=tuple("xyz"[r] for r in rows))
