"""The composite law of the note's Eq. (11), and its non-adaptive (constant-gain) form.

    τ = Jᵀ(q) (K_p e_p + K_d e_v) + K_v (q̇ − q̇_m)                         (Eqs. 10-12)

with e_y = [e_p, e_v] = y_m − y_p the task-space tracking error of Eq. (10), K_p, K_d
diagonal (one entry per task axis) and K_v the fast term's damping of the joint
vibration. :class:`TaskComposite` is this law with the gains left to a subclass: the
note's fuzzy adaptation (:mod:`.fuzzy`, K_p(t), K_d(t) of Eqs. 13-14) or constant gains
(:class:`CompositeController`, ``controller.kind = "composite"``), the "nonadaptive
version" ref. [6] (Ulrich, Sasiadek, Barkana 2012) compares its adaptive law against, and
the yardstick for what adaptation adds.

Two extensions beyond the note (docs/arms.md), both zero on the note's arm:

* **Null-space damping** for a redundant arm (n > m joints for m task coordinates):
  τ += −K_null N q̇ with N = I − J⁺J the projector on the self-motions (J⁺ the
  pseudo-inverse; N = Nᵀ = N², so the power q̇ᵀ τ_null = −K_null ‖N q̇‖² <= 0). The task
  torques Jᵀ K_e e_y move nothing in the null space, so without it the self-motion is
  only damped through K_v (q̇ − q̇_m) and drifts. Off unless ``null_damping`` > 0, and
  skipped when n == m (the note's arm): the law is then exactly Eq. (11).
* **Gravity feed-forward** τ += g(q) (``gravity_feedforward``, on by default): at rest
  the springs then carry the links' weight, k (q_m − q) = g(q), and the slow term only
  corrects errors. Zero without gravity (the note's space robot).
"""

from __future__ import annotations

import copy
from abc import abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from flexarm.controllers.base import CONTROLLERS, Controller, Observation, Outputs
from flexarm.parameters import parameter

if TYPE_CHECKING:
    from flexarm.arm import Arm
    from flexarm.plant import FlexibleJointArm
    from flexarm.trajectory import Trajectory


