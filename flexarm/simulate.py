"""Closed-loop simulation of one run: what a run is, and everything before integrating it.

A :class:`Run` is a plant, a controller, a trajectory, the settings
(:class:`~flexarm.settings.SimulationSettings`) and the run's start and perturbations.
:func:`prepare` checks it, finds its start, binds its controller, wires its blocks
(:class:`~flexarm.loop.Blocks`) and cuts it into pieces; :mod:`flexarm.drive` integrates
prepared runs, alone (:func:`simulate`, a batch of one) or among others
(:func:`flexarm.batch.simulate_many`), by one path. The result names the method that ran
and why (``method``, ``method_reason``).

The trajectory's breakpoints (corners of the square, the end of the lap) and a
disturbance's switches split the integration into smooth pieces (:func:`_pieces`), so no
step straddles a jump of the desired velocity.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flexarm.controllers.base import Controller, bound, first_state, observation_row
from flexarm.disturbances import (
    Actuators,
    BoundPerturbations,
    Disturbance,
    SensorNoise,
    bind_perturbations,
)
from flexarm.drive import Outcome, Prepared, alone, integrate
from flexarm.errors import (
    ControllerError,
    SimulationError,
    SimulationSettingsError,
)
from flexarm.ik import check_reachable, default_seed, solve_ik
from flexarm.integrate import Problem
from flexarm.loop import Blocks, ClosedLoop
from flexarm.mujoco import check_plant, run_mujoco
from flexarm.plant import FlexibleJointArm
from flexarm.reference import ReferenceModel
from flexarm.result import SimulationResult
from flexarm.runtime import ControllerRuntime
from flexarm.sampled import Sampler
from flexarm.sampling import Control, Sensors
from flexarm.settings import SimulationSettings
from flexarm.stacking import check_stacking
from flexarm.trajectory import Hold, Trajectory, separated


@dataclass(frozen=True)
class Run:
    """One run: what :func:`simulate` integrates.

    Attributes:
        plant: the flexible-joint arm.
        controller: the control law.
        trajectory: the desired path; None holds the start point.
        settings: the integration and sampling (:class:`~flexarm.settings.SimulationSettings`).
        q0: initial link positions [rad]; default on the trajectory's first point
            (inverse kinematics on ``settings.elbow``'s branch, :mod:`flexarm.ik`).
        dq0: initial link velocities [rad/s]; default 0 (at rest).
        qm0: initial motor positions [rad]; default q0 (unloaded springs) or, with
            gravity, q0 + δ with the springs carrying the links' weight, τ_s(δ, 0) = g(q0).
        dqm0: initial motor velocities [rad/s]; default 0.
        reference: the reference model of Eqs. (6)-(9); default the note's.
        noise: measurement noise the controller sees.
        disturbance: external force and torque on the links (its switches are breakpoints).
        actuators: motor torque limits.
        control: the control rate and delay (:mod:`flexarm.sampling`); None: the note's
            continuous law.
        sensors: encoders and the velocity estimate (needs ``control``); None: exact.
    """

    plant: FlexibleJointArm
    controller: Controller
    trajectory: Trajectory | None = None
    settings: SimulationSettings = SimulationSettings()
    q0: np.ndarray | None = None
    dq0: np.ndarray | None = None
    qm0: np.ndarray | None = None
    dqm0: np.ndarray | None = None
    reference: ReferenceModel | None = None
    noise: SensorNoise | None = None
    disturbance: Disturbance | None = None
    actuators: Actuators | None = None
    control: Control | None = None
    sensors: Sensors | None = None


def simulate(
    plant: FlexibleJointArm,
    controller: Controller,
    trajectory: Trajectory | None = None,
    settings: SimulationSettings | None = None,
    *,
    q0: np.ndarray | None = None,
    dq0: np.ndarray | None = None,
    qm0: np.ndarray | None = None,
    dqm0: np.ndarray | None = None,
    reference: ReferenceModel | None = None,
    noise: SensorNoise | None = None,
    disturbance: Disturbance | None = None,
    actuators: Actuators | None = None,
    control: Control | None = None,
    sensors: Sensors | None = None,
    progress: Callable[[str, float, float], None] | None | bool = None,
    **changes: Any,
) -> SimulationResult:
    """Integrate the closed loop and sample it.

    Args:
        plant: the flexible-joint arm.
        controller: the control law.
        trajectory: the desired path; None holds the start point.
        settings: the integration and sampling; default
            :class:`~flexarm.settings.SimulationSettings`'s defaults.
        q0: initial link positions [rad] (default: :class:`Run`'s).
        dq0: initial link velocities [rad/s] (default 0).
        qm0: initial motor positions [rad] (default: :class:`Run`'s).
        dqm0: initial motor velocities [rad/s] (default 0).
        reference: the reference model (default the note's).
        noise: measurement noise the controller sees.
        disturbance: external force and torque on the links.
        actuators: motor torque limits.
        control: a control rate and delay: the law runs at the samples, its torque held
            (:mod:`flexarm.sampled`); None: the note's continuous law.
        sensors: encoders and the velocity estimate of a run with ``control``.
        progress: called as ``progress(phase, t, duration)`` with the simulated time
            reached [s]: phase ``"integrating"`` at every breakpoint and every 10 000
            right-hand-side evaluations, then ``"sampling"`` after every 10 000 output
            samples evaluated; None or False for none.
        changes: fields of the settings to change (``duration=2.0, rtol=1e-6``).

    Raises:
        SimulationSettingsError: bad settings or initial state, or too many samples.
        SimulationError: an integrator failure, divergence (NaN or blow-up), a
            right-hand side that raised, or a step-size collapse under LSODA (RK45's
            collapse moves the run to LSODA first); the message gives time and state.
        EvaluationBudgetError: more than ``settings.max_evaluations`` evaluations.
        TrajectoryError: a point of the trajectory is not reachable, or only near a
            singular configuration (:func:`flexarm.ik.check_reachable`, before integrating).
        ControllerError: the controller does not fit the plant.
    """
    if settings is not None and not isinstance(settings, SimulationSettings):
        raise TypeError(f"simulate()'s fourth argument is the settings, a SimulationSettings, "
                        f"got {settings!r}: give duration=... (or settings=SimulationSettings"
                        f"(duration=...))")
    if progress is False:  # simulate_many's spelling of "no progress"
        progress = None
    if progress is not None and not callable(progress):
        raise TypeError(f"simulate()'s progress is a function progress(phase, t, duration) "
                        f"or None, got {progress!r}")
    settings = settings or SimulationSettings()
    if changes:
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(settings)})
        if unknown:
            raise TypeError(
                f"simulate() got an unexpected keyword argument {unknown[0]!r}; the settings "
                f"are {', '.join(f.name for f in dataclasses.fields(settings))}")
        settings = replace(settings, **changes)
    return simulate_run(Run(plant, controller, trajectory, settings, q0, dq0, qm0, dqm0,
                            reference, noise, disturbance, actuators, control, sensors),
                        progress)


def simulate_run(run: Run, progress: Callable[[str, float, float], None] | None = None
                 ) -> SimulationResult:
    """:func:`simulate` of a :class:`Run` (``progress`` as there); raises its errors."""
    prepared = prepare(run, progress=progress)
    outcomes: list[Outcome] = []
    if prepared.method == "RK45":
        integrate([prepared], lambda _, outcome: outcomes.append(outcome))
    else:
        outcomes.append(separately(prepared))
    outcome = outcomes[0]
    if outcome.error is not None:
        raise outcome.error
    assert outcome.result is not None
    return outcome.result


#: The most controller samples of one run (each a step of the controller).
MAX_CONTROL_SAMPLES = 10_000_000


def separately(p: Prepared) -> Outcome:
    """A prepared run integrated on its own: by MuJoCo (``settings.engine``), else scipy."""
    if p.settings.engine == "mujoco":
        return run_mujoco(p)
    return alone(p, p.method, p.reason)


def prepare(run: Run, reachable: Callable[..., object] = check_reachable,
            progress: Callable[[str, float, float], None] | None = None) -> Prepared:
    """Everything before integrating a run: its checks, start, loop and pieces.

    ``reachable`` checks the trajectory (the batch passes one that checks each arm and
    trajectory once).
    """
    plant, trajectory, settings = run.plant, run.trajectory, run.settings
    _check_types(run)
    n, m = plant.n, plant.arm.task.dim
    reference = ReferenceModel() if run.reference is None else run.reference
    duration = settings.duration
    if duration is None:
        duration = trajectory.duration if trajectory is not None else 60.0
    samples = settings.samples(duration)
    if trajectory is not None and trajectory.dim != m:
        raise SimulationSettingsError(
            f"the trajectory has {trajectory.dim} coordinates but the arm's task has {m} "
            f"({', '.join(plant.arm.task.names)})")
    q_start = _initial(run.q0, n, "q0")
    if trajectory is not None:
        # fail before integrating; along the branch the run starts on
        p0 = trajectory(0.0)[0]
        seed = q_start if q_start is not None else default_seed(plant.arm, p0, settings.elbow)
        reachable(plant.arm, trajectory, seed=seed,
                  singularity_margin=settings.singularity_margin)
    if q_start is None:
        q_start = (np.zeros(n) if trajectory is None else
                   solve_ik(plant.arm, p0, default_seed(plant.arm, p0, settings.elbow)))
    desired = trajectory if trajectory is not None else Hold(plant.arm.forward_kinematics(q_start))
    x0_plant = np.concatenate([
        q_start,
        _or_zeros(_initial(run.dq0, n, "dq0"), n),
        _loaded(plant, q_start) if run.qm0 is None else _initial(run.qm0, n, "qm0"),
        _or_zeros(_initial(run.dqm0, n, "dqm0"), n),
    ])
    perturbations = bind_perturbations(plant.arm, run.noise, run.disturbance, run.actuators)
    if run.control is not None or settings.engine == "mujoco":
        return _prepare_sampled(run, x0_plant, duration, samples, reference, perturbations,
                                progress)
    if run.sensors is not None:
        raise SimulationSettingsError(
            "[sensors] needs [control]: the sensors are read at the control rate (give "
            "control = Control(rate=...), or a [control] section)")
    controller = bound(run.controller, plant, trajectory)
    method = settings.method or controller.integration_method
    reason = "controller" if settings.method is None else "run"
    blocks = Blocks(plant, controller, desired, reference, perturbations,
                    runaway_torque=_runaway(settings))
    loop = ClosedLoop([blocks])
    t0 = np.zeros(1)
    seen = loop.measure(t0, x0_plant[None])
    obs0 = observation_row(loop.observation(
        t0, seen, reference.initial_state(desired(0.0)[0])[None],
        loop.terms(seen[:, :n], seen[:, n : 2 * n])), 0)
    z0 = first_state(controller, plant, obs0, check_stacking)
    x0 = np.concatenate([x0_plant, obs0.y_ref, z0])
    switches = desired.breakpoints + (perturbations.breakpoints if perturbations else ())
    cuts, inputs = _pieces(switches, duration)
    problem = Problem(x0, cuts, inputs, samples, settings.rtol, settings.atol)
    return Prepared(settings, blocks, problem, method, reason, duration, _tick(progress, duration))


def _prepare_sampled(run: Run, x0_plant: np.ndarray, duration: float, samples: np.ndarray,
                     reference: ReferenceModel, perturbations: BoundPerturbations | None,
                     progress: Callable[[str, float, float], None] | None) -> Prepared:
    """:func:`prepare`'s end for a run with a control rate (:mod:`flexarm.sampled`).

    The plant is integrated by RK45 unless ``settings.method`` says otherwise (the law's
    ``integration_method`` is for its continuous loop; between samples the plant moves
    under a held torque).
    """
    control, sensors, settings = run.control or Control(), run.sensors or Sensors(), run.settings
    if settings.engine == "mujoco":
        check_plant(run.plant)
        if settings.method is not None:
            raise SimulationSettingsError(
                f'simulation.method = {settings.method!r} is for flexarm\'s engine; '
                f'simulation.engine = "mujoco" steps with MuJoCo\'s RK4 (remove the method)')
        if run.disturbance is not None:
            raise SimulationSettingsError(
                'simulation.engine = "mujoco" runs without [disturbance] (its link-side '
                "forces are flexarm's; remove the section or use engine = \"flexarm\")")
        if settings.runaway_torque is not None:
            raise SimulationSettingsError(
                'simulation.runaway_torque is a check of flexarm\'s engine; remove it or use '
                'engine = "flexarm"')
    if not duration * control.rate <= MAX_CONTROL_SAMPLES:
        raise SimulationSettingsError(
            f"control.rate {control.rate:g} Hz over {duration:g} s is {duration * control.rate:.3g}"
            f" samples of the controller; at most {MAX_CONTROL_SAMPLES:.0e} a run (a lower "
            f"rate or a shorter run)")
    if not control.delay < duration:
        raise SimulationSettingsError(
            f"control.delay must be shorter than the run ({duration:g} s), got "
            f"{control.delay:g} s")
    runtime = ControllerRuntime(run.plant, run.controller, run.trajectory, reference,
                                control, sensors)
    sampler = Sampler(runtime, control, sensors, perturbations, duration, samples)
    switches = (run.trajectory.breakpoints if run.trajectory is not None else ()) + (
        perturbations.breakpoints if perturbations else ())
    cuts, inputs = _pieces(switches + sampler.switches(), duration)
    held = sampler.start(np.asarray(cuts), x0_plant)
    assert runtime.desired is not None  # set by start's reset
    blocks = Blocks(run.plant, runtime.controller, runtime.desired, reference, perturbations,
                    sampled=True, runaway_torque=_runaway(settings))
    problem = Problem(np.concatenate([x0_plant, held]), cuts, inputs, samples, settings.rtol,
                      settings.atol, sampler.events, carry=True)
    method, reason = ((settings.method, "run") if settings.method else ("RK45", "sampled"))
    if settings.engine == "mujoco":
        method, reason = "MuJoCo RK4", "engine"
    return Prepared(settings, blocks, problem, method, reason, duration,
                    _tick(progress, duration), sampler)


def _runaway(settings: SimulationSettings) -> float:
    return math.inf if settings.runaway_torque is None else float(settings.runaway_torque)


def _tick(progress: Callable[[str, float, float], None] | None, duration: float
          ) -> Callable[[str, float], None] | None:
    return None if progress is None else (lambda phase, t: progress(phase, t, duration))


def _check_types(run: Run) -> None:
    """The kinds of a run's fields, each a one-line error naming what was given."""
    for name, value, kind, error in (
            ("plant", run.plant, FlexibleJointArm, SimulationSettingsError),
            ("controller", run.controller, Controller, ControllerError),
            ("settings", run.settings, SimulationSettings, SimulationSettingsError)):
        if not isinstance(value, kind):
            raise error(f"the run's {name} must be a {kind.__name__}, got "
                        f"{type(value).__name__} {value!r:.80}")
    if isinstance(run.trajectory, SimulationSettings):
        raise SimulationSettingsError(
            "the run's trajectory is a SimulationSettings: the settings come fourth "
            "(simulate(plant, controller, trajectory, settings)) or as settings=...")


def _pieces(switches: tuple[float, ...], duration: float
            ) -> tuple[list[float], list[tuple[float, float]]]:
    """The run's pieces: their cuts, and the times each piece reads its inputs at.

    The cuts are 0, the switches inside (0, duration) and the duration. A switch not
    :func:`separated` from the previous cut or from the end makes no cut: LSODA (ODEPACK)
    rejects an output time that close to its start ("Illegal input", measured for
    pieces of 1-3 ulps), and such switches arise from float sums (the square's third
    corner at 44.99999999999999 s of a 45 s run) or a force timed on a corner.

    The inputs (the path's v_d, a disturbance's force) switch at the switches and are
    right-continuous there, while a piece's last step evaluates t = its end. Each piece
    reads its inputs at t clamped into its window (low, high): high the float before its
    end, or before the first switch merged into the end; low its start, or the last
    switch merged into its start. So a piece sees only its own side of every switch
    (with the reference model's printed form, which integrates v_d, reading the next
    side moved p_m off p_d: docs/performance.md).
    """
    cuts, lows, end = [0.0], [0.0], duration
    for b in sorted({b for b in switches if 0.0 < b < duration}):
        if not separated(b, duration, duration):
            end = min(end, b)  # merged into the end: the last piece stops reading before it
        elif separated(cuts[-1], b, duration):
            cuts.append(b)
            lows.append(b)
        else:
            lows[-1] = b  # merged into the piece's start: read from it on
    highs = [float(np.nextafter(b, -math.inf)) for b in [*cuts[1:], end]]
    return [*cuts, duration], list(zip(lows, highs, strict=True))


def _initial(value: np.ndarray | None, n: int, name: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise SimulationSettingsError(
            f"{name} must be {n} finite numbers, got {np.ravel(arr).tolist()}"
        )
    return arr.copy()


def _loaded(plant: FlexibleJointArm, q: np.ndarray) -> np.ndarray:
    """Motor positions that hold the links still at q: q + δ with τ_s(δ, 0) = g(q)."""
    if not plant.arm.has_gravity:
        return q.copy()
    from scipy.optimize import root  # only with gravity (0.3 s to import)

    g = plant.arm.gravity_torque(q)
    rate = np.zeros_like(q)
    sol = root(lambda d: plant.joints.spring_torque(d, rate) - g, np.zeros_like(q))
    if not sol.success:
        raise SimulationError(
            f"no spring deflection carries the weight g(q0) = {np.round(g, 4).tolist()} N·m "
            f"at q0 = {np.round(q, 4).tolist()} rad ({sol.message}); pass qm0"
        )
    return q + sol.x


def _or_zeros(value: np.ndarray | None, n: int) -> np.ndarray:
    return np.zeros(n) if value is None else value
