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

Gravity (Tomei 1991, Eq. 9): with gravity on, the law adds g(q_d) and moves the motor
set-point by the spring deflection that carries it, q̃_d = q_d + K̂⁻¹ g(q_d)::

    τ = K_p (q̃_d − q_m) + K_d (q̇_d − q̇_m) + g(q_d)         (regulation: − K_d q̇_m)

with K̂ the nominal joint stiffness (``stiffness``, 500 N·m/rad). Still no link
measurement: g is evaluated at the desired q_d. Without gravity (the note's space robot)
both terms are zero and the law is the note's.

q_d, q̇_d come from the closed-loop inverse kinematics of the reference-model output
(:mod:`flexarm.controllers.joint_reference`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Literal

import numpy as np

from flexarm.controllers.base import CONTROLLERS, Observation
from flexarm.controllers.joint_reference import JointSpaceController
from flexarm.parameters import parameter

if TYPE_CHECKING:
    from flexarm.plant import FlexibleJointArm

PDForm = Literal["tracking", "regulation"]
PD_FORMS: tuple[PDForm, ...] = ("tracking", "regulation")


@CONTROLLERS.register
@dataclass(frozen=True)
class PDController(JointSpaceController):
    """Tomei's motor-side PD (module docstring).

    Attributes:
        kp: K_p [N·m/rad], scalar or one per joint, > 0 (note: 3025).
        kd: K_d [N·m·s/rad], scalar or one per joint, >= 0 (note: 1000).
        form: ``"tracking"`` (default, K_d (q̇_d − q̇_m)) or ``"regulation"``
            (Tomei's literal −K_d q̇_m).
        stiffness: K̂ [N·m/rad], scalar or one per joint, > 0, for the set-point offset
            K̂⁻¹ g(q_d) (gravity only; note's nominal 500).
        joint_reference: how q_d is derived (keyword only; default CLIK, κ = 20 1/s).
    """

    name: ClassVar[str] = "pd"
    #: The motor damping K_d / J_m = 1000 1/s makes the loop stiff: LSODA needs far fewer
    #: evaluations than RK45 at the same path accuracy (docs/simulation.md).
    integration_method: ClassVar[str] = "LSODA"
    reads_dynamics: ClassVar[bool] = False  # motor-side: q_m, q̇_m and q_d (its own IK)
    kp: float | tuple[float, ...] = parameter(
        3025.0, "N·m/rad", "K_p on the motor position error (note: 3025)", bound="positive",
        per="joint")
    kd: float | tuple[float, ...] = parameter(
        1000.0, "N·m·s/rad", "K_d on the motor velocity (error) (note: 1000)",
        bound="nonnegative", per="joint")
    form: PDForm = parameter(
        "tracking", doc="tracking: K_d (q̇_d − q̇_m); regulation: Tomei's −K_d q̇_m",
        choices=PD_FORMS)
    stiffness: float | tuple[float, ...] = parameter(
        500.0, "N·m/rad", "K̂, nominal stiffness of the gravity set-point offset",
        bound="positive", per="joint")

    def instant(self, obs: Observation, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(τ [N·m] of the chosen form, ż = q̇_d, the logs) at this instant."""
        q_d = z[: self.clik.n]
        kp, kd = np.asarray(self.kp), np.asarray(self.kd)
        g = 0.0 if self._gravity is None else self._gravity.gravity_torque(q_d)
        qm_d = q_d + g / np.asarray(self.stiffness)  # = q_d without gravity
        dq_d, task_error = self.clik.velocity(obs, q_d)
        damping = -kd * obs.dqm if self.form == "regulation" else kd * (dq_d - obs.dqm)
        logs = np.append(self._base_log(obs, q_d, task_error), np.linalg.norm(q_d - obs.qm))
        return kp * (qm_d - obs.qm) + damping + g, dq_d, logs

    def log_names(self, plant: FlexibleJointArm) -> tuple[str, ...]:
        """The base's (q_d, ``joint_error``, ``ik_error``) and ``motor_error`` ‖q_d − q_m‖ [rad]."""
        return super().log_names(plant) + ("motor_error",)
