"""Closed-loop simulation: plant, reference model and controller integrated together.

The integrated state is ``[x_plant (4n), x_m (2m), z (controller)]``: the plant of
Eqs. (1)-(2), the reference model of Eq. (6) driven by the trajectory, and any internal
state of an adaptive controller. The trajectory's breakpoints (corners of the square,
the end of the lap) split the integration into smooth pieces, so the adaptive step
never straddles a jump of the desired velocity.

Torques and the controller's logged quantities are evaluated after integration at the
output samples from the same functions the right-hand side uses.

The right-hand side runs thousands of times per run, so it does only what the closed loop
needs: one Pinocchio pass (:meth:`~flexarm.arm.Arm.terms`), one :class:`Observation`, the
controller, the plant's accelerations and one concatenation (docs/performance.md has the
cost of each part).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from flexarm.controllers.base import Controller, Observation, check_contract
from flexarm.disturbances import (
    Actuators,
    BoundPerturbations,
    Disturbance,
    SensorNoise,
    bind_perturbations,
)
from flexarm.errors import EvaluationBudgetError, SimulationError, SimulationSettingsError
from flexarm.ik import ELBOWS, SINGULARITY_MARGIN, check_reachable, default_seed, solve_ik
from flexarm.plant import FlexibleJointArm
from flexarm.reference import ReferenceModel
from flexarm.result import SimulationResult
from flexarm.terms import TERMS_BLOCK, TermsPass
from flexarm.trajectory import Trajectory, separated

#: Tolerances chosen by measurement (docs/simulation.md): on the nominal fuzzy run they
#: keep the end-effector path within 1 mm of a rtol 1e-10 run. The method is the
#: controller's ``integration_method`` (RK45 unless the law makes the loop stiff).
DEFAULT_RTOL = 1e-4
DEFAULT_ATOL = 1e-6
DEFAULT_SAMPLE_RATE = 100.0  # Hz
#: Step-size collapse: over every window of _WINDOW right-hand-side evaluations the run
#: must advance at least _WINDOW x min_step in time. Healthy runs advance 1e-4..1e-2 s
#: per evaluation (the nominal run 1.2e-2, a rtol 1e-10 run 3.8e-4, PD under RK45
#: 5.5e-4); a relay torque chattering on q̇_m = 0 advances 1e-7 s and would take
#: 5 million evaluations (150 s of wall time) for half a simulated second.
DEFAULT_MIN_STEP = 1e-6  # s per evaluation
_WINDOW = 10_000
#: The most output samples of one run. The outputs are evaluated _SAMPLE_CHUNK samples at
#: a time, so memory grows with the samples only through the state history and the
#: result's arrays (a peak of ~0.65 kB a sample for the note's arm, 0.8 GB at this limit:
#: docs/simulation.md has the measured peaks).
MAX_SAMPLES = 1_000_000
_SAMPLE_CHUNK = 10_000  # samples whose stacked observation is held at once
_SMALLEST_NORMAL = float(np.finfo(float).tiny)
_RTOL_FLOOR = 100 * np.finfo(float).eps  # scipy raises a smaller rtol to this, warning
#: The integration methods of :func:`simulate` (scipy's ``solve_ivp``).
METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
_BLOW_UP = 1e6  # any state entry beyond this magnitude (rad, rad/s, m, m/s) is divergence
_BLOW_UP_SQUARED = _BLOW_UP**2


def simulate(
    plant: FlexibleJointArm,
    controller: Controller,
    trajectory: Trajectory | None = None,
    duration: float | None = None,
    q0: np.ndarray | None = None,
    dq0: np.ndarray | None = None,
    qm0: np.ndarray | None = None,
    dqm0: np.ndarray | None = None,
    reference: ReferenceModel | None = None,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    method: str | None = None,
    sample_rate: float = DEFAULT_SAMPLE_RATE,
    min_step: float = DEFAULT_MIN_STEP,
    singularity_margin: float = SINGULARITY_MARGIN,
    elbow: str = "positive",
    noise: SensorNoise | None = None,
    disturbance: Disturbance | None = None,
    actuators: Actuators | None = None,
    progress: Callable[[str, float, float], None] | None = None,
    max_evaluations: int | None = None,
) -> SimulationResult:
    """Integrate the closed loop and sample it.

    Args:
        plant: the flexible-joint arm.
        controller: the control law.
        trajectory: the desired path; ``None`` holds the start point (a free response
            under :class:`~flexarm.controllers.passive.PassiveController`).
        duration: simulated time [s]; default the trajectory's duration (60 s without one).
        q0: initial link positions [rad]; default on the trajectory's first point
            (inverse kinematics on the ``elbow`` branch, see :mod:`flexarm.ik`).
        dq0: initial link velocities [rad/s]; default 0 (at rest).
        qm0: initial motor positions [rad]; default q0 (unloaded springs) or, with
            gravity, q0 + δ with the springs carrying the links' weight, τ_s(δ, 0) = g(q0)
            (the static equilibrium, so the run does not start with a fall).
        dqm0: initial motor velocities [rad/s]; default 0.
        reference: the reference model of Eqs. (6)-(9); default the note's
            (ω_n = 10 rad/s, ζ = 0.9, standard form).
        rtol: relative tolerance of the integrator (> 0).
        atol: absolute tolerance of the integrator (> 0).
        method: a :func:`scipy.integrate.solve_ivp` method; default the controller's
            ``integration_method``.
        sample_rate: output samples per second [Hz].
        min_step: the smallest mean time advance per right-hand-side evaluation [s],
            measured over windows of 10 000 evaluations; a slower run has a collapsed
            step size (a loop too stiff or discontinuous for the method) and stops.
        singularity_margin: how far from singular configurations the trajectory must stay
            (:func:`flexarm.ik.check_reachable`; 0 turns the check off).
        elbow: the branch of the default start, ``"positive"`` (q2 > 0 on the note's arm)
            or ``"negative"``; the note only says "starting from rest at the lower-right-hand
            corner", which both branches do (docs/reproduction.md).
        noise: measurement noise the controller sees (:class:`~flexarm.disturbances.SensorNoise`).
        disturbance: external force and torque on the links
            (:class:`~flexarm.disturbances.Disturbance`); its switching times are
            integration breakpoints.
        actuators: motor torque limits (:class:`~flexarm.disturbances.Actuators`).
        progress: called as ``progress(phase, t, duration)`` with the simulated time
            reached [s]: phase ``"integrating"`` at every breakpoint and every 10 000
            right-hand-side evaluations (about a second of wall time), then
            ``"sampling"`` after every 10 000 output samples evaluated (on long runs the
            outputs take longer than the integration).
        max_evaluations: a budget of right-hand-side evaluations (an integer >= 1): the
            run stops with :class:`~flexarm.errors.EvaluationBudgetError` at the first
            evaluation beyond it, so a run that succeeds used at most this many. None (the
            default): no budget. A deterministic cap on a run's cost, unlike a wall-clock
            limit (docs/simulation.md); set it in a tune's scenarios to cut stiff or
            diverging trials short.

    Raises:
        SimulationSettingsError: bad tolerances, duration, sample rate or initial state,
            or more than :data:`MAX_SAMPLES` output samples (bad input, before
            integrating; a subclass of SimulationError).
        SimulationError: an integrator failure, a step-size collapse, or divergence (NaN
            or blow-up); the message gives the time and the state.
        EvaluationBudgetError: more than ``max_evaluations`` right-hand-side evaluations
            (a SimulationError; the message names the budget, the time and the state).
        TrajectoryError: a point of the trajectory is not reachable, or only near a
            singular configuration (:func:`flexarm.ik.check_reachable`, before
            integrating).
        ControllerError: the controller does not fit the plant.
    """
    prepared = _prepare(plant, controller, trajectory, duration, q0, dq0, qm0, dqm0, reference,
                        rtol, atol, method, sample_rate, min_step, singularity_margin,
                        elbow=elbow, noise=noise, disturbance=disturbance, actuators=actuators,
                        progress=progress, max_evaluations=max_evaluations)
    closed_loop, x0, samples, cuts = (prepared.loop, prepared.x0, prepared.samples,
                                      prepared.cuts)
    reason = "controller" if method is None else "run"
    method, duration = prepared.method, prepared.duration
    # here, not at the top: scipy.integrate costs 0.3 s to import (scipy.special and
    # scipy.optimize come with it), which every command that does not integrate would pay
    from scipy.integrate import solve_ivp

    pieces_t, pieces_x = [], []
    start = time.perf_counter()
    x = x0
    for a, b, (low, high) in zip(cuts[:-1], cuts[1:], prepared.inputs, strict=True):
        last = b == duration
        inside = samples[(samples >= a) & ((samples <= b) if last else (samples < b))]
        t_eval = inside if last else np.append(inside, b)
        closed_loop.begin_piece(low, high)
        sol = solve_ivp(
            closed_loop.rhs, (a, b), x, method=method, rtol=rtol, atol=atol, t_eval=t_eval
        )
        if sol.status != 0:  # the last output reached, or the piece's start before any
            t_last, x_last = (sol.t[-1], sol.y[:, -1]) if sol.t.size else (a, x)
            raise SimulationError(
                _failure(f"the integrator failed ({sol.message})", t_last, x_last, plant))
        keep = inside.size
        pieces_t.append(sol.t[:keep])
        pieces_x.append(sol.y[:, :keep].T)
        x = sol.y[:, -1]
        if not np.all(np.abs(x) < _BLOW_UP):  # as rhs tests: the next piece would start there
            raise SimulationError(_failure("the run diverged", b, x, plant))
        if progress is not None:
            progress("integrating", b, duration)
    result = _sample(closed_loop, np.concatenate(pieces_t), np.concatenate(pieces_x))
    return replace(result, wall_time_s=time.perf_counter() - start, method=method,
                   method_reason=reason,
                   plant=plant, trajectory=trajectory)


@dataclass(frozen=True)
class _Prepared:
    """A run ready to integrate (:func:`_prepare`): the loop, x(0), samples, pieces, method.

    Piece k runs from ``cuts[k]`` to ``cuts[k + 1]`` and reads its inputs at times within
    ``inputs[k]`` (:func:`_pieces`).
    """

    loop: _ClosedLoop
    x0: np.ndarray
    samples: np.ndarray
    cuts: list[float]
    inputs: list[tuple[float, float]]
    method: str
    duration: float
    rtol: float
    atol: float


def _prepare(
    plant: FlexibleJointArm,
    controller: Controller,
    trajectory: Trajectory | None,
    duration: float | None,
    q0: np.ndarray | None,
    dq0: np.ndarray | None,
    qm0: np.ndarray | None,
    dqm0: np.ndarray | None,
    reference: ReferenceModel | None,
    rtol: float,
    atol: float,
    method: str | None,
    sample_rate: float,
    min_step: float,
    singularity_margin: float,
    reachable: Callable[..., object] = check_reachable,
    elbow: str = "positive",
    noise: SensorNoise | None = None,
    disturbance: Disturbance | None = None,
    actuators: Actuators | None = None,
    progress: Callable[[str, float, float], None] | None = None,
    max_evaluations: int | None = None,
) -> _Prepared:
    """Everything :func:`simulate` does before integrating (its arguments, its checks).

    Shared by :func:`simulate` and the batch integrator (:func:`flexarm.batch.simulate_many`),
    which passes a ``reachable`` that checks each arm and trajectory once per batch.
    """
    n, m = plant.n, plant.arm.task.dim
    reference = ReferenceModel() if reference is None else reference
    if duration is None:
        duration = trajectory.duration if trajectory is not None else 60.0
    _check_settings(duration, rtol, atol, sample_rate, min_step)
    budget = _check_budget(max_evaluations)
    product = duration * sample_rate  # a float first: 1e308 x 10 is inf, which no int holds
    if not product < MAX_SAMPLES - 0.5:  # round(product) + 1 samples > MAX_SAMPLES
        rate = (MAX_SAMPLES - 1) / duration
        quantum = 10.0 ** (math.floor(math.log10(rate)) - 3)  # 4 digits, rounded down
        count = (f"{round(product) + 1}" if product < 1e15 else
                 f"{product:.3g}" if math.isfinite(product) else "over 1.8e308")
        raise SimulationSettingsError(
            f"duration {duration:g} s at sample_rate {sample_rate:g} Hz is {count} "
            f"output samples; at most {MAX_SAMPLES}: ask for fewer, at most "
            f"{math.floor(rate / quantum) * quantum:.4g} Hz (--sample-rate, "
            "simulation.sample_rate in a scenario), or a shorter duration"
        )
    intervals = max(int(round(product)), 1)  # so both ends are sampled
    if trajectory is not None and trajectory.dim != m:
        raise SimulationSettingsError(
            f"the trajectory has {trajectory.dim} coordinates but the arm's task has {m} "
            f"({', '.join(plant.arm.task.names)})"
        )
    if elbow not in ELBOWS:
        raise SimulationSettingsError(
            f"elbow must be one of {', '.join(ELBOWS)}, got {elbow!r}")
    q_start = _initial(q0, n, "q0")
    if trajectory is not None:
        # ~15 ms: fail before integrating; along the branch the run starts on
        p0 = trajectory(0.0)[0]
        seed = q_start if q_start is not None else default_seed(plant.arm, p0, elbow)
        reachable(plant.arm, trajectory, seed=seed, singularity_margin=singularity_margin)
    if q_start is None:
        if trajectory is None:
            q_start = np.zeros(n)
        else:
            q_start = solve_ik(plant.arm, p0, default_seed(plant.arm, p0, elbow))
    desired = trajectory if trajectory is not None else _Hold(plant.arm.forward_kinematics(q_start))
    x0_plant = np.concatenate(
        [
            q_start,
            _or_zeros(_initial(dq0, n, "dq0"), n),
            _loaded(plant, q_start) if qm0 is None else _initial(qm0, n, "qm0"),
            _or_zeros(_initial(dqm0, n, "dqm0"), n),
        ]
    )
    controller = controller.bind(plant, trajectory)
    method = method or controller.integration_method
    if method not in METHODS:
        raise SimulationSettingsError(
            f"method must be one of {', '.join(METHODS)} (scipy's solve_ivp), got {method!r}")
    perturbations = bind_perturbations(plant.arm, noise, disturbance, actuators)
    closed_loop = _ClosedLoop(plant, controller, desired, reference, min_step, method,
                              perturbations, budget)
    if progress is not None:
        closed_loop.progress = lambda phase, t: progress(phase, t, duration)
    x0_seen = x0_plant if perturbations is None else perturbations.measure(0.0, x0_plant)
    obs0 = closed_loop.observe(0.0, x0_seen, reference.initial_state(desired(0.0)[0]))
    z0 = controller.initial_state(obs0)
    check_contract(controller, plant, obs0, z0)
    x0 = np.concatenate([x0_plant, obs0.y_ref, z0])

    samples = np.linspace(0.0, duration, intervals + 1)
    switches = desired.breakpoints + (perturbations.breakpoints if perturbations else ())
    cuts, inputs = _pieces(switches, duration)
    return _Prepared(closed_loop, x0, samples, cuts, inputs, method, duration, rtol, atol)


def _pieces(switches: tuple[float, ...], duration: float
            ) -> tuple[list[float], list[tuple[float, float]]]:
    """The run's pieces: their cuts, and the times each piece reads its inputs at.

    The cuts are 0, the switches inside (0, duration) and the duration. A switch not
    :func:`separated` from the previous cut or from the end makes no cut: LSODA (ODEPACK)
    rejects an output time that close to its start ("Illegal input", measured for
    pieces of 1-3 ulps), and such switches arise from float sums (the square's third
    corner at 44.99999999999999 s of a 45 s run) or a force timed on a corner.

    The inputs (the path's v_d, a disturbance's force) switch at the switches and are
    right-continuous there, while a piece's last step evaluates t = its end (RK45's last
    stage, LSODA at its critical time). Each piece reads its inputs at t clamped into
    its window (low, high): high the float before its end, or before the first switch
    merged into the end; low its start, or the last switch merged into its start. So a
    piece sees only its own side of every switch (measured: with the reference model's
    printed form, which integrates v_d, p_m left p_d by 5.9e-4 m within 3 s when the
    corners' steps read the next side's v_d; 2e-15 m on the window).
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


