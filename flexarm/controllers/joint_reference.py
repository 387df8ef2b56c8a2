"""The desired joint trajectory q_d, q̇_d, q̈_d of the joint-space baselines.

Tomei's PD and Spong's composite controller (Sec. V of the note) act in joint space, but
the note specifies the task only in Cartesian space. They get their joint reference from
the *reference-model output* y_m = [p_m, v_m] of Eqs. (6)-(9), the signal the fuzzy
controller tracks, so that the three controllers are compared on the same target.

Closed-loop inverse kinematics (CLIK), integrated as controller state z = q_d::

    w     = ṗ_m + κ (p_m − Ω(q_d))                                  task velocity [m/s]
    q̇_d   = J⁺(q_d) w                                                joint velocity [rad/s]
    q̈_d   = J⁺ (p̈_m + κ (ṗ_m − J q̇_d) − J̇ q̇_d) + (I − J⁺J) J̇ᵀ (J Jᵀ)⁻¹ w

with J = J(q_d), J̇ = dJ/dt along q̇_d (Pinocchio's ``computeJointJacobiansTimeVariation``)
and J⁺ = Jᵀ (J Jᵀ)⁻¹, the minimum-norm right pseudo-inverse (J⁻¹ for a non-redundant
arm, m = n, where the last term vanishes). q̈_d is the exact time derivative of q̇_d: the
last term is the derivative of J⁺ itself. The task error e = p_m − Ω(q_d) obeys
ė = −κ e exactly, so Ω(q_d) tracks p_m up to the integrator's error, which κ removes.

The task signals come from the reference model: p_m = y_m[:m], ṗ_m = ẏ_m[:m] (exact for
every form), p̈_m = ẏ_m[m:] = v̇_m. With the standard and tracking forms ṗ_m = v_m, so
v̇_m *is* p̈_m and the derivation is exact. With the printed form started on the
trajectory, p_m = p_d and v_m ≡ 0, so v̇_m = 0 equals p̈_d on the straight sides of a
polygon (exact there) but not on a curved path (a circle): there q̈_d misses the term
J⁺ p̈_d, because a controller does not see the desired acceleration.

Start: q_d(0) is the inverse kinematics of p_m(0) seeded at the measured q(0), so
q_d(0) = q(0) when the arm starts on the trajectory (the simulator's default).

:class:`JointSpaceController` is the shared base of the joint-space baselines: it owns
the joint reference, keeps q_d as the first n entries of the controller state, checks
the per-joint gains and logs q_d and the joint and inverse-kinematics errors.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from flexarm.arm import Arm
from flexarm.controllers.base import Controller, InstantController, Observation
from flexarm.errors import ControllerError
from flexarm.ik import solve_ik
from flexarm.parameters import check_parameters, group, parameter

if TYPE_CHECKING:
    from flexarm.plant import FlexibleJointArm
    from flexarm.trajectory import Trajectory


@dataclass(frozen=True)
class JointTarget:
    """The desired joint motion at one instant.

    Attributes:
        q: q_d [rad], (n,).
        dq: q̇_d [rad/s], (n,).
        ddq: q̈_d [rad/s²], (n,).
        task_error: p_m − Ω(q_d) [m], (m,): how far the joint reference is from the task one.
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    task_error: np.ndarray


@dataclass(frozen=True)
class JointReference:
    """Closed-loop inverse kinematics of the reference-model output (module docstring).

    Attributes:
        gain: κ [1/s], the rate at which a drift of Ω(q_d) from p_m decays (> 0). The
            drift is only integration error, so κ barely matters; 20 1/s removes it well
            within a side of the square and adds no stiffness next to the plant's modes.
    """

    gain: float = parameter(20.0, "1/s", "κ, the CLIK drift correction rate", bound="positive")

    def __post_init__(self) -> None:
        check_parameters(self, ControllerError, "joint_reference.")

    def bind(self, arm: Arm) -> BoundJointReference:
        """The joint reference of this arm.

        Raises:
            ControllerError: the task has more coordinates than the arm has joints.
        """
        return BoundJointReference(arm, self.gain)


