"""The note's direct fuzzy adaptive composite controller, Eqs. (11)-(14).

    τ = Jᵀ(q) K_e(t) e_y + K_v (q̇ − q̇_m),     K_e = [K_p(t)  K_d(t)]          (Eqs. 11-12)
    K_p = diag(λ_p,i h_p),  K_d = diag(λ_d,i h_d),  one λ pair per task axis   (Eqs. 13-14)

The slow term Jᵀ K_e e_y acts on the task-space tracking error of Eq. (10); the fast term
K_v (q̇ − q̇_m) damps the joint vibration. The λ come from the fuzzy adaptation of Sec. IV
(:mod:`flexarm.fuzzy`), evaluated afresh at every instant from the current error: the
adaptation is memoryless, so the controller has no internal state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from flexarm.controllers.base import Controller, Observation
from flexarm.errors import ControllerError
from flexarm.fuzzy import FuzzyGainSchedule, note_gain_schedule

if TYPE_CHECKING:
    from flexarm.plant import FlexibleJointArm
    from flexarm.trajectory import Trajectory


@dataclass(frozen=True)
class FuzzyAdaptiveController(Controller):
    """Direct fuzzy adaptive composite controller of the note.

    Attributes:
        schedule: the fuzzy gain adaptation (input gains g, output gains h, rule bases);
            default the note's (g1 = g2 = 1.5, g3 = g4 = 0.1, h1 = h2 = 100, h3 = h4 = 270).
        fast_gain: K_v [N·m·s/rad] of the fast term, scalar or one per joint (note: 35).
    """

    name: ClassVar[str] = "fuzzy"
    schedule: FuzzyGainSchedule = field(default_factory=note_gain_schedule)
    fast_gain: float | tuple[float, ...] = 35.0

    def __post_init__(self) -> None:
        kv = np.atleast_1d(np.asarray(self.fast_gain, dtype=float))
        if not np.all(np.isfinite(kv) & (kv >= 0)):
            raise ControllerError(f"fuzzy.fast_gain (K_v) must be >= 0 N·m·s/rad, got {kv}")

    def bind(self, plant: FlexibleJointArm, trajectory: Trajectory | None) -> Controller:
        """Check that K_v has one value or one per joint."""
        kv = np.atleast_1d(np.asarray(self.fast_gain, dtype=float))
        if kv.size not in (1, plant.n):
            raise ControllerError(
                f"fuzzy.fast_gain: expected a scalar or {plant.n} values, got {kv.size}"
            )
        return self

    def log_names(self, plant: FlexibleJointArm) -> tuple[str, ...]:
        """λ_1..λ_2m (positions, then velocities, the note's order), K_p1.., K_d1.."""
        m = plant.arm.task.dim
        return (
            tuple(f"lambda{i + 1}" for i in range(2 * m))
            + tuple(f"Kp{i + 1}" for i in range(m))
            + tuple(f"Kd{i + 1}" for i in range(m))
        )

    def torque(self, obs: Observation, z: np.ndarray) -> np.ndarray:
        """τ of Eq. (11) [N·m]."""
        return self.torque_and_log(obs, z)[0]

    def log(self, obs: Observation, z: np.ndarray) -> np.ndarray:
        """λ_1..λ_2m, then the diagonals of K_p and K_d."""
        return self.torque_and_log(obs, z)[1]

    def torque_and_log(self, obs: Observation, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """τ of Eq. (11) and the logged gains, from one evaluation of the fuzzy system."""
        e = obs.error
        m = e.size // 2
        lam_p, lam_d = self.schedule.lambdas(e[:m], e[m:])
        kp = lam_p * self.schedule.position_output_gain
        kd = lam_d * self.schedule.velocity_output_gain
        slow = obs.arm.J.T @ (kp * e[:m] + kd * e[m:])
        tau = slow + np.asarray(self.fast_gain) * (obs.dq - obs.dqm)
        return tau, np.concatenate([lam_p, lam_d, kp, kd])

    def outputs(
        self, observations: Sequence[Observation], Z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`torque_and_log` at every sample in one pass of the fuzzy engine.

        The axes of all samples are independent inputs of the same per-axis systems, so
        they are evaluated as one batch of N·m axes (a test holds this equal to the
        sample-by-sample loop).
        """
        E = np.array([obs.error for obs in observations])
        N, m = E.shape[0], E.shape[1] // 2
        lam_p, lam_d = self.schedule.lambdas(E[:, :m].ravel(), E[:, m:].ravel())
        kp = lam_p.reshape(N, m) * self.schedule.position_output_gain
        kd = lam_d.reshape(N, m) * self.schedule.velocity_output_gain
        J = np.array([obs.arm.J for obs in observations])
        force = kp * E[:, :m] + kd * E[:, m:]
        dq = np.array([obs.dq - obs.dqm for obs in observations])
        tau = np.einsum("kmn,km->kn", J, force) + np.asarray(self.fast_gain) * dq
        logs = np.hstack([lam_p.reshape(N, m), lam_d.reshape(N, m), kp, kd])
        return tau, logs