class _ClosedLoop:
    """The right-hand side of the closed loop; counts its evaluations."""

    def __init__(
        self,
        plant: FlexibleJointArm,
        controller: Controller,
        desired: Trajectory,
        reference: ReferenceModel,
        min_step: float = DEFAULT_MIN_STEP,
        method: str = "RK45",
        perturbations: BoundPerturbations | None = None,
        max_evaluations: int | None = None,
    ) -> None:
        self.plant, self.controller, self.desired = plant, controller, desired
        self.perturbations = perturbations
        self.min_step, self.method = min_step, method
        self.max_evaluations = max_evaluations
        self._next_window, self._t_check = _WINDOW, 0.0
        self.begin_piece(-math.inf, math.inf)
        self._schedule_checkpoint()
        self.reference = reference
        self.A, self.B = reference.matrices(plant.arm.task.dim)
        self.n_plant = plant.state_size
        self.n_ref = self.A.shape[0]
        self.evaluations = 0
        self._n = plant.n
        self._stateless = controller.state_size == 0  # then ż is empty: skip the call
        self.progress: Callable[[str, float], None] | None = None  # (phase, t)
        # BLAS's x·x, which (unlike numpy's dot) does not warn on overflow; imported
        # here, since scipy.linalg costs 0.17 s to import and a command may not integrate
        from scipy.linalg.blas import ddot

        self._ddot = ddot

    def observe(self, t: float, x_plant: np.ndarray, x_ref: np.ndarray) -> Observation:
        n = self._n  # plant.split, without its call
        q, dq, qm, dqm = x_plant[:n], x_plant[n : 2 * n], x_plant[2 * n : 3 * n], x_plant[3 * n :]
        p_d, v_d = self.desired(t)
        dx_ref = self.reference.derivative(x_ref, p_d, v_d)
        # positional: t, q, dq, qm, dqm, arm, y_ref, dy_ref, p_d, v_d
        return Observation(t, q, dq, qm, dqm, self.plant.arm.terms(q, dq), x_ref, dx_ref, p_d, v_d)

    def _checkpoint(self, t: float, x: np.ndarray) -> None:
        """The budget (``max_evaluations``), then at a window's end the step-size test."""
        if self.max_evaluations is not None and self.evaluations > self.max_evaluations:
            raise EvaluationBudgetError(_failure(budget_message(self.max_evaluations), t, x,
                                                 self.plant))
        if self.evaluations >= self._next_window:
            self._check_progress(t, x)
        self._schedule_checkpoint()

    def _schedule_checkpoint(self) -> None:
        """rhs calls :meth:`_checkpoint` at ``_next_check``: the window's end or the budget's."""
        self._next_check = (self._next_window if self.max_evaluations is None
                            else min(self._next_window, self.max_evaluations + 1))

    def _check_progress(self, t: float, x: np.ndarray) -> None:
        """Stop a run whose step size collapsed (see ``DEFAULT_MIN_STEP``)."""
        advance = t - self._t_check
        if advance < _WINDOW * self.min_step:
            raise SimulationError(
                _failure(
                    f"the integrator's step size collapsed ({_WINDOW} evaluations advanced "
                    f"{advance:.3g} s, {advance / _WINDOW:.3g} s each, below min_step = "
                    f"{self.min_step:g} s: the loop is too stiff or discontinuous for "
                    f"{self.method})",
                    t,
                    x,
                    self.plant,
                )
            )
        self._next_window += _WINDOW
        self._t_check = t
        if self.progress is not None:
            self.progress("integrating", t)

    def begin_piece(self, low: float, high: float) -> None:
        """The piece being integrated reads its inputs at t clamped into [low, high].

        The window of :func:`_pieces`: the piece's own side of every switch.
        """
        self._low, self._high = low, high

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, b = self.n_plant, self.n_plant + self.n_ref
        return x[:a], x[a:b], x[b:]

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        if t > self._high:  # the piece's own side of a switch (begin_piece)
            t = self._high
        elif t < self._low:
            t = self._low
        self.evaluations += 1
        if self.evaluations >= self._next_check:
            self._checkpoint(t, x)
        # |x_i| < B for every i when |x| < B (one BLAS dot product, which neither warns
        # nor raises on overflow); only a large or non-finite state pays for the
        # entry-wise test, which decides
        if not self._ddot(x, x) < _BLOW_UP_SQUARED and not np.all(np.abs(x) < _BLOW_UP):
            raise SimulationError(_failure("the run diverged", t, x, self.plant))
        a, b = self.n_plant, self.n_plant + self.n_ref
        x_plant, z = x[:a], x[b:]
        if self.perturbations is not None:
            return self._perturbed_rhs(t, x_plant, x[a:b], z, self.perturbations)
        obs = self.observe(t, x_plant, x[a:b])
        # ẋ = [q̇, q̈, q̇_m, q̈_m, ẋ_m, ż] (plant.derivative's layout, then the rest)
        if self._stateless:
            tau = self.controller.torque(obs, z)
            ddq, ddqm = self.plant.accelerations(obs.arm, x_plant, tau)
            return np.concatenate([obs.dq, ddq, obs.dqm, ddqm, obs.dy_ref])
        tau, dz = self.controller.torque_and_derivative(obs, z)
        ddq, ddqm = self.plant.accelerations(obs.arm, x_plant, tau)
        return np.concatenate([obs.dq, ddq, obs.dqm, ddqm, obs.dy_ref, dz])


    def _perturbed_rhs(self, t: float, x_plant: np.ndarray, x_ref: np.ndarray, z: np.ndarray,
                       perturbations: BoundPerturbations) -> np.ndarray:
        """ẋ with noise, disturbances and limits: the controller sees the measurement.

        The controller's observation is built from the measured state x + n(t); the
        plant moves under the applied (saturated) torque and the external link torque,
        with its own link terms at the true (q, q̇).
        """
        seen = perturbations.measure(t, x_plant)
        obs = self.observe(t, seen, x_ref)
        if self._stateless:
            command, dz = self.controller.torque(obs, z), z[:0]
        else:
            command, dz = self.controller.torque_and_derivative(obs, z)
        n = self._n
        q, dq, dqm = x_plant[:n], x_plant[n : 2 * n], x_plant[3 * n :]
        terms = obs.arm if seen is x_plant else self.plant.arm.terms(q, dq)
        ddq, ddqm = self.plant.accelerations(terms, x_plant, perturbations.apply(command),
                                             perturbations.link_torque(t, terms.J))
        return np.concatenate([dq, ddq, dqm, ddqm, obs.dy_ref, dz])


