"""The compiled inner loop of the Mamdani engine: one pass per input row, no temporaries.

The same three steps as the numpy engine of :mod:`flexarm.fuzzy.engine` (fuzzification,
MIN/MIN inference, the note's centre of gravity, Eqs. 16-25), written as scalar loops and
compiled with numba. The area of an implied set is read off the same tabulated
piecewise-linear ``A(alpha)``; the engine uses this module when numba imports and falls
back to its numpy path otherwise, and a test holds the two equal.

Locating alpha among an output set's sorted breakpoints is the inner step (R rules per
row). A binary search costs ~20 ns there, mostly mispredicted branches; instead, the bits
of a positive float64 sort as the float does, so ``bits(alpha) >> 50`` numbers buckets of
a quarter octave, and a table gives the first breakpoint row of each bucket. The search
then scans forward from there (past at most a few breakpoints) with exact comparisons.

Tables (built by ``tables.compile_tables``; few arrays, because numba's call overhead grows
with the number of arguments and one control step is a few microseconds):

* ``sets`` (S, 6) float: per input set, the input column, the centre c (or a sigmoid's
  inflection point), -1/(2 sigma^2), the low and high clamps of x - c, and a/2 (0 marks a
  Gaussian-type set; a sigmoid has a != 0);
* ``rules`` (R, P + 2) int: per rule, the positions of its P premise sets among the S
  sets, its output set (the block of ``table``) and its system;
* ``table`` (rows, 4) float: per output set, a block of one row per sorted sampled
  membership mu_j and a sentinel row (mu = +inf): (mu_j, sum of w mu over the points
  below, sum of w over the others, b of Eq. 25 for the set). With j breakpoints below
  alpha the area is ``table[first + j, 1] + alpha * table[first + j, 2]``;
* ``buckets`` (K, 1 + B) int32 and ``bucket0``: per output set, column 0 its block's first
  row (where the scan starts for alpha below the indexed range), column 1 + i the first
  row whose mu is not below the lower bound of bucket ``bucket0 + i``.

Importing this module imports numba and compiles (or loads from the per-user cache of
:mod:`flexarm.cache`, never the package folder) the kernels; the engine does it on first
use, inside :func:`flexarm.cache.numba_cache`, so that ``import flexarm`` stays light.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["NAN_INPUT", "NONFINITE_ERROR", "NO_RULE_FIRES", "OK", "run", "run_scaled",
           "run_scaled_type2", "run_type2"]

OK = 0
"""Status: every output defined."""
NAN_INPUT = 1
"""Status: a normalised input is NaN."""
NO_RULE_FIRES = 2
"""Status: every implied set of some system has zero area (Eq. 25 undefined)."""
NONFINITE_ERROR = 3
"""Status: an error fed to :func:`run_scaled` is NaN or infinite."""


@njit(cache=True)
def _memberships(x, sets, mu):  # pragma: no cover - compiled
    """Fuzzification, Eq. (16): mu[s] of the input ``x[column of s]`` in set s."""
    for s in range(sets.shape[0]):
        d = x[int(sets[s, 0])] - sets[s, 1]
        if d < sets[s, 3]:
            d = sets[s, 3]
        if d > sets[s, 4]:
            d = sets[s, 4]
        half_a = sets[s, 5]
        if half_a != 0.0:
            mu[s] = 0.5 + 0.5 * math.tanh(d * half_a)
        else:
            mu[s] = math.exp(d * d * sets[s, 2])


@njit(cache=True)
def _defuzzify(mu, rules, table, buckets, bucket0, bits, num, den):  # pragma: no cover
    """Inference and Eq. (25): fills num[s], den[s]; False if a denominator is not > 0.

    ``bits`` is a scratch float64 array of length 1 viewed as int64 (``bits.view``).
    """
    num[:] = 0.0
    den[:] = 0.0
    n_premises = rules.shape[1] - 2
    last = buckets.shape[1] - 1
    as_int = bits.view(np.int64)
    for r in range(rules.shape[0]):
        alpha = mu[rules[r, 0]]  # Eqs. (17)-(20): MIN over the premises
        for p in range(1, n_premises):
            m = mu[rules[r, p]]
            if m < alpha:
                alpha = m
        # Eqs. (21)-(24): area sum_j w_j min(alpha, mu_j) of the implied set; find the
        # first breakpoint row not below alpha (the sentinel stops the scan).
        bits[0] = alpha
        i = (as_int[0] >> 50) - bucket0 + 1
        if i < 1:
            i = 0
        elif i > last:
            i = last
        k = rules[r, n_premises]
        j = buckets[k, i]
        while table[j, 0] < alpha:
            j += 1
        area = table[j, 1] + alpha * table[j, 2]
        s = rules[r, n_premises + 1]
        num[s] += table[j, 3] * area
        den[s] += area
    for s in range(den.shape[0]):
        if not den[s] > 0.0:
            return False
    return True


@njit(cache=True)
def _has_nan(x):  # pragma: no cover - compiled
    """Whether an input row holds a NaN."""
    for c in range(x.shape[0]):
        if x[c] != x[c]:
            return True
    return False


@njit(cache=True)
def _type1_row(x, sets, rules, table, buckets, bucket0, bits, mu, num, den, out,
               i):  # pragma: no cover - compiled
    """Column i of ``out``: every system's output at the inputs x; False if no rule fires."""
    _memberships(x, sets, mu)
    if not _defuzzify(mu, rules, table, buckets, bucket0, bits, num, den):
        return False
    for s in range(out.shape[0]):
        out[s, i] = num[s] / den[s]
    return True


