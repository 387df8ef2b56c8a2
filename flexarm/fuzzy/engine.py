"""A small Mamdani engine with the note's exact semantics (Sec. IV-C/D, Eqs. 17-25).

One evaluation runs three separated steps (the engine runs inside every right-hand side
of the simulation, so neither implementation below loops over rules in Python):

1. **fuzzification** -- the membership of every crisp input in each of its sets
   (Eqs. 15-16);
2. **inference** -- the firing strength of each rule, MIN over its premises
   (Eqs. 17-20), and the area of its implied set, the consequent set clipped by MIN at
   that strength and sampled on ``output_points`` evenly spaced points (Eqs. 21-24);
3. **defuzzification** -- the note's "center of gravity" over the implied sets,
   Eq. (25): ``lambda = sum_i b_i A_i / sum_i A_i``.

The area of an implied set depends only on the firing strength ``alpha`` and the
consequent set: on the fixed grid, ``A(alpha) = sum_j w_j min(alpha, mu_j)`` is piecewise
linear in ``alpha`` with breakpoints at the sampled memberships ``mu_j``. Each output set
stores its ``mu_j`` sorted, with cumulative sums of ``w_j mu_j`` and of ``w_j``; one
``np.searchsorted`` then gives every rule's area exactly (to rounding), without
materialising the 100-point clipped curves. An interval type-2 variant would replace the
fuzzification and inference steps by lower/upper pairs and keep this structure.

Two implementations run these steps on the same compiled tables: the numpy one below (a
handful of array calls per step), and a compiled per-row loop
(:mod:`flexarm.fuzzy.kernel`, numba) that allocates nothing and costs a few microseconds
per control step, several times less (docs/performance.md). The compiled one is used
when numba imports; the environment variable ``FLEXARM_FUZZY_KERNEL`` (``numba`` or
``numpy``) forces either. Tests hold both equal to each other and to the literal
algorithm of the note to 1e-12.
"""

from __future__ import annotations

import math
import operator
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import cache
from types import ModuleType
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexarm.cache import numba_cache
from flexarm.errors import FuzzyError
from flexarm.fuzzy.sets import (
    GAUSS_REACH,
    SIGMOID_REACH,
    Gauss,
    GaussLeftShoulder,
    GaussRightShoulder,
    MembershipSet,
    Sigmoid,
)

__all__ = ["AREA_RULES", "CENTER_RULES", "KERNELS", "MamdaniBank", "MamdaniSystem", "Rule",
           "active_kernel"]

AREA_RULES = ("trapezoid", "sum")
"""Quadratures for the areas of Eq. (25): the trapezoid rule, or the plain sum of the
sampled memberships times the grid spacing."""

CENTER_RULES = ("parameter", "centroid")
"""What ``b_i`` of Eq. (25) is for a consequent set: ``"parameter"`` -- the parameter
that locates it (the centre c of a Gaussian or a shoulder, the inflection point c of a
sigmoid); ``"centroid"`` -- the centroid of its sampled curve on the output grid, with
the same quadrature as the areas."""

Rule = tuple[tuple[int, ...], int]
"""One rule: (index of the antecedent set of each input, index of the consequent set)."""

_SET_CLASSES = (Gauss, GaussLeftShoulder, GaussRightShoulder, Sigmoid)
# Output set k keeps its sorted memberships, offset by _KEY_STRIDE * k, in one sorted array
# so that one searchsorted serves every rule. The offset makes the comparisons with a
# firing strength exact only to ulp(_KEY_STRIDE * k); since A(alpha) is continuous, a
# misplaced breakpoint changes an area by at most w_j * ulp(_KEY_STRIDE * k) (~1e-16).
_KEY_STRIDE = 2.0

_BUCKET_SHIFT = 50  # the kernel's breakpoint index: 4 buckets per octave (kernel.py)

KERNELS = ("numba", "numpy")
"""Implementations of the evaluation: the compiled loop (needs numba) and plain numpy."""
_KERNEL_VARIABLE = "FLEXARM_FUZZY_KERNEL"


