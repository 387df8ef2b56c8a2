"""What every controller is: a map from (time, measured state, reference) to motor torque.

The simulator builds an :class:`Observation` once per right-hand-side evaluation and asks
the controller for τ and, for adaptive laws, the derivative of its internal state z.
Logging happens once per output sample, after integration, through :meth:`Controller.log`;
validation of the plant happens once, in :meth:`Controller.bind`, and the controller's
contract (sizes of its state, torque and logs) is checked once by :func:`check_contract`
before any integration starts.

Every controller declares its gains on its own fields (:mod:`flexarm.parameters`) and
registers itself in :data:`CONTROLLERS` by its ``name``; one spelling serves every law:
``kp``, ``kd`` for the proportional and derivative gains of the slow term, ``kv`` for
the fast term's damping K_v (q̇ − q̇_m).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from flexarm.arm import ArmTerms
from flexarm.errors import ControllerError
from flexarm.registry import Registry

if TYPE_CHECKING:
    from flexarm.plant import FlexibleJointArm
    from flexarm.trajectory import Trajectory


@dataclass(frozen=True)
class Observation:
    """Everything a controller may use at one instant.

    A *stacked* observation (:func:`stack_observations`) holds N instants, of one run or
    of N runs: every array gains a leading axis of N and ``t`` is an array (N,).

    Attributes:
        t: time [s].
        q, dq: link positions [rad] and velocities [rad/s], (n,).
        qm, dqm: motor positions [rad] and velocities [rad/s], (n,).
        arm: link-side terms at (q, q̇): M, C q̇, J, end-effector position and velocity.
        y_ref: reference-model output y_m = [p_m, v_m] of Eq. (7) [m, m/s], (2m,).
        dy_ref: its time derivative ẏ_m = A_m x_m + B_m u_m [m/s, m/s²], (2m,).
        p_d, v_d: desired task position [m] and velocity [m/s] (the input u_m), (m,).
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    qm: np.ndarray
    dqm: np.ndarray
    arm: ArmTerms
    y_ref: np.ndarray
    dy_ref: np.ndarray
    p_d: np.ndarray
    v_d: np.ndarray

    @property
    def y(self) -> np.ndarray:
        """Plant output y_p = [p, ṗ] of Eq. (5) [m, m/s], (2m,) (or (N, 2m), stacked)."""
        return np.concatenate([self.arm.position, self.arm.velocity], axis=-1)

    @property
    def error(self) -> np.ndarray:
        """Output tracking error e_y = y_m − y_p of Eq. (10) [m, m/s], (2m,)."""
        return self.y_ref - self.y


def stack_observations(observations: Sequence[Observation]) -> Observation:
    """Many observations as one whose arrays have a leading axis N (t becomes (N,)).

    The stacked form is what the batched methods read (:meth:`Controller.outputs_stacked`,
    :meth:`Controller.batch_law`): N instants of one run, or one instant of N runs.
    """
    arms = [obs.arm for obs in observations]
    fields: dict[str, Any] = {
        f: np.array([getattr(obs, f) for obs in observations])
        for f in ("q", "dq", "qm", "dqm", "y_ref", "dy_ref", "p_d", "v_d")}
    fields["t"] = np.array([obs.t for obs in observations], dtype=float)  # (N,)
    fields["arm"] = ArmTerms(*(np.array([getattr(a, f) for a in arms])
                               for f in ("M", "h", "J", "position", "velocity")))
    return Observation(**fields)


def observation_row(obs: Observation, i: int) -> Observation:
    """Row i of a stacked observation (:func:`stack_observations`), as one instant."""
    a = obs.arm
    return Observation(float(np.asarray(obs.t)[i]), obs.q[i], obs.dq[i], obs.qm[i], obs.dqm[i],
                       ArmTerms(a.M[i], a.h[i], a.J[i], a.position[i], a.velocity[i]),
                       obs.y_ref[i], obs.dy_ref[i], obs.p_d[i], obs.v_d[i])


