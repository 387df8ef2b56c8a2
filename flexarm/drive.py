"""Integrating prepared runs (:func:`flexarm.simulate.prepare`), one or many, by one path.

* Under RK45, :func:`integrate` steps the rows of one :class:`~flexarm.loop.ClosedLoop`
  with :mod:`flexarm.integrate`'s Dormand–Prince, each run its own steps, so a run's
  numbers do not depend on what else is integrated with it.
* Under another method, :func:`alone` integrates the run's single row with scipy's
  ``solve_ivp`` (imported only then).
* A run that RK45 finds stiff, or whose step size collapses, is integrated again from the
  start with LSODA (:data:`STIFF_METHOD`), alone or in a batch alike.

The checks of a run are written once (:class:`_Watch`): its budget of evaluations and
the step-size collapse; divergence is the loop's own check.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from flexarm.errors import EvaluationBudgetError, FlexarmError, SimulationError
from flexarm.integrate import STIFF_COUNT, Integration, Problem
from flexarm.loop import Blocks, ClosedLoop, failure, sample
from flexarm.result import SimulationResult
from flexarm.sampled import Sampler
from flexarm.settings import SimulationSettings, budget_message
from flexarm.terms import TermsPass
from flexarm.trajectory import Hold

#: The step-size collapse test: over every window of _WINDOW right-hand-side evaluations a
#: run must advance at least _WINDOW x min_step in time (docs/simulation.md).
_WINDOW = 10_000
#: The method a run found stiff (or with a collapsed step) is integrated again with.
STIFF_METHOD = "LSODA"
_NO_BUDGET = np.iinfo(np.int64).max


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


@dataclass(frozen=True)
class Prepared:
    """A run ready to integrate (:func:`prepare`)."""

    settings: SimulationSettings
    blocks: Blocks
    problem: Problem
    method: str
    reason: str
    duration: float
    progress: Callable[[str, float], None] | None = None
    sampler: Sampler | None = None

    def start(self, y: np.ndarray) -> None:
        """Begin the run's integration (again) in state y, its start (changed in place).

        A sampled run's blocks are reset and its first held torque written into y.
        """
        if self.sampler is not None:
            lay = self.blocks.layout
            y[lay.held] = self.sampler.start(np.asarray(self.problem.cuts), y[lay.plant])

    def at_cut(self, cut: int, y: np.ndarray) -> None:
        """At cut ``cut``, in state y (changed in place): the held torque of a sampled run."""
        if self.sampler is not None:
            lay = self.blocks.layout
            y[lay.held] = self.sampler.at_cut(cut, y[lay.plant])

    def at_events(self, first: int, states: np.ndarray) -> None:
        """Events ``first`` .. ``first + c - 1`` passed, in their states (c, d).

        A sampled run's samples inside the pieces (:meth:`flexarm.sampled.Sampler.at_sample`).
        """
        if self.sampler is not None:
            for k, x in self.samples_at(first, states):
                self.sampler.at_sample(k, x)

    def samples_at(self, first: int, states: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """The samples of events ``first`` .. and their plant states (4n,), from (c, d)."""
        assert self.sampler is not None
        plant, index = self.blocks.layout.plant, self.sampler.event_samples
        return [(int(index[i]), x[plant]) for i, x in enumerate(states, start=first)]


def _sampled(p: Prepared, t: np.ndarray, X: np.ndarray, evaluations: int,
             sampler: TermsPass | None = None) -> SimulationResult:
    """:func:`~flexarm.loop.sample` of a run, a law's error there as the run's failure."""
    try:
        return sample(p.blocks, t, X, evaluations, sampler, progress=p.progress,
                      held=None if p.sampler is None else p.sampler.record())
    except FlexarmError:
        raise
    except Exception as exc:
        raise SimulationError(
            f"evaluating the outputs at the samples raised {type(exc).__name__}: {exc}"
        ) from exc


class _Watch:
    """The checks of a run, row by row: its budget of evaluations and the step collapse.

    The budget: a run that needed more than ``max_evaluations`` fails
    (:class:`~flexarm.errors.EvaluationBudgetError`, so a run that succeeds used at most
    its budget). The collapse: over every window of _WINDOW evaluations a run must
    advance at least _WINDOW x ``min_step`` (a relay torque chattering on q̇_m = 0 would
    otherwise take millions of evaluations for half a simulated second).
    """

    def __init__(self, prepared: Sequence[Prepared]) -> None:
        settings = [p.settings for p in prepared]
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
    for r, p in enumerate(members):
        p.start(rows.y[r])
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
        for r, first, states in rows.crossed:  # before the cuts: a sample's time comes first
            if r not in failed:
                try:
                    watch.prepared[r].at_events(first, states)
                except FlexarmError as exc:
                    failed[r] = exc
        for r in np.flatnonzero(rows.piece != pieces).tolist():
            p = watch.prepared[r]
            if r not in failed:
                try:
                    p.at_cut(int(rows.piece[r]), rows.y[r])
                except FlexarmError as exc:
                    failed[r] = exc
            if p.progress is not None:
                p.progress("integrating", float(rows.t[r]))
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


def advance(p: Prepared, loop: ClosedLoop, y: np.ndarray, cut: int, step: float | None
            ) -> tuple[np.ndarray, int, np.ndarray, float]:
    """The state at the end of piece ``cut`` of a run, from y at its start, by RK45.

    The piece alone, as :func:`integrate` integrates it inside the whole run (the
    integrator restarts at every cut, or carries the step size across it, which
    ``step`` passes on: so it gives the same bits): for stepping a run piece by piece
    (:mod:`flexarm.gym`). ``loop`` is the run's own (``ClosedLoop([p.blocks])``);
    ``step``: what the previous piece returned (None for the first). Returns the end
    state, the index of the first of the run's events inside the piece and their states
    (c, d), and the step size the next piece starts with.

    Raises:
        SimulationError: the piece diverged or its step collapsed below 10 ulp of t.
    """
    problem = p.problem
    a, b = problem.cuts[cut : cut + 2]
    first, events = problem.events_in(a, b)
    piece = Problem(y, [a, b], [problem.inputs[cut]], np.empty(0), problem.rtol,
                    problem.atol, events,
                    first_step=step if problem.carry and cut > 0 else None)
    rows = Integration([piece], loop.evaluate,
                       lambda r, what, t, x: SimulationError(loop.failure(r, what, t, x)),
                       detect_stiffness=False)
    states = []
    while True:
        failed: dict[int, Exception] = {}
        finished = rows.attempt(failed)
        if failed:
            raise failed[0]
        states += [x for _, _, x in rows.crossed]
        if finished:
            return (rows.y[0].copy(), first,
                    np.concatenate(states) if states else np.empty((0, y.size)),
                    float(rows.h_abs[0]))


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
    x = problem.y0.copy()
    p.start(x)
    for piece, (a, b, (low, high)) in enumerate(zip(cuts[:-1], cuts[1:], problem.inputs,
                                                    strict=True)):
        if piece:
            x = x.copy()
            p.at_cut(piece, x)
        last = b == duration
        inside = samples[(samples >= a) & ((samples <= b) if last else (samples < b))]
        first, events = problem.events_in(a, b)
        window[:] = [low, high]
        # the outputs, the events inside the piece and its end, once each in time order
        t_eval, where = np.unique(np.concatenate([inside, events, [] if last else [b]]),
                                  return_inverse=True)
        sol = solve_ivp(rhs, (a, b), x, method=method, rtol=problem.rtol, atol=problem.atol,
                        t_eval=t_eval)
        if sol.status != 0:  # the last output reached, or the piece's start before any
            t_last, x_last = (sol.t[-1], sol.y[:, -1]) if sol.t.size else (a, x)
            raise SimulationError(loop.failure(
                0, f"the integrator failed ({sol.message})", t_last, x_last))
        states = sol.y.T[where]
        pieces_t.append(inside)
        pieces_x.append(states[: inside.size])
        p.at_events(first, states[inside.size : inside.size + events.size])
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
