"""Tomei's PD controller on the motor side, the note's first baseline (Sec. V).

Tomei, "A simple PD controller for robots with elastic joints", IEEE Trans. Automatic
Control 36(10), 1991, regulates an elastic-joint arm to a constant set-point q_d with
motor-side feedback only::

    τ = K_p (q_d − q_m) − K_d q̇_m (+ g(q_d))                          "regulation"

The note applies it to *tracking* the square (gains K_p = diag[3025] N·m/rad,
K_d = diag[1000] N·m·s/rad) without saying how the moving q_d enters. Our default is
the tracking form, which damps the motor velocity *error*::

    τ = K_p (q_d − q_m) + K_d (q̇_d − q̇_m)                              "tracking"

Reason: against a moving set-point Tomei's −K_d q̇_m term acts as a brake; at a constant
joint speed it holds the motor a lag K_d/K_p q̇_d ≈ 0.33 s × q̇_d behind q_d, a path
offset that comes from using a regulator on a moving target, not from the PD structure.
The tracking form equals Tomei's law whenever q̇_d = 0, and it is what "PD tracking" of
a trajectory means in the flexible-joint literature; ``form="regulation"`` keeps
Tomei's literal law for comparison. Both feed back only motor-side signals (q_m, q̇_m),
which is the point of Tomei's controller: no link measurement and no model.

Gravity: g ≡ 0 for flexarm's arms (space robots), so the gravity term and the motor
set-point offset K⁻¹ g(q_d) of Tomei's paper vanish; binding to an arm with gravity is
refused (:class:`~flexarm.controllers.joint_reference.JointSpaceController`).

q_d, q̇_d come from the closed-loop inverse kinematics of the reference-model output
(:mod:`flexarm.controllers.joint_reference`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Literal

import numpy as np

from flexarm.controllers.base import Observation
from flexarm.controllers.joint_reference import JointSpaceController, check_gain, per_joint
from flexarm.errors import ControllerError

if TYPE_CHECKING:
    from flexarm.plant import FlexibleJointArm

PDForm = Literal["tracking", "regulation"]
PD_FORMS: tuple[PDForm, ...] = ("tracking", "regulation")


@dataclass(frozen=True)
class PDController(JointSpaceController):
    """Tomei's motor-side PD (module docstring).

    Attributes:
        kp: K_p [N·m/rad], scalar or one per joint, > 0 (note: 3025).
        kd: K_d [N·m·s/rad], scalar or one per joint, >= 0 (note: 1000).
        form: ``"tracking"`` (default, K_d (q̇_d − q̇_m)) or ``"regulation"``
            (Tomei's literal −K_d q̇_m).
        joint_reference: how q_d is derived (keyword only; default CLIK, κ = 20 1/s).
    """

    name: ClassVar[str] = "pd"
    #: The motor damping K_d / J_m = 1000 1/s makes the loop stiff: RK45 needs ~110 000
    #: evaluations for the note's run, LSODA ~10x fewer at the same 0.1 mm path accuracy
    #: (docs/simulation.md).
    integration_method: ClassVar[str] = "LSODA"
    kp: float | tuple[float, ...] = 3025.0
    kd: float | tuple[float, ...] = 1000.0
    form: PDForm = "tracking"

    def __post_init__(self) -> None:
        check_gain(self.kp, "pd.kp (K_p)", "N·m/rad", strict=True)
        check_gain(self.kd, "pd.kd (K_d)", "N·m·s/rad")
        if self.form not in PD_FORMS:
            raise ControllerError(f"pd.form must be one of {PD_FORMS}, got {self.form!r}")

    def _bind_extra(self, plant: FlexibleJointArm) -> None:
        """Check K_p and K_d have one value or one per joint."""
        per_joint(self.kp, plant.n, "pd.kp (K_p)")
        per_joint(self.kd, plant.n, "pd.kd (K_d)")

    def torque(self, obs: Observation, z: np.ndarray) -> np.ndarray:
        """τ [N·m] of the chosen form."""
        q_d = z[: self.joints.n]
        kp, kd = np.asarray(self.kp), np.asarray(self.kd)
        if self.form == "regulation":
            return kp * (q_d - obs.qm) - kd * obs.dqm
        dq_d = self.joints.velocity(obs, q_d)
        return kp * (q_d - obs.qm) + kd * (dq_d - obs.dqm)

    def log_names(self, plant: FlexibleJointArm) -> tuple[str, ...]:
        """The base's (q_d, ``joint_error``, ``ik_error``) and ``motor_error`` ‖q_d − q_m‖ [rad]."""
        return super().log_names(plant) + ("motor_error",)

    def log(self, obs: Observation, z: np.ndarray) -> np.ndarray:
        """Values of :meth:`log_names`."""
        target = self.joints.target(obs, z[: self.joints.n])
        motor_error = np.linalg.norm(target.q - obs.qm)
        return np.append(self._base_log(obs, target), motor_error)
