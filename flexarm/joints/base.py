"""The joint model interface, and the parameter checks every joint model shares.

A joint model tells the plant (:class:`flexarm.plant.FlexibleJointArm`) four things,
per joint: the motor rotor inertia J_m, the torque the spring transmits for a deflection
δ = q_m − q, the friction torque on the motor, and the inertial coupling between motor
and link accelerations. The linear model of the note (:mod:`.linear`) has a constant
spring, no friction and no coupling; richer models answer the same questions, so they
slot in beside it without touching the plant. Each model registers itself in
:data:`JOINT_MODELS` by its name.
"""

from __future__ import annotations

from typing import ClassVar, Protocol

import numpy as np

from flexarm.errors import JointModelError
from flexarm.parameters import per_joint
from flexarm.registry import Registry


class JointModel(Protocol):
    """What the plant needs from a joint model; arrays have shape (n,), or (N, n) in a batch.

    A joint model is a frozen dataclass whose parameters are declared on its fields
    (:mod:`flexarm.parameters`); ``name`` is its ``joints.model`` in a scenario. The closed
    loop (:mod:`flexarm.loop`) evaluates N runs at once with one object whose
    quantities are stacked per run (:func:`flexarm.stacking.stacked_fields`), (N, 1) for a
    scalar and (N, n) per joint, and the
    states (N, n): the methods must be element-wise in numpy (broadcasting, no loop over
    joints and no ``float()`` of a field) to batch. docs/joints.md has a plugin example.
    """

    name: ClassVar[str]

    @property
    def motor_inertia(self) -> np.ndarray:
        """Motor rotor inertias J_m [kg·m²] (the diagonal of J_m in Eq. 2)."""
        ...

    def for_joints(self, n: int) -> JointModel:
        """The model with every parameter broadcast to n joints (or a JointModelError)."""
        ...

    def spring_torque(self, deflection: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Torque [N·m] the joint transmits: on the link +τ_s, on the motor −τ_s.

        Args:
            deflection: δ = q_m − q [rad].
            rate: δ̇ = q̇_m − q̇ [rad/s].
        """
        ...

    def spring_energy(self, deflection: np.ndarray) -> float:
        """Potential energy [J] stored in the springs at deflection δ [rad]."""
        ...

    def motor_friction(self, dqm: np.ndarray) -> np.ndarray:
        """Friction torque [N·m] acting on the motors at motor velocity q̇_m [rad/s]."""
        ...

    def coupling(self) -> np.ndarray | None:
        """Constant motor-link inertial coupling S [kg·m²] of the full model, or None.

        With S, the plant's accelerations solve ``[[M, S], [Sᵀ, J_m]] [q̈; q̈_m] = rhs``
        (Spong's reduced model is S = 0).
        """
        ...

    def nominal_stiffness(self) -> np.ndarray:
        """The stiffness k [N·m/rad] per joint that sets the elastic time scale.

        What the scaling rule (:mod:`flexarm.tuning.scaling`) carries the note's gains by,
        ω_f = min √(k / J_m): the linear model's k, the nonlinear model's large-deflection
        k1. A model without one cannot be tuned from the scaling rule's start.
        """
        ...


#: Joint models by name (``joints.model`` in a scenario); plugins register through the
#: entry point group ``flexarm.joint_models`` (:mod:`flexarm.registry`).
JOINT_MODELS: Registry[type] = Registry("flexarm.joint_models", "joint model", JointModelError)


def broadcast(value: float | np.ndarray | tuple[float, ...], n: int, name: str) -> np.ndarray:
    """A scalar or per-joint parameter as an array of shape (n,), or a JointModelError."""
    return per_joint(value, n, name, JointModelError)
