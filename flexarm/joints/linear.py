"""The note's linear elastic joints, Eqs. (1)-(2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from flexarm.errors import JointModelError
from flexarm.joints.base import JOINT_MODELS, broadcast
from flexarm.parameters import check_parameters, parameter


@JOINT_MODELS.register
@dataclass(frozen=True)
class LinearJoints:
    """The note's linear joints, Eqs. (1)-(2): τ_s = k (q_m − q), no friction, no coupling.

    Attributes:
        stiffness: k [N·m/rad], a scalar or one per joint (note: 500 nominal, 200 soft).
        motor_inertia: J_m [kg·m²], a scalar or one per joint (note: 1).
    """

    name: ClassVar[str] = "linear"
    stiffness: float | np.ndarray = parameter(
        500.0, "N·m/rad", "k, the joint stiffness (note: 500 nominal, 200 soft)",
        bound="positive", per="joint")
    motor_inertia: float | np.ndarray = parameter(
        1.0, "kg·m²", "J_m, the motor rotor inertia (note: 1)", bound="positive", per="joint")

    def __post_init__(self) -> None:
        check_parameters(self, JointModelError)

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

    def nominal_stiffness(self) -> np.ndarray:
        """k [N·m/rad] per joint."""
        return np.asarray(self.stiffness, dtype=float)