@njit(cache=True)
def run(X, sets, rules, table, buckets, bucket0):  # pragma: no cover - compiled
    """Outputs (n_systems, N) for the input rows X (N, columns), and a status."""
    n_systems = rules[:, -1].max() + 1
    out = np.empty((n_systems, X.shape[0]))
    mu = np.empty(sets.shape[0])
    num = np.empty(n_systems)
    den = np.empty(n_systems)
    bits = np.empty(1)
    for i in range(X.shape[0]):
        x = X[i]
        if _has_nan(x):
            return out, NAN_INPUT
        if not _type1_row(x, sets, rules, table, buckets, bucket0, bits, mu, num, den, out, i):
            return out, NO_RULE_FIRES
    return out, OK


@njit(cache=True)
def _scaled_inputs(ea, eb, scaling, x):  # pragma: no cover - compiled
    """x[c] = clip(scaling[c, 1] e, -1, 1), e = ea or eb by scaling[c, 0]; False if not finite."""
    if not (math.isfinite(ea) and math.isfinite(eb)):
        return False
    for c in range(scaling.shape[0]):
        u = scaling[c, 1] * (ea if scaling[c, 0] == 0.0 else eb)
        x[c] = -1.0 if u < -1.0 else (1.0 if u > 1.0 else u)
    return True


@njit(cache=True)
def run_scaled(a, b, scaling, sets, rules, table, buckets, bucket0):  # pragma: no cover
    """:func:`run` on inputs built from two error signals a, b (N,), row by row.

    ``x[c] = clip(scaling[c, 1] * e[i], -1, 1)`` with ``e = a`` where ``scaling[c, 0]``
    is 0 and ``e = b`` otherwise: a huge error saturates, an infinite or NaN one is the
    status :data:`NONFINITE_ERROR`.
    """
    n_systems = rules[:, -1].max() + 1
    out = np.empty((n_systems, a.shape[0]))
    mu = np.empty(sets.shape[0])
    num = np.empty(n_systems)
    den = np.empty(n_systems)
    x = np.empty(scaling.shape[0])
    bits = np.empty(1)
    for i in range(a.shape[0]):
        if not _scaled_inputs(a[i], b[i], scaling, x):
            return out, NONFINITE_ERROR
        if not _type1_row(x, sets, rules, table, buckets, bucket0, bits, mu, num, den, out, i):
            return out, NO_RULE_FIRES
    return out, OK


