"""The flexible-joint arm: rigid links from Pinocchio plus a joint model, Eqs. (1)-(2).

State layout (length 4n): ``x = [q, q̇, q_m, q̇_m]``, link positions [rad], link
velocities [rad/s], motor positions [rad], motor velocities [rad/s].

Equations of motion, with δ = q_m − q, τ_s the spring torque, τ_f the motor friction and
S the motor-link coupling of the joint model (:mod:`flexarm.joints`)::

    M(q) q̈ + C(q, q̇) q̇ + S q̈_m = τ_s(δ, δ̇)            (Eq. 1: M q̈ + C q̇ − k δ = 0)
    Sᵀ q̈ + J_m q̈_m           = τ − τ_s(δ, δ̇) − τ_f(q̇_m)  (Eq. 2: J_m q̈_m + k δ = τ)

With J_m diagonal, the coupled system is solved by eliminating q̈_m (the Schur complement
M − S J_m⁻¹ Sᵀ, symmetric positive definite like the whole inertia matrix)::

    (M − S J_m⁻¹ Sᵀ) q̈ = τ_s − h − S J_m⁻¹ (τ − τ_s − τ_f),   q̈_m = J_m⁻¹ (τ − τ_s − τ_f − Sᵀ q̈)

This runs in every right-hand side of a simulation, so the small solves avoid
``np.linalg.solve``'s per-call overhead (:func:`_solve_small`; a test holds both paths equal
to the full 2n × 2n solve).
"""

from __future__ import annotations

import numpy as np

from flexarm.arm import Arm, ArmTerms
from flexarm.errors import JointModelError
from flexarm.joints import JointModel
from flexarm.parameters import describe


def _cramer2(a00, a01, a10, a11, b0, b1):  # type: ignore[no-untyped-def]
    """Cramer's rule for a 2 × 2 system, on floats or element-wise on arrays.

    One formula for a run (Python floats) and a batch (arrays of N rows): IEEE
    arithmetic gives the same bits either way. Raises ``np.linalg.LinAlgError`` for a
    singular matrix, as ``np.linalg.solve`` does.
    """
    det = a00 * a11 - a01 * a10
    if np.any(det == 0.0):
        raise np.linalg.LinAlgError("Singular matrix")
    return (a11 * b0 - a01 * b1) / det, (a00 * b1 - a10 * b0) / det


