"""What every controller is: a map from (time, measured state, reference) to motor torque.

A controller is one method, :meth:`Controller.law`: from the stacked :class:`Observation`
of N rows and their internal states z, the motor torques τ, the derivative ż of an
adaptive law's state and the logged quantities, all at once. The closed loop
(:mod:`flexarm.loop`) calls it for the right-hand side of N runs and for the output
samples of one run, so a law has one evaluation path. A law written for one instant
subclasses :class:`InstantController` and implements :meth:`InstantController.instant`.
Validation of the plant happens once, in :meth:`Controller.bind`, and the controller's
contract (sizes of its state, torque and logs) is checked once by :func:`check_contract`
before any integration starts.

Every controller declares its gains on its own fields (:mod:`flexarm.parameters`),
checked when it is made, and registers itself in :data:`CONTROLLERS` by its ``name``; one
spelling serves every law: ``kp``, ``kd`` for the proportional and derivative gains of
the slow term, ``kv`` for the fast term's damping K_v (q̇ − q̇_m).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from flexarm.arm import ArmTerms
from flexarm.errors import ControllerError, FlexarmError
from flexarm.parameters import check_parameters, check_sizes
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

    The stacked form is what :meth:`Controller.law` reads: N instants of one run, or one
    instant of N runs.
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


def observation_rows(obs: Observation, rows: slice | np.ndarray) -> Observation:
    """The rows ``rows`` (a slice or an index array) of a stacked observation, stacked."""
    a = obs.arm
    t = np.asarray(obs.t)[rows]
    return Observation(t, obs.q[rows], obs.dq[rows], obs.qm[rows], obs.dqm[rows],  # type: ignore[arg-type]
                       ArmTerms(a.M[rows], a.h[rows], a.J[rows], a.position[rows],
                                a.velocity[rows]),
                       obs.y_ref[rows], obs.dy_ref[rows], obs.p_d[rows], obs.v_d[rows])


#: What :meth:`Controller.law` returns: τ (N, n), ż (N, state_size), logs (N, k).
Outputs = tuple[np.ndarray, np.ndarray, np.ndarray]


class Controller(ABC):
    """Base of all controllers: one method, :meth:`law`, on N stacked rows.

    Subclasses are frozen dataclasses of their declared parameters
    (:mod:`flexarm.parameters`), checked here when an instance is made (a subclass with
    its own ``__post_init__`` calls this one). A law written for one instant subclasses
    :class:`InstantController` instead.

    Attributes:
        name: short name used on the command line and in output folders.
        state_size: length of the internal state z (0 for static laws).
        integration_method: the method a run of this controller uses unless told
            otherwise (:data:`flexarm.settings.METHODS`; chosen by measurement per law; a
            law that makes the closed loop stiff names an implicit or switching method).
        reads_dynamics: whether the law reads ``obs.arm.M`` or ``obs.arm.h``. Where it
            does not (False), the observations of the output samples, taken after the
            integration, carry them as NaN and Pinocchio computes only the kinematics
            there (about half the cost). The right-hand sides always have every term:
            the plant needs them. Inherited like any class attribute: a subclass that
            reads M or h where its parent does not says True. A law that says False
            wrongly and so gets non-finite outputs at the samples, or raises there, is
            evaluated again with every term; one that reads them otherwise (a comparison
            with NaN) is not detected.
    """

    name: ClassVar[str] = "controller"
    state_size: ClassVar[int] = 0
    integration_method: ClassVar[str] = "RK45"
    reads_dynamics: ClassVar[bool] = True

    def __post_init__(self) -> None:
        """Check the declared parameters (:func:`~flexarm.parameters.check_parameters`)."""
        check_parameters(self, ControllerError, f"{self.name}.")

    def bind(self, plant: FlexibleJointArm, trajectory: Trajectory | None) -> Controller:
        """Check the controller fits the plant and precompute what it needs.

        Here: every per-joint and per-axis parameter has one value or one per joint (task
        axis) of the plant (:func:`~flexarm.parameters.check_sizes`). A law that checks or
        precomputes more overrides this, calls it first, and returns the controller to
        simulate with (``self``, or a copy with what it precomputed). Raises
        :class:`~flexarm.errors.ControllerError` on a mismatch.
        """
        check_sizes(self, plant.n, ControllerError, f"{self.name}.")
        check_sizes(self, plant.arm.task.dim, ControllerError, f"{self.name}.", per="axis")
        return self

    def log_names(self, plant: FlexibleJointArm) -> tuple[str, ...]:
        """Names of the logged quantities of :meth:`law` for this plant, in order."""
        return ()

    def initial_state(self, obs: Observation) -> np.ndarray:
        """Internal state z at t = 0 (empty for static laws), from one instant's ``obs``."""
        return np.zeros(self.state_size)

    @abstractmethod
    def law(self, obs: Observation, z: np.ndarray) -> Outputs:
        """(τ [N·m] (N, n), ż (N, state_size), logs (N, len(log_names))) of N rows.

        ``obs`` is stacked (:func:`stack_observations`): row i is one instant, of one run
        (the output samples) or of N runs (a batch's right-hand side), and ``z`` is
        (N, state_size). Row i of every result depends on row i alone. Where the runs of
        a batch have controllers that differ only in their quantities (declared number
        parameters, undeclared float fields: :func:`flexarm.stacking.stacked_fields`), the
        closed loop calls :meth:`law` once, on a controller whose quantities are stacked
        per row (a scalar becomes (N, 1), k values (N, k)): a law's arithmetic on them
        broadcasts against the rows.
        """


