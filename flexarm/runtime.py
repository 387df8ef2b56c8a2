"""A flexarm controller stepped at a fixed rate, with no simulator inside.

:class:`ControllerRuntime` is what a real arm's control loop, another simulator
(:mod:`flexarm.mujoco`) or a learning agent calls: ``reset(q, qm)`` at the start, then
``step(t, measurement) -> torque`` every T = 1/f_s seconds. It holds the scenario's arm
model (Pinocchio's terms at the measured state, for the laws that read them), the bound
controller, the reference model and the path. flexarm's own sampled-data simulation
(:mod:`flexarm.sampled`) calls exactly this, so its torques are the runtime's, bit for bit.

One step at t_k, from the measurement [q, q̇, q_m, q̇_m]:

1. the velocities: measured (``velocity = "ideal"``), or estimated from the positions,
   v_k = a v_{k−1} + (1 − a)(q_k − q_{k−1}) / T (:meth:`~flexarm.sampling.Sensors.filter_gain`);
2. the observation of the closed loop (:meth:`flexarm.loop.ClosedLoop.observation`, the
   one place it is built) and the law (:meth:`~flexarm.controllers.base.Controller.law`);
3. the controller's states advance by forward Euler, x_{k+1} = x_k + T ẋ(t_k), for the
   reference model's x_m (Eq. 6) and the adaptive states z: first order, a global error
   O(T) against the continuous law (measured in docs/sampled.md); the scheme a real
   controller runs, explicit and one evaluation a step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from flexarm.controllers.base import Controller, bound, first_state, observation_row
from flexarm.errors import ControllerError, SimulationSettingsError
from flexarm.loop import Blocks, ClosedLoop
from flexarm.plant import FlexibleJointArm
from flexarm.reference import ReferenceModel
from flexarm.sampling import Control, Sensors
from flexarm.trajectory import Hold, Trajectory

if TYPE_CHECKING:
    from flexarm.controllers.base import Observation


class RunSource(Protocol):
    """What makes a run (a :class:`~flexarm.scenario.Scenario`, which sits above this module)."""

    def to_run(self) -> Any:
        """The run: plant, controller, trajectory, reference, control, sensors."""


class ControllerRuntime:
    """A bound flexarm controller, stepped from measurements (module docstring).

    Args:
        plant: the arm as the controller knows it (its model: kinematics, M and h for
            the laws that read them, the joints for those that use k and J_m).
        controller: the control law (bound here to ``plant`` and ``trajectory``).
        trajectory: the desired path; None holds the position at :meth:`reset`.
        reference: the reference model (default the note's).
        control: the rate (its delay is the actuation path's, not the runtime's).
        sensors: how velocities are measured (the encoders are the sensors', not the
            runtime's: the measurement arrives quantised).

    Attributes:
        observation: the last step's observation (stacked, one row).
        z: the controller's state the last step used; ``logs`` its logged quantities.
    """

    def __init__(self, plant: FlexibleJointArm, controller: Controller,
                 trajectory: Trajectory | None = None, reference: ReferenceModel | None = None,
                 control: Control | None = None, sensors: Sensors | None = None) -> None:
        self.plant = plant
        self.control = control or Control()
        self.sensors = sensors or Sensors()
        self.sensors.check_rate(self.control)
        self.period = self.control.period
        self.trajectory = trajectory
        self.reference = reference or ReferenceModel()
        self.controller = bound(controller, plant, trajectory)
        self._gain = self.sensors.filter_gain(self.period) if self.sensors.filtered else None
        self._loop: ClosedLoop | None = None
        self.desired: Trajectory | None = trajectory
        self.observation: Observation | None = None
        self.z = np.zeros(self.controller.state_size)
        self.logs = np.zeros(0)

    @classmethod
    def from_scenario(cls, scenario: RunSource) -> ControllerRuntime:
        """The runtime of a :class:`~flexarm.scenario.Scenario` (its ``to_run()``).

        Its arm and joints, controller, reference, path and rate: ``[control]`` gives the
        rate (absent: :class:`~flexarm.sampling.Control`'s default), ``[sensors]`` the
        velocity estimate (absent: measured velocities).
        """
        run = scenario.to_run()
        return cls(run.plant, run.controller, run.trajectory, run.reference, run.control,
                   run.sensors)

    def reset(self, q: np.ndarray, qm: np.ndarray, dq: np.ndarray | None = None,
              dqm: np.ndarray | None = None) -> None:
        """Start at t = 0 from positions q, q_m [rad] (velocities default 0).

        The reference model starts on the path's first point, the controller's state at
        its ``initial_state``, and its contract is checked there.
        """
        n = self.plant.n
        parts = [_joints(v, n, name) for v, name in ((q, "q"), (dq, "dq"), (qm, "qm"),
                                                    (dqm, "dqm"))]
        seen = np.concatenate(parts)[None]
        #: the path: the trajectory, or the measured start held
        self.desired = desired = (self.trajectory if self.trajectory is not None else
                                  Hold(self.plant.arm.forward_kinematics(parts[0])))
        self._loop = loop = ClosedLoop([Blocks(self.plant, self.controller, desired,
                                               self.reference)])
        t0 = np.zeros(1)
        x_ref = self.reference.initial_state(desired(0.0)[0])[None]
        stacked = loop.observation(t0, seen, x_ref, loop.terms(seen[:, :n], seen[:, n : 2 * n]))
        self.z = first_state(self.controller, self.plant, observation_row(stacked, 0))
        self._x_ref, self._z = x_ref, self.z[None].copy()
        self._positions = np.concatenate([parts[0], parts[2]])
        self._velocity = np.zeros(2 * n)
        self.observation = stacked
        self.logs = np.zeros(len(self.controller.log_names(self.plant)))

    def step(self, t: float, measurement: np.ndarray) -> np.ndarray:
        """The motor torque τ_k [N·m] (n,) for the measurement at t_k [s].

        Each call advances the controller's states by one period T, whatever ``t`` says:
        call it once per sample, at t_k = k T (a missed deadline is a skipped call, and
        the states fall one period behind the path).

        Args:
            t: the sample's time (the path and reference are read there).
            measurement: [q, q̇, q_m, q̇_m] (4n,) as the sensors give it; with
                ``velocity = "filtered"`` the velocity entries are not read.

        Raises:
            ControllerError: before :meth:`reset`, a time or measurement that is not finite
                numbers of the right size, or the law returned a non-finite torque.
        """
        loop = self._loop
        if loop is None:
            raise ControllerError("ControllerRuntime.step before reset(q, qm)")
        n = self.plant.n
        if not (isinstance(t, int | float | np.integer | np.floating) and np.isfinite(t)):
            raise ControllerError(f"ControllerRuntime.step: t must be a finite time [s], got "
                                  f"{t!r}")
        try:
            seen = np.array(measurement, dtype=float)
        except (TypeError, ValueError):
            seen = np.full(0, np.nan)
        if seen.shape != (4 * n,):
            raise ControllerError(
                f"ControllerRuntime.step: the measurement is [q, dq, qm, dqm], {4 * n} numbers "
                f"for {n} joints, got {measurement!r:.80}")
        read = seen if self._gain is None else np.concatenate([seen[:n], seen[2 * n : 3 * n]])
        if not np.all(np.isfinite(read)):
            raise ControllerError(f"ControllerRuntime.step: the measurement at t = {t:g} s is "
                                  f"not finite: {seen.tolist()}")
        seen = seen.reshape(1, 4 * n)
        if self._gain is not None:  # the positions' filtered backward difference
            positions = np.concatenate([seen[0, :n], seen[0, 2 * n : 3 * n]])
            a = self._gain
            self._velocity = a * self._velocity + (1 - a) * (
                (positions - self._positions) / self.period)
            self._positions = positions
            seen[0, n : 2 * n], seen[0, 3 * n :] = self._velocity[:n], self._velocity[n:]
        T = np.array([float(t)])
        obs = loop.observation(T, seen, self._x_ref, loop.terms(seen[:, :n], seen[:, n : 2 * n]))
        tau, dz, logs = self.controller.law(obs, self._z)
        if not np.isfinite(tau).all():
            c = self.controller
            raise ControllerError(f"controller {c.name!r} ({type(c).__qualname__}) returned a "
                                  f"non-finite torque {tau[0].tolist()} N·m at t = {t:.6g} s")
        self.observation, self.z, self.logs = obs, self._z[0], logs[0]
        # forward Euler of the controller's states (module docstring)
        self._x_ref = self._x_ref + self.period * obs.dy_ref
        self._z = self._z + self.period * dz
        return tau[0].copy()


def _joints(value: np.ndarray | None, n: int, name: str) -> np.ndarray:
    if value is None:
        return np.zeros(n)
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise SimulationSettingsError(
            f"reset: {name} must be {n} finite numbers, got {np.ravel(arr).tolist()}")
    return arr.copy()
