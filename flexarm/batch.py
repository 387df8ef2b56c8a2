"""Many runs in one vectorised integration, each with its own steps: :func:`simulate_many`.

A robustness study, a Monte-Carlo sweep or a tuning loop is made of many runs of the same
kind of closed loop. One run's right-hand side costs ~30 µs, of which Pinocchio's pass is
~1 µs and the fuzzy inference ~3 µs: the rest is Python paid once per evaluation. Here the
right-hand sides of N runs are evaluated together, on arrays with one row per run, so that
overhead is paid once per batch (docs/performance.md has the numbers).

**Each run keeps its own integration.** The integrator is Dormand–Prince 5(4) with
exactly the error control and step-size rule of scipy's ``RK45``
(``scipy/integrate/_ivp/rk.py``; Dormand & Prince, J. Comp. Appl. Math. 6, 1980;
Hairer, Nørsett & Wanner, *Solving ODEs I*, Sec. II.4): the same tableau and error
estimator, the RMS error norm with scale atol + max(|y|, |y_new|) rtol, the safety
factor 0.9, the factors 0.2 and 10, no growth after a rejection, the initial step of
Hairer et al. (scipy's ``select_initial_step``, one extra evaluation), the same smallest
step (10 ulp of t) and the dense output of Shampine (1986) at the output samples. Every
run has its own t, step size, accepted and rejected steps and breakpoints (the square's
corners, where it restarts as :func:`~flexarm.simulate.simulate` does), its own rtol,
atol and samples; the batch only evaluates the runs' stage values together. Every
operation on the batch is row by row (element-wise arithmetic, sums in a fixed order,
Pinocchio run by run, the fuzzy kernel row by row), so **a run's numbers do not depend on
what else is in its batch**: alone and among 63 others it gives the same bits (tested).
Against scipy's ``RK45`` through :func:`~flexarm.simulate.simulate` the algorithm is the
same but the rounding is not (BLAS sums in another order), so the two agree to the
integration error, not bit for bit.

**Per-run outcomes.** A run that diverges (a state entry beyond 1e6 or NaN), whose step
falls below 10 ulp of t, whose controller raises, or that needs more right-hand-side
evaluations than its ``max_evaluations`` (an
:class:`~flexarm.errors.EvaluationBudgetError`, checked after every step attempt, so
as :func:`~flexarm.simulate.simulate` checks it: a run that succeeds used at most its
budget) fails alone: its :class:`Outcome` carries the error (the message of
:func:`~flexarm.simulate.simulate`, with time and state) and the others go on. A run
that leaves the batch for LSODA (below) is re-run by :func:`~flexarm.simulate.simulate`
with the same budget, so its cost is bounded by twice the budget.

**Stiff runs leave the batch.** An explicit method on a stiff loop takes steps bounded by
stability, not accuracy (Tomei's PD, K_d / J_m = 1000 1/s, needs ~110 000 evaluations
under RK45 against ~7 000 under LSODA). A run is integrated by scipy through
:func:`~flexarm.simulate.simulate` instead when (1) its method is not RK45: the
controller's declared ``integration_method`` (PD: LSODA) or the run's ``method``; or
(2) the batch detects stiffness by the test of Hairer & Wanner (*Solving ODEs II*,
Sec. IV.2, as in their code DOPRI5): h ρ ≈ h ‖f(y₇) − f(y₆)‖ / ‖y₇ − y₆‖ (the last two
stages, both at t + h) above 3.25 on 15 accepted steps without 6 non-stiff steps in
between; or (3) its step size collapsed (the window test of
:func:`~flexarm.simulate.simulate`, ``min_step``). Cases (2) and (3) re-run from the start
with LSODA. The outcome says which method ran and why; the result's ``method`` too.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm.arm import Arm
from flexarm.controllers.base import Controller, Observation
from flexarm.disturbances import (
    Actuators,
    BoundPerturbations,
    Disturbance,
    Multisine,
    SensorNoise,
    smooth_saturation,
)
from flexarm.errors import EvaluationBudgetError, FlexarmError, SimulationError
from flexarm.ik import SINGULARITY_MARGIN, check_reachable
from flexarm.plant import FlexibleJointArm, link_motor_accelerations
from flexarm.reference import ReferenceModel
from flexarm.result import SimulationResult
from flexarm.simulate import (
    _BLOW_UP,
    _WINDOW,
    DEFAULT_ATOL,
    DEFAULT_MIN_STEP,
    DEFAULT_RTOL,
    DEFAULT_SAMPLE_RATE,
    _failure,
    _Hold,
    _prepare,
    _Prepared,
    _sample,
    budget_message,
    simulate,
)
from flexarm.terms import TermsPass
from flexarm.trajectory import Trajectory

# Dormand–Prince 5(4), scipy's RK45 tableau (rk.py), as Python floats.
_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0)
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
)
_B = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84)
_E = (-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40)
_P = np.array([
    [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0, 0, 0, 0],
    [0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0, 127303824393 / 49829197408, -318862633887 / 49829197408,
     701980252875 / 199316789632],
    [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423]])
# scipy's step-size rule (rk.py)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_NO_BUDGET = np.iinfo(np.int64).max  # a run without simulation.max_evaluations
_EXPONENT = -1 / 5  # −1 / (error estimator order + 1)
# Hairer & Wanner's stiffness test (DOPRI5): h ρ above 3.25 on 15 steps, reset by 6 below
_STIFF_HRHO, _STIFF_COUNT, _NONSTIFF_RESET = 3.25, 15, 6
#: The method a run detected as stiff (or with a collapsed step) is re-run with.
STIFF_METHOD = "LSODA"


@dataclass(frozen=True)
class Run:
    """One run of a batch: the arguments of :func:`~flexarm.simulate.simulate`.

    Every field is the argument of the same name of :func:`~flexarm.simulate.simulate`
    (``method`` None: the controller's ``integration_method``; RK45 runs are batched,
    with their noise, disturbances and actuator limits too, the others run alone).
    """

    plant: FlexibleJointArm
    controller: Controller
    trajectory: Trajectory | None = None
    duration: float | None = None
    q0: np.ndarray | None = None
    dq0: np.ndarray | None = None
    qm0: np.ndarray | None = None
    dqm0: np.ndarray | None = None
    reference: ReferenceModel | None = None
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    method: str | None = None
    sample_rate: float = DEFAULT_SAMPLE_RATE
    min_step: float = DEFAULT_MIN_STEP
    singularity_margin: float = SINGULARITY_MARGIN
    elbow: str = "positive"
    noise: SensorNoise | None = None
    disturbance: Disturbance | None = None
    actuators: Actuators | None = None
    max_evaluations: int | None = None

    def simulate(self, **changes: Any) -> SimulationResult:
        """This run alone through :func:`~flexarm.simulate.simulate` (scipy)."""
        kwargs = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        kwargs.update(changes)
        return simulate(**kwargs)


@dataclass(frozen=True)
class Outcome:
    """What became of one run of :func:`simulate_many`.

    Attributes:
        result: the run, or None if it failed.
        error: the error that stopped it (a :class:`~flexarm.errors.FlexarmError`), or None.
        method: the integration method that ran: ``"RK45"`` (this module's, in the batch)
            or the scipy method of :func:`~flexarm.simulate.simulate`.
        batched: True when the run was integrated in the batch.
        reason: why this method: ``"batch"``, ``"method"`` (the controller's or the run's
            method is not RK45), ``"stiff at t = … s"`` or ``"step collapse at t = … s"``.
        steps, rejected_steps: accepted and rejected steps in the batch (0 for scipy runs).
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


def simulate_many(
    runs: Sequence[Run],
    *,
    detect_stiffness: bool = True,
    progress: bool = True,
) -> list[Outcome]:
    """Simulate many runs, integrating the compatible ones together (module docstring).

    Runs are batched when they have the same kind of controller (class and state size),
    joint model (class and switches), reference-model form, number of joints, task rows
    and motor coupling, and either all have sensor noise or none has (disturbances and
    limits mix freely); other runs form other batches. Each batched run's result is what it would
    be alone in a batch, bit for bit, and agrees with :func:`~flexarm.simulate.simulate`
    to the integration error.

    Args:
        runs: the runs.
        detect_stiffness: move a run that the stiffness test finds stiff to LSODA.
        progress: a progress bar (tqdm) of finished runs on stderr; ``False`` for none.

    Returns:
        One :class:`Outcome` per run, in order. Never raises for a run's failure: the
        outcome carries the error.
    """
    outcomes: list[Outcome | None] = [None] * len(runs)
    bar = _progress_bar(len(runs)) if progress else None

    def done(i: int, outcome: Outcome) -> None:
        outcomes[i] = outcome
        if bar is not None:
            bar.update(1)

    checked: list[tuple[Arm, Trajectory, float, np.ndarray]] = []

    def reachable(arm: Arm, trajectory: Trajectory, seed: np.ndarray,
                  singularity_margin: float) -> None:
        # one check per arm, trajectory and start branch of the batch (~15 ms each)
        for a, t, s, q in checked:
            if (a is arm and _same_trajectory(t, trajectory) and s == singularity_margin
                    and np.array_equal(q, seed)):
                return
        check_reachable(arm, trajectory, seed=seed, singularity_margin=singularity_margin)
        checked.append((arm, trajectory, singularity_margin, np.asarray(seed)))

    groups: dict[tuple[Any, ...], list[tuple[int, _Prepared]]] = {}
    for i, run in enumerate(runs):
        try:
            prepared = _prepare(run.plant, run.controller, run.trajectory, run.duration, run.q0,
                                run.dq0, run.qm0, run.dqm0, run.reference, run.rtol, run.atol,
                                run.method, run.sample_rate, run.min_step,
                                run.singularity_margin, reachable, elbow=run.elbow,
                                noise=run.noise, disturbance=run.disturbance,
                                actuators=run.actuators, max_evaluations=run.max_evaluations)
        except FlexarmError as exc:
            done(i, Outcome(None, exc, run.method or run.controller.integration_method, False,
                            "setup"))
            continue
        if prepared.method != "RK45":
            done(i, _alone(run, prepared.method, "method"))
            continue
        groups.setdefault(_group_key(prepared), []).append((i, prepared))
    for members in groups.values():
        _integrate_group(members, runs, detect_stiffness, done)
    if bar is not None:
        bar.close()
    return [o for o in outcomes if o is not None]


def _progress_bar(total: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc="simulate_many", file=sys.stderr)


def _alone(run: Run, method: str, reason: str) -> Outcome:
    """The run through :func:`~flexarm.simulate.simulate` with ``method`` (scipy).

    Its result names the method as that run alone would (``"controller"`` or ``"run"``),
    unless the batch switched it (``reason`` then says why).
    """
    try:  # a run that is not RK45 is simulated as it would be alone (its own method)
        result = run.simulate() if reason == "method" else run.simulate(method=method)
    except FlexarmError as exc:
        return Outcome(None, exc, method, False, reason)
    if reason != "method":
        result = dataclasses.replace(result, method_reason=reason)
    return Outcome(result, None, method, False, reason)


def _group_key(p: _Prepared) -> tuple[Any, ...]:
    """Runs with equal keys are integrated together."""
    loop = p.loop
    joints = loop.plant.joints
    noisy = loop.perturbations is not None and loop.perturbations.noise is not None
    return (type(loop.controller), loop.controller.state_size, loop.plant.n,
            tuple(loop.plant.arm.task.rows), _fixed_fields(joints),
            loop.plant.coupling_terms is None, _fixed_fields(loop.reference), p.x0.size, noisy)


def _fixed_fields(component: Any) -> tuple[Any, ...]:
    """The class and the non-numeric fields of a dataclass (those a batch cannot stack)."""
    return (type(component),) + tuple(
        (f.name, getattr(component, f.name)) for f in dataclasses.fields(component)
        if not _numeric(getattr(component, f.name)))


def _numeric(value: Any) -> bool:
    return not isinstance(value, bool | np.bool_) and isinstance(
        value, int | float | np.floating | np.integer | np.ndarray)


def _stack(components: Sequence[Any]) -> Any:
    """One dataclass whose numeric fields are stacked per run: (N, 1) or (N, n).

    The joint models and reference models of a batch (equal in their other fields, see
    :func:`_fixed_fields`); their element-wise methods then evaluate all runs at once.
    """
    first = components[0]
    out = object.__new__(type(first))
    for f in dataclasses.fields(first):
        value = getattr(first, f.name)
        if _numeric(value):
            value = np.array([np.asarray(getattr(c, f.name), dtype=float) for c in components])
            if value.ndim == 1:
                value = value[:, None]
        object.__setattr__(out, f.name, value)
    return out


class _Evaluator:
    """The closed loop's right-hand side of several runs at once, one row per run.

    The equations are those of :class:`flexarm.simulate._ClosedLoop`, from the same
    functions: :class:`~flexarm.terms.TermsPass` (Pinocchio, run by run),
    :meth:`~flexarm.reference.ReferenceModel.derivative`, the trajectory's ``sample``,
    the controller class's :meth:`~flexarm.controllers.base.Controller.batch_law` and
    :func:`~flexarm.plant.link_motor_accelerations`.
    """

    def __init__(self, prepared: Sequence[_Prepared], terms: TermsPass | None = None,
                 true_terms: TermsPass | None = None) -> None:
        loops = [p.loop for p in prepared]
        plant = loops[0].plant
        self.n, self.n_plant, self.n_ref = plant.n, loops[0].n_plant, loops[0].n_ref
        self.arms = [loop.plant.arm for loop in loops]
        #: Pinocchio's pass of every row, each with its own Data (given: kept rows' ones)
        self.terms = TermsPass(self.arms) if terms is None else terms
        #: the rows' noise, disturbances and limits, evaluated for all rows at once
        self.perturbations = _Perturbations([loop.perturbations for loop in loops])
        #: with noise (a batch has noise on every row or none, :func:`_group_key`), the
        #: controller's terms are at the measured state and the plant's at the true one
        self.true_terms = (None if self.perturbations.noise is None else
                           TermsPass(self.arms) if true_terms is None else true_terms)
        self.joints = _stack([loop.plant.joints for loop in loops])
        self.jm = np.array([loop.plant._jm for loop in loops])
        coupling = [loop.plant.coupling_terms for loop in loops]
        self.coupling = (None if coupling[0] is None else
                         tuple(np.array([c[k] for c in coupling if c is not None])
                               for k in range(3)))
        self.reference = _stack([loop.reference for loop in loops])
        self.law = type(loops[0].controller).batch_law([loop.controller for loop in loops])
        groups: list[tuple[Trajectory, list[int]]] = []
        for i, loop in enumerate(loops):
            for desired, rows in groups:
                if _same_trajectory(desired, loop.desired):
                    rows.append(i)
                    break
            else:
                groups.append((loop.desired, [i]))
        self.desired = groups

    def trajectory(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p_d, v_d of every run at its own time, (N, m) each."""
        if len(self.desired) == 1:
            return self.desired[0][0].sample(t)
        m = self.n_ref // 2
        p_d, v_d = np.empty((t.size, m)), np.empty((t.size, m))
        for desired, rows in self.desired:
            p_d[rows], v_d[rows] = desired.sample(t[rows])
        return p_d, v_d

    def __call__(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        """ẋ (N, d) of the runs at times t (N,) and states x (N, d).

        With perturbations, as :meth:`flexarm.simulate._ClosedLoop.rhs` has them, row by
        row with the same functions: the controller sees x + n(t), the plant moves under
        the applied (saturated) torque and the external link torque at the true state.
        """
        n, a = self.n, self.n_plant
        b = a + self.n_ref
        q, dq, dqm = x[:, :n], x[:, n : 2 * n], x[:, 3 * n : a]
        perturbations = self.perturbations
        seen = x[:, :a] if perturbations.noise is None else perturbations.measure(t, x[:, :a])
        terms = self.terms(seen[:, :n], seen[:, n : 2 * n])
        p_d, v_d = self.trajectory(t)
        x_ref = x[:, a:b]
        dx_ref = self.reference.derivative(x_ref, p_d, v_d)
        obs = Observation(t, seen[:, :n], seen[:, n : 2 * n], seen[:, 2 * n : 3 * n],  # type: ignore[arg-type]
                          seen[:, 3 * n :], terms, x_ref, dx_ref, p_d, v_d)
        tau, dz = self.law(obs, x[:, b:])
        plant_terms = terms if self.true_terms is None else self.true_terms(q, dq)
        ddq, ddqm = link_motor_accelerations(self.joints, self.jm, self.coupling, plant_terms,  # type: ignore[arg-type]
                                             x[:, :a], perturbations.apply(tau),
                                             perturbations.link_torque(t, plant_terms.J))
        return np.concatenate([dq, ddq, dqm, ddqm, dx_ref, dz], axis=1)


class _Perturbations:
    """The noise, disturbances and limits of a batch's rows, evaluated for all at once.

    The element-wise arithmetic of :class:`~flexarm.disturbances.BoundPerturbations` on
    stacked rows: the multisines' amplitudes, frequencies and phases stacked per row (one
    ``sin`` over all, summed along each row's own sines, as a row alone sums them), the
    saturation on the limited rows, Jᵀ F row by row where the force is on. A row's values
    are those of its run alone, bit for bit (tests/test_batch.py).
    """

    def __init__(self, rows: Sequence[BoundPerturbations | None]) -> None:
        def signals(pick: Callable[[BoundPerturbations], Multisine | None]
                    ) -> tuple[np.ndarray, tuple[np.ndarray, ...]] | None:
            found = [(r, s) for r, s in ((r, pick(p)) for r, p in enumerate(rows)
                                         if p is not None) if s is not None]
            if not found:
                return None
            index = np.array([r for r, _ in found])
            return index, tuple(np.stack([getattr(s, f) for _, s in found])
                                for f in ("_amplitude", "_omega", "_phase"))

        self.noise = signals(lambda p: p.noise)
        self.torque = signals(lambda p: p.torque)
        limited = [(r, p) for r, p in enumerate(rows) if p is not None and p.limit is not None]
        self.limited = np.array([r for r, _ in limited], dtype=int)
        self.limit = np.array([p.limit for _, p in limited], dtype=float)
        self.knee = np.array([[p.knee] for _, p in limited], dtype=float)
        pushed = [(r, p.force, p.disturbance) for r, p in enumerate(rows)
                  if p is not None and p.disturbance is not None]
        self.forces = [(r, force) for r, force, _ in pushed]
        #: each force's row, switch-on time and duration (0: a step), as force_at reads them
        self.switches = np.array([(r, d.force_time, d.force_duration) for r, _, d in pushed],
                                 dtype=float).reshape(len(pushed), 3)

    @staticmethod
    def _signal(stacked: tuple[np.ndarray, tuple[np.ndarray, ...]], t: np.ndarray
                ) -> np.ndarray:
        """Multisine ``__call__`` of every stacked row at its own time, (rows, C)."""
        index, (amplitude, omega, phase) = stacked
        return (amplitude * np.sin(omega * t[index, None, None] + phase)).sum(axis=2)

    def measure(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        """What the controllers see, x + n(t), (N, 4n): every row has noise here."""
        assert self.noise is not None
        return x + self._signal(self.noise, t)

    def apply(self, tau: np.ndarray) -> np.ndarray:
        """The applied torques of the commands tau (N, n)."""
        if not self.limited.size:
            return tau
        tau = tau.copy()
        tau[self.limited] = smooth_saturation(tau[self.limited], self.limit, self.knee)
        return tau

    def link_torque(self, t: np.ndarray, J: np.ndarray) -> np.ndarray | float:
        """The external link torques at t (N, n): Jᵀ F where the force is on, + n(t)."""
        if not self.forces and self.torque is None:
            return 0.0
        out = np.zeros((t.size, J.shape[2]))
        if self.forces:  # Disturbance.force_at of every row: on at the switch-on time
            at = t[self.switches[:, 0].astype(int)]
            start, length = self.switches[:, 1], self.switches[:, 2]
            on = (at >= start) & ((length == 0) | (at < start + length))
            for (r, force), active in zip(self.forces, on.tolist(), strict=True):
                if active:
                    out[r] = J[r].T @ force
        if self.torque is not None:
            out[self.torque[0]] += self._signal(self.torque, t)
        return out


def _same_trajectory(a: Any, b: Any) -> bool:
    """The same object, or equal dataclasses (arrays compared entry by entry)."""
    if a is b:
        return True
    if type(a) is not type(b) or not dataclasses.is_dataclass(a):
        return False
    for f in dataclasses.fields(a):
        if f.compare:
            x, y = getattr(a, f.name), getattr(b, f.name)
            same = (np.array_equal(x, y) if isinstance(x, np.ndarray) or isinstance(y, np.ndarray)
                    else x == y)
            if not same:
                return False
    return True


def _row_sums(x: np.ndarray) -> np.ndarray:
    """Σ_j x_ij of every row (N, d), by halving: columns j and j + d/2 added, then again.

    A fixed order of element-wise additions (the odd column out is added into the first),
    so that a row never depends on the others, in ~log2(d) array operations instead of d.
    """
    while x.shape[1] > 1:
        half = x.shape[1] // 2
        pairs = x[:, :half] + x[:, half : 2 * half]
        if x.shape[1] % 2:
            pairs[:, :1] += x[:, 2 * half :]
        x = pairs
    return x[:, 0]


def _rms(x: np.ndarray) -> np.ndarray:
    """scipy's RMS norm of every row, ‖x‖ / √d, with the row's sum in a fixed order."""
    return np.sqrt(_row_sums(x * x)) / math.sqrt(x.shape[1])


def _combine(K: list[np.ndarray], coefficients: Sequence[float]) -> np.ndarray:
    """Σ_j c_j K_j, term by term in order (zero coefficients skipped)."""
    total: np.ndarray | None = None
    for k, c in zip(K, coefficients, strict=False):
        if c != 0.0:
            total = k * c if total is None else total + k * c
    assert total is not None
    return total


class _State:
    """The integration state of the runs of one batch, one row per run still running."""

    def __init__(self, members: Sequence[tuple[int, _Prepared]],
                 detect_stiffness: bool = True) -> None:
        self.index = np.array([i for i, _ in members])  # the runs' positions in the call
        self.prepared = [p for _, p in members]
        rows = len(members)
        self.d = self.prepared[0].x0.size
        self.t = np.zeros(rows)
        self.y = np.array([p.x0 for p in self.prepared])
        self.f = np.zeros_like(self.y)
        self.h_abs = np.zeros(rows)
        self.rtol = np.array([p.rtol for p in self.prepared])[:, None]
        self.atol = np.array([p.atol for p in self.prepared])[:, None]
        self.piece = np.zeros(rows, dtype=int)  # index of the current piece
        self.end = np.array([p.cuts[1] for p in self.prepared])  # its end
        # the window each row's piece reads its inputs in (simulate._pieces)
        self.low = np.array([p.inputs[0][0] for p in self.prepared])
        self.high = np.array([p.inputs[0][1] for p in self.prepared])
        self.final = np.array([len(p.cuts) == 2 for p in self.prepared])
        self.starting = np.ones(rows, dtype=bool)  # f and h of the piece not yet known
        self.rejected = np.zeros(rows, dtype=bool)  # the current step was rejected once
        self.evaluations = np.zeros(rows, dtype=int)
        self.steps = np.zeros(rows, dtype=int)
        self.rejections = np.zeros(rows, dtype=int)
        self.stiff = np.zeros(rows, dtype=int)
        self.nonstiff = np.zeros(rows, dtype=int)
        self.next_check = np.full(rows, _WINDOW)
        self.t_check = np.zeros(rows)
        self.min_step = np.array([p.loop.min_step for p in self.prepared])
        # simulation.max_evaluations per run (no budget: the most an int64 holds)
        self.budget = np.array([_NO_BUDGET if p.loop.max_evaluations is None
                                else min(p.loop.max_evaluations, _NO_BUDGET)
                                for p in self.prepared], dtype=np.int64)
        # the output samples: one flat table, run i's rows from offset[i]
        sizes = [p.samples.size for p in self.prepared]
        self.offset = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        self.size = np.array(sizes)
        width = max(sizes) + 1
        self.sample_times = np.full((rows, width), np.inf)
        for r, p in enumerate(self.prepared):
            self.sample_times[r, : p.samples.size] = p.samples
        self.next_sample = np.zeros(rows, dtype=int)
        self.window = 8  # output samples looked at per step (doubled when a step holds more)
        self.detect_stiffness = detect_stiffness
        self.out = np.empty((sum(sizes), self.d))
        self.evaluate = _Evaluator(self.prepared)

    def keep(self, mask: np.ndarray) -> None:
        """Drop the rows not in ``mask`` (finished, failed or moved runs)."""
        for name in ("index", "t", "y", "f", "h_abs", "rtol", "atol", "piece", "end", "low",
                     "high", "final",
                     "starting", "rejected", "evaluations", "steps", "rejections", "stiff",
                     "nonstiff", "next_check", "t_check", "min_step", "budget", "offset", "size",
                     "sample_times", "next_sample"):
            setattr(self, name, getattr(self, name)[mask])
        keep = mask.tolist()
        self.prepared = [p for p, k in zip(self.prepared, keep, strict=True) if k]
        if self.prepared:
            true = self.evaluate.true_terms
            self.evaluate = _Evaluator(self.prepared, self.evaluate.terms.subset(keep),
                                       None if true is None else true.subset(keep))


def _integrate_group(members: Sequence[tuple[int, _Prepared]], runs: Sequence[Run],
                     detect_stiffness: bool, done: Callable[[int, Outcome], None]) -> None:
    """Integrate one batch of compatible RK45 runs (module docstring), reporting each."""
    clock = time.perf_counter()
    s = _State(members, detect_stiffness)
    samplers: dict[Arm, TermsPass] = {}  # Pinocchio's pass of each arm's output samples
    while s.index.size:
        remove: dict[int, tuple[str, Any]] = {}  # row -> (kind, payload)
        _attempt(s, remove)
        # the budget as simulate() keeps it: a run that needed more evaluations fails,
        # also one that finished in this attempt (its last attempt went beyond the budget)
        for r in np.flatnonzero(s.evaluations > s.budget).tolist():
            if remove.get(r, ("done",))[0] == "done":
                p = s.prepared[r]
                remove[r] = ("failed", EvaluationBudgetError(_failure(
                    budget_message(int(s.budget[r])), float(s.t[r]), s.y[r], p.loop.plant)))
        if detect_stiffness:
            for r in np.flatnonzero(s.stiff >= _STIFF_COUNT).tolist():
                remove.setdefault(r, ("stiff", float(s.t[r])))
        collapse = np.flatnonzero(s.evaluations >= s.next_check)
        for r in collapse.tolist():
            if s.t[r] - s.t_check[r] < _WINDOW * s.min_step[r]:
                remove.setdefault(r, ("collapse", float(s.t[r])))
            else:
                s.next_check[r] += _WINDOW
                s.t_check[r] = s.t[r]
        if not remove:
            continue
        for r, (kind, payload) in remove.items():
            i = int(s.index[r])
            if kind == "done":
                result = _result(s.prepared[r], s.out[s.offset[r] : s.offset[r] + s.size[r]],
                                 int(s.evaluations[r]), clock, samplers)
                done(i, Outcome(result, None, "RK45", True, "batch", int(s.steps[r]),
                                int(s.rejections[r])))
            elif kind == "failed":
                done(i, Outcome(None, payload, "RK45", True, "batch", int(s.steps[r]),
                                int(s.rejections[r])))
            else:
                what = "stiff" if kind == "stiff" else "step collapse"
                reason = f"{what} at t = {payload:.6g} s"
                done(i, _alone(runs[i], STIFF_METHOD, reason))
        mask = np.ones(s.index.size, dtype=bool)
        mask[list(remove)] = False
        s.keep(mask)


def _attempt(s: _State, remove: dict[int, tuple[str, Any]]) -> None:
    """One step attempt of every run (rows starting a piece: its f and initial step)."""
    t, y, f = s.t, s.y, s.f
    start = s.starting
    stepping = ~start
    any_start = bool(start.any())
    # scipy's _step_impl: the smallest step, 10 ulp of t; h_abs clipped on a first attempt
    min_step = 10 * np.abs(np.nextafter(t, np.inf) - t)
    h_abs = np.where(~s.rejected & (s.h_abs < min_step), min_step, s.h_abs)
    tiny = stepping & (h_abs < min_step)
    for r in np.flatnonzero(tiny).tolist():
        remove[r] = ("failed", SimulationError(_failure(
            "the integrator failed (Required step size is less than spacing between numbers.)",
            float(t[r]), y[r], s.prepared[r].loop.plant)))
    t_new = t + h_abs
    t_new = np.where(t_new > s.end, s.end, t_new)
    h = t_new - t
    h_abs = np.abs(h)
    hc = h[:, None]
    K: list[np.ndarray] = [f]
    y_new = y
    stage6 = y
    h0 = np.zeros_like(t)
    scale0 = s.atol + np.abs(y) * s.rtol if any_start else y
    for stage in range(1, 7):
        if stage < 6:
            T = t + _C[stage] * h
            Y = y + _combine(K, _A[stage]) * hc
            if stage == 5:
                stage6 = Y
        else:
            y_new = y + hc * _combine(K, _B)
            T, Y = t + h, y_new
        if any_start:  # a starting row: f(t0, y0) first, then scipy's initial-step probe
            if stage == 2:
                Tp, Yp = t + h0, y + h0[:, None] * K[1]
            else:
                Tp, Yp = t, y
            T = np.where(start, Tp, T)
            Y = np.where(start[:, None], Yp, Y)
        F = _evaluate(s, T, Y, remove)
        K.append(F)
        if any_start and stage == 1:
            f0 = F
            d0, d1 = _rms(y / scale0), _rms(f0 / scale0)
            h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / np.where(d1 > 0, d1, 1.0))
            h0 = np.minimum(h0, s.end - t)
    s.evaluations += np.where(start, 2, 6)
    if any_start:
        f0, f1 = K[1], K[2]
        d1 = _rms(f0 / scale0)
        with np.errstate(divide="ignore"):
            d2 = _rms((f1 - f0) / scale0) / h0
            h1 = np.where((d1 <= 1e-15) & (d2 <= 1e-15), np.maximum(1e-6, h0 * 1e-3),
                          (0.01 / np.maximum(d1, d2)) ** (1 / 5))
        first = np.minimum(np.minimum(100 * h0, h1), s.end - t)
    # scipy's error control on the stepping rows
    f_new = K[6]
    scale = s.atol + np.maximum(np.abs(y), np.abs(y_new)) * s.rtol
    error = _combine(K, _E) * hc
    error_norm = _rms(error / scale)
    with np.errstate(divide="ignore"):
        grow = _SAFETY * error_norm**_EXPONENT
    accept = stepping & (error_norm < 1)
    factor = np.where(error_norm == 0, _MAX_FACTOR, np.minimum(_MAX_FACTOR, grow))
    factor = np.where(s.rejected, np.minimum(1.0, factor), factor)
    shrink = np.maximum(_MIN_FACTOR, grow)
    reject = stepping & ~accept
    new_h = np.where(accept, h_abs * factor, np.where(reject, h_abs * shrink, s.h_abs))
    if any_start:
        new_h = np.where(start, first, new_h)
        s.f = np.where(start[:, None], K[1], s.f)
    s.h_abs = new_h
    s.rejected = reject
    s.rejections += reject
    s.steps += accept
    if not accept.any():
        s.starting = np.zeros_like(start)
        return
    rows = np.flatnonzero(accept)
    _dense_samples(s, rows, K, y, t, t_new, h)
    # the stiffness test of Hairer & Wanner on the accepted steps:
    # h ρ = h ‖f(y₇) − f(y₆)‖ / ‖y₇ − y₆‖, the two norms' ratio under one square root
    if s.detect_stiffness:
        numerator = _row_sums(np.square(f_new - K[5]))
        denominator = _row_sums(np.square(y_new - stage6))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            h_rho = np.where(denominator > 0, h * np.sqrt(numerator / denominator), 0.0)
        stiff = accept & (h_rho > _STIFF_HRHO)
        s.stiff = s.stiff + stiff
        s.nonstiff = np.where(stiff, 0, s.nonstiff + (accept & ~stiff))
        s.stiff = np.where(s.nonstiff >= _NONSTIFF_RESET, 0, s.stiff)
    s.t = np.where(accept, t_new, t)
    s.y = np.where(accept[:, None], y_new, y)
    s.f = np.where(accept[:, None], f_new, s.f)
    s.starting = np.zeros_like(start)
    # pieces that ended: the run restarts at the breakpoint, or is done
    ended = rows[t_new[rows] == s.end[rows]]
    for r in ended.tolist():
        if s.final[r]:
            remove.setdefault(r, ("done", None))
            continue
        cuts = s.prepared[r].cuts
        s.piece[r] += 1
        s.end[r] = cuts[s.piece[r] + 1]
        s.low[r], s.high[r] = s.prepared[r].inputs[s.piece[r]]
        s.final[r] = s.piece[r] + 2 == len(cuts)
        s.starting[r] = True
    # a run that ended a piece at its last sample has it written by its next start
    last = rows[(t_new[rows] == s.end[rows]) & s.final[rows]]
    for r in last.tolist():
        if s.next_sample[r] < s.size[r]:  # the final sample, exactly at the end
            s.out[s.offset[r] + s.next_sample[r]] = s.y[r]
            s.next_sample[r] += 1


def _dense_samples(s: _State, rows: np.ndarray, K: list[np.ndarray], y: np.ndarray,
                   t: np.ndarray, t_new: np.ndarray, h: np.ndarray) -> None:
    """Write the output samples inside the accepted steps, by Shampine's dense output.

    scipy's ``RkDenseOutput``: y(t_old + x h) = y_old + h Σ_k Q_k x^(k+1), Q = Kᵀ P. A
    sample at a breakpoint belongs to the next piece (as in
    :func:`~flexarm.simulate.simulate`), where it is the start, x = 0.
    """
    pointer = s.next_sample[rows]
    limit = t_new[rows]
    open_end = (limit == s.end[rows]) & ~s.final[rows]  # the breakpoint is the next piece's
    last = s.sample_times.shape[1] - 1  # a column of +inf: past every run's samples
    while True:  # how many samples each step holds: a window of the next ones at once
        k = np.minimum(pointer + np.arange(s.window)[:, None], last)  # (window, rows)
        at = s.sample_times[rows, k]
        # due samples are a prefix of the window (the times are sorted, +inf after the end)
        count = ((at < limit) | ((at == limit) & ~open_end)).sum(axis=0)
        if count.max() < s.window:
            break
        s.window *= 2
    holding = count > 0
    if not holding.any():
        return
    rows, pointer, count = rows[holding], pointer[holding], count[holding]
    Ks = [k[rows] for k in K]
    Q = [_combine(Ks, _P[:, j].tolist()) for j in range(4)]
    which = np.repeat(np.arange(rows.size), count)  # one entry per sample
    first = np.cumsum(count) - count
    k = pointer[which] + np.arange(which.size) - first[which]
    r = rows[which]
    step = h[r]
    x = ((s.sample_times[r, k] - t[r]) / step)[:, None]
    p1 = x
    p2 = p1 * x
    p3 = p2 * x
    p4 = p3 * x
    value = (Q[0][which] * p1 + Q[1][which] * p2 + Q[2][which] * p3
             + Q[3][which] * p4) * step[:, None] + y[r]
    s.out[s.offset[r] + k] = value
    s.next_sample[rows] = pointer + count


def _evaluate(s: _State, T: np.ndarray, Y: np.ndarray,
              remove: dict[int, tuple[str, Any]]) -> np.ndarray:
    """ẋ of every row; a row that diverged or raised fails alone (its ẋ is then 0).

    Each row reads its inputs at T clamped into its piece's window, its own side of
    every switch (:func:`flexarm.simulate._pieces`).
    """
    T = np.minimum(np.maximum(T, s.low), s.high)
    if not np.abs(Y).max() < _BLOW_UP:  # some entry is large or NaN (NaN compares False)
        fine = np.abs(Y).max(axis=1) < _BLOW_UP  # the rows: a NaN makes its row's max NaN
        for r in np.flatnonzero(~fine).tolist():
            remove.setdefault(r, ("failed", SimulationError(_failure(
                "the run diverged", float(T[r]), Y[r], s.prepared[r].loop.plant))))
        Y = np.where(fine[:, None], Y, s.y)
        T = np.where(fine, T, s.t)
    failed = [r for r, (kind, _) in remove.items() if kind == "failed"]
    if failed:  # rows failed earlier in this attempt: keep them off the evaluation
        Y, T = Y.copy(), T.copy()
        Y[failed], T[failed] = s.y[failed], s.t[failed]
    try:
        return s.evaluate(T, Y)
    except Exception:  # one row raised: evaluate row by row to find it, the others go on
        F = np.zeros_like(Y)
        for r in range(T.size):
            if r in remove:
                continue
            try:
                F[r] = _Evaluator([s.prepared[r]])(T[r : r + 1], Y[r : r + 1])[0]
            except FlexarmError as exc:
                remove[r] = ("failed", exc)
            except Exception as exc:  # noqa: BLE001 - a run's failure is its outcome
                remove[r] = ("failed", SimulationError(_failure(
                    f"the right-hand side raised {type(exc).__name__}: {exc}", float(T[r]),
                    Y[r], s.prepared[r].loop.plant)))
        return F


def _result(p: _Prepared, X: np.ndarray, evaluations: int, clock: float,
            samplers: dict[Arm, TermsPass]) -> SimulationResult:
    """The sampled result of a batched run: :func:`~flexarm.simulate._sample`, as alone.

    Its ``wall_time_s`` is from ``clock`` (the batch's start) to the end of its sampling,
    as a single run's covers its integration and sampling.

    Pinocchio's pass over the samples is a :class:`~flexarm.terms.TermsPass` of
    :data:`~flexarm.arm.TERMS_BLOCK` rows per arm, kept in ``samplers`` for the batch's
    other runs of that arm.
    """
    loop = p.loop
    arm = loop.plant.arm
    if arm not in samplers:
        samplers[arm] = TermsPass.of_arm(arm)
    result = _sample(loop, p.samples.copy(), X, samplers[arm])
    return dataclasses.replace(
        result, wall_time_s=time.perf_counter() - clock, rhs_evaluations=evaluations,
        method="RK45", method_reason="batch", plant=loop.plant,
        trajectory=None if isinstance(loop.desired, _Hold) else loop.desired)


__all__ = ["Outcome", "Run", "STIFF_METHOD", "simulate_many"]
