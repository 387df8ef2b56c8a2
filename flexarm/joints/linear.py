"""The note's linear elastic joints, Eqs. (1)-(2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexarm.joints.base import broadcast, require_positive


@dataclass(frozen=True)
class LinearJoints:
    """The note's linear joints, Eqs. (1)-(2): τ_s = k (q_m − q), no friction, no coupling.

    Attributes:
        stiffness: k [N·m/rad], a scalar or one per joint (note: 500 nominal, 200 soft).
        motor_inertia: J_m [kg·m²], a scalar or one per joint (note: 1).
    """

    stiffness: float | np.ndarray = 500.0
    motor_inertia: float | np.ndarray = 1.0

    def __post_init__(self) -> None:
        k = np.atleast_1d(np.asarray(self.stiffness, dtype=float))
        jm = np.atleast_1d(np.asarray(self.motor_inertia, dtype=float))
        require_positive(k, "stiffness", "N·m/rad")
        require_positive(jm, "motor_inertia", "kg·m²")

    def for_joints(self, n: int) -> LinearJoints:
        """This model with stiffness and motor inertia as arrays of shape (n,)."""
        return LinearJoints(
            stiffness=broadcast(self.stiffness, n, "stiffness"),
            motor_inertia=broadcast(self.motor_inertia, n, "motor_inertia"),
        )

    def spring_torque(self, deflection: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """k δ [N·m], Eqs. (1)-(2)."""
        return self.stiffness * deflection

    def spring_energy(self, deflection: np.ndarray) -> float:
        """½ δᵀ k δ [J]."""
        return float(0.5 * np.sum(self.stiffness * deflection**2))

    def motor_friction(self, dqm: np.ndarray) -> np.ndarray:
        """Zero: the note's linear model has no friction."""
        return np.zeros(dqm.shape)

    def coupling(self) -> None:
        """None: the linear model neglects motor-link inertial coupling."""
        return None