# -- interval type-2 (flexarm/fuzzy/type2.py) ---------------------------------------------
#
# The lower and upper systems have the same layout, so their type-1 tables are stacked
# (few arguments: numba's call overhead grows by ~0.1 us per argument):
#
# * ``sets`` (2, S, 6), ``table`` (2, rows, 4), ``buckets`` (2, K, B) (the narrower index
#   padded with its last column), ``bucket0`` (2,): index 0 the lower, 1 the upper system;
# * ``rules`` (R, P + 3) int: the type-1 rule rows and, last, the rank of the rule's
#   consequent among its system's output sets sorted by ascending centre;
# * ``centers`` (R + K,): b of Eq. (25) of every rule, then every system's output-set
#   centres sorted (pre-sorted once, at construction);
# * ``starts`` (2, n_systems + 1) int: row 0, where each system's rules begin; row 1, where
#   its sorted output sets begin (offsets into the last K entries of ``centers``).
#
# Karnik–Mendel iterates on the areas summed per output set, in centre order (9 and 5
# values: rules sharing a consequent share b); the end point is then summed over the
# rules in rule order with the switch found, as the type-1 kernel sums, so that with a
# zero footprint (lower = upper) the output is the type-1 one bit for bit.


@njit(cache=True)
def _interval_areas(mu, rules, table, buckets, bucket0, bound, starts, bits, area,
                    grouped):  # pragma: no cover - compiled
    """Areas of the rules' implied sets (Eqs. 17-24) for one bound (0 lower, 1 upper).

    ``area[r]`` per rule, and ``grouped[j]`` summed per output set in sorted position j.
    """
    n_premises = rules.shape[1] - 3
    last = buckets.shape[2] - 1
    as_int = bits.view(np.int64)
    grouped[:] = 0.0
    for r in range(rules.shape[0]):
        alpha = mu[rules[r, 0]]
        for p in range(1, n_premises):
            m = mu[rules[r, p]]
            if m < alpha:
                alpha = m
        bits[0] = alpha
        i = (as_int[0] >> 50) - bucket0[bound] + 1
        if i < 1:
            i = 0
        elif i > last:
            i = last
        k = rules[r, n_premises]
        j = buckets[bound, k, i]
        while table[bound, j, 0] < alpha:
            j += 1
        a = table[bound, j, 1] + alpha * table[bound, j, 2]
        area[r] = a
        grouped[starts[1, rules[r, n_premises + 1]] + rules[r, n_premises + 2]] += a


@njit(cache=True)
def _km_switch(b, lower, upper, s0, s1, left):  # pragma: no cover - compiled
    """The Karnik–Mendel switch point of one end (Karnik & Mendel 2001), or -1.

    Over the output sets s0..s1 sorted by centre b, with summed areas in [lower, upper]:
    ``left`` (y_l, the minimum) takes the upper weights on the centres <= y, else (y_r,
    the maximum) beyond y. From the midpoint weights, y and the switch (the number of
    centres <= y) are iterated until the switch repeats; -1 if a sum of weights is 0.
    """
    num = 0.0
    den = 0.0
    for j in range(s0, s1):
        w = 0.5 * (lower[j] + upper[j])
        num += b[j] * w
        den += w
    if not den > 0.0:
        return -1
    y = num / den
    previous = -1
    for _ in range(s1 - s0 + 2):
        switch = 0
        for j in range(s0, s1):
            if b[j] <= y:
                switch += 1
            else:
                break
        if switch == previous:
            return switch
        num = 0.0
        den = 0.0
        for j in range(s0, s1):
            w = upper[j] if (j - s0 < switch) == left else lower[j]
            num += b[j] * w
            den += w
        if not den > 0.0:
            return -1
        y = num / den
        previous = switch
    return previous