class BoundJointReference:
    """:class:`JointReference` for one arm; holds its own Pinocchio data as scratch space.

    Args:
        arm: the arm; its task dimension m must not exceed its number of joints n.
        gain: κ [1/s].
    """

    def __init__(self, arm: Arm, gain: float) -> None:
        n, m = arm.nq, arm.task.dim
        if m > n:
            raise ControllerError(
                f"joint reference: the task has {m} coordinates "
                f"({', '.join(arm.task.names)}) but the arm has only {n} joints; "
                "inverse kinematics needs m <= n"
            )
        self.arm = arm
        self.gain = gain
        self.n, self.m = n, m
        self._model = arm.model
        self._data = arm.model.createData()
        self._frame = arm.model.getFrameId(arm.end_effector)
        self._rows = np.array(arm.task.rows)
        self._redundant = m < n

    def initial(self, obs: Observation) -> np.ndarray:
        """q_d(0) [rad]: inverse kinematics of p_m(0), seeded at the measured q(0)."""
        return solve_ik(self.arm, obs.y_ref[: self.m], seed=obs.q)

    def _kinematics(self, q_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Ω(q_d), J(q_d)) from one Pinocchio pass."""
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data, q_d)
        placement = pin.updateFramePlacement(model, data, self._frame)
        J = pin.getFrameJacobian(model, data, self._frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return placement.translation[self._rows].copy(), J[self._rows].copy()

    def _solve(self, J: np.ndarray, w: np.ndarray, t: float, q_d: np.ndarray) -> np.ndarray:
        """J⁺ w (J⁻¹ w when m = n); a ControllerError at a singular configuration."""
        try:
            if self._redundant:
                return J.T @ np.linalg.solve(J @ J.T, w)
            return np.linalg.solve(J, w)
        except np.linalg.LinAlgError as exc:
            raise ControllerError(
                f"joint reference: the Jacobian is singular at t = {t:.6g} s, "
                f"q_d = {np.array2string(q_d, precision=4)} rad (the path passes through a "
                "singular configuration)"
            ) from exc

    def velocity(self, obs: Observation, q_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q̇_d [rad/s], the task error p_m − Ω(q_d) [m]) alone, without q̈_d."""
        m = self.m
        p, J = self._kinematics(q_d)
        e = obs.y_ref[:m] - p
        return self._solve(J, obs.dy_ref[:m] + self.gain * e, obs.t, q_d), e

    def target(self, obs: Observation, q_d: np.ndarray) -> JointTarget:
        """q_d, q̇_d, q̈_d and the task error at this instant (module docstring)."""
        m, kappa = self.m, self.gain
        p, J = self._kinematics(q_d)
        e = obs.y_ref[:m] - p
        dp_ref = obs.dy_ref[:m]
        w = dp_ref + kappa * e
        dq_d = self._solve(J, w, obs.t, q_d)
        model, data = self._model, self._data
        pin.computeJointJacobiansTimeVariation(model, data, q_d, dq_d)
        pin.updateFramePlacement(model, data, self._frame)
        dJ = pin.getFrameJacobianTimeVariation(
            model, data, self._frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )[self._rows]
        dw = obs.dy_ref[m:] + kappa * (dp_ref - J @ dq_d)
        ddq_d = self._solve(J, dw - dJ @ dq_d, obs.t, q_d)
        if self._redundant:
            # d(J⁺)/dt w = −J⁺ J̇ J⁺ w + (I − J⁺J) J̇ᵀ (J Jᵀ)⁻¹ w; the first part is in ddq_d.
            lam = np.linalg.solve(J @ J.T, w)
            jpinv_j = J.T @ np.linalg.solve(J @ J.T, J)
            ddq_d = ddq_d + (np.eye(self.n) - jpinv_j) @ (dJ.T @ lam)
        return JointTarget(q=q_d.copy(), dq=dq_d, ddq=ddq_d, task_error=e)


@dataclass(frozen=True)
class JointSpaceController(InstantController):
    """Base of controllers that track the desired joint trajectory q_d of this module.

    The controller state is z = [q_d, extra]: q_d (n entries, integrated with
    ż = q̇_d) followed by ``extra_state_size`` entries of the subclass (the parameter
    estimates of an adaptive law). :meth:`bind` builds the joint reference for the
    plant's arm. With gravity on, each baseline adds its own gravity term (Tomei's
    g(q_d) and set-point offset, Spong's ĝ(q) in the slow model).

    Attributes:
        joint_reference: how q_d is derived from the reference model (keyword only).
    """

    joint_reference: JointReference = group(
        JointReference, "the CLIK that derives q_d from the reference model", kw_only=True)
    _clik: BoundJointReference | None = field(default=None, init=False, repr=False, compare=False)
    #: the arm when it has gravity (its g(q) is the law's to compensate), else None
    _gravity: Arm | None = field(default=None, init=False, repr=False, compare=False)

    def bind(self, plant: FlexibleJointArm, trajectory: Trajectory | None) -> Controller:
        """A copy bound to the plant: joint reference built, per-joint gains checked.

        Raises:
            ControllerError: the task is larger than the joint space, or a gain has the
                wrong length.
        """
        super().bind(plant, trajectory)
        bound = copy.copy(self)
        object.__setattr__(bound, "_clik", self.joint_reference.bind(plant.arm))
        object.__setattr__(bound, "_gravity", plant.arm if plant.arm.has_gravity else None)
        bound._bind_extra(plant)
        return bound

    def _bind_extra(self, plant: FlexibleJointArm) -> None:
        """Subclass hook run on the bound copy: check gains, precompute (default nothing)."""

    @property
    def clik(self) -> BoundJointReference:
        """The bound joint reference, the CLIK of q_d (after :meth:`bind`)."""
        if self._clik is None:
            raise ControllerError(
                f"{self.name}: the controller is not bound to a plant; call "
                "bind(plant, trajectory) first (simulate() does)"
            )
        return self._clik

    @property
    def extra_state_size(self) -> int:
        """Length of the subclass's state after q_d (0 unless adaptive)."""
        return 0

    @property
    def state_size(self) -> int:  # type: ignore[override]
        """n (q_d) plus :attr:`extra_state_size`."""
        return self.clik.n + self.extra_state_size

    def initial_state(self, obs: Observation) -> np.ndarray:
        """z(0) = [q_d(0), extra(0)], q_d(0) from inverse kinematics (module docstring)."""
        return np.concatenate([self.clik.initial(obs), self._initial_extra(obs)])

    def _initial_extra(self, obs: Observation) -> np.ndarray:
        """Initial value of the subclass's state (default empty)."""
        return np.zeros(0)

    def log_names(self, plant: FlexibleJointArm) -> tuple[str, ...]:
        """q_d1..q_dn [rad], ``joint_error`` ‖q_d − q‖ [rad], ``ik_error`` ‖p_m − Ω(q_d)‖ [m]."""
        return tuple(f"qd{i + 1}" for i in range(plant.n)) + ("joint_error", "ik_error")

    @staticmethod
    def _base_log(obs: Observation, q_d: np.ndarray, task_error: np.ndarray) -> np.ndarray:
        """The values of the base's :meth:`log_names`."""
        return np.concatenate([q_d, [np.linalg.norm(q_d - obs.q), np.linalg.norm(task_error)]])
