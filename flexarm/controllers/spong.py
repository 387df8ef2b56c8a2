"""Spong's (indirect adaptive) composite controller, the note's second baseline (Sec. V).

Spong, "Adaptive control of flexible joint manipulators", Systems & Control Letters 13,
1989: by singular perturbation, the elastic-joint arm of Eqs. (1)-(2) splits into a
quasi-steady-state (rigid) model and a fast boundary layer. The slow model is Eq. (1)
plus Eq. (2) with q_m = q::

    (M(q) + J_m) q̈ + C(q, q̇) q̇ + g(q) = τ_s

and the composite law is τ = τ_s + τ_f, with a Slotine–Li adaptive law on the slow model
and a damping term on the fast one (sign as in the note's Eq. 11)::

    τ_f = K_v (q̇ − q̇_m)                                   damps the deflection rate
    q̇_r = q̇_d − Λ (q − q_d),   q̈_r = q̈_d − Λ (q̇ − q̇_d),   σ = q̇ − q̇_r
    τ_s = (M̂(q) + Ĵ_m) q̈_r + Ĉ(q, q̇) q̇_r + ĝ(q) − K_d σ = Y(q, q̇, q̇_r, q̈_r) θ̂ − K_d σ

(g ≡ 0 for the note's space robot; with gravity on, ĝ is Pinocchio's g(q) and, in the
adaptive mode, part of the regressor: g is linear in the inertial parameters too.)

The note assumes "perfect approximation": the estimates are the true matrices. That is
the default here (``adaptive=False``): M from Pinocchio's CRBA, C from Pinocchio's
Christoffel-symbol Coriolis matrix (so Ṁ − 2C is skew-symmetric and, on the slow model,
d/dt(½ σᵀ (M + J_m) σ) = −σᵀ K_d σ), J_m the plant's motor inertia. Gains of the note:
Λ = diag[1] 1/s, K_d = diag[2] N·m·s/rad, K_v = diag[35] N·m·s/rad.

``adaptive=True`` (a bonus; not in the note's runs) is Slotine and Li's gradient law
θ̂̇ = −Γ Yᵀ σ, with θ̂ in the controller state. θ = [π_1 … π_n, J_m,1 … J_m,n]: the ten
inertial parameters π_j = [m, m c, I] of every link in Pinocchio's convention
(``Inertia.toDynamicParameters``) and the n motor inertias; θ̂(0) is the true θ scaled
by ``initial_estimate_scale`` (default 0.5: every parameter underestimated by 50 %).
The regressor is exact (:class:`SlotineLiRegressor`). q_d, q̇_d, q̈_d come from the
closed-loop inverse kinematics of the reference-model output
(:mod:`flexarm.controllers.joint_reference`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import pinocchio as pin

from flexarm.arm import Arm
from flexarm.controllers.base import CONTROLLERS, Observation
from flexarm.controllers.joint_reference import JointSpaceController, JointTarget
from flexarm.errors import ControllerError
from flexarm.parameters import parameter

if TYPE_CHECKING:
    from flexarm.plant import FlexibleJointArm


class SlotineLiRegressor:
    """Exact regressor of the slow model: Y θ = (M + J_m) q̈_r + C(q, q̇) q̇_r + g(q).

    Pinocchio's ``computeJointTorqueRegressor`` gives R(q, v, a) with
    R π = M(q) a + C(q, v) v + g(q) (the RNEA). Slotine–Li needs C(q, q̇) q̇_r with two *different*
    velocities. With the Christoffel C, C(q, v) w = Σ_jk Γ_ijk v_k w_j and Γ_ijk is
    symmetric in (j, k), so (v, w) ↦ C(q, v) w is a symmetric bilinear form and by
    polarisation::

        M a + C(q, v) w + g = ½ [R(q, v + w, 2a) − R(q, v, 0) − R(q, w, 0) + 3 R(q, 0, 0)] π

    (the M a term of the first is 2 M a / 2; each R carries one g, so the bracket has
    −g and 3 R(q, 0, 0) = 3 g restores +g; the fourth regressor is skipped without
    gravity). The motor part is J_m q̈_r = diag(q̈_r) J_m.

    Args:
        arm: the arm (with or without gravity).
        motor_inertia: J_m [kg·m²], shape (n,).
    """

    def __init__(self, arm: Arm, motor_inertia: np.ndarray) -> None:
        self._model = arm.model
        self._data = arm.model.createData()
        self.n = arm.nq
        self._gravity = arm.has_gravity
        links = [arm.model.inertias[j].toDynamicParameters() for j in range(1, arm.model.njoints)]
        self.true_parameters = np.concatenate(links + [np.asarray(motor_inertia, dtype=float)])

    @property
    def size(self) -> int:
        """Number of parameters p = 10 n + n."""
        return int(self.true_parameters.size)

    def __call__(
        self, q: np.ndarray, dq: np.ndarray, dq_r: np.ndarray, ddq_r: np.ndarray
    ) -> np.ndarray:
        """Y [mixed units], shape (n, p), such that Y θ is the slow-model torque [N·m]."""
        model, data = self._model, self._data
        zero = np.zeros(self.n)
        both = pin.computeJointTorqueRegressor(model, data, q, dq + dq_r, 2.0 * ddq_r).copy()
        both -= pin.computeJointTorqueRegressor(model, data, q, dq, zero)
        both -= pin.computeJointTorqueRegressor(model, data, q, dq_r, zero)
        if self._gravity:
            both += 3.0 * pin.computeJointTorqueRegressor(model, data, q, zero, zero)
        return np.hstack([0.5 * both, np.diag(ddq_r)])


@CONTROLLERS.register
@dataclass(frozen=True)
class SpongController(JointSpaceController):
    """Spong's composite controller with a Slotine–Li slow term (module docstring).

    Attributes:
        lam: Λ [1/s], scalar or one per joint, > 0 (note: 1).
        kd: K_d [N·m·s/rad] on σ, scalar or one per joint, >= 0 (note: 2).
        kv: K_v [N·m·s/rad] of the fast term, scalar or one per joint, >= 0 (note: 35).
        adaptive: False (the note's "perfect approximation": exact M, C, J_m) or True
            (Slotine–Li parameter adaptation).
        adaptation_gain: Γ (adaptive only), scalar or one per parameter (p = 11 n), > 0;
            units [param²/(N·m·s)] per parameter. Not in the note; 0.1 by measurement
            (docs/baselines.md): it lowers the error side after side on k = 500 and 200;
            with 0.3 the decrease is no longer monotone and 1 diverges on k = 500 (it
            converges on a near-rigid k = 10⁴ plant, the model Slotine–Li is made for).
        initial_estimate_scale: θ̂(0) = scale × θ (adaptive only), >= 0 (0.5: 50 % low).
        joint_reference: how q_d is derived (keyword only; default CLIK, κ = 20 1/s).
    """

    name: ClassVar[str] = "spong"
    lam: float | tuple[float, ...] = parameter(
        1.0, "1/s", "Λ, slope of the sliding variable σ = q̇ − q̇_d + Λ (q − q_d) (note: 1)",
        bound="positive", per="joint")
    kd: float | tuple[float, ...] = parameter(
        2.0, "N·m·s/rad", "K_d on σ (note: 2)", bound="nonnegative", per="joint")
    kv: float | tuple[float, ...] = parameter(
        35.0, "N·m·s/rad", "K_v, damping of the fast term K_v (q̇ − q̇_m) (note: 35)",
        bound="nonnegative", per="joint")
    adaptive: bool = parameter(
        False, doc="false: the note's exact M, C, J_m; true: Slotine–Li adaptation")
    adaptation_gain: float | tuple[float, ...] = parameter(
        0.1, "", "Γ, scalar or one per parameter (11 per joint; adaptive only)",
        bound="positive", kind="numbers")
    initial_estimate_scale: float = parameter(
        0.5, "", "θ̂(0) = scale × θ (adaptive only)", bound="nonnegative")
    _motor_inertia: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _regressor: SlotineLiRegressor | None = field(
        default=None, init=False, repr=False, compare=False
    )

    def _bind_extra(self, plant: FlexibleJointArm) -> None:
        """Take J_m from the plant; build the regressor if adaptive."""
        jm = np.asarray(plant.joints.motor_inertia, dtype=float)
        object.__setattr__(self, "_motor_inertia", np.diag(jm))
        regressor = SlotineLiRegressor(plant.arm, jm) if self.adaptive else None
        object.__setattr__(self, "_regressor", regressor)
        if regressor is not None:
            gamma = np.atleast_1d(np.asarray(self.adaptation_gain, dtype=float))
            if gamma.size not in (1, regressor.size):
                raise ControllerError(
                    f"spong.adaptation_gain (Γ): expected a scalar or {regressor.size} values "
                    f"(10 per link and 1 per motor), got {gamma.size}"
                )

    @property
    def regressor(self) -> SlotineLiRegressor:
        """The bound regressor (adaptive mode, after :meth:`bind`)."""
        regressor = self._regressor
        if regressor is None:
            raise ControllerError(
                "spong: the regressor exists only for a bound controller with adaptive=True"
            )
        return regressor

    @property
    def extra_state_size(self) -> int:
        """p = 11 n parameter estimates when adaptive, else 0."""
        return self.regressor.size if self.adaptive else 0

    def _initial_extra(self, obs: Observation) -> np.ndarray:
        """θ̂(0) = initial_estimate_scale × θ."""
        if not self.adaptive:
            return np.zeros(0)
        return self.initial_estimate_scale * self.regressor.true_parameters

    def _slow(
        self, obs: Observation, target: JointTarget, theta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(τ_s without −K_d σ, σ, Y or None) at this instant."""
        lam = np.asarray(self.lam)
        e, de = obs.q - target.q, obs.dq - target.dq
        dq_r = target.dq - lam * e
        ddq_r = target.ddq - lam * de
        sigma = de + lam * e
        if self.adaptive:
            Y = self.regressor(obs.q, obs.dq, dq_r, ddq_r)
            return Y @ theta, sigma, Y
        arm = self.clik.arm
        Mbar = obs.arm.M + self._motor_inertia
        slow = Mbar @ ddq_r + arm.coriolis_matrix(obs.q, obs.dq) @ dq_r
        if self._gravity is not None:
            slow = slow + self._gravity.gravity_torque(obs.q)
        return slow, sigma, None

    def instant(self, obs: Observation, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(τ = τ_s + τ_f [N·m], ż = [q̇_d, θ̂̇], the logs) at this instant (module docstring).

        θ̂̇ = −Γ Yᵀ σ (Slotine–Li), from the same target and regressor as τ.
        """
        n = self.clik.n
        target = self.clik.target(obs, z[:n])
        theta = z[n:]
        feedforward, sigma, Y = self._slow(obs, target, theta)
        tau = feedforward - np.asarray(self.kd) * sigma + np.asarray(self.kv) * (obs.dq - obs.dqm)
        logs: list[Any] = [self._base_log(obs, target.q, target.task_error),
                           [np.linalg.norm(sigma)]]
        if Y is None:  # not adaptive: no parameter state
            return tau, target.dq, np.concatenate(logs)
        true = self.regressor.true_parameters
        error = theta - true
        logs.append([np.linalg.norm(theta), np.linalg.norm(error) / np.linalg.norm(true),
                     np.linalg.norm(Y @ error)])
        dz = np.concatenate([target.dq, -np.asarray(self.adaptation_gain) * (Y.T @ sigma)])
        return tau, dz, np.concatenate(logs)

    def log_names(self, plant: FlexibleJointArm) -> tuple[str, ...]:
        """The base's logs and ``sigma`` ‖σ‖ [rad/s]; adaptive mode adds three more.

        ``theta_norm`` ‖θ̂‖ [mixed units], ``theta_error`` ‖θ̂ − θ‖/‖θ‖ [-] and
        ``model_error`` ‖Y (θ̂ − θ)‖ [N·m], the slow-model torque error along the motion.
        """
        names = super().log_names(plant) + ("sigma",)
        if self.adaptive:
            names += ("theta_norm", "theta_error", "model_error")
        return names
