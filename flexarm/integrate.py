"""An explicit Runge–Kutta integrator over rows: N problems stepped together, each its own.

A method is its tableau as data (:class:`Tableau`, as in scipy's ``_ivp/rk.py``) plus one
generic step (:meth:`Integration.attempt`). The one method shipped is Dormand–Prince 5(4)
(:data:`DORMAND_PRINCE`; Dormand & Prince, J. Comp. Appl. Math. 6, 1980; Hairer, Nørsett &
Wanner, *Solving ODEs I*, Sec. II.4) with exactly the error control and step-size rule of
scipy's ``RK45``: the RMS error norm with scale atol + max(|y|, |y_new|) rtol, the safety
factor 0.9, the factors 0.2 and 10, no growth after a rejection, the initial step of
Hairer et al. (scipy's ``select_initial_step``, one extra evaluation), the smallest step
(10 ulp of t) and the dense output of Shampine (1986) at the output samples and at the
events (the times a sampled controller reads the plant, inside the pieces).

Every row has its own t, step size, accepted and rejected steps, pieces (it restarts at
each cut, as at the corners of a square, or carries its step size across one,
:attr:`Problem.carry`) with the window its right-hand side reads its
inputs in, its own rtol, atol and samples; only the stage evaluations are shared. Every
operation is row by row (element-wise arithmetic, sums in a fixed order), so a row's
numbers do not depend on the other rows. Hand-written because no library steps many
independent adaptive problems in one vectorised call (scipy's ``solve_ivp`` integrates
one system; stacking runs into one system would give them one step size).

Stiffness is detected by the test of Hairer & Wanner (*Solving ODEs II*, Sec. IV.2, as
in their code DOPRI5): h ρ ≈ h ‖f(y₇) − f(y₆)‖ / ‖y₇ − y₆‖ (the last two stages, both at
t + h) above 3.25 on 15 accepted steps without 6 non-stiff steps in between
(:attr:`Integration.stiff`). Other checks (budgets, divergence) are the caller's,
through the right-hand side it passes and the counters it reads.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Tableau:
    """An explicit embedded Runge–Kutta pair with dense output (scipy's ``rk.py`` fields).

    Attributes:
        c: the nodes, one per stage.
        a: the coefficients of the stages, row s has s entries.
        b: the weights of the solution (its order is ``order``).
        e: the weights of the error estimate (b − b̂, with the last, FSAL, stage).
        p: the dense-output coefficients (stages + 1, degree).
        error_order: the order of the error estimator (step factor exponent −1/(it + 1)).
    """

    c: tuple[float, ...]
    a: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]
    e: tuple[float, ...]
    p: np.ndarray
    error_order: int


#: Dormand–Prince 5(4), scipy's RK45 tableau (rk.py), as Python floats.
DORMAND_PRINCE = Tableau(
    c=(0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0),
    a=((), (1 / 5,), (3 / 40, 9 / 40), (44 / 45, -56 / 15, 32 / 9),
       (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
       (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656)),
    b=(35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
    e=(-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40),
    p=np.array([
        [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
        [0, 0, 0, 0],
        [0, 131558114200 / 32700410799, -68118460800 / 10900136933,
         87487479700 / 32700410799],
        [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
        [0, 127303824393 / 49829197408, -318862633887 / 49829197408,
         701980252875 / 199316789632],
        [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
        [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423]]),
    error_order=4,
)
# scipy's step-size rule (rk.py)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
# Hairer & Wanner's stiffness test (DOPRI5): h ρ above 3.25 on 15 steps, reset by 6 below
_STIFF_HRHO, STIFF_COUNT, _NONSTIFF_RESET = 3.25, 15, 6

#: ẏ of the rows: ``fun(T, Y, safe, failed)`` with times T (N,) and states Y (N, d); a
#: row it cannot evaluate goes into ``failed`` (row -> error) and is evaluated at its
#: ``safe`` state (its last accepted one) instead.
Fun = Callable[[np.ndarray, np.ndarray, np.ndarray, dict[int, Exception]], np.ndarray]
#: The error of row r that failed with message ``what`` at time t and state y.
Fail = Callable[[int, str, float, np.ndarray], Exception]


@dataclass(frozen=True)
class Problem:
    """One row's problem: y(0), its pieces, output samples, events and tolerances.

    Piece k runs from ``cuts[k]`` to ``cuts[k + 1]`` and evaluates the right-hand side at
    times clamped into ``inputs[k]`` (its own side of every switch of its inputs). The
    events (sorted, each inside a piece, never on a cut) are times whose states the
    caller reads as the integration passes them (:attr:`Integration.crossed`).

    With ``carry``, a piece after the first starts with the step size the last step
    proposed (one evaluation, f at the cut) instead of the initial-step probe (two, and
    from a state at rest a first step of 1e-6 s that takes four more to grow): a
    sampled run's cuts are the arrivals of its held torque, every period, and the
    switches of its disturbance, where an input jumps; the error control rejects a
    carried step too long for the new piece. ``first_step`` starts the first piece so
    too (a piece of such a run integrated alone, :func:`flexarm.drive.advance`).
    """

    y0: np.ndarray
    cuts: Sequence[float]
    inputs: Sequence[tuple[float, float]]
    samples: np.ndarray
    rtol: float
    atol: float
    events: np.ndarray = field(default_factory=lambda: np.empty(0))
    carry: bool = False
    first_step: float | None = None

    def events_in(self, a: float, b: float) -> tuple[int, np.ndarray]:
        """The events in (a, b): the index of the first, and their times [s]."""
        first, stop = np.searchsorted(self.events, [a, b])
        return int(first), self.events[first:stop]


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


def _combine(K: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Σ_j c_j K_j over the leading axis of K (stages, N, d), in the order of j.

    numpy reduces a leading axis by adding its slices one after the other, element-wise,
    so every entry is summed in the same order whatever N: a row never depends on the
    others. ``coefficients`` is (j, 1, 1), or (k, j, 1, 1) for k sums at once.
    """
    return np.add.reduce(K * coefficients, axis=-3)


class Integration:
    """The integration of N problems, one row each, advanced one attempt at a time.

    Args:
        problems: one per row (the same state size).
        fun: the right-hand side of the rows (:data:`Fun`).
        fail: makes a row's error (:data:`Fail`), for a step below the smallest one.
        tableau: the method.
        detect_stiffness: count stiff steps (:attr:`stiff`).
    """

    _ROW_FIELDS = ("t", "y", "f", "h_abs", "rtol", "atol", "piece", "end", "low", "high",
                   "final", "starting", "resuming", "rejected", "evaluations",
                   "steps", "rejections", "stiff", "nonstiff", "offset", "size",
                   "sample_times", "next_sample", "event_times", "next_event")

    def __init__(self, problems: Sequence[Problem], fun: Fun, fail: Fail,
                 tableau: Tableau = DORMAND_PRINCE, detect_stiffness: bool = True) -> None:
        self.problems = list(problems)
        self.fun, self.fail, self.tableau = fun, fail, tableau
        # the tableau's coefficients shaped to multiply the stages (stages, N, d)
        column: Callable[[Sequence[float]], np.ndarray] = lambda c: np.array(  # noqa: E731
            c, dtype=float).reshape(-1, 1, 1)
        self._a = [column(row) for row in tableau.a]
        self._b, self._e = column(tableau.b), column(tableau.e)
        self._p = tableau.p.T.reshape(tableau.p.shape[1], -1, 1, 1)
        self.detect_stiffness = detect_stiffness
        rows = len(self.problems)
        self.t = np.array([p.cuts[0] for p in self.problems], dtype=float)  # each its start
        self.y = np.array([p.y0 for p in self.problems])
        self.f = np.zeros_like(self.y)
        self.h_abs = np.array([p.first_step or 0.0 for p in self.problems])
        self.rtol = np.array([p.rtol for p in self.problems])[:, None]
        self.atol = np.array([p.atol for p in self.problems])[:, None]
        self.piece = np.zeros(rows, dtype=int)  # index of the current piece
        self.end = np.array([p.cuts[1] for p in self.problems])  # its end
        self.low = np.array([p.inputs[0][0] for p in self.problems])
        self.high = np.array([p.inputs[0][1] for p in self.problems])
        self.final = np.array([len(p.cuts) == 2 for p in self.problems])
        # f and h of the piece not yet known (starting), or f only (resuming: h carried)
        self.resuming = np.array([p.first_step is not None for p in self.problems])
        self.starting = ~self.resuming
        self.rejected = np.zeros(rows, dtype=bool)  # the current step was rejected once
        #: right-hand-side evaluations, accepted and rejected steps per row
        self.evaluations = np.zeros(rows, dtype=int)
        self.steps = np.zeros(rows, dtype=int)
        self.rejections = np.zeros(rows, dtype=int)
        #: stiff accepted steps since the last run of non-stiff ones (Hairer & Wanner)
        self.stiff = np.zeros(rows, dtype=int)
        self.nonstiff = np.zeros(rows, dtype=int)
        # the output samples: one flat table, row i's from offset[i]
        sizes = [p.samples.size for p in self.problems]
        self.offset = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        self.size = np.array(sizes)
        self.sample_times = _table([p.samples for p in self.problems])
        self.next_sample = np.zeros(rows, dtype=int)
        # output samples and events looked at per step (doubled when a step holds more)
        self.window = self.event_window = 8
        self.out = np.empty((sum(sizes), self.y.shape[1]))
        self.event_times = _table([p.events for p in self.problems])
        self.next_event = np.zeros(rows, dtype=int)
        #: the events the last attempt passed: (row, index of its first, states (c, d))
        self.crossed: list[tuple[int, int, np.ndarray]] = []

    def __len__(self) -> int:
        return len(self.problems)

    def output(self, r: int) -> np.ndarray:
        """The states of row r at its output samples (complete once it is done)."""
        return self.out[self.offset[r] : self.offset[r] + self.size[r]]

    def keep(self, mask: np.ndarray, fun: Fun) -> None:
        """Drop the rows not in ``mask``; ``fun`` is the right-hand side of those kept."""
        for name in self._ROW_FIELDS:
            setattr(self, name, getattr(self, name)[mask])
        self.problems = [p for p, k in zip(self.problems, mask.tolist(), strict=True) if k]
        self.fun = fun

    def _evaluate(self, T: np.ndarray, Y: np.ndarray, failed: dict[int, Exception]
                  ) -> np.ndarray:
        """ẏ of every row, each at T clamped into its piece's input window."""
        return self.fun(np.minimum(np.maximum(T, self.low), self.high), Y, self.y, failed)

    def attempt(self, failed: dict[int, Exception]) -> list[int]:
        """One step attempt of every row; returns the rows that reached their end.

        A row starting a piece evaluates f and its initial step instead (two
        evaluations); the others take one step of the tableau (one evaluation per
        stage), a resuming row after evaluating f at its cut. Rows that cannot go on are
        put in ``failed``.
        """
        tab = self.tableau
        t, y = self.t, self.y
        self.crossed = []
        start, resume = self.starting, self.resuming
        if resume.any():  # f at the cut, under the new piece's inputs
            self.f = np.where(resume[:, None], self._evaluate(t, y, failed), self.f)
            self.evaluations += resume
            self.resuming = np.zeros_like(resume)
        f = self.f
        stepping = ~start
        any_start = bool(start.any())
        # scipy's _step_impl: the smallest step, 10 ulp of t; h_abs clipped on a first attempt
        min_step = 10 * np.abs(np.nextafter(t, np.inf) - t)
        h_abs = np.where(~self.rejected & (self.h_abs < min_step), min_step, self.h_abs)
        tiny = stepping & (h_abs < min_step)
        for r in np.flatnonzero(tiny).tolist():
            failed[r] = self.fail(r, "the integrator failed (Required step size is less than "
                                  "spacing between numbers.)", float(t[r]), y[r])
        t_new = t + h_abs
        t_new = np.where(t_new > self.end, self.end, t_new)
        h = t_new - t
        h_abs = np.abs(h)
        hc = h[:, None]
        stages = len(tab.c)
        K = np.empty((stages + 1, *y.shape))  # the stages' derivatives, K[0] = f
        K[0] = f
        y_new = y
        last_stage = y
        h0 = np.zeros_like(t)
        scale0 = self.atol + np.abs(y) * self.rtol if any_start else y
        # every row starting a piece (a single run at each cut): two evaluations are all
        # it needs, the stages after them are not evaluated
        only_start = not stepping.any()
        for stage in range(1, 3 if only_start else stages + 1):
            if stage < stages:
                T = t + tab.c[stage] * h
                Y = y + _combine(K[:stage], self._a[stage]) * hc
                if stage == stages - 1:
                    last_stage = Y
            else:
                y_new = y + hc * _combine(K[:stages], self._b)
                T, Y = t + h, y_new
            if any_start:  # a starting row: f(t0, y0) first, then scipy's initial-step probe
                if stage == 2:
                    Tp, Yp = t + h0, y + h0[:, None] * K[1]
                else:
                    Tp, Yp = t, y
                T = np.where(start, Tp, T)
                Y = np.where(start[:, None], Yp, Y)
            F = self._evaluate(T, Y, failed)
            K[stage] = F
            if any_start and stage == 1:
                f0 = F
                d0, d1 = _rms(y / scale0), _rms(f0 / scale0)
                h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6,
                              0.01 * d0 / np.where(d1 > 0, d1, 1.0))
                h0 = np.minimum(h0, self.end - t)
        self.evaluations += np.where(start, 2, stages)
        exponent = -1 / (tab.error_order + 1)
        if any_start:
            f0, f1 = K[1], K[2]
            d1 = _rms(f0 / scale0)
            with np.errstate(divide="ignore"):
                d2 = _rms((f1 - f0) / scale0) / h0
                h1 = np.where((d1 <= 1e-15) & (d2 <= 1e-15), np.maximum(1e-6, h0 * 1e-3),
                              (0.01 / np.maximum(d1, d2)) ** (-exponent))
            first = np.minimum(np.minimum(100 * h0, h1), self.end - t)
            if only_start:  # what the general path below leaves for starting rows
                self.h_abs, self.f = first, K[1].copy()
                self.rejected = np.zeros_like(start)
                self.starting = np.zeros_like(start)
                return []
        # scipy's error control on the stepping rows
        f_new = K[stages]
        scale = self.atol + np.maximum(np.abs(y), np.abs(y_new)) * self.rtol
        error = _combine(K, self._e) * hc
        error_norm = _rms(error / scale)
        with np.errstate(divide="ignore"):
            grow = _SAFETY * error_norm**exponent
        accept = stepping & (error_norm < 1)
        factor = np.where(error_norm == 0, _MAX_FACTOR, np.minimum(_MAX_FACTOR, grow))
        factor = np.where(self.rejected, np.minimum(1.0, factor), factor)
        shrink = np.maximum(_MIN_FACTOR, grow)
        reject = stepping & ~accept
        new_h = np.where(accept, h_abs * factor, np.where(reject, h_abs * shrink, self.h_abs))
        if any_start:
            new_h = np.where(start, first, new_h)
            self.f = np.where(start[:, None], K[1], self.f)
        self.h_abs = new_h
        self.rejected = reject
        self.rejections += reject
        self.steps += accept
        self.starting = np.zeros_like(start)
        if not accept.any():
            return []
        rows = np.flatnonzero(accept)
        self._dense_samples(rows, K, y, t, t_new, h)
        self._dense_events(rows, K, y, t, t_new, h)
        if self.detect_stiffness:
            # h ρ = h ‖f(y₇) − f(y₆)‖ / ‖y₇ − y₆‖, the two norms' ratio under one square root
            numerator = _row_sums(np.square(f_new - K[stages - 1]))
            denominator = _row_sums(np.square(y_new - last_stage))
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                h_rho = np.where(denominator > 0, h * np.sqrt(numerator / denominator), 0.0)
            stiff = accept & (h_rho > _STIFF_HRHO)
            self.stiff = self.stiff + stiff
            self.nonstiff = np.where(stiff, 0, self.nonstiff + (accept & ~stiff))
            self.stiff = np.where(self.nonstiff >= _NONSTIFF_RESET, 0, self.stiff)
        self.t = np.where(accept, t_new, t)
        self.y = np.where(accept[:, None], y_new, y)
        self.f = np.where(accept[:, None], f_new, self.f)
        # pieces that ended: the row restarts at the cut, or is done
        done = []
        for r in rows[t_new[rows] == self.end[rows]].tolist():
            if self.final[r]:
                done.append(r)
                if self.next_sample[r] < self.size[r]:  # the final sample, exactly at the end
                    self.out[self.offset[r] + self.next_sample[r]] = self.y[r]
                    self.next_sample[r] += 1
                continue
            cuts = self.problems[r].cuts
            self.piece[r] += 1
            self.end[r] = cuts[self.piece[r] + 1]
            self.low[r], self.high[r] = self.problems[r].inputs[self.piece[r]]
            self.final[r] = self.piece[r] + 2 == len(cuts)
            if self.problems[r].carry:
                self.resuming[r] = True
            else:
                self.starting[r] = True
        return done

    def _dense_samples(self, rows: np.ndarray, K: np.ndarray, y: np.ndarray,
                       t: np.ndarray, t_new: np.ndarray, h: np.ndarray) -> None:
        """Write the output samples inside the accepted steps, by Shampine's dense output.

        A sample at a cut belongs to the next piece, where it is the start, x = 0; one at
        the run's end is its end state (:meth:`attempt`), as a piece's end is the next's
        start (to the bit: Shampine's x = 1 can round otherwise).
        """
        open_end = t_new[rows] == self.end[rows]
        self.window, due = _due(self.sample_times, self.next_sample, rows, t_new[rows],
                                open_end, self.window)
        if due is None:
            return
        rows, pointer, count = due
        r, k, value = self._dense(rows, pointer, count, self.sample_times, K, y, t, h)
        self.out[self.offset[r] + k] = value
        self.next_sample[rows] = pointer + count

    def _dense_events(self, rows: np.ndarray, K: np.ndarray, y: np.ndarray,
                      t: np.ndarray, t_new: np.ndarray, h: np.ndarray) -> None:
        """The states at the events inside the accepted steps (:attr:`crossed`)."""
        if self.event_times.shape[1] == 1:  # no row has events (the +inf column only)
            return
        self.event_window, due = _due(self.event_times, self.next_event, rows, t_new[rows],
                                      np.zeros(rows.size, dtype=bool), self.event_window)
        if due is None:
            return
        rows, pointer, count = due
        _, _, value = self._dense(rows, pointer, count, self.event_times, K, y, t, h)
        ends = np.cumsum(count)
        self.crossed = [(int(row), int(first), value[end - c : end]) for row, first, c, end
                        in zip(rows.tolist(), pointer.tolist(), count.tolist(), ends.tolist(),
                               strict=True)]
        self.next_event[rows] = pointer + count

    def _dense(self, rows: np.ndarray, pointer: np.ndarray, count: np.ndarray,
               times: np.ndarray, K: np.ndarray, y: np.ndarray, t: np.ndarray,
               h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shampine's dense output at ``count`` times of each row from its ``pointer``.

        scipy's ``RkDenseOutput``: y(t_old + x h) = y_old + h Σ_k Q_k x^(k+1), Q = Kᵀ P.
        Returns each value's row, index in the row's times and state, row by row in order.
        """
        Q = _combine(K[:, rows], self._p)  # (degree, rows, d)
        which = np.repeat(np.arange(rows.size), count)  # one entry per time
        first = np.cumsum(count) - count
        k = pointer[which] + np.arange(which.size) - first[which]
        r = rows[which]
        step = h[r]
        x = ((times[r, k] - t[r]) / step)[:, None]
        power = x
        value = Q[0][which] * power
        for q in Q[1:]:
            power = power * x
            value = value + q[which] * power
        return r, k, value * step[:, None] + y[r]


def _table(times: Sequence[np.ndarray]) -> np.ndarray:
    """The rows' sorted times in one table (rows, longest + 1), +inf after each row's."""
    table = np.full((len(times), max((a.size for a in times), default=0) + 1), np.inf)
    for r, a in enumerate(times):
        table[r, : a.size] = a
    return table


def _due(times: np.ndarray, pointer: np.ndarray, rows: np.ndarray, limit: np.ndarray,
         open_end: np.ndarray, window: int
         ) -> tuple[int, tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """How many of each row's next times an accepted step reaching ``limit`` holds.

    A time at the limit is due unless ``open_end`` (the cut is the next piece's). Looks at
    a window of the next times at once, doubled while a step holds all of it. Returns the
    window, and the rows holding any, their pointers and counts (None if no row holds one).
    """
    pointer = pointer[rows]
    last = times.shape[1] - 1  # a column of +inf: past every row's times
    while True:
        k = np.minimum(pointer + np.arange(window)[:, None], last)  # (window, rows)
        at = times[rows, k]
        # due times are a prefix of the window (sorted times, +inf after the end)
        count = ((at < limit) | ((at == limit) & ~open_end)).sum(axis=0)
        if count.max(initial=0) < window:
            break
        window *= 2
    holding = count > 0
    if not holding.any():
        return window, None
    return window, (rows[holding], pointer[holding], count[holding])