def stack_rows(values: Sequence[Any], size: int) -> np.ndarray:
    """Per-run gains, each a scalar or ``size`` values, as the rows of one (N, size) array.

    The float values of ``np.array([np.broadcast_to(v, (size,)) for v in values])`` for
    the callers' gains (float scalars, (1,) or (size,) float arrays; a row of another
    length raises ValueError), by one row assignment per run, ~10× cheaper than a
    ``broadcast_to`` each: a batch stacks its laws' gains again whenever runs leave it.
    """
    out = np.empty((len(values), size))
    for i, value in enumerate(values):
        out[i] = value
    return out


#: τ (N, n) and ż (N, state_size) of N runs from their stacked observation and states
#: (:meth:`Controller.batch_law`).
BatchLaw = Callable[[Observation, np.ndarray], tuple[np.ndarray, np.ndarray]]


class Controller(ABC):
    """Base of all controllers.

    Subclasses are frozen dataclasses of their parameters; they implement
    :meth:`torque` and, if adaptive, set ``state_size`` and implement
    :meth:`initial_state` and :meth:`state_derivative`.

    Attributes:
        name: short name used on the command line and in output folders.
        state_size: length of the internal state z (0 for static laws).
        integration_method: the method a run of this controller uses unless told
            otherwise (:data:`flexarm.settings.METHODS`; chosen by measurement per law; a
            law that makes the closed loop stiff names an implicit or switching method).
        reads_dynamics: whether the law reads ``obs.arm.M`` or ``obs.arm.h``. Where it
            does not (False), the observations of the output samples, taken after the
            integration, carry them as NaN, and Pinocchio computes only the kinematics
            there (about half the cost: docs/performance.md, fifth pass). The right-hand sides
            always have every term: the plant needs them. Not inherited: True for every
            class whose own body does not set it (a subclass of a law that reads neither
            may read them). A test holds every registered law that says False to the
            same outputs either way. A law that says False wrongly and so gets
            non-finite outputs at the samples, or raises there, is evaluated again with
            every term; one that reads them otherwise (a comparison with NaN) is not
            detected.
    """

    name: ClassVar[str] = "controller"
    state_size: ClassVar[int] = 0
    integration_method: ClassVar[str] = "RK45"
    reads_dynamics: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "reads_dynamics" not in cls.__dict__:  # not inherited (see the class docstring)
            cls.reads_dynamics = True

    def bind(self, plant: FlexibleJointArm, trajectory: Trajectory | None) -> Controller:
        """Check the controller fits the plant and precompute what it needs.

        Returns the controller to simulate with (``self`` unless something was
        precomputed). Raises :class:`~flexarm.errors.ControllerError` on a mismatch.
        """
        return self

    def log_names(self, plant: FlexibleJointArm) -> tuple[str, ...]:
        """Names of the quantities :meth:`log` returns for this plant, in order."""
        return ()

    def initial_state(self, obs: Observation) -> np.ndarray:
        """Internal state z at t = 0 (empty for static laws)."""
        return np.zeros(self.state_size)

    @abstractmethod
    def torque(self, obs: Observation, z: np.ndarray) -> np.ndarray:
        """Motor torque τ [N·m], shape (n,)."""

    def state_derivative(self, obs: Observation, z: np.ndarray) -> np.ndarray:
        """ż of the internal state (empty for static laws)."""
        return np.zeros(self.state_size)

    def torque_and_derivative(
        self, obs: Observation, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(:meth:`torque`, :meth:`state_derivative`) together, for the right-hand side.

        The simulator calls this for a controller with internal state. Override where
        the two share work (the joint-space baselines' q̇_d, q̈_d and regressor), so it
        is done once per evaluation.
        """
        return self.torque(obs, z), self.state_derivative(obs, z)

    def log(self, obs: Observation, z: np.ndarray) -> np.ndarray:
        """Values of the logged quantities :meth:`log_names` at this instant."""
        return np.zeros(0)

    def torque_and_log(self, obs: Observation, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(:meth:`torque`, :meth:`log`) together at one instant.

        Override where the two share work (the fuzzy gains), so it is done once.
        """
        return self.torque(obs, z), self.log(obs, z)

    def outputs(
        self, observations: Sequence[Observation], Z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Torques (N, n) and logs (N, len(log_names)) at all output samples.

        The simulator calls this once after integration. The default loops over
        :meth:`torque_and_log`; a controller may vectorise it, provided the result is the
        same (tested).
        """
        pairs = [self.torque_and_log(obs, z) for obs, z in zip(observations, Z, strict=True)]
        n_logs = pairs[0][1].size if pairs else 0
        tau = np.array([p[0] for p in pairs])
        logs = np.array([p[1] for p in pairs]).reshape(len(pairs), n_logs)
        return tau, logs

    def outputs_stacked(self, obs: Observation, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`outputs` from one stacked observation of N instants (the batch's sampling).

        The default takes the rows apart and calls :meth:`outputs`; a controller whose
        ``outputs`` works on arrays overrides it (and ``outputs`` stacks and calls it).
        """
        return self.outputs([observation_row(obs, i) for i in range(np.size(obs.t))], Z)

    @classmethod
    def batch_law(cls, controllers: Sequence[Controller]) -> BatchLaw:
        """τ and ż of many runs at once, run i by ``controllers[i]`` (all bound, this class).

        The closed loop (:class:`flexarm.loop.ClosedLoop`) evaluates the right-hand sides
        of all its rows together and calls the returned function with their stacked observation
        (:func:`stack_observations`; row i is run i's instant, each run at its own time)
        and states Z (N, state_size). The default is a loop over
        :meth:`torque_and_derivative`, correct for every law; a law whose maths works on
        arrays returns a vectorised function, provided row i is exactly what
        ``controllers[i].torque_and_derivative`` gives and does not depend on the other
        rows (tested bit for bit).
        """
        laws = list(controllers)

        def loop(obs: Observation, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            pairs = [law.torque_and_derivative(observation_row(obs, i), Z[i])
                     for i, law in enumerate(laws)]
            return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])

        return loop


#: Controllers by name (``controller.kind`` in a scenario, ``flexarm simulate
#: --controller``); plugins register through the entry point group
#: ``flexarm.controllers`` (:mod:`flexarm.registry`).
CONTROLLERS: Registry[type[Controller]] = Registry(
    "flexarm.controllers", "controller", ControllerError)


def check_contract(controller: Controller, plant: FlexibleJointArm, obs: Observation,
                   z: np.ndarray) -> None:
    """Check a bound controller keeps its own promises, once, before integration.

    The internal state has ``state_size`` entries, the torque and the state derivative
    have the plant's and the state's sizes, and :meth:`Controller.log` returns one value
    per name of :meth:`Controller.log_names`, all finite at the start.

    Raises:
        ControllerError: naming the controller and what does not agree.
    """
    who = f"controller {controller.name!r} ({type(controller).__qualname__})"
    n = plant.n
    state = np.asarray(z)
    if state.shape != (controller.state_size,):
        raise ControllerError(f"{who}: initial_state has shape {state.shape}, but state_size "
                              f"is {controller.state_size}")
    tau, dz = controller.torque_and_derivative(obs, z)
    for what, value, size in (("torque", tau, n), ("state_derivative", dz, state.size)):
        shape = np.shape(value)
        if shape != (size,):
            raise ControllerError(f"{who}: {what} has shape {shape}, expected ({size},)")
    names = controller.log_names(plant)
    logs = np.asarray(controller.outputs([obs], state.reshape(1, -1))[1])
    if logs.shape != (1, len(names)):
        raise ControllerError(
            f"{who}: log_names promises {len(names)} values ({', '.join(names) or 'none'}) but "
            f"log returns {logs.size}")
    if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(dz))):
        raise ControllerError(f"{who}: the torque or state derivative at t = {obs.t:g} s is not "
                              f"finite: tau = {np.asarray(tau).tolist()}")