@cache
def kernel_module() -> ModuleType | None:
    """The compiled kernel module, or None for the numpy path (read once per process)."""
    choice = os.environ.get(_KERNEL_VARIABLE, "")
    if choice not in ("", *KERNELS):
        raise FuzzyError(f"{_KERNEL_VARIABLE} must be one of {KERNELS} or unset, got "
                         f"{choice!r}")
    if choice == "numpy":
        return None
    try:
        with numba_cache():  # compiled kernels cached per user, not in the package folder
            from flexarm.fuzzy import kernel
    except Exception as exc:  # no numba, or one that cannot load (version, cache folder)
        if choice == "numba":
            raise FuzzyError(f"{_KERNEL_VARIABLE}=numba but numba does not import ({exc}); "
                             "install it: pip install numba") from exc
        return None  # the numpy path: the same numbers, slower
    return kernel


def active_kernel() -> str:
    """Which implementation evaluates the fuzzy systems: ``"numba"`` or ``"numpy"``.

    ``"numba"`` when numba imports, unless the environment variable
    ``FLEXARM_FUZZY_KERNEL`` says ``numpy``; both give the same numbers to rounding.
    """
    return "numpy" if kernel_module() is None else "numba"


@dataclass(frozen=True)
class Tables:
    """Arrays compiled from one or more systems for the fast evaluation.

    S counts the input sets of all systems, R their rules, K their output sets. The P_k
    sampled memberships of output set k sit sorted in ``keys``, offset by
    ``_KEY_STRIDE * k`` and followed by a sentinel no firing strength reaches; ``table``
    holds, for each of these P_k + 1 positions, the sum of ``w_j mu_j`` over the points
    passed and the sum of ``w_j`` over the points not passed, so that with
    ``j = searchsorted(keys, alpha + key_offset)`` the area is
    ``table[j, 0] + alpha * table[j, 1]``.
    """

    set_column: NDArray[np.intp]  # (S,) input column of each set
    center: NDArray[np.float64]  # (S,) centre c (Gaussian-type) or inflection c (sigmoid)
    neg_half_inv_var: NDArray[np.float64]  # (S,) -0.5 / sigma^2 (0 for a sigmoid)
    d_low: NDArray[np.float64]  # (S,) clamp of x - c from below (0 for a left shoulder)
    d_high: NDArray[np.float64]  # (S,) clamp of x - c from above (0 for a right shoulder)
    sigmoid: NDArray[np.intp]  # positions of the sigmoid sets among the S sets
    sigmoid_half_a: NDArray[np.float64]  # a / 2 of those sigmoids
    antecedents: tuple[NDArray[np.intp], ...]  # per premise, (R,) set position per rule
    key_offset: NDArray[np.float64]  # (R,) _KEY_STRIDE * global consequent index
    keys: NDArray[np.float64]  # (sum_k (P_k + 1),) sorted sampled memberships, offset
    table: NDArray[np.float64]  # (len(keys) + 1, 2): sums passed and not passed
    num_den: NDArray[np.float64]  # (R, 2 n_systems): b_i and 1 in the system's columns
    kernel_args: tuple[NDArray | int, ...]  # the same tables laid out for fuzzy.kernel


def _sample(system: MamdaniSystem) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                            NDArray[np.float64], NDArray[np.float64]]:
    """Output grid, quadrature weights, sampled output sets (K, P) and their b."""
    lo, hi = system.output_universe
    n = system.output_points
    y = np.linspace(lo, hi, n)
    w = np.full(n, (hi - lo) / (n - 1))
    if system.area_rule == "trapezoid":
        w[0] *= 0.5
        w[-1] *= 0.5
    sampled = np.array([s(y) for s in system.output_sets])
    mass = sampled @ w
    for k, s in enumerate(system.output_sets):
        if not mass[k] > 0.0:
            raise FuzzyError(
                f"output_sets[{k}] {s.name!r}: membership is 0 at every output point of "
                f"{system.output_universe}")
    if system.center_rule == "parameter":
        centers = np.array([s.location for s in system.output_sets])
    else:
        centers = (sampled * w) @ y / mass
    return y, w, sampled, centers