class _Hold:
    """A trajectory that stays at one point (used when none is given)."""

    def __init__(self, point: np.ndarray) -> None:
        self.point = point
        self.dim = point.size
        self.duration = 0.0
        self.breakpoints: tuple[float, ...] = ()

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.point, np.zeros_like(self.point)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        shape = (np.size(t), self.dim)
        return np.broadcast_to(self.point, shape).copy(), np.zeros(shape)

    def path_distance(self, p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.atleast_2d(p) - self.point, axis=1)


def _sample(loop: _ClosedLoop, t: np.ndarray, X: np.ndarray,
            sampler: TermsPass | None = None) -> SimulationResult:
    """The result at the output samples t of the states X (N, state size), of one run.

    The observation of every sample is built stacked (``_ClosedLoop.observe``'s
    quantities for N instants at once: Pinocchio sample by sample through
    ``sampler``, a :class:`~flexarm.terms.TermsPass` of the plant's arm, made here if not
    given; the trajectory's ``sample``, the reference model's ``derivative`` on arrays)
    and handed to the controller's
    :meth:`~flexarm.controllers.base.Controller.outputs_stacked`; a test holds it to the
    right-hand side's own functions. Used by :func:`simulate` and by the batch
    integrator (:mod:`flexarm.batch`) for its runs.
    """
    plant, controller = loop.plant, loop.controller
    names = controller.log_names(plant)
    a, b = loop.n_plant, loop.n_plant + loop.n_ref
    x_plant, x_ref, z = X[:, :a], X[:, a:b], X[:, b:]
    perturbations = loop.perturbations
    noise = perturbations.noise if perturbations is not None else None
    seen = x_plant if noise is None else x_plant + noise.sample(t)
    n = plant.n
    p_d, v_d = loop.desired.sample(t)
    if sampler is None:
        sampler = TermsPass.of_arm(plant.arm, min(TERMS_BLOCK, t.size))
    # chunk by chunk, so that only _SAMPLE_CHUNK samples' link terms exist at a time
    y_parts, tau_parts, log_parts = [], [], []
    for start in range(0, t.size, _SAMPLE_CHUNK):
        rows = slice(start, start + _SAMPLE_CHUNK)
        q, dq, qm, dqm = plant.split(seen[rows])
        # Pinocchio's kinematics alone for a law that reads no M, h (Controller.reads_dynamics)
        terms = sampler.blocks(q, dq, kinematics=not controller.reads_dynamics)
        dx_ref = loop.reference.derivative(x_ref[rows], p_d[rows], v_d[rows])
        obs = Observation(t[rows], q, dq, qm, dqm, terms, x_ref[rows],  # type: ignore[arg-type]
                          dx_ref, p_d[rows], v_d[rows])
        # y_p = [p, ṗ] (Observation.y) of the true state
        true = terms if noise is None else sampler.blocks(x_plant[rows, :n],
                                                          x_plant[rows, n : 2 * n],
                                                          kinematics=True)
        y_parts.append(np.hstack([true.position, true.velocity]))
        tau_chunk, logs_chunk = _outputs(controller, obs, z[rows], sampler)
        tau_parts.append(tau_chunk)
        log_parts.append(logs_chunk)
        if loop.progress is not None:
            loop.progress("sampling", float(t[rows][-1]))
    y, tau, logs = (np.concatenate(p) for p in (y_parts, tau_parts, log_parts))
    extra: dict[str, np.ndarray] = {}
    if perturbations is not None:
        extra = _perturbation_series(perturbations, tau, seen - x_plant, n)
        tau = perturbations.apply(tau)
    q, dq, qm, dqm = plant.split(x_plant)
    return SimulationResult(
        t=t,
        q=q.copy(),
        dq=dq.copy(),
        qm=qm.copy(),
        dqm=dqm.copy(),
        tau=tau,
        y=y,
        y_ref=x_ref.copy(),
        p_d=p_d,
        v_d=v_d,
        z=z.copy(),
        logs=MappingProxyType({name: logs[:, j].copy() for j, name in enumerate(names)}),
        task_names=plant.arm.task.names,
        controller=controller.name,
        wall_time_s=0.0,
        rhs_evaluations=loop.evaluations,
        perturbations=MappingProxyType(extra),
    )


