"""Closed-loop simulation: one run or many, integrated by one path.

A :class:`Run` is a plant, a controller, a trajectory, the settings
(:class:`~flexarm.settings.SimulationSettings`) and the run's start and perturbations.
Every run is integrated the same way, alone (:func:`simulate`) or among others
(:func:`flexarm.batch.simulate_many`):

* under RK45 (the default), by :mod:`flexarm.integrate`'s Dormand–Prince on the rows of
  one :class:`~flexarm.loop.ClosedLoop` (a run alone is a loop of one row), so a run's
  numbers do not depend on what else is integrated with it;
* under another method (the controller's ``integration_method``, e.g. PD's LSODA, or the
  run's ``method``), by scipy's ``solve_ivp`` on the same loop's row;
* a run that RK45 finds stiff (the test of Hairer & Wanner, :mod:`flexarm.integrate`) or
  whose step size collapses is integrated again from the start with LSODA, alone or in a
  batch alike; the result names the method and why (``method``, ``method_reason``).

The trajectory's breakpoints (corners of the square, the end of the lap) and a
disturbance's switches split the integration into smooth pieces, so no step straddles a
jump of the desired velocity. The checks of a run are written once (:class:`_Watch`): its
budget of evaluations, the step-size collapse, and divergence (in the loop).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flexarm.controllers.base import Controller, check_contract, observation_row
from flexarm.disturbances import Actuators, Disturbance, SensorNoise, bind_perturbations
from flexarm.errors import (
    ControllerError,
    EvaluationBudgetError,
    FlexarmError,
    SimulationError,
    SimulationSettingsError,
)
from flexarm.ik import check_reachable, default_seed, solve_ik
from flexarm.integrate import STIFF_COUNT, Integration, Problem
from flexarm.loop import Blocks, ClosedLoop, failure, sample
from flexarm.plant import FlexibleJointArm
from flexarm.reference import ReferenceModel
from flexarm.result import SimulationResult
from flexarm.settings import SimulationSettings, budget_message
from flexarm.terms import TermsPass
from flexarm.trajectory import Hold, Trajectory, separated

#: The step-size collapse test: over every window of _WINDOW right-hand-side evaluations a
#: run must advance at least _WINDOW x min_step in time (docs/simulation.md).
_WINDOW = 10_000
#: The method a run found stiff (or with a collapsed step) is integrated again with.
STIFF_METHOD = "LSODA"
_NO_BUDGET = np.iinfo(np.int64).max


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


@dataclass(frozen=True)
class Outcome:
    """What became of one run.

    Attributes:
        result: the run, or None if it failed.
        error: the error that stopped it (a :class:`~flexarm.errors.FlexarmError`), or None.
        method: the integration method that ran.
        batched: True when it was integrated by :mod:`flexarm.integrate` (RK45).
        reason: why this method: ``"controller"`` (the law's ``integration_method``),
            ``"run"`` (``settings.method``), ``"stiff at t = … s"``, ``"step collapse at
            t = … s"``, or ``"setup"`` (the run failed before integrating).
        steps, rejected_steps: accepted and rejected RK45 steps (0 for scipy runs).
    """

    result: SimulationResult | None
    error: FlexarmError | None
    method: str
    batched: bool
    reason: str
    steps: int = 0
    rejected_steps: int = 0

    @property
    def ok(self) -> bool:
        """True when the run finished."""
        return self.result is not None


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
    run = Run(plant, controller, trajectory, settings, q0, dq0, qm0, dqm0, reference, noise,
              disturbance, actuators)
    prepared = prepare(run, progress=progress)
    outcomes: list[Outcome] = []
    if prepared.method == "RK45":
        integrate([prepared], lambda _, outcome: outcomes.append(outcome))
    else:
        outcomes.append(alone(prepared, prepared.method, prepared.reason))
    outcome = outcomes[0]
    if outcome.error is not None:
        raise outcome.error
    assert outcome.result is not None
    return outcome.result


@dataclass(frozen=True)
class Prepared:
    """A run ready to integrate (:func:`prepare`)."""

    run: Run
    blocks: Blocks
    problem: Problem
    method: str
    reason: str
    duration: float
    progress: Callable[[str, float], None] | None = None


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
        # ~15 ms: fail before integrating; along the branch the run starts on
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
    try:  # the law's own code, before any integration: a plugin's error names the law
        controller = run.controller.bind(plant, trajectory)
    except FlexarmError:
        raise
    except Exception as exc:
        raise ControllerError(_raised(run.controller, "bind", exc)) from exc
    method = settings.method or controller.integration_method
    reason = "controller" if settings.method is None else "run"
    perturbations = bind_perturbations(plant.arm, run.noise, run.disturbance, run.actuators)
    blocks = Blocks(plant, controller, desired, reference, perturbations)
    loop = ClosedLoop([blocks])
    t0 = np.zeros(1)
    seen = loop.measure(t0, x0_plant[None])
    obs0 = observation_row(loop.observation(
        t0, seen, reference.initial_state(desired(0.0)[0])[None],
        loop.terms(seen[:, :n], seen[:, n : 2 * n])), 0)
    try:
        z0 = controller.initial_state(obs0)
        check_contract(controller, plant, obs0, z0)
    except FlexarmError:
        raise
    except Exception as exc:
        raise ControllerError(_raised(controller, "its first evaluation", exc)) from exc
    x0 = np.concatenate([x0_plant, obs0.y_ref, z0])
    switches = desired.breakpoints + (perturbations.breakpoints if perturbations else ())
    cuts, inputs = _pieces(switches, duration)
    problem = Problem(x0, cuts, inputs, samples, settings.rtol, settings.atol)
    tick = None if progress is None else (lambda phase, t: progress(phase, t, duration))
    return Prepared(run, blocks, problem, method, reason, duration, tick)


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


def _raised(controller: Controller, where: str, exc: Exception) -> str:
    return (f"controller {controller.name!r} ({type(controller).__qualname__}) raised "
            f"{type(exc).__name__} in {where}: {exc}")


def _sampled(p: Prepared, t: np.ndarray, X: np.ndarray, evaluations: int,
             sampler: TermsPass | None = None) -> SimulationResult:
    """:func:`~flexarm.loop.sample` of a run, a law's error there as the run's failure."""
    try:
        return sample(p.blocks, t, X, evaluations, sampler, progress=p.progress)
    except FlexarmError:
        raise
    except Exception as exc:
        raise SimulationError(
            f"evaluating the outputs at the samples raised {type(exc).__name__}: {exc}"
        ) from exc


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


class _Watch:
    """The checks of a run, row by row: its budget of evaluations and the step collapse.

    The budget: a run that needed more than ``max_evaluations`` fails
    (:class:`~flexarm.errors.EvaluationBudgetError`, so a run that succeeds used at most
    its budget). The collapse: over every window of _WINDOW evaluations a run must
    advance at least _WINDOW x ``min_step`` (a relay torque chattering on q̇_m = 0 would
    otherwise take millions of evaluations for half a simulated second).
    """

    def __init__(self, prepared: Sequence[Prepared]) -> None:
        settings = [p.run.settings for p in prepared]
        self.budget = np.array([_NO_BUDGET if s.max_evaluations is None
                                else min(s.max_evaluations, _NO_BUDGET) for s in settings],
                               dtype=np.int64)
        self.min_step = np.array([s.min_step for s in settings])
        self.next_window = np.full(len(settings), _WINDOW)
        self.t_window = np.zeros(len(settings))
        self.prepared = list(prepared)

    def keep(self, mask: np.ndarray) -> None:
        for name in ("budget", "min_step", "next_window", "t_window"):
            setattr(self, name, getattr(self, name)[mask])
        self.prepared = [p for p, k in zip(self.prepared, mask.tolist(), strict=True) if k]

    def over_budget(self, evaluations: np.ndarray, t: np.ndarray, y: np.ndarray
                    ) -> dict[int, FlexarmError]:
        """The rows beyond their budget, with their errors."""
        return {r: EvaluationBudgetError(failure(
                    budget_message(int(self.budget[r])), float(t[r]), y[r],
                    self.prepared[r].blocks.plant))
                for r in np.flatnonzero(evaluations > self.budget).tolist()}

    def collapsed(self, evaluations: np.ndarray, t: np.ndarray) -> list[int]:
        """The rows whose step collapsed over their last window (each window once)."""
        out = []
        for r in np.flatnonzero(evaluations >= self.next_window).tolist():
            if t[r] - self.t_window[r] < _WINDOW * self.min_step[r]:
                out.append(r)
            else:
                self.next_window[r] += _WINDOW
                self.t_window[r] = t[r]
                tick = self.prepared[r].progress
                if tick is not None:
                    tick("integrating", float(t[r]))
        return out

    def collapse_message(self, r: int, t: float, method: str) -> str:
        advance = t - self.t_window[r]
        return (f"the integrator's step size collapsed ({_WINDOW} evaluations advanced "
                f"{advance:.3g} s, {advance / _WINDOW:.3g} s each, below min_step = "
                f"{self.min_step[r]:g} s: the loop is too stiff or discontinuous for {method})")


def integrate(members: Sequence[Prepared], done: Callable[[int, Outcome], None],
              detect_stiffness: bool = True) -> None:
    """Integrate RK45 runs of one kind together (:func:`flexarm.loop.batch_key`).

    ``done(i, outcome)`` is called for ``members[i]`` as it finishes, fails or is moved
    to LSODA (stiff or collapsed: integrated again from the start, alone).
    """
    clock = time.perf_counter()
    loop = ClosedLoop([p.blocks for p in members])
    index = np.arange(len(members))
    watch = _Watch(members)

    def fail(r: int, what: str, t: float, y: np.ndarray) -> Exception:
        return SimulationError(loop.failure(r, what, t, y))

    rows = Integration([p.problem for p in members], loop.evaluate, fail,
                       detect_stiffness=detect_stiffness)
    samplers: dict[int, TermsPass] = {}  # Pinocchio's pass for the samples, one per arm
    pieces = rows.piece.copy()
    while len(rows):
        failed: dict[int, Exception] = {}
        finished = rows.attempt(failed)
        for r, exc in watch.over_budget(rows.evaluations, rows.t, rows.y).items():
            failed.setdefault(r, exc)  # also a run that finished beyond its budget
        moved: dict[int, str] = {}
        if detect_stiffness:
            for r in np.flatnonzero(rows.stiff >= STIFF_COUNT).tolist():
                moved[r] = f"stiff at t = {rows.t[r]:.6g} s"
        for r in watch.collapsed(rows.evaluations, rows.t):
            moved.setdefault(r, f"step collapse at t = {rows.t[r]:.6g} s")
        for r in np.flatnonzero(rows.piece != pieces).tolist():
            tick = watch.prepared[r].progress
            if tick is not None:
                tick("integrating", float(rows.t[r]))
        pieces = rows.piece.copy()
        leaving = set(failed) | set(moved) | set(finished)
        if not leaving:
            continue
        for r in sorted(leaving):
            i, p = int(index[r]), watch.prepared[r]
            steps = (int(rows.steps[r]), int(rows.rejections[r]))
            if r in failed:
                error = failed[r]
                assert isinstance(error, FlexarmError)
                done(i, Outcome(None, error, "RK45", True, p.reason, *steps))
            elif r in finished:  # done wins over a move decided on its last step
                if p.progress is not None:
                    p.progress("integrating", float(rows.t[r]))
                arm = p.blocks.plant.arm
                if id(arm) not in samplers:
                    samplers[id(arm)] = TermsPass.of_arm(arm)
                sampler = samplers[id(arm)]
                try:
                    result = _sampled(p, p.problem.samples.copy(), rows.output(r),
                                      int(rows.evaluations[r]), sampler)
                except FlexarmError as exc:
                    done(i, Outcome(None, exc, "RK45", True, p.reason, *steps))
                    continue
                done(i, Outcome(_finish(result, p, "RK45", p.reason, clock), None, "RK45",
                                True, p.reason, *steps))
            else:
                done(i, alone(p, STIFF_METHOD, moved[r]))
        mask = np.ones(len(rows), dtype=bool)
        mask[list(leaving)] = False
        index = index[mask]
        watch.keep(mask)
        pieces = pieces[mask]
        if not mask.any():
            return
        loop = loop.subset(mask.tolist())
        rows.keep(mask, loop.evaluate)


def alone(p: Prepared, method: str, reason: str) -> Outcome:
    """The run integrated from the start by scipy's ``solve_ivp`` with ``method``.

    On its loop's single row, with the same checks (divergence, budget, step collapse).
    """
    try:
        result = _scipy(p, method, reason)
    except FlexarmError as exc:
        if reason not in ("controller", "run"):  # moved: say from where
            exc = type(exc)(f"{exc} (integrated with {method} after RK45: {reason})")
        return Outcome(None, exc, method, False, reason)
    return Outcome(result, None, method, False, reason)


def _scipy(p: Prepared, method: str, reason: str) -> SimulationResult:
    # here, not at the top: scipy.integrate costs 0.3 s to import (scipy.special and
    # scipy.optimize come with it), which the RK45 runs do not need
    from scipy.integrate import solve_ivp

    clock = time.perf_counter()
    loop, problem = ClosedLoop([p.blocks]), p.problem
    watch = _Watch([p])
    evaluations = np.zeros(1, dtype=int)
    window = [-math.inf, math.inf]
    samples, cuts, duration = problem.samples, problem.cuts, p.duration

    def checks_due() -> int:  # the evaluation at which the next check can fire
        return min(int(watch.next_window[0]), int(watch.budget[0]) + 1)

    due = [checks_due()]

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        T = np.array([min(max(t, window[0]), window[1])])
        X = x[None]
        evaluations[0] += 1
        if evaluations[0] >= due[0]:
            over = watch.over_budget(evaluations, T, X)
            if over:
                raise over[0]
            if watch.collapsed(evaluations, T):
                raise SimulationError(loop.failure(0, watch.collapse_message(0, t, method),
                                                   t, x))
            due[0] = checks_due()
        failed: dict[int, Exception] = {}
        dx = loop.evaluate(T, X, X, failed)
        if failed:
            raise failed[0]
        return dx[0]

    pieces_t, pieces_x = [], []
    x = problem.y0
    for a, b, (low, high) in zip(cuts[:-1], cuts[1:], problem.inputs, strict=True):
        last = b == duration
        inside = samples[(samples >= a) & ((samples <= b) if last else (samples < b))]
        window[:] = [low, high]
        sol = solve_ivp(rhs, (a, b), x, method=method, rtol=problem.rtol, atol=problem.atol,
                        t_eval=inside if last else np.append(inside, b))
        if sol.status != 0:  # the last output reached, or the piece's start before any
            t_last, x_last = (sol.t[-1], sol.y[:, -1]) if sol.t.size else (a, x)
            raise SimulationError(loop.failure(
                0, f"the integrator failed ({sol.message})", t_last, x_last))
        pieces_t.append(sol.t[: inside.size])
        pieces_x.append(sol.y[:, : inside.size].T)
        x = sol.y[:, -1]
        failed: dict[int, Exception] = {}
        loop.check(np.array([b]), x[None], failed)  # the next piece would start there
        if failed:
            raise failed[0]
        if p.progress is not None:
            p.progress("integrating", b)
    result = _sampled(p, np.concatenate(pieces_t), np.concatenate(pieces_x),
                      int(evaluations[0]))
    return _finish(result, p, method, reason, clock)


def _finish(result: SimulationResult, p: Prepared, method: str, reason: str,
            clock: float) -> SimulationResult:
    """The result with what the run's integration knows: time, method, plant, path."""
    desired = p.blocks.desired
    return dataclasses.replace(
        result, wall_time_s=time.perf_counter() - clock, method=method, method_reason=reason,
        plant=p.blocks.plant, trajectory=None if isinstance(desired, Hold) else desired)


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