def compile_tables(systems: tuple[MamdaniSystem, ...], columns: tuple[tuple[int, ...], ...]
             ) -> Tables:
    """Compile systems, system s reading input i from column ``columns[s][i]``."""
    n_premises = max(system.n_inputs for system in systems)
    set_column: list[int] = []
    center: list[float] = []
    nhiv: list[float] = []
    d_low: list[float] = []
    d_high: list[float] = []
    sigmoid: list[int] = []
    half_a: list[float] = []
    antecedents: list[list[int]] = [[] for _ in range(n_premises)]
    key_offset: list[float] = []
    keys: list[NDArray[np.float64]] = []
    table: list[NDArray[np.float64]] = []
    blocks: list[NDArray[np.float64]] = []  # the kernel's table, per output set
    rule_rows: list[list[int]] = []  # per rule, the kernel's (premises, output set, system)
    num_den = np.zeros((sum(len(system.rules) for system in systems), 2 * len(systems)))
    k_global = r_global = 0
    for s_idx, (system, cols) in enumerate(zip(systems, columns, strict=True)):
        first = []
        for i, sets in enumerate(system.input_sets):
            first.append(len(set_column))
            for ms in sets:
                set_column.append(cols[i])
                if isinstance(ms, Sigmoid):
                    reach = SIGMOID_REACH / abs(ms.a)
                    sigmoid.append(len(center))
                    half_a.append(0.5 * ms.a)
                    center.append(ms.c)
                    nhiv.append(0.0)
                    d_low.append(-reach)
                    d_high.append(reach)
                else:
                    reach = GAUSS_REACH * ms.sigma
                    center.append(ms.center)
                    nhiv.append(-0.5 / (ms.sigma * ms.sigma))
                    d_low.append(0.0 if isinstance(ms, GaussLeftShoulder) else -reach)
                    d_high.append(0.0 if isinstance(ms, GaussRightShoulder) else reach)
        _, w, sampled, centers = _sample(system)
        order = np.argsort(sampled, axis=1, kind="stable")
        mu_set = np.take_along_axis(sampled, order, axis=1)
        w_sorted = w[order]
        for k in range(len(system.output_sets)):
            offset = _KEY_STRIDE * (k_global + k)
            keys.append(np.append(mu_set[k], 1.5) + offset)  # 1.5: the sentinel
            table.append(np.column_stack([
                np.concatenate([[0.0], np.cumsum(w_sorted[k] * mu_set[k])]),
                w.sum() - np.concatenate([[0.0], np.cumsum(w_sorted[k])])]))
            blocks.append(np.column_stack([np.append(mu_set[k], np.inf), table[-1],
                                           np.full(mu_set.shape[1] + 1, centers[k])]))
        for ant, k in system.rules:
            for p in range(n_premises):  # a missing premise repeats the first: min(a, a) = a
                i = p if p < system.n_inputs else 0
                antecedents[p].append(first[i] + ant[i])
            key_offset.append(_KEY_STRIDE * (k_global + k))
            rule_rows.append([a[-1] for a in antecedents] + [k_global + k, s_idx])
            num_den[r_global, 2 * s_idx] = centers[k]
            num_den[r_global, 2 * s_idx + 1] = 1.0
            r_global += 1
        k_global += len(system.output_sets)
    set_half_a = np.zeros(len(center))
    set_half_a[sigmoid] = half_a
    all_table = np.concatenate([*table, [[0.0, 0.0]]])  # last row: where a NaN sorts
    kernel_args = (  # the layout of flexarm/fuzzy/kernel.py
        np.column_stack([set_column, center, nhiv, d_low, d_high, set_half_a]).astype(float),
        np.array(rule_rows, dtype=np.intp),
        np.concatenate(blocks),
        *_bucket_index(blocks),
    )
    return Tables(
        set_column=np.array(set_column, dtype=np.intp),
        center=np.array(center),
        neg_half_inv_var=np.array(nhiv),
        d_low=np.array(d_low),
        d_high=np.array(d_high),
        sigmoid=np.array(sigmoid, dtype=np.intp),
        sigmoid_half_a=np.array(half_a),
        antecedents=tuple(np.array(a, dtype=np.intp) for a in antecedents),
        key_offset=np.array(key_offset),
        keys=np.concatenate(keys),
        table=all_table,
        num_den=num_den,
        kernel_args=kernel_args,
    )