class InstantController(Controller):
    """A controller written for one instant: :meth:`instant`, looped over the rows.

    The simple way to write a law (the plugin example, the joint-space baselines): the
    closed loop never stacks its parameters, each row is evaluated by its own run's
    controller.
    """

    @abstractmethod
    def instant(self, obs: Observation, z: np.ndarray) -> tuple[Any, Any, Any]:
        """(τ [N·m] (n,), ż (state_size,), logs (len(log_names),)) at one instant.

        ``obs`` is one instant (``t`` a float, ``q`` (n,), ...) and ``z`` is
        (state_size,); ż and the logs may be ``()`` where there are none.
        """

    def law(self, obs: Observation, z: np.ndarray) -> Outputs:
        """:meth:`instant` row by row, stacked."""
        if len(z) == 1:  # a run's right-hand side: the one row, without a list to stack
            one = _check_instant(self, self.instant(observation_row(obs, 0), z[0]))
            return tuple(np.asarray(v, dtype=float).reshape(1, -1) for v in one)  # type: ignore[return-value]
        rows = [_check_instant(self, self.instant(observation_row(obs, i), z[i]))
                for i in range(len(z))]
        return tuple(np.array([r[k] for r in rows], dtype=float).reshape(len(rows), -1)  # type: ignore[return-value]
                     for k in range(3))


def _check_instant(controller: Controller, out: Any) -> Any:
    """``out`` if :meth:`InstantController.instant` returned three values, else the error."""
    if not isinstance(out, tuple) or len(out) != 3:
        raise ControllerError(
            f"controller {controller.name!r} ({type(controller).__qualname__}): instant must "
            f"return (tau, dz, logs), with () for none, got {type(out).__name__}"
            + (f" of {len(out)}" if isinstance(out, tuple) else ""))
    return out


#: Controllers by name (``controller.kind`` in a scenario, ``flexarm simulate
#: --controller``); plugins register through the entry point group
#: ``flexarm.controllers`` (:mod:`flexarm.registry`).
CONTROLLERS: Registry[type[Controller]] = Registry(
    "flexarm.controllers", "controller", ControllerError, base=Controller)


def bound(controller: Controller, plant: FlexibleJointArm,
          trajectory: Trajectory | None) -> Controller:
    """``controller.bind(plant, trajectory)``; an error of a plugin's own code names the law."""
    try:
        return controller.bind(plant, trajectory)
    except FlexarmError:
        raise
    except Exception as exc:
        raise raised(controller, "bind", exc) from exc


def raised(controller: Controller, where: str, exc: Exception) -> ControllerError:
    """The error of a law's code that raised ``exc`` in ``where`` (the law named)."""
    return ControllerError(f"controller {controller.name!r} ({type(controller).__qualname__}) "
                           f"raised {type(exc).__name__} in {where}: {exc}")


def first_state(controller: Controller, plant: FlexibleJointArm, obs: Observation,
                *checks: Callable[[Controller, Observation, np.ndarray], None]) -> np.ndarray:
    """z(0) of a bound controller at its first instant ``obs``, its contract checked.

    :func:`check_contract`, then each of ``checks(controller, obs, z0)``; an error of the
    law's own code there names the law.
    """
    try:
        z0 = controller.initial_state(obs)
        check_contract(controller, plant, obs, z0)
        for check in checks:
            check(controller, obs, z0)
    except FlexarmError:
        raise
    except Exception as exc:
        raise raised(controller, "its first evaluation", exc) from exc
    return np.asarray(z0, dtype=float)


def law_at(controller: Controller, obs: Observation, z: np.ndarray) -> tuple[np.ndarray, ...]:
    """(τ (n,), ż (state_size,), logs) of :meth:`Controller.law` at one instant ``obs``."""
    tau, dz, logs = controller.law(stack_observations([obs]), np.asarray(z).reshape(1, -1))
    return tau[0], dz[0], logs[0]


def check_contract(controller: Controller, plant: FlexibleJointArm, obs: Observation,
                   z: np.ndarray) -> None:
    """Check a bound controller keeps its own promises, once, before integration.

    The internal state has ``state_size`` entries and :meth:`Controller.law` on the one
    row of ``obs`` (stacked) returns a torque of the plant's size, a state derivative of
    the state's and one log per name of :meth:`Controller.log_names`, τ and ż finite.

    Raises:
        ControllerError: naming the controller and what does not agree.
    """
    who = f"controller {controller.name!r} ({type(controller).__qualname__})"
    state = np.asarray(z)
    if state.shape != (controller.state_size,):
        raise ControllerError(f"{who}: initial_state has shape {state.shape}, but state_size "
                              f"is {controller.state_size}")
    names = controller.log_names(plant)
    outputs = controller.law(stack_observations([obs]), state.reshape(1, -1))
    if not isinstance(outputs, tuple) or len(outputs) != 3:
        raise ControllerError(f"{who}: law must return (tau, dz, logs), got "
                              f"{type(outputs).__name__}")
    for what, value, size in (("torque", outputs[0], plant.n),
                              ("state derivative", outputs[1], state.size),
                              ("logs", outputs[2], len(names))):
        shape = np.shape(value)
        if shape != (1, size):
            hint = f" (log_names: {', '.join(names) or 'none'})" if what == "logs" else ""
            raise ControllerError(f"{who}: law's {what} has shape {shape}, expected "
                                  f"(1, {size}) for one row{hint}")
    tau, dz = outputs[0], outputs[1]
    if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(dz))):
        raise ControllerError(f"{who}: the torque or state derivative at t = {obs.t:g} s is not "
                              f"finite: tau = {np.asarray(tau)[0].tolist()}")