def _outputs(controller: Controller, obs: Observation, z: np.ndarray,
             sampler: TermsPass) -> tuple[np.ndarray, np.ndarray]:
    """``controller.outputs_stacked`` at the samples of ``obs``.

    A law that says it reads no M, h (``reads_dynamics``) is evaluated on NaN M and h;
    where its outputs then come out non-finite, or it raises, it read them after all,
    and is evaluated again with every term (a law that reads them otherwise, by a
    comparison with NaN, is not detected: the declaration is the law's promise).
    """
    if controller.reads_dynamics:
        return controller.outputs_stacked(obs, z)
    try:
        tau, logs = controller.outputs_stacked(obs, z)
        if np.isfinite(tau).all() and np.isfinite(logs).all():
            return tau, logs
    except Exception:  # evaluated again below with every term, where it raises for real
        pass
    return controller.outputs_stacked(replace(obs, arm=sampler.blocks(obs.q, obs.dq)), z)


def _perturbation_series(perturbations: BoundPerturbations, command: np.ndarray,
                         noise: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """The named series of :attr:`SimulationResult.perturbations`."""
    out = {f"tau_cmd{j + 1}": command[:, j].copy() for j in range(n)}
    if perturbations.limit is not None:
        out["saturated"] = perturbations.saturated(command).astype(float)
    if perturbations.noise is not None:
        for k, name in enumerate(("q", "dq", "qm", "dqm")):
            for j in range(n):
                out[f"noise_{name}{j + 1}"] = noise[:, k * n + j].copy()
    return out


def _check_settings(
    duration: float, rtol: float, atol: float, sample_rate: float, min_step: float
) -> None:
    for name, value, unit in (
        ("duration", duration, " s"),
        ("rtol", rtol, ""),
        ("atol", atol, ""),
        ("sample_rate", sample_rate, " Hz"),
        ("min_step", min_step, " s"),
    ):
        if not (np.isfinite(value) and value > 0):
            raise SimulationSettingsError(f"{name} must be > 0{unit}, got {value}")
    if duration < _SMALLEST_NORMAL:  # subnormal: scipy's Radau fails on NaN steps
        raise SimulationSettingsError(
            f"duration must be >= {_SMALLEST_NORMAL:.3g} s (the smallest normal float), "
            f"got {duration}")
    if rtol < _RTOL_FLOOR:
        raise SimulationSettingsError(
            f"rtol must be >= {_RTOL_FLOOR:.3g} (100 x machine epsilon, the least scipy's "
            f"integrators resolve), got {rtol:g}"
        )


def _check_budget(max_evaluations: Any) -> int | None:
    """``max_evaluations`` as an int (None: no budget); an integer >= 1 or a settings error.

    A float of integral value (TOML's ``2e5``, a sweep's number) is taken as that integer.
    """
    if max_evaluations is None:
        return None
    number = isinstance(max_evaluations, int | float | np.integer | np.floating) \
        and not isinstance(max_evaluations, bool)
    if not (number and float(max_evaluations).is_integer() and max_evaluations >= 1):
        raise SimulationSettingsError(
            f"max_evaluations must be an integer >= 1 (a budget of right-hand-side "
            f"evaluations), got {max_evaluations!r}")
    return int(max_evaluations)


def budget_message(max_evaluations: int) -> str:
    """What a run that exceeded its budget says (:func:`simulate` and the batch)."""
    return (f"the run exceeded its budget of max_evaluations = {max_evaluations} "
            "right-hand-side evaluations (simulation.max_evaluations)")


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
    from scipy.optimize import root  # with scipy.integrate's import (see simulate)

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


def _failure(what: str, t: float, x: np.ndarray, plant: FlexibleJointArm) -> str:
    q, dq, qm, dqm = plant.split(x[: plant.state_size])
    fmt: Callable[[np.ndarray], str] = lambda v: np.array2string(v, precision=4)  # noqa: E731
    return (
        f"{what} at t = {t:.6g} s: q = {fmt(q)} rad, dq = {fmt(dq)} rad/s, "
        f"qm = {fmt(qm)} rad, dqm = {fmt(dqm)} rad/s"
    )