def _bucket_index(blocks: list[NDArray[np.float64]]) -> tuple[NDArray[np.int32], int]:
    """The kernel's bucket index of the breakpoints: (K, 1 + B) first rows, and bucket0.

    Bucket b holds the floats x >= 0 with ``bits(x) >> _BUCKET_SHIFT == b``; they run
    from the one of the smallest positive breakpoint to the one of 1.0 (memberships and
    firing strengths are in [0, 1]).
    """
    mu = np.concatenate([block[:-1, 0] for block in blocks])
    bucket0 = int(mu[mu > 0.0].min().view(np.int64) >> _BUCKET_SHIFT)
    top = int(np.float64(1.0).view(np.int64) >> _BUCKET_SHIFT)
    lows = (np.arange(bucket0, top + 1, dtype=np.int64) << _BUCKET_SHIFT).view(np.float64)
    index = np.empty((len(blocks), 1 + lows.size), dtype=np.int32)
    first = 0
    for k, block in enumerate(blocks):
        index[k, 0] = first
        index[k, 1:] = first + np.searchsorted(block[:-1, 0], lows, side="left")
        first += block.shape[0]
    return index, bucket0


def fuzzify(t: Tables, X: NDArray[np.float64]) -> NDArray[np.float64]:
    """Fuzzification: memberships (N, S) of the inputs in every set, Eq. (16).

    The distance to the centre is clamped where the membership is exactly 0 or 1 in
    float64 (so +-inf inputs give the exact limit and nothing overflows); the clamp at 0
    on the flat side realises the shoulders.
    """
    d = X.take(t.set_column, axis=1)
    d -= t.center
    np.maximum(d, t.d_low, out=d)
    np.minimum(d, t.d_high, out=d)
    if t.sigmoid.size:
        s = d.take(t.sigmoid, axis=1)
        mu = np.exp(d * d * t.neg_half_inv_var)
        mu[:, t.sigmoid] = 0.5 + 0.5 * np.tanh(s * t.sigmoid_half_a)
        return mu
    d *= d
    d *= t.neg_half_inv_var
    return np.exp(d, out=d)


