"""A user's own controller in its own package: the example of docs/controllers.md.

A task-space PD with constant gains, τ = Jᵀ(q) (k_p e_p + k_d e_v) + K_v (q̇ − q̇_m): Eq.
(11) of the note with K_e constant. It is one file; installed with the entry point
``[project.entry-points."flexarm.controllers"] task_pd = "flexarm_demo_plugin:TaskPD"``
it is selectable as ``controller.kind = "task_pd"``, ``flexarm simulate --controller
task_pd`` and ``flexarm sweep --controllers task_pd`` without editing flexarm.
"""

from dataclasses import dataclass
from typing import ClassVar

from flexarm.controllers import InstantController
from flexarm.parameters import parameter


@dataclass(frozen=True)
class TaskPD(InstantController):
    """Constant-gain Eq. (11), written for one instant."""

    name: ClassVar[str] = "task_pd"
    reads_dynamics: ClassVar[bool] = False  # it reads J, not M or C q̇ + g
    kp: float = parameter(5.19, "N/m", "K_p on the task position error", bound="nonnegative")
    kd: float = parameter(5.67, "N·s/m", "K_d on the task velocity error", bound="nonnegative")
    kv: float = parameter(35.0, "N·m·s/rad", "K_v of the fast term", bound="nonnegative")

    def instant(self, obs, z):
        """(τ [N·m], no state derivative, no logs) at this instant."""
        m = obs.y_ref.size // 2
        e = obs.error
        tau = obs.arm.J.T @ (self.kp * e[:m] + self.kd * e[m:]) + self.kv * (obs.dq - obs.dqm)
        return tau, (), ()