def _cramer2_rows(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`_cramer2` on a batch (N, 2, 2), (N, 2), both unknowns in one pass.

    x = ([a11, a00] * [b0, b1] − [a01, a10] * [b1, b0]) / det: the same products and
    differences, element by element, as the scalar formulas (so the same bits), in five
    array operations on (N, 2) views instead of a dozen on columns and a stack.
    """
    flat = A.reshape(A.shape[0], 4)  # a00, a01, a10, a11
    det = flat[:, 0] * flat[:, 3] - flat[:, 1] * flat[:, 2]
    if not det.all():  # a zero determinant (NaN is no zero, as in _cramer2)
        raise np.linalg.LinAlgError("Singular matrix")
    return (flat[:, 3::-3] * b - flat[:, 1:3] * b[:, ::-1]) / det[:, None]


def _solve_small(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b for a small nonsingular A (n, n), b (n,), or a batch (N, n, n), (N, n).

    n = 1 and n = 2 by the explicit formulas (about a fifth of ``np.linalg.solve``'s cost
    on these sizes, where its call overhead dominates; a single system on Python floats,
    a batch element-wise); larger n by ``np.linalg.solve``. Raises
    ``np.linalg.LinAlgError`` for a singular A, as ``np.linalg.solve`` does.
    """
    n = b.shape[-1]
    if n == 2:
        if b.ndim == 1:
            (a00, a01), (a10, a11) = A.tolist()
            return np.array(_cramer2(a00, a01, a10, a11, *b.tolist()))
        return _cramer2_rows(A, b)
    if n == 1:
        if np.any(A[..., 0, 0] == 0.0):
            raise np.linalg.LinAlgError("Singular matrix")
        return b / A[..., 0]
    if b.ndim == 1:
        return np.linalg.solve(A, b)
    return np.linalg.solve(A, b[..., None])[..., 0]


def _matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x for (n, n) and (n,), or row by row for (N, n, n) and (N, n).

    Summed term by term in a fixed order, so that a row of a batch does not depend on the
    other rows (a BLAS product may block and fuse differently with the batch's size).
    """
    y = A[..., :, 0] * x[..., None, 0]
    for k in range(1, x.shape[-1]):
        y = y + A[..., :, k] * x[..., None, k]
    return y


def link_motor_accelerations(
    joints: JointModel,
    motor_inertia: np.ndarray,
    coupling: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    terms: ArmTerms,
    x: np.ndarray,
    tau: np.ndarray,
    link_torque: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(q̈, q̈_m) [rad/s²] of Eqs. (1)-(2) (module docstring), for one run or a batch.

    The one implementation of the plant's equations: :meth:`FlexibleJointArm.accelerations`
    calls it for a run (arrays (n,), ``terms`` of :meth:`~flexarm.arm.Arm.terms`), the
    closed loop (:mod:`flexarm.loop`) for N runs at once (arrays (N, n), the
    joint model's parameters stacked per run, ``terms`` of a :class:`~flexarm.terms.TermsPass`).

    Args:
        joints: the joint model (its parameters (n,) or stacked (N, n)).
        motor_inertia: J_m [kg·m²], (n,) or (N, n).
        coupling: None, or (S, S J_m⁻¹, S J_m⁻¹ Sᵀ), each (n, n) or (N, n, n).
        terms: link-side terms at (q, q̇).
        x: plant states [q, q̇, q_m, q̇_m], (4n,) or (N, 4n).
        tau: motor torques τ [N·m], (n,) or (N, n).
        link_torque: an external torque on the links [N·m], added to the right of Eq. (1)
            (a disturbance, :mod:`flexarm.disturbances`); default none.
    """
    n = motor_inertia.shape[-1]
    q, dq, qm, dqm = x[..., :n], x[..., n : 2 * n], x[..., 2 * n : 3 * n], x[..., 3 * n : 4 * n]
    spring = joints.spring_torque(qm - q, dqm - dq)
    link_rhs = spring - terms.h + link_torque
    motor_rhs = tau - spring - joints.motor_friction(dqm)
    if coupling is None:
        return _solve_small(terms.M, link_rhs), motor_rhs / motor_inertia
    # Block elimination of q̈_m (module docstring).
    S, s_over_jm, schur_offset = coupling
    ddq = _solve_small(terms.M - schur_offset, link_rhs - _matvec(s_over_jm, motor_rhs))
    return ddq, (motor_rhs - _matvec(np.swapaxes(S, -1, -2), ddq)) / motor_inertia


class FlexibleJointArm:
    """An elastic-joint arm: an :class:`~flexarm.arm.Arm` and a joint model.

    Args:
        arm: the link side (Pinocchio).
        joints: the joint model, e.g. :class:`flexarm.joints.LinearJoints`; scalar
            parameters are broadcast to the arm's joints.

    Raises:
        JointModelError: a per-joint parameter has the wrong length, or the motor-link
            coupling is not finite (a gear ratio too small for floating point).
    """

    def __init__(self, arm: Arm, joints: JointModel) -> None:
        self.arm = arm
        self.joints = joints.for_joints(arm.nq)
        self.n = arm.nq
        #: J_m [kg·m²] per motor, (n,)
        self.motor_inertia = np.asarray(self.joints.motor_inertia, dtype=float)
        self._coupling = self.joints.coupling()
        #: (S, S J_m⁻¹, S J_m⁻¹ Sᵀ), constant, or None without coupling
        self.coupling_terms: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if self._coupling is not None:
            with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                s_over_jm = self._coupling / self.motor_inertia
                terms = (self._coupling, s_over_jm, s_over_jm @ self._coupling.T)
            if not all(np.all(np.isfinite(t)) for t in terms):
                raise JointModelError(
                    f"the motor-link coupling S = J_m / r (J_m = {self.motor_inertia.tolist()} "
                    f"kg·m²) is not finite in floating point: the gear ratio is too small")
            self.coupling_terms = terms

    def __repr__(self) -> str:
        """The arm in short and the joint model with its parameters."""
        arm = self.arm
        return (f"FlexibleJointArm(arm={arm.model.name!r} ({self.n} joints, task "
                f"{', '.join(arm.task.names)}), joints={describe(self.joints)})")

    @property
    def state_size(self) -> int:
        """Length 4n of the state ``[q, q̇, q_m, q̇_m]``."""
        return 4 * self.n

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Views ``(q, dq, qm, dqm)`` of a state vector (or of an (N, 4n) array of states)."""
        n = self.n
        return x[..., :n], x[..., n : 2 * n], x[..., 2 * n : 3 * n], x[..., 3 * n : 4 * n]

    def accelerations(
        self, terms: ArmTerms, x: np.ndarray, tau: np.ndarray,
        link_torque: np.ndarray | float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Link and motor accelerations ``(q̈, q̈_m)`` [rad/s²] from Eqs. (1)-(2).

        Args:
            terms: the link-side terms at this state's (q, q̇), from ``arm.terms``.
            x: the plant state.
            tau: motor torques τ [N·m], shape (n,).
            link_torque: an external torque on the links [N·m] (n,), added to the right
                of Eq. (1) (a disturbance, :mod:`flexarm.disturbances`); default none.
        """
        return link_motor_accelerations(self.joints, self.motor_inertia, self.coupling_terms,
                                        terms, x, tau, link_torque)

    def derivative(
        self, x: np.ndarray, tau: np.ndarray, terms: ArmTerms | None = None
    ) -> np.ndarray:
        """ẋ for the plant state x under motor torques τ [N·m]."""
        q, dq, _, dqm = self.split(x)
        if terms is None:
            terms = self.arm.terms(q, dq)
        ddq, ddqm = self.accelerations(terms, x, tau)
        return np.concatenate([dq, ddq, dqm, ddqm])

    def energy(self, x: np.ndarray) -> float:
        """Total mechanical energy E [J] of the plant state x.

        The energy whose rate is the power of the motor torques less what friction and
        damping dissipate, so constant for the unforced (τ = 0), undamped plant::

            E = ½ q̇ᵀ M(q) q̇ + q̇ᵀ S q̇_m + ½ q̇_mᵀ J_m q̇_m + V_s(δ) + V_g(q)

        link and motor kinetic energy (the cross term only with a coupling S), the spring
        energy V_s(δ) of the joint model (δ = q_m − q) and the links' gravity potential
        V_g(q) (:meth:`flexarm.arm.Arm.potential_energy`, zero without gravity; its zero
        is the base frame's level, so only differences of E are meaningful in gravity).
        """
        q, dq, qm, dqm = self.split(x)
        M = self.arm.mass_matrix(q)
        kinetic = 0.5 * dq @ M @ dq + 0.5 * np.sum(self.motor_inertia * dqm**2)
        if self._coupling is not None:
            kinetic += dq @ self._coupling @ dqm
        potential = self.joints.spring_energy(qm - q) + self.arm.potential_energy(q)
        return float(kinetic + potential)
