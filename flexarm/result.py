"""A simulated run as data: its samples by name, what ran, and its metrics.

:class:`SimulationResult` is what :func:`flexarm.simulate` and :func:`flexarm.simulate_many`
return and what every output takes: figures (:mod:`flexarm.output.figures`), the files of
``flexarm simulate`` (:mod:`flexarm.output.results`), animations
(:mod:`flexarm.output.animation`) and the notebook display (:mod:`flexarm.output.notebook`;
``flexarm.plot``, ``flexarm.show`` and ``flexarm.to_pandas`` are shortcuts). It imports none
of them: a result is data, and what draws it consumes it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from flexarm.errors import SimulationError
from flexarm.metrics import Metrics, evaluate

if TYPE_CHECKING:
    from flexarm.plant import FlexibleJointArm
    from flexarm.trajectory import Trajectory


@dataclass(frozen=True)
class SimulationResult:
    """A simulated run, sampled at fixed times.

    Attributes:
        t: sample times [s], (N,).
        q, dq: link positions [rad] and velocities [rad/s], (N, n).
        qm, dqm: motor positions [rad] and velocities [rad/s], (N, n).
        tau: motor torques [N·m], (N, n).
        y: end-effector output y_p = [p, ṗ] of Eq. (5) [m, m/s], (N, 2m).
        y_ref: reference-model output y_m [m, m/s], (N, 2m).
        p_d, v_d: desired position [m] and velocity [m/s], (N, m).
        z: controller internal state, (N, state_size).
        logs: the controller's logged quantities by name, each (N,).
        task_names: names of the task coordinates, e.g. ("x", "y").
        controller: the controller's name.
        wall_time_s: wall-clock time of the simulation (integration and sampling) [s].
        rhs_evaluations: number of right-hand-side evaluations.
        method: the integration method that ran: ``"RK45"`` (flexarm's Dormand–Prince,
            :mod:`flexarm.integrate`) or a :func:`scipy.integrate.solve_ivp` method.
        method_reason: why that method: ``"controller"`` (the law's declared
            ``integration_method``), ``"run"`` (the settings' ``method``), or the switch
            from RK45 to LSODA (``"stiff at t = … s"``, ``"step collapse at t = … s"``).
        plant: the plant that was simulated (its arm draws the animation), or None.
        trajectory: the desired path (:meth:`metrics` measures against it), or None.
        perturbations: with noise, disturbances or actuator limits
            (:mod:`flexarm.disturbances`), named series (N,): ``tau_cmd1..`` the
            commanded torques (``tau`` is the applied one), ``saturated`` (with limits: 1
            where a limit acts), ``noise_q1..``, ``noise_dq1..``, ``noise_qm1..``,
            ``noise_dqm1..`` the measurement noise; empty otherwise. Every other field is the
            true state.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    qm: np.ndarray
    dqm: np.ndarray
    tau: np.ndarray
    y: np.ndarray
    y_ref: np.ndarray
    p_d: np.ndarray
    v_d: np.ndarray
    z: np.ndarray
    logs: Mapping[str, np.ndarray]
    task_names: tuple[str, ...]
    controller: str
    wall_time_s: float
    rhs_evaluations: int
    method: str = "RK45"
    method_reason: str = "controller"
    plant: FlexibleJointArm | None = field(default=None, repr=False, compare=False)
    trajectory: Trajectory | None = field(default=None, repr=False, compare=False)
    perturbations: Mapping[str, np.ndarray] = field(
        default_factory=lambda: MappingProxyType({}))

    @property
    def position(self) -> np.ndarray:
        """End-effector position [m], (N, m)."""
        return self.y[:, : len(self.task_names)]

    def metrics(self) -> Metrics:
        """Overshoot per corner, path errors, extremes (:func:`flexarm.metrics.evaluate`).

        Raises:
            SimulationError: the result does not know its trajectory (``trajectory``).
        """
        if self.trajectory is None:
            raise SimulationError("this result has no trajectory to measure against; "
                                  "use flexarm.metrics.evaluate(result, trajectory)")
        return evaluate(self, self.trajectory)

    def summary(self) -> list[tuple[str, str]]:
        """The headline numbers as (label, text) rows, for the repr and the notebook.

        Duration and samples, controller, arm and joint model (when known), the overshoot
        and path errors (when the trajectory is known, :meth:`metrics`), the
        time-synchronised tracking error ‖p − p_d‖, the largest torque, the gains' range
        and the cost of the run.
        """
        t = self.t
        rows = [("controller", self.controller)]
        span = float(t[-1] - t[0]) if t.size else 0.0
        rate = f" at {(t.size - 1) / span:g} Hz" if t.size > 1 and span > 0 else ""
        rows.append(("duration", f"{span:g} s, {t.size} samples{rate}"))
        if self.plant is not None:
            arm = self.plant.arm
            rows.append(("arm", f"{arm.model.name}, {arm.nq} joints, task "
                                f"({', '.join(arm.task.names)})"))
            rows.append(("joints", type(self.plant.joints).__name__))
        if self.trajectory is not None and t.size:
            m = self.metrics()
            if m.overshoot_m is not None:
                corners = ", ".join(f"{o:.3f}" for o in m.overshoot_per_corner_m)
                rows.append(("overshoot", f"{m.overshoot_m:.4f} m (per corner: {corners} m)"))
            rows.append(("path error", f"RMS {m.rms_path_error_m:.4f} m, "
                                       f"max {m.max_path_error_m:.4f} m"))
        if t.size:
            error = np.linalg.norm(self.position - self.p_d, axis=1)
            rows.append(("tracking error ‖p − p_d‖",
                         f"RMS {np.sqrt(np.mean(error**2)):.4f} m, max {error.max():.4f} m"))
            rows.append(("max |τ|", f"{np.max(np.abs(self.tau)):.4g} N·m"))
            for prefix, unit in (("Kp", "N/m"), ("Kd", "N·s/m")):
                series = [v for k, v in self.logs.items()
                          if k.startswith(prefix) and k[2:].isdigit()]
                if series:
                    both = np.concatenate(series)
                    rows.append((prefix, f"{both.min():.4g} to {both.max():.4g} {unit}"))
        rows.append(("cost", f"{self.rhs_evaluations} evaluations in "
                             f"{self.wall_time_s:.2f} s ({self.method})"))
        return rows

    def __repr__(self) -> str:
        """One line of :meth:`summary` (the dataclass's own would print every array)."""
        return "SimulationResult(" + "; ".join(f"{k}: {v}" for k, v in self.summary()) + ")"
