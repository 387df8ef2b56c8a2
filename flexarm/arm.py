"""The rigid link side of the arm, from a URDF through Pinocchio.

Pinocchio supplies everything on the link side of Eq. (1) and the output map of
Eqs. (3)-(5): the inertia matrix M(q) (CRBA), the centrifugal-Coriolis matrix C(q, q̇),
the end-effector Jacobian J(q) and the forward kinematics Ω(q). Motors and springs are
not part of the Pinocchio model (they live in :mod:`flexarm.joints`); in particular the
motor inertia is *not* put in ``model.armature``, which would add it to the link inertia.

The arm is a space robot: gravity is switched off in the Pinocchio model.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from flexarm.errors import UrdfError

#: The note's arm, with point masses at the distal link ends (MISSION.md, "Arm").
DEFAULT_URDF = "two_link_planar.urdf"

_REVOLUTE = {"JointModelRZ", "JointModelRY", "JointModelRX", "JointModelRevoluteUnaligned"}
_AXIS_ROWS = {0: (1, 2), 1: (0, 2), 2: (0, 1)}  # rotation axis -> task rows of a planar arm
_PARALLEL_TOL = 1e-9


def shipped_urdf(name: str = DEFAULT_URDF) -> Path:
    """Path of a URDF shipped with flexarm (``urdf/`` of the source tree).

    Args:
        name: file name, e.g. ``"two_link_planar.urdf"`` or ``"two_link_planar_rod.urdf"``.

    Raises:
        UrdfError: no shipped URDF has that name.
    """
    folder = resources.files("flexarm") / "urdf"
    path = Path(str(folder / name))
    if not path.is_file():
        available = sorted(p.name for p in Path(str(folder)).glob("*.urdf"))
        raise UrdfError(f"no shipped URDF named {name!r}; available: {', '.join(available)}")
    return path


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

    Use :func:`load_arm` to build one. All methods take link-side joint positions
    ``q`` [rad] and velocities ``dq`` [rad/s] as arrays of shape (nq,).

    Attributes:
        model: the Pinocchio model (gravity zero).
        urdf: the URDF file it was built from.
        end_effector: name of the end-effector frame.
        task: the task space (planar arms: the plane normal to their parallel axes).
        joint_names: names of the actuated joints, base to tip.
    """

    def __init__(self, model: pin.Model, urdf: Path, end_effector: str) -> None:
        self.model = model
        self.urdf = urdf
        self.end_effector = end_effector
        self._data = model.createData()
        self._frame = model.getFrameId(end_effector)
        self.joint_names = tuple(model.names[1:])
        self.task = _task_space(model, self._data)
        self._rows = np.array(self.task.rows)
        self._lower = np.tril_indices(model.nq, -1)

    @property
    def nq(self) -> int:
        """Number of joints n."""
        return int(self.model.nq)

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
        """C(q, q̇) q̇ [N·m] (plus g(q), which is zero here), by Pinocchio's RNEA."""
        return pin.nonLinearEffects(self.model, self._data, q, dq).copy()

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        """End-effector task position Ω(q) of Eq. (4) [m], shape (m,)."""
        pin.forwardKinematics(self.model, self._data, q)
        placement = pin.updateFramePlacement(self.model, self._data, self._frame)
        return placement.translation[self._rows].copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Task Jacobian J(q) of Eq. (3) [m/rad], shape (m, nq), rows in the world frame."""
        J = pin.computeFrameJacobian(
            self.model, self._data, q, self._frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return J[self._rows].copy()

    def terms(self, q: np.ndarray, dq: np.ndarray) -> ArmTerms:
        """Everything one right-hand-side evaluation needs, from one Pinocchio pass.

        ``computeAllTerms`` fills M, C q̇, the joint Jacobians and the kinematics at once;
        this is the same arithmetic as the single-purpose methods above (a test holds them
        equal) at a fraction of the Python overhead.
        """
        model, data = self.model, self._data
        pin.computeAllTerms(model, data, q, dq)
        M = self._symmetric(data.M)
        placement = pin.updateFramePlacement(model, data, self._frame)
        J = pin.getFrameJacobian(model, data, self._frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        J = J[self._rows]
        return ArmTerms(
            M=M,
            h=data.nle.copy(),
            J=J,
            position=placement.translation[self._rows].copy(),
            velocity=J @ dq,
        )


@dataclass(frozen=True)
class ArmTerms:
    """Link-side quantities at one (q, q̇).

    Attributes:
        M: inertia matrix M(q) [kg·m²], (n, n).
        h: C(q, q̇) q̇ [N·m], (n,).
        J: task Jacobian [m/rad], (m, n).
        position: end-effector task position [m], (m,).
        velocity: end-effector task velocity J q̇ [m/s], (m,).
    """

    M: np.ndarray
    h: np.ndarray
    J: np.ndarray
    position: np.ndarray
    velocity: np.ndarray


def load_arm(urdf: str | Path | None = None, end_effector: str | None = None) -> Arm:
    """Load a serial revolute arm from a URDF into Pinocchio.

    Args:
        urdf: path of the URDF; ``None`` loads the note's arm (``urdf/two_link_planar.urdf``).
        end_effector: name of the frame whose origin is the end effector; ``None`` takes
            the last frame of the model (the tip link of the shipped URDFs).

    Returns:
        The arm, with gravity switched off (space robot).

    Raises:
        UrdfError: the file is missing or malformed, a joint is not revolute, the chain
            branches, or the end-effector frame does not exist (the message lists the
            frames that do).
    """
    path = shipped_urdf() if urdf is None else Path(urdf)
    if not path.is_file():
        raise UrdfError(f"URDF file not found: {str(path)!r}")
    try:
        model = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        raise UrdfError(f"{path}: Pinocchio cannot parse this URDF: {exc}") from exc
    if model.nq == 0:
        raise UrdfError(f"{path}: the URDF has no actuated joint")
    for j in range(1, model.njoints):
        shortname = model.joints[j].shortname()
        if shortname not in _REVOLUTE:
            raise UrdfError(
                f"{path}: joint {model.names[j]!r} is {shortname}; only revolute joints "
                "(and fixed ones) are supported"
            )
        if model.parents[j] != j - 1:
            raise UrdfError(
                f"{path}: joint {model.names[j]!r} hangs off {model.names[model.parents[j]]!r}, "
                "not the previous joint; only serial chains are supported"
            )
    frames = [f.name for f in model.frames]
    if end_effector is None:
        end_effector = frames[-1]
    elif not model.existFrame(end_effector):
        raise UrdfError(
            f"{path}: no frame named {end_effector!r}; frames are: {', '.join(frames)}"
        )
    model.gravity.linear[:] = 0.0
    return Arm(model, path, end_effector)


def _task_space(model: pin.Model, data: pin.Data) -> TaskSpace:
    """Task rows: the plane normal to the joint axes when they are all parallel to x, y or z.

    The world-frame joint axes are the angular rows of the joint Jacobian at the neutral
    configuration; any other arm gets the 3-D end-effector position.
    """
    axes = pin.computeJointJacobians(model, data, pin.neutral(model))[3:].T
    first = axes[0] / np.linalg.norm(axes[0])
    parallel = all(np.linalg.norm(np.cross(first, a)) < _PARALLEL_TOL for a in axes)
    dominant = int(np.argmax(np.abs(first)))
    if parallel and abs(abs(first[dominant]) - 1.0) < _PARALLEL_TOL:
        rows = _AXIS_ROWS[dominant]
    else:
        rows = (0, 1, 2)
    return TaskSpace(rows=rows, names=tuple("xyz"[r] for r in rows))