@dataclass(frozen=True)
class TaskComposite(Controller):
    """Eq. (11) with the task gains K_p, K_d of :meth:`task_gains` (module docstring).

    Attributes:
        kv: K_v [N·m·s/rad] of the fast term, scalar or one per joint (note: 35).
        null_damping: K_null [N·m·s/rad] on the self-motion N q̇ of a redundant arm (>= 0;
            default 0, off; 20 damps the three-link arm's self-motion, docs/arms.md).
        gravity_feedforward: add g(q) [N·m] when the arm has gravity (default True).
    """

    kv: float | tuple[float, ...] = parameter(
        35.0, "N·m·s/rad", "K_v, damping of the fast term K_v (q̇ − q̇_m) (note: 35)",
        bound="nonnegative", per="joint")
    null_damping: float = parameter(
        0.0, "N·m·s/rad", "K_null on the self-motion of a redundant arm (0: off)",
        bound="nonnegative")
    gravity_feedforward: bool = parameter(True, doc="add g(q) when the arm has gravity")
    _gravity: Arm | None = field(default=None, init=False, repr=False, compare=False)
    _null: bool = field(default=False, init=False, repr=False, compare=False)

    @abstractmethod
    def task_gains(self, e_pos: np.ndarray, e_vel: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """(K_p [N/m], K_d [N·s/m], extra logs) for errors of shape (m,) or (N, m).

        The gains have the errors' shape; the extra logs (each of that shape) are logged
        before K_p and K_d under :meth:`extra_log_names`.
        """

    def extra_log_names(self, m: int) -> tuple[str, ...]:
        """Names of the extra logs of :meth:`task_gains`, m per array (default none)."""
        return ()

    def bind(self, plant: FlexibleJointArm, trajectory: Trajectory | None) -> Controller:
        """Check per-joint and per-axis gain sizes; switch the extensions on where they act."""
        super().bind(plant, trajectory)
        arm = plant.arm
        gravity = arm if self.gravity_feedforward and arm.has_gravity else None
        null = self.null_damping > 0 and arm.nq > arm.task.dim
        if gravity is None and not null and self._gravity is None and not self._null:
            return self
        bound = copy.copy(self)
        object.__setattr__(bound, "_gravity", gravity)
        object.__setattr__(bound, "_null", null)
        return bound

    def _extensions(self, obs: Observation) -> np.ndarray | float:
        """−K_null N q̇ + g(q) [N·m] of the rows (module docstring); 0.0 when both are off.

        N = I − J⁺J by NumPy's stacked pseudo-inverse and products, one matrix per row;
        g(q) row by row (the rows of one call share the arm, :func:`flexarm.stacking.law_groups`).
        """
        extra: np.ndarray | float = 0.0
        if self._null:
            J = obs.arm.J
            N = np.eye(J.shape[-1]) - np.linalg.pinv(J) @ J
            extra = -self.null_damping * (N @ obs.dq[..., None])[..., 0]
        if self._gravity is not None:
            extra = extra + np.array([self._gravity.gravity_torque(q) for q in obs.q])
        return extra

    def log_names(self, plant: FlexibleJointArm) -> tuple[str, ...]:
        """The extra logs, then K_p1.., K_d1.. (the diagonals)."""
        m = plant.arm.task.dim
        return (self.extra_log_names(m) + tuple(f"Kp{i + 1}" for i in range(m))
                + tuple(f"Kd{i + 1}" for i in range(m)))

    def law(self, obs: Observation, z: np.ndarray) -> Outputs:
        """τ of Eq. (11) [N·m] on the rows, no state, and the logged gains (Eqs. 10-12)."""
        a = obs.arm
        tau, kp, kd, extra = eq11(self.task_gains, obs.y_ref, a.position, a.velocity, a.J,
                                  obs.dq, obs.dqm, np.asarray(self.kv, dtype=float))
        if self._null or self._gravity is not None:
            tau = tau + self._extensions(obs)
        return tau, np.zeros((len(z), 0)), np.concatenate([*extra, kp, kd], axis=-1)


#: K_p, K_d and extra logs from the position and velocity errors (:func:`eq11`).
Gains = Callable[[np.ndarray, np.ndarray], tuple[Any, Any, tuple[Any, ...]]]


def eq11(
    gains: Gains,
    y_ref: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    J: np.ndarray,
    dq: np.ndarray,
    dqm: np.ndarray,
    kv: np.ndarray,
) -> tuple[np.ndarray, Any, Any, tuple[Any, ...]]:
    """(τ, K_p, K_d, extra logs) of Eqs. (10)-(12), the one implementation.

    τ = Jᵀ (K_p e_p + K_d e_v) + K_v (q̇ − q̇_m) with e_y = y_m − y_p (Eq. 10). Every
    array may carry leading axes: one instant ((2m,), (m, n), ...), the samples of a run
    or one instant of many runs ((N, 2m), (N, m, n), ...); the gains broadcast ((n,) or
    (N, n)). Jᵀ f is summed term by term in a fixed order, so that a row never depends
    on the other rows (a run in a batch is the same run alone, bit for bit).
    """
    m = y_ref.shape[-1] // 2
    e_pos = y_ref[..., :m] - position
    e_vel = y_ref[..., m:] - velocity
    kp, kd, extra = gains(e_pos, e_vel)
    force = kp * e_pos + kd * e_vel
    slow = J[..., 0, :] * force[..., 0, None]
    for k in range(1, m):
        slow = slow + J[..., k, :] * force[..., k, None]
    return slow + kv * (dq - dqm), kp, kd, extra


@CONTROLLERS.register
@dataclass(frozen=True)
class CompositeController(TaskComposite):
    """Eq. (11) with constant gains: the non-adaptive composite law (module docstring).

    The defaults are the fuzzy law's gains at zero error (λ(0) h: 0.0519 × 100 and
    0.0210 × 270), so that the two laws coincide where the fuzzy one adapts least.

    Attributes:
        kp: K_p [N/m], scalar or one per task axis.
        kd: K_d [N·s/m], scalar or one per task axis.
    """

    name: ClassVar[str] = "composite"
    reads_dynamics: ClassVar[bool] = False  # Eq. (11): J, p, ṗ, q̇, q̇_m (and g(q) itself)
    kp: float | tuple[float, ...] = parameter(
        5.19, "N/m", "K_p on the task position error (fuzzy floor λ1(0) h1 = 5.19)",
        bound="nonnegative", per="axis")
    kd: float | tuple[float, ...] = parameter(
        5.675, "N·s/m", "K_d on the task velocity error (fuzzy floor λ3(0) h3 = 5.675)",
        bound="nonnegative", per="axis")

    def task_gains(self, e_pos: np.ndarray, e_vel: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """The constant K_p, K_d, broadcast to the errors' shape; no extra logs."""
        shape = np.shape(e_pos)
        return (np.broadcast_to(np.asarray(self.kp, dtype=float), shape),
                np.broadcast_to(np.asarray(self.kd, dtype=float), shape), ())