@njit(cache=True)
def _reduce(rules, centers, starts, nie_tan, area_lo, area_hi, group_lo, group_hi, out,
            i):  # pragma: no cover - compiled
    """Type reduction of every system into ``out[:, i]``; False if one is undefined."""
    rank = rules.shape[1] - 1
    n_rules = rules.shape[0]
    for s in range(starts.shape[1] - 1):
        r0, r1 = starts[0, s], starts[0, s + 1]
        if nie_tan:  # Nie & Tan 2008: Σ b (A_lo + A_hi) / Σ (A_lo + A_hi)
            num = 0.0
            den = 0.0
            for r in range(r0, r1):
                w = area_lo[r] + area_hi[r]
                num += centers[r] * w
                den += w
            if not den > 0.0:
                return False
            out[s, i] = num / den
            continue
        s0, s1 = starts[1, s], starts[1, s + 1]
        sorted_b = centers[n_rules:]
        left = _km_switch(sorted_b, group_lo, group_hi, s0, s1, True)
        right = _km_switch(sorted_b, group_lo, group_hi, s0, s1, False)
        if left < 0 or right < 0:
            return False
        num_l = 0.0
        den_l = 0.0
        num_r = 0.0
        den_r = 0.0
        for r in range(r0, r1):  # y_l and y_r at their switch points, in rule order
            below_l = rules[r, rank] < left
            below_r = rules[r, rank] < right
            w_l = area_hi[r] if below_l else area_lo[r]
            w_r = area_lo[r] if below_r else area_hi[r]
            num_l += centers[r] * w_l
            den_l += w_l
            num_r += centers[r] * w_r
            den_r += w_r
        if not (den_l > 0.0 and den_r > 0.0):
            return False
        out[s, i] = 0.5 * (num_l / den_l + num_r / den_r)
    return True


@njit(cache=True)
def _type2_row(x, sets, rules, table, buckets, bucket0, centers, starts, nie_tan, mu_lo,
               mu_hi, area_lo, area_hi, group_lo, group_hi, bits, out,
               i):  # pragma: no cover - compiled
    """Fuzzification, interval areas and type reduction of one input row x."""
    _memberships(x, sets[0], mu_lo)
    _memberships(x, sets[1], mu_hi)
    _interval_areas(mu_lo, rules, table, buckets, bucket0, 0, starts, bits, area_lo, group_lo)
    _interval_areas(mu_hi, rules, table, buckets, bucket0, 1, starts, bits, area_hi, group_hi)
    return _reduce(rules, centers, starts, nie_tan, area_lo, area_hi, group_lo, group_hi,
                   out, i)


@njit(cache=True)
def _type2_work(sets, rules, centers):  # pragma: no cover - compiled
    """The work arrays of a type-2 row: memberships, rule areas, per-set groups (lo, hi)."""
    groups = centers.shape[0] - rules.shape[0]
    return (np.empty(sets.shape[1]), np.empty(sets.shape[1]), np.empty(rules.shape[0]),
            np.empty(rules.shape[0]), np.empty(groups), np.empty(groups))


@njit(cache=True)
def run_type2(X, sets, rules, table, buckets, bucket0, centers, starts,
              nie_tan):  # pragma: no cover - compiled
    """Interval type-2 outputs (n_systems, N) of the input rows X (N, columns), and a status.

    The tables are described above.
    """
    n_systems = starts.shape[1] - 1
    out = np.empty((n_systems, X.shape[0]))
    mu_lo, mu_hi, area_lo, area_hi, group_lo, group_hi = _type2_work(sets, rules, centers)
    bits = np.empty(1)
    for i in range(X.shape[0]):
        x = X[i]
        if _has_nan(x):
            return out, NAN_INPUT
        if not _type2_row(x, sets, rules, table, buckets, bucket0, centers, starts, nie_tan,
                          mu_lo, mu_hi, area_lo, area_hi, group_lo, group_hi, bits, out, i):
            return out, NO_RULE_FIRES
    return out, OK


@njit(cache=True)
def run_scaled_type2(a, b, scaling, sets, rules, table, buckets, bucket0, centers, starts,
                     nie_tan):  # pragma: no cover - compiled
    """:func:`run_type2` on inputs clip(g e, -1, 1) built from a, b as in :func:`run_scaled`."""
    n_systems = starts.shape[1] - 1
    out = np.empty((n_systems, a.shape[0]))
    mu_lo, mu_hi, area_lo, area_hi, group_lo, group_hi = _type2_work(sets, rules, centers)
    x = np.empty(scaling.shape[0])
    bits = np.empty(1)
    for i in range(a.shape[0]):
        if not _scaled_inputs(a[i], b[i], scaling, x):
            return out, NONFINITE_ERROR
        if not _type2_row(x, sets, rules, table, buckets, bucket0, centers, starts, nie_tan,
                          mu_lo, mu_hi, area_lo, area_hi, group_lo, group_hi, bits, out, i):
            return out, NO_RULE_FIRES
    return out, OK
