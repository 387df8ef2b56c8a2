"""A small Mamdani engine with the note's exact semantics (Sec. IV-C/D, Eqs. 17-25).

One evaluation runs three separated steps (the engine runs inside every right-hand side
of the simulation, so neither implementation, :mod:`.tables`, loops over rules in Python):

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

Two implementations run these steps on the same compiled tables (:mod:`.tables`): a
numpy one (a handful of array calls per step), and a compiled per-row loop
(:mod:`flexarm.fuzzy.kernel`, numba) that allocates nothing and costs a few microseconds
per control step, several times less (docs/performance.md). The compiled one is used
when numba imports; the environment variable ``FLEXARM_FUZZY_KERNEL`` (``numba`` or
``numpy``) forces either. Tests hold both equal to each other and to the literal
algorithm of the note to 1e-12.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexarm.errors import FuzzyError
from flexarm.fuzzy.sets import (
    Gauss,
    GaussLeftShoulder,
    GaussRightShoulder,
    MembershipSet,
    Sigmoid,
)
from flexarm.fuzzy.tables import (
    KERNELS,
    Rule,
    Tables,
    active_kernel,
    compile_tables,
    no_output_error,
    run_scaled,
    run_tables,
    sample_system,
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

_SET_CLASSES = (Gauss, GaussLeftShoulder, GaussRightShoulder, Sigmoid)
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
        return sample_system(self)[0]

    @property
    def output_centers(self) -> tuple[float, ...]:
        """``b`` of Eq. (25) for each output set, as chosen by ``center_rule``."""
        return tuple(float(b) for b in sample_system(self)[3])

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
        out = run_tables(self.tables, X)
        if out is None:
            raise no_output_error(X, "MamdaniSystem")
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
        out = run_tables(self.tables, X)
        if out is None:
            raise no_output_error(X, "MamdaniBank")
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
