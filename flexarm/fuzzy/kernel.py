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

Tables (built by ``engine._compile``; few arrays, because numba's call overhead grows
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

Importing this module imports numba and compiles (or loads from numba's cache) the
kernels; the engine does it on first use, so that ``import flexarm`` stays light.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["NAN_INPUT", "NONFINITE_ERROR", "NO_RULE_FIRES", "OK", "run", "run_scaled"]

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
        for c in range(x.shape[0]):
            if x[c] != x[c]:
                return out, NAN_INPUT
        _memberships(x, sets, mu)
        if not _defuzzify(mu, rules, table, buckets, bucket0, bits, num, den):
            return out, NO_RULE_FIRES
        for s in range(n_systems):
            out[s, i] = num[s] / den[s]
    return out, OK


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
        ea = a[i]
        eb = b[i]
        if not (math.isfinite(ea) and math.isfinite(eb)):
            return out, NONFINITE_ERROR
        for c in range(scaling.shape[0]):
            u = scaling[c, 1] * (ea if scaling[c, 0] == 0.0 else eb)
            x[c] = -1.0 if u < -1.0 else (1.0 if u > 1.0 else u)
        _memberships(x, sets, mu)
        if not _defuzzify(mu, rules, table, buckets, bucket0, bits, num, den):
            return out, NO_RULE_FIRES
        for s in range(n_systems):
            out[s, i] = num[s] / den[s]
    return out, OK