def infer(t: Tables, mu: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inference: areas (N, R) of the implied sets.

    Firing strength = MIN over the premises (Eqs. 17-20); implied set = MIN of that
    strength with the sampled consequent set (Eqs. 21-24); its area
    ``sum_j w_j min(alpha, mu_j)`` read exactly off the sorted breakpoints.
    """
    ants = t.antecedents
    alpha = mu.take(ants[0], axis=1)
    for ant in ants[1:]:
        np.minimum(alpha, mu.take(ant, axis=1), out=alpha)
    passed_not_passed = t.table.take(np.searchsorted(t.keys, alpha + t.key_offset), axis=0)
    return passed_not_passed[..., 0] + alpha * passed_not_passed[..., 1]


def _defuzzify(t: Tables, areas: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Defuzzification: centre of gravity over the implied sets, Eq. (25), (N, n_systems).

    Returns None where a denominator is not > 0 (no rule fires, or a NaN input), for the
    caller to raise an error that names the input.
    """
    sums = areas @ t.num_den
    den = sums[:, 1::2]
    if not den.min() > 0.0:  # False for a NaN too
        return None
    return sums[:, 0::2] / den


def _run_numpy(t: Tables, X: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Fuzzification, inference and defuzzification of X (N, columns) -> (N, n_systems)."""
    if X.shape[0] == 0:
        return np.empty((0, t.num_den.shape[1] // 2))
    return _defuzzify(t, infer(t, fuzzify(t, X)))


def _run_compiled(kernel: ModuleType, t: Tables, X: NDArray[np.float64]
                  ) -> NDArray[np.float64] | None:
    """:func:`_run_numpy` by the compiled kernel (the same numbers to rounding)."""
    out, status = kernel.run(np.ascontiguousarray(X), *t.kernel_args)
    return out.T if status == kernel.OK else None


def _run(t: Tables, X: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Outputs (N, n_systems) of X (N, columns) by the active kernel; None where undefined."""
    kernel = kernel_module()
    if kernel is None:
        return _run_numpy(t, X)
    return _run_compiled(kernel, t, X)


def _scaled_inputs(a: NDArray[np.float64], b: NDArray[np.float64],
                   scaling: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Inputs (N, columns): column c is clip(g_c e, -1, 1), (source_c, g_c) = scaling[c].

    e is a where the source is 0, b otherwise. None if an entry of a or b is not finite.
    """
    X = np.where(scaling[:, 0] != 0.0, b[:, None], a[:, None])
    with np.errstate(over="ignore"):  # a huge error saturates: inf clips to 1 below
        X *= scaling[:, 1]
    if not np.isfinite(X).all() and not (np.isfinite(a).all() and np.isfinite(b).all()):
        return None
    return np.minimum(np.maximum(X, -1.0, out=X), 1.0, out=X)


def _no_output_error(X: NDArray[np.float64], what: str) -> FuzzyError:
    """The error for inputs at which Eq. (25) is undefined: a NaN, or no rule firing."""
    nan_rows, nan_cols = np.nonzero(np.isnan(X))
    if nan_rows.size:
        row, col = int(nan_rows[0]), int(nan_cols[0])
        where = f"input {col}" if X.shape[0] == 1 else f"row {row}, input {col}"
        return FuzzyError(f"{what}: {where} is NaN; inputs must be numbers")
    return FuzzyError(
        f"{what}: no rule fires for some input row (e.g. one of {X[:3].tolist()}): every "
        "implied set has zero area, so Eq. (25) is undefined; widen the input sets or "
        "clip the inputs")


@dataclass(frozen=True)
class MamdaniSystem:
    """A Mamdani fuzzy system with the note's MIN/MIN/centre-of-gravity semantics.

    Attributes:
        input_sets: per input, the tuple of its membership sets (Eqs. 15-16). Inputs are
            normalised crisp values; the caller scales and clips them.
        output_universe: ``(lo, hi)`` of the output variable, ``lo < hi``.
        output_points: number of evenly spaced points (>= 2) on which each output set is
            sampled for implication (Eqs. 21-24; 100 in the note).
        output_sets: the consequent sets.
        rules: ``((antecedent index per input), consequent index)`` for every rule (Tables
            1 and 2); antecedent combinations must be distinct.
        area_rule: quadrature of the implied-set areas of Eq. (25), ``"trapezoid"`` or
            ``"sum"`` (see :data:`AREA_RULES`).
        center_rule: what ``b_i`` of Eq. (25) is, ``"parameter"`` or ``"centroid"`` (see
            :data:`CENTER_RULES`).

    Raises:
        FuzzyError: at construction, naming the offending field and value.
    """

    input_sets: tuple[tuple[MembershipSet, ...], ...]
    output_universe: tuple[float, float]
    output_points: int
    output_sets: tuple[MembershipSet, ...]
    rules: tuple[Rule, ...]
    area_rule: Literal["trapezoid", "sum"] = "trapezoid"
    center_rule: Literal["parameter", "centroid"] = "parameter"
    tables: Tables = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "input_sets", _check_input_sets(self.input_sets))
        object.__setattr__(self, "output_universe", _check_universe(self.output_universe))
        object.__setattr__(self, "output_points", _check_points(self.output_points))
        object.__setattr__(self, "output_sets", _check_output_sets(self.output_sets))
        object.__setattr__(self, "rules", _check_rules(self.rules, self.input_sets,
                                                       len(self.output_sets)))
        if self.area_rule not in AREA_RULES:
            raise FuzzyError(f"area_rule must be one of {AREA_RULES}, got {self.area_rule!r}")
        if self.center_rule not in CENTER_RULES:
            raise FuzzyError(
                f"center_rule must be one of {CENTER_RULES}, got {self.center_rule!r}")
        object.__setattr__(self, "tables", compile_tables((self,), (tuple(range(self.n_inputs)),)))

    def __repr__(self) -> str:
        """A one-line summary: sets per input, rules, output sets and their universe.

        The full definition (every set and rule) is :func:`flexarm.fuzzy.system_to_dict`.
        """
        sets = " x ".join(str(len(s)) for s in self.input_sets)
        lo, hi = self.output_universe
        return (f"MamdaniSystem({self.n_inputs} input{'s' * (self.n_inputs != 1)} ({sets} "
                f"sets), {len(self.rules)} rules, {len(self.output_sets)} output sets on "
                f"[{lo:g}, {hi:g}] at {self.output_points} points)")

    @property
    def n_inputs(self) -> int:
        """Number of crisp inputs."""
        return len(self.input_sets)

    @property
    def output_grid(self) -> NDArray[np.float64]:
        """The ``output_points`` evenly spaced points of the output universe."""
        return _sample(self)[0]

    @property
    def output_centers(self) -> tuple[float, ...]:
        """``b`` of Eq. (25) for each output set, as chosen by ``center_rule``."""
        return tuple(float(b) for b in _sample(self)[3])

    def evaluate(self, u: ArrayLike) -> float:
        """Crisp output for one crisp input vector, Eqs. (17)-(25).

        Args:
            u: the normalised inputs, shape ``(n_inputs,)`` (or a scalar for a one-input
                system). Infinite values give the exact limit of the memberships.

        Returns:
            The defuzzified output, inside the output universe.

        Raises:
            FuzzyError: for a wrong shape, a NaN input, or an input at which no rule fires.
        """
        x = _as_float_array(u, "u")
        if x.ndim == 0 and self.n_inputs == 1:
            x = x.reshape(1)
        if x.shape != (self.n_inputs,):
            raise FuzzyError(f"u must have shape ({self.n_inputs},), got {x.shape}")
        return float(self._evaluate(x.reshape(1, -1))[0])

    def evaluate_many(self, U: ArrayLike) -> NDArray[np.float64]:
        """Crisp outputs for a batch of input vectors, Eqs. (17)-(25) row by row.

        Args:
            U: the normalised inputs, shape ``(N, n_inputs)``.

        Returns:
            The ``N`` defuzzified outputs.

        Raises:
            FuzzyError: for a wrong shape, a NaN input, or a row at which no rule fires.
        """
        X = _as_float_array(U, "U")
        if X.ndim != 2 or X.shape[1] != self.n_inputs:
            raise FuzzyError(f"U must have shape (N, {self.n_inputs}), got {X.shape}")
        return self._evaluate(X)

    def _evaluate(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        out = _run(self.tables, X)
        if out is None:
            raise _no_output_error(X, "MamdaniSystem")
        return out[:, 0]


@dataclass(frozen=True)
class MamdaniBank:
    """Several Mamdani systems evaluated together, in one pass, on shared input columns.

    The note's schedule evaluates its position and velocity systems at every control
    step; compiled together they cost about as much as one.

    Attributes:
        systems: the systems.
        columns: for each system, the column of the input matrix feeding each of its
            inputs.

    Raises:
        FuzzyError: at construction, for a bad system or column map.
    """

    systems: tuple[MamdaniSystem, ...]
    columns: tuple[tuple[int, ...], ...]
    tables: Tables = field(init=False, repr=False, compare=False)
    _n_columns: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        systems = tuple(self.systems) if hasattr(self.systems, "__iter__") else ()
        if not systems or not all(isinstance(s, MamdaniSystem) for s in systems):
            raise FuzzyError(f"systems must be a non-empty sequence of MamdaniSystem, got "
                             f"{self.systems!r}")
        try:
            columns = tuple(tuple(_check_index(c, f"columns[{s}][{i}]")
                                  for i, c in enumerate(cols))
                            for s, cols in enumerate(self.columns))
        except TypeError:
            raise FuzzyError(f"columns must be a sequence of index sequences, got "
                             f"{self.columns!r}") from None
        if len(columns) != len(systems):
            raise FuzzyError(f"columns has {len(columns)} entries, expected {len(systems)} "
                             "(one per system)")
        for s, (system, cols) in enumerate(zip(systems, columns, strict=True)):
            if len(cols) != system.n_inputs:
                raise FuzzyError(f"columns[{s}] has {len(cols)} entries, expected "
                                 f"{system.n_inputs} (one per input of systems[{s}])")
            if any(c < 0 for c in cols):
                raise FuzzyError(f"columns[{s}] must hold indices >= 0, got {cols}")
        object.__setattr__(self, "systems", systems)
        object.__setattr__(self, "columns", columns)
        object.__setattr__(self, "tables", compile_tables(systems, columns))
        object.__setattr__(self, "_n_columns", 1 + max(max(c) for c in columns))

    def evaluate_many(self, X: ArrayLike) -> NDArray[np.float64]:
        """Outputs of every system for a batch of input rows, Eqs. (17)-(25).

        Args:
            X: the normalised inputs, shape ``(N, n_columns)`` with ``n_columns`` one more
                than the largest column index.

        Returns:
            Shape ``(N, n_systems)``: column s is the output of ``systems[s]``.

        Raises:
            FuzzyError: for a wrong shape, a NaN input, or a row at which no rule fires.
        """
        Y = _as_float_array(X, "X")
        if Y.ndim != 2 or Y.shape[1] != self._n_columns:
            raise FuzzyError(f"X must have shape (N, {self._n_columns}), got {Y.shape}")
        return self._evaluate(Y)

    def _evaluate(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`evaluate_many` for a float array of the right shape (unchecked)."""
        out = _run(self.tables, X)
        if out is None:
            raise _no_output_error(X, "MamdaniBank")
        return out

    def evaluate_scaled(self, a: NDArray[np.float64], b: NDArray[np.float64],
                         scaling: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """Outputs (n_systems, N) on inputs clip(g e, -1, 1) (unchecked, the hot path).

        The hot path of a gain schedule: with the compiled kernel, scaling, clipping and
        evaluation are one call. Column c of the systems' inputs is clip(g_c e, -1, 1)
        with (source_c, g_c) = ``scaling[c]``: e is ``a`` where the source is 0, ``b``
        otherwise. The caller checks shapes.

        Args:
            a: the first error signal (source 0), shape (N,).
            b: the second error signal (source 1), shape (N,).
            scaling: (columns, 2), each row (source 0 or 1, gain).

        Returns:
            Outputs (n_systems, N), or None if an entry of a or b is not finite.
        """
        return run_scaled("run_scaled", self.tables.kernel_args, self._evaluate, a, b, scaling)


def run_scaled(kernel_function: str, kernel_args: tuple[Any, ...],
               evaluate: Callable[[NDArray[np.float64]], NDArray[np.float64]],
               a: NDArray[np.float64], b: NDArray[np.float64],
               scaling: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The scaled hot path of a bank: the compiled kernel, else numpy on the same inputs.

    Shared by the type-1 and the interval type-2 banks: ``kernel_function`` names the
    kernel's entry point (called with a, b, scaling and ``kernel_args``), ``evaluate``
    runs the bank on the (N, columns) inputs of :func:`_scaled_inputs` without a kernel.

    Returns:
        Outputs (n_systems, N), or None if an entry of a or b is not finite.
    """
    kernel = kernel_module()  # looked up at call time (tests switch it)
    if kernel is not None:
        out, status = getattr(kernel, kernel_function)(a, b, scaling, *kernel_args)
        if status == kernel.OK:
            return out
        if status == kernel.NONFINITE_ERROR:
            return None
    X = _scaled_inputs(a, b, scaling)
    if X is None:
        return None
    return evaluate(X).T


def _as_float_array(value: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise FuzzyError(f"{name} must be an array of numbers, got {value!r}") from exc


def _check_sets(sets: object, where: str) -> tuple[MembershipSet, ...]:
    if isinstance(sets, str | bytes) or not hasattr(sets, "__iter__"):
        raise FuzzyError(f"{where} must be a sequence of membership sets, got {sets!r}")
    out = tuple(sets)  # type: ignore[call-overload]
    if not out:
        raise FuzzyError(f"{where} is empty; it needs at least one membership set")
    for j, s in enumerate(out):
        if not isinstance(s, _SET_CLASSES):
            raise FuzzyError(
                f"{where}[{j}] must be a Gauss, GaussLeftShoulder, GaussRightShoulder or "
                f"Sigmoid, got {s!r}")
    return out


def _check_input_sets(input_sets: object) -> tuple[tuple[MembershipSet, ...], ...]:
    if isinstance(input_sets, str | bytes) or not hasattr(input_sets, "__iter__"):
        raise FuzzyError(f"input_sets must be a sequence (one entry per input), got "
                         f"{input_sets!r}")
    out = tuple(_check_sets(sets, f"input_sets[{i}]")
                for i, sets in enumerate(input_sets))  # type: ignore[arg-type]
    if not out:
        raise FuzzyError("input_sets is empty; a system needs at least one input")
    return out


def _check_output_sets(output_sets: object) -> tuple[MembershipSet, ...]:
    return _check_sets(output_sets, "output_sets")


def _check_universe(universe: object) -> tuple[float, float]:
    try:
        first, second = cast("Iterable[Any]", universe)
        lo, hi = float(first), float(second)
    except (TypeError, ValueError):
        raise FuzzyError(f"output_universe must be a pair (lo, hi), got {universe!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise FuzzyError(
            f"output_universe must be finite with lo < hi, got {universe!r} (empty universe)")
    return lo, hi


def _check_index(value: object, where: str) -> int:
    if isinstance(value, bool):
        raise FuzzyError(f"{where} must be an integer, got {value!r}")
    try:
        return operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise FuzzyError(f"{where} must be an integer, got {value!r}") from None


def _check_points(points: object) -> int:
    n = _check_index(points, "output_points")
    if n < 2:
        raise FuzzyError(f"output_points must be >= 2, got {n}")
    return n


def _check_rules(rules: object, input_sets: tuple[tuple[MembershipSet, ...], ...],
                 n_out: int) -> tuple[Rule, ...]:
    if isinstance(rules, str | bytes) or not hasattr(rules, "__iter__"):
        raise FuzzyError(f"rules must be a sequence of (antecedents, consequent), got "
                         f"{rules!r}")
    out: list[Rule] = []
    seen: dict[tuple[int, ...], int] = {}
    for r, rule in enumerate(rules):  # type: ignore[arg-type]
        try:
            ant, cons = rule
            ant = tuple(ant)
        except (TypeError, ValueError):
            raise FuzzyError(
                f"rules[{r}] must be a pair (antecedent index per input, consequent index), "
                f"got {rule!r}") from None
        if len(ant) != len(input_sets):
            raise FuzzyError(
                f"rules[{r}]: antecedent {ant!r} has {len(ant)} indices, expected "
                f"{len(input_sets)} (one per input)")
        idx = tuple(_check_index(a, f"rules[{r}] antecedent for input {i}")
                    for i, a in enumerate(ant))
        for i, (a, sets) in enumerate(zip(idx, input_sets, strict=True)):
            if not 0 <= a < len(sets):
                raise FuzzyError(
                    f"rules[{r}]: antecedent index {a} for input {i} is out of range "
                    f"0..{len(sets) - 1}")
        k = _check_index(cons, f"rules[{r}] consequent")
        if not 0 <= k < n_out:
            raise FuzzyError(
                f"rules[{r}]: consequent index {k} is out of range 0..{n_out - 1}")
        if idx in seen:
            raise FuzzyError(f"rules[{r}]: antecedent {idx} repeats rules[{seen[idx]}]")
        seen[idx] = r
        out.append((idx, k))
    if not out:
        raise FuzzyError("rules is empty; a system needs at least one rule")
    return tuple(out)
