"""The compiled tables of Mamdani systems, and their evaluation (Sec. IV-C/D, Eqs. 15-25).

:func:`compile_tables` lays one or more systems (:mod:`flexarm.fuzzy.engine`) out as a
few arrays; the three steps of an evaluation run on them: :func:`fuzzify` (Eqs. 15-16),
:func:`infer` (MIN firing strengths and the exact areas of the implied sets, Eqs. 17-24)
and the centre of gravity (Eq. 25), by numpy (:func:`run_numpy`) or by the compiled
per-row loop of :mod:`flexarm.fuzzy.kernel` (:func:`run_compiled`), whichever
:func:`kernel_module` chooses (:func:`run_tables`). The engine's module docstring gives
the method.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from types import ModuleType
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from flexarm.cache import numba_cache
from flexarm.errors import FuzzyError
from flexarm.fuzzy.sets import (
    GAUSS_REACH,
    SIGMOID_REACH,
    GaussLeftShoulder,
    GaussRightShoulder,
    MembershipSet,
    Sigmoid,
)

#: One rule: (index of the antecedent set of each input, index of the consequent set).
Rule = tuple[tuple[int, ...], int]


class System(Protocol):
    """What :func:`compile_tables` reads of a system (:class:`.engine.MamdaniSystem`)."""

    @property
    def input_sets(self) -> tuple[tuple[MembershipSet, ...], ...]:
        """The sets of each input."""

    @property
    def output_sets(self) -> tuple[MembershipSet, ...]:
        """The output sets."""

    @property
    def rules(self) -> tuple[Rule, ...]:
        """The rules."""

    @property
    def output_universe(self) -> tuple[float, float]:
        """(lo, hi) of the output."""

    @property
    def output_points(self) -> int:
        """Points of the output grid."""

    @property
    def area_rule(self) -> str:
        """The quadrature of the areas."""

    @property
    def center_rule(self) -> str:
        """What b_i is."""

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""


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


def sample_system(system: System) -> tuple[NDArray[np.float64], NDArray[np.float64],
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


def compile_tables(systems: tuple[System, ...], columns: tuple[tuple[int, ...], ...]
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
        _, w, sampled, centers = sample_system(system)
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


def run_numpy(t: Tables, X: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Fuzzification, inference and defuzzification of X (N, columns) -> (N, n_systems)."""
    if X.shape[0] == 0:
        return np.empty((0, t.num_den.shape[1] // 2))
    return _defuzzify(t, infer(t, fuzzify(t, X)))


def run_compiled(kernel: ModuleType, t: Tables, X: NDArray[np.float64]
                  ) -> NDArray[np.float64] | None:
    """:func:`run_numpy` by the compiled kernel (the same numbers to rounding)."""
    out, status = kernel.run(np.ascontiguousarray(X), *t.kernel_args)
    return out.T if status == kernel.OK else None


def run_tables(t: Tables, X: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Outputs (N, n_systems) of X (N, columns) by the active kernel; None where undefined."""
    kernel = kernel_module()
    if kernel is None:
        return run_numpy(t, X)
    return run_compiled(kernel, t, X)


def scaled_inputs(a: NDArray[np.float64], b: NDArray[np.float64],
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


def no_output_error(X: NDArray[np.float64], what: str) -> FuzzyError:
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


def run_scaled(kernel_function: str, kernel_args: tuple[Any, ...],
               evaluate: Callable[[NDArray[np.float64]], NDArray[np.float64]],
               a: NDArray[np.float64], b: NDArray[np.float64],
               scaling: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The scaled hot path of a bank: the compiled kernel, else numpy on the same inputs.

    Shared by the type-1 and the interval type-2 banks: ``kernel_function`` names the
    kernel's entry point (called with a, b, scaling and ``kernel_args``), ``evaluate``
    runs the bank on the (N, columns) inputs of :func:`scaled_inputs` without a kernel.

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
    X = scaled_inputs(a, b, scaling)
    if X is None:
        return None
    return evaluate(X).T
