"""The reference model of Eqs. (6)-(9): the ideal closed-loop response y_m to u_m.

State ``x_m = [p_m, v_m]`` (m task positions [m], then m velocities [m/s]), output
``y_m = C_m x_m = x_m`` (Eq. 7, C_m = I), input ``u_m = [p_d, v_d]`` (Eq. 8).

Three forms are offered, because the note's Eq. (9) is not self-consistent
(docs/reference_model.md has the evidence for the default):

``"standard"`` (default)
    the second-order model p̈_m + 2ζω_n ṗ_m + ω_n² p_m = ω_n² p_d, i.e. ṗ_m = v_m and
    v̇_m = ω_n² (p_d − p_m) − 2ζω_n v_m. Its velocity output is the derivative of its
    position output.
``"printed"``
    A_m, B_m exactly as printed in Eq. (9): ṗ_m = v_d (the position states integrate the
    desired velocity and ignore v_m), v̇_m = ω_n² (p_d − p_m) − 2ζω_n v_m. Started on the
    trajectory, p_m equals p_d and v_m decays to zero.
``"tracking"``
    the second-order model that also uses the desired velocity the note puts in u_m
    (Eq. 8): ṗ_m = v_m, v̇_m = ω_n² (p_d − p_m) + 2ζω_n (v_d − v_m). On a ramp p_d = v t
    it has no lag (the error obeys the homogeneous equation); at a corner it still
    rounds the velocity step with ω_n and ζ. It is the consistent reading of the printed
    B_m, whose velocity column feeds v_d in (there into ṗ_m).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from flexarm.errors import ScenarioError
from flexarm.parameters import check_parameters, parameter

ReferenceForm = Literal["standard", "printed", "tracking"]
FORMS: tuple[ReferenceForm, ...] = ("standard", "printed", "tracking")


@dataclass(frozen=True)
class ReferenceModel:
    """Second-order reference model per task axis, Eqs. (6)-(9).

    Attributes:
        omega_n: undamped natural frequency ω_n [rad/s] (note: 10).
        zeta: damping ratio ζ [-] (note: 0.9).
        form: ``"standard"``, ``"printed"`` or ``"tracking"`` (see the module docstring).
    """

    omega_n: float = parameter(10.0, "rad/s", "ω_n, undamped natural frequency (note: 10)",
                               bound="positive")
    zeta: float = parameter(0.9, "", "ζ, damping ratio (note: 0.9)", bound="positive")
    form: ReferenceForm = parameter(
        "standard", doc="standard, printed (Eq. 9 as printed) or tracking (uses v_d)",
        choices=FORMS)

    def __post_init__(self) -> None:
        check_parameters(self, ScenarioError, "reference.")

    def matrices(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """(A_m, B_m) of Eq. (9) for m task axes, shapes (2m, 2m) and (2m, 2m).

        For m = 2 and ``form="printed"`` these are exactly the printed matrices.
        """
        eye, zero = np.eye(m), np.zeros((m, m))
        w2, d = self.omega_n**2, 2.0 * self.zeta * self.omega_n
        if self.form == "printed":
            A = np.block([[zero, zero], [-w2 * eye, -d * eye]])
            B = np.block([[zero, eye], [w2 * eye, zero]])
        elif self.form == "tracking":
            A = np.block([[zero, eye], [-w2 * eye, -d * eye]])
            B = np.block([[zero, zero], [w2 * eye, d * eye]])
        else:
            A = np.block([[zero, eye], [-w2 * eye, -d * eye]])
            B = np.block([[zero, zero], [w2 * eye, zero]])
        return A, B

    def derivative(self, x_m: np.ndarray, p_d: np.ndarray, v_d: np.ndarray) -> np.ndarray:
        """ẋ_m = A_m x_m + B_m u_m of Eq. (6), entry by entry, for one run or a batch.

        standard: ṗ_m = v_m, v̇_m = ω_n² (p_d − p_m) − 2ζω_n v_m; printed (Eq. 9 as
        printed): ṗ_m = v_d, the same v̇_m; tracking: ṗ_m = v_m, v̇_m = ω_n² (p_d − p_m) +
        2ζω_n (v_d − v_m). The same numbers as the product with
        :meth:`matrices` (a test holds them equal) without the products by zero, and
        element-wise, so that a run of a batch does not depend on the others.

        Args:
            x_m: [p_m, v_m] in m and m/s, (2m,) or (N, 2m).
            p_d: desired position [m], (m,) or (N, m) (the first half of u_m).
            v_d: desired velocity [m/s], (m,) or (N, m).

        ``omega_n`` and ``zeta`` may be arrays of shape (N, 1) (a batch of reference
        models, :mod:`flexarm.loop`).
        """
        m = p_d.shape[-1]
        p_m, v_m = x_m[..., :m], x_m[..., m:]
        w2, d = self.omega_n**2, 2.0 * self.zeta * self.omega_n
        if self.form == "tracking":
            dv = w2 * (p_d - p_m) + d * (v_d - v_m)
        else:
            dv = w2 * (p_d - p_m) - d * v_m
        return np.concatenate([v_d if self.form == "printed" else v_m, dv], axis=-1)

    def initial_state(self, p_d: np.ndarray) -> np.ndarray:
        """Start at rest on the trajectory's first point: x_m(0) = [p_d(0), 0].

        The note's arm starts from rest; a reference model started at the desired speed
        would demand an instantaneous jump of the end-effector velocity.
        """
        return np.concatenate([p_d, np.zeros_like(p_d)])
