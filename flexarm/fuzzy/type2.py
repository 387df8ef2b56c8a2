"""Interval type-2 fuzzy adaptation: the note's future work, on the type-1 engine's pieces.

The note's conclusion names "a controller gain adaptation mechanism based on the type-2
fuzzy logic theory" as future work. This is that mechanism, built on the note's rule
bases (Tables 1-2) and its MIN/MIN inference and area-weighted centre of gravity
(Eqs. 17-25), with every set made an interval type-2 (IT2) set:

**Sets** (Mendel, *Uncertain Rule-Based Fuzzy Systems*, 2nd ed., Springer 2017,
Sec. 6.3; Liang & Mendel, "Interval type-2 fuzzy logic systems: theory and design",
IEEE Trans. Fuzzy Syst. 8(5), 2000): a Gaussian of Eq. (16) with an *uncertain width*
σ̃ ∈ [σ (1 − f), σ (1 + f)] (and the same for the Gaussian flank of a shoulder), with one
footprint-of-uncertainty parameter f in [0, 1); its lower membership function is the
Gaussian of width σ (1 − f), its upper one that of width σ (1 + f); f = 0 is the type-1
set. Every input and output set of the note's systems gets the footprint. Sigmoid end
sets (the laboratory variant) have no uncertain-width form here and are refused.

**Firing intervals** (Mendel 2017, Sec. 7.3, the MIN t-norm): rule i fires on
[f̲_i, f̄_i] = [MIN of its premises' lower memberships, MIN of their upper ones]
(Eqs. 17-20 applied to each bound).

**Eq. (25) generalised to interval areas.** The implied set of rule i is bounded by the
lower consequent clipped at f̲_i and the upper one clipped at f̄_i (Eqs. 21-24 on each
bound); their areas on the note's 100-point grid, A̲_i <= Ā_i, are read off the type-1
engine's tabulated area functions exactly. Eq. (25), λ = Σ b_i A_i / Σ A_i with b_i the
centre of the rule's (embedded type-1) consequent set, then becomes the interval of
values it takes as every A_i ranges over [A̲_i, Ā_i]: a centre-of-sets type reduction
whose weights are the areas (Mendel 2017, Sec. 9.3), reduced by

* **Karnik–Mendel** (``"km"``; Karnik & Mendel, "Centroid of a type-2 fuzzy set",
  Information Sciences 132, 2001; Mendel 2017, Sec. 8.2): the exact end points
  y_l = min and y_r = max of that ratio, each attained with one switch point between
  the b sorted ascending (upper weights left of the switch for y_l, right of it for
  y_r), found iteratively; λ = (y_l + y_r) / 2;
* **Nie–Tan** (``"nie-tan"``; Nie & Tan, "Towards an efficient type-reduction method
  for interval type-2 fuzzy logic systems", FUZZ-IEEE 2008): the closed form
  λ = Σ b_i (A̲_i + Ā_i) / Σ (A̲_i + Ā_i).

Rules that share a consequent share b, and the ratio depends only on the sum of their
areas, so the reduction runs over the output sets (9 and 5, not 81 and 9 rules) with the
centres sorted once at construction ("pre-sorted"). With f = 0 the bounds coincide and
both reductions are Eq. (25) exactly (to rounding).

Two implementations, as for type-1: a compiled kernel (:mod:`flexarm.fuzzy.kernel`,
:func:`~flexarm.fuzzy.kernel.run_scaled_type2`: the iterative KM) and a numpy path that
enumerates every switch point (exact by the same theorem); tests hold both equal to each
other, to a literal implementation and to the published ``pyit2fls`` library.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexarm.errors import FuzzyError
from flexarm.fuzzy import tables
from flexarm.fuzzy.engine import MamdaniBank, MamdaniSystem
from flexarm.fuzzy.schedule import FuzzyGainSchedule, InputGains, OutputGains, scaled_lambdas
from flexarm.fuzzy.sets import Gauss, GaussLeftShoulder, GaussRightShoulder, MembershipSet
from flexarm.fuzzy.tables import Tables, fuzzify, infer

__all__ = [
    "TYPE2_SETS",
    "TYPE_REDUCTIONS",
    "IntervalType2Bank",
    "IntervalType2Schedule",
    "interval_set",
    "interval_system",
]

TypeReduction = Literal["km", "nie-tan"]
TYPE_REDUCTIONS: tuple[TypeReduction, ...] = ("km", "nie-tan")
"""The type reductions: Karnik–Mendel (exact interval, then its midpoint) and Nie–Tan."""


def _check_footprint(footprint: object) -> float:
    if isinstance(footprint, bool) or not isinstance(footprint, int | float | np.floating):
        raise FuzzyError(f"footprint must be a number in [0, 1), got {footprint!r}")
    f = float(footprint)
    if not 0.0 <= f < 1.0:
        raise FuzzyError(f"footprint must be in [0, 1) (the widths are σ (1 ± footprint)), "
                         f"got {f:g}")
    return f


def interval_set(s: MembershipSet, footprint: float) -> tuple[MembershipSet, MembershipSet]:
    """(lower, upper) membership functions of the IT2 set with width σ (1 ± footprint).

    Raises:
        FuzzyError: for a sigmoid set, or a footprint outside [0, 1).
    """
    f = _check_footprint(footprint)
    if not isinstance(s, Gauss | GaussLeftShoulder | GaussRightShoulder):
        raise FuzzyError(f"{type(s).__name__} {s.name!r}: interval type-2 sets have an "
                         "uncertain Gaussian width; sigmoid end sets have none (use shoulder "
                         "end sets)")
    return (dataclasses.replace(s, sigma=s.sigma * (1.0 - f)),
            dataclasses.replace(s, sigma=s.sigma * (1.0 + f)))


def interval_system(system: MamdaniSystem, footprint: float
                    ) -> tuple[MamdaniSystem, MamdaniSystem]:
    """The lower and upper type-1 systems of a system whose sets all get the footprint.

    The same rules, universe, grid and quadrature; the lower system has every set's lower
    membership function, the upper one every upper one.
    """
    def bound(k: int) -> MamdaniSystem:
        return dataclasses.replace(
            system,
            input_sets=tuple(tuple(interval_set(s, footprint)[k] for s in sets)
                             for sets in system.input_sets),
            output_sets=tuple(interval_set(s, footprint)[k] for s in system.output_sets))

    return bound(0), bound(1)


@dataclass(frozen=True)
class IntervalType2Bank:
    """Interval type-2 versions of several systems, evaluated together (module docstring).

    Attributes:
        systems: the type-1 systems whose sets get the footprint (their output set
            centres are the b of Eq. 25).
        columns: for each system, the input column feeding each of its inputs.
        footprint: f in [0, 1): widths σ (1 ± f).
        type_reduction: ``"km"`` or ``"nie-tan"``.

    Raises:
        FuzzyError: at construction, for a bad footprint, reduction, set or column map.
    """

    systems: tuple[MamdaniSystem, ...]
    columns: tuple[tuple[int, ...], ...]
    footprint: float = 0.0
    type_reduction: TypeReduction = "km"
    _lower: MamdaniBank = field(init=False, repr=False, compare=False)
    _upper: MamdaniBank = field(init=False, repr=False, compare=False)
    _centers: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _order: NDArray[np.intp] = field(init=False, repr=False, compare=False)
    _starts: NDArray[np.intp] = field(init=False, repr=False, compare=False)
    _groups: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _n_columns: int = field(init=False, repr=False, compare=False)
    _args: tuple[Any, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "footprint", _check_footprint(self.footprint))
        if self.type_reduction not in TYPE_REDUCTIONS:
            raise FuzzyError(f"type_reduction must be one of {', '.join(TYPE_REDUCTIONS)}, "
                             f"got {self.type_reduction!r}")
        bank = MamdaniBank(self.systems, self.columns)  # validates systems and columns
        bounds = [interval_system(s, self.footprint) for s in bank.systems]
        object.__setattr__(self, "systems", bank.systems)
        object.__setattr__(self, "columns", bank.columns)
        object.__setattr__(self, "_lower", MamdaniBank(tuple(b[0] for b in bounds), bank.columns))
        object.__setattr__(self, "_upper", MamdaniBank(tuple(b[1] for b in bounds), bank.columns))
        centers = np.concatenate([s.output_centers for s in bank.systems])
        order: list[int] = []
        starts, first = [0], 0
        for s in bank.systems:  # the output sets of each system, by ascending centre
            k = len(s.output_sets)
            order.extend(int(v) for v in first + np.argsort(centers[first:first + k],
                                                            kind="stable"))
            first += k
            starts.append(first)
        # one column per output set: the rules' areas summed by consequent, (R, K)
        groups = np.zeros((bank.tables.num_den.shape[0], centers.size))
        rule, first = 0, 0
        for s in bank.systems:
            for _, k in s.rules:
                groups[rule, first + k] = 1.0
                rule += 1
            first += len(s.output_sets)
        object.__setattr__(self, "_centers", centers)
        object.__setattr__(self, "_order", np.array(order, dtype=np.intp))
        object.__setattr__(self, "_starts", np.array(starts, dtype=np.intp))
        object.__setattr__(self, "_groups", groups)
        object.__setattr__(self, "_n_columns", bank._n_columns)
        object.__setattr__(self, "_args", self._kernel_tables(bank, centers))

    def _kernel_tables(self, bank: MamdaniBank, centers: NDArray[np.float64]
                       ) -> tuple[Any, ...]:
        """The type-2 kernel's tables (the layout of :func:`flexarm.fuzzy.kernel.run_type2`)."""
        rank: list[int] = []
        rule_centers: list[float] = []
        rule_starts, offset = [0], 0
        for s in bank.systems:
            k = len(s.output_sets)
            position = np.empty(k, dtype=np.intp)  # sorted position of each output set
            position[self._order[offset:offset + k] - offset] = np.arange(k)
            for _, c in s.rules:
                rank.append(int(position[c]))
                rule_centers.append(float(centers[offset + c]))
            rule_starts.append(rule_starts[-1] + len(s.rules))
            offset += k
        lo: tuple[Any, ...] = self._lower.tables.kernel_args
        hi: tuple[Any, ...] = self._upper.tables.kernel_args
        width = max(lo[3].shape[1], hi[3].shape[1])  # pad the narrower bucket index
        buckets = np.stack([np.pad(b, ((0, 0), (0, width - b.shape[1])), mode="edge")
                            for b in (lo[3], hi[3])])
        return (
            np.stack([lo[0], hi[0]]),
            np.column_stack([lo[1], rank]).astype(np.intp),
            np.stack([lo[2], hi[2]]),
            buckets,
            np.array([lo[4], hi[4]], dtype=np.int64),
            np.concatenate([rule_centers, centers[self._order]]),
            np.array([rule_starts, self._starts], dtype=np.intp),
            self.type_reduction == "nie-tan",
        )

    def evaluate_many(self, X: ArrayLike) -> NDArray[np.float64]:
        """Outputs (N, n_systems) for the normalised input rows X (N, columns).

        Raises:
            FuzzyError: for a wrong shape, a NaN input, or a row at which no rule fires.
        """
        Y = np.asarray(X, dtype=float)
        if Y.ndim != 2 or Y.shape[1] != self._n_columns:
            raise FuzzyError(f"X must have shape (N, {self._n_columns}), got {Y.shape}")
        if np.isnan(Y).any():
            row, col = (int(v[0]) for v in np.nonzero(np.isnan(Y)))
            raise FuzzyError(f"IntervalType2Bank: row {row}, input {col} is NaN; inputs must "
                             "be numbers")
        out = self._run(Y)
        if out is None:
            raise FuzzyError("IntervalType2Bank: no rule fires for some input row: every "
                             "implied set has zero area, so Eq. (25) is undefined")
        return out

    def interval_areas(self, X: NDArray[np.float64]
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(A̲, Ā), each (N, K): the rules' lower and upper areas summed per output set."""
        lower: Tables = self._lower.tables
        upper: Tables = self._upper.tables
        a_lo = infer(lower, fuzzify(lower, X)) @ self._groups
        a_hi = infer(upper, fuzzify(upper, X)) @ self._groups
        return a_lo, a_hi

    def _run(self, X: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """Outputs (N, n_systems) by the active kernel; None where undefined."""
        kernel = tables.kernel_module()  # looked up at call time (tests switch it)
        if kernel is not None:
            out, status = kernel.run_type2(np.ascontiguousarray(X), *self._args)
            return out.T if status == kernel.OK else None
        return self._reduce(*self.interval_areas(X))

    def bounds(self, X: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The type-reduced intervals [y_l, y_r] (each (N, n_systems)) of the input rows X.

        Every switch point tried (numpy); the Karnik–Mendel output is their midpoint.
        """
        Y = np.asarray(X, dtype=float)
        a_lo, a_hi = self.interval_areas(Y)
        lows, highs = [], []
        for s in range(self._starts.size - 1):
            order = self._order[self._starts[s]:self._starts[s + 1]]
            b, lo, hi = self._centers[order], a_lo[:, order], a_hi[:, order]
            lows.append(_switch_extreme(b, hi, lo, np.nanmin))
            highs.append(_switch_extreme(b, lo, hi, np.nanmax))
        return np.column_stack(lows), np.column_stack(highs)

    def _reduce(self, a_lo: NDArray[np.float64], a_hi: NDArray[np.float64]
                ) -> NDArray[np.float64] | None:
        """Type reduction (N, n_systems) of the interval areas, every switch point tried."""
        outputs = []
        for s in range(self._starts.size - 1):
            order = self._order[self._starts[s]:self._starts[s + 1]]
            b, lo, hi = self._centers[order], a_lo[:, order], a_hi[:, order]
            if not (lo + hi).sum(axis=1).min() > 0.0:
                return None
            if self.type_reduction == "nie-tan":
                outputs.append(((lo + hi) @ b) / (lo + hi).sum(axis=1))
                continue
            y_l = _switch_extreme(b, hi, lo, np.nanmin)  # upper weights left of the switch
            y_r = _switch_extreme(b, lo, hi, np.nanmax)  # upper weights right of it
            outputs.append(0.5 * (y_l + y_r))
        return np.column_stack(outputs)

    def evaluate_scaled(self, a: NDArray[np.float64], b: NDArray[np.float64],
                        scaling: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """Outputs (n_systems, N) on inputs clip(g e, -1, 1) (unchecked, the hot path).

        As :meth:`flexarm.fuzzy.engine.MamdaniBank.evaluate_scaled`.

        Returns:
            Outputs (n_systems, N), or None if an entry of a or b is not finite.
        """
        return tables.run_scaled("run_scaled_type2", self._args, self.evaluate_many, a, b,
                                 scaling)


def _switch_extreme(b: NDArray[np.float64], left: NDArray[np.float64],
                    right: NDArray[np.float64], pick: Any) -> NDArray[np.float64]:
    """min or max over the switch points L = 0..K of Σ b w / Σ w, w = left before L.

    ``b`` (K,) ascending; ``left``, ``right`` (N, K) the weights used before and from the
    switch. A switch with Σ w = 0 is skipped (NaN, ignored by ``pick``).
    """
    zero = np.zeros((left.shape[0], 1))
    num_left = np.hstack([zero, np.cumsum(left * b, axis=1)])
    den_left = np.hstack([zero, np.cumsum(left, axis=1)])
    num_right = np.hstack([np.cumsum((right * b)[:, ::-1], axis=1)[:, ::-1], zero])
    den_right = np.hstack([np.cumsum(right[:, ::-1], axis=1)[:, ::-1], zero])
    den = den_left + den_right
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(den > 0.0, (num_left + num_right) / den, np.nan)
    return np.asarray(pick(ratio, axis=1))


#: The ``sets`` of a ``fuzzy.json``'s ``type2`` entry: how the type-1 sets become
#: interval type-2 ones.
TYPE2_SETS = "uncertain width: sigma in [sigma (1 - footprint), sigma (1 + footprint)]"


@dataclass(frozen=True)
class IntervalType2Schedule:
    """The note's decentralised adaptation with interval type-2 sets (module docstring).

    The same two systems per axis as :class:`~flexarm.fuzzy.FuzzyGainSchedule` (λ_p from
    the position and velocity errors, λ_d from the velocity error), the same gains g
    and h and clipping, the sets widened into IT2 sets by ``footprint``.

    Attributes:
        base: the type-1 schedule whose sets get the footprint (the note's by default).
        footprint: f in [0, 1): every set's width is uncertain in [σ (1 − f), σ (1 + f)];
            0 gives the type-1 schedule exactly.
        type_reduction: ``"km"`` (Karnik–Mendel) or ``"nie-tan"``.

    Raises:
        FuzzyError: at construction, for a bad footprint, reduction or base.
    """

    name: ClassVar[str] = "type2"
    base: FuzzyGainSchedule
    footprint: float = 0.0
    type_reduction: TypeReduction = "km"
    _bank: IntervalType2Bank = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.base, FuzzyGainSchedule):
            raise FuzzyError(f"base must be a type-1 FuzzyGainSchedule, got {self.base!r}")
        object.__setattr__(self, "_bank", IntervalType2Bank(
            (self.base.position_system, self.base.velocity_system), ((0, 1), (2,)),
            self.footprint, self.type_reduction))
        object.__setattr__(self, "footprint", self._bank.footprint)

    @property
    def input_gains(self) -> InputGains:
        """g, the base schedule's input gains."""
        return self.base.input_gains

    @property
    def output_gains(self) -> OutputGains:
        """h, the base schedule's output gains."""
        return self.base.output_gains

    def lambdas(self, e_pos: ArrayLike, e_vel: ArrayLike
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """λ_p, λ_d of every axis from the errors, as the type-1 schedule's ``lambdas``.

        Raises:
            FuzzyError: for shapes that differ or are not 1-D or 2-D, per-axis gains of
                another length than m, or an error that is NaN or infinite.
        """
        return scaled_lambdas(self._bank, self.base.scaling, self.base.axis_gains, e_pos,
                              e_vel)

    def evaluate(self, u_pos: ArrayLike, u_vel: ArrayLike
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(λ_p, λ_d) at normalised inputs u in [-1, 1], each of shape (N,)."""
        up = np.atleast_1d(np.asarray(u_pos, dtype=float)).ravel()
        uv = np.atleast_1d(np.asarray(u_vel, dtype=float)).ravel()
        lam = self._bank.evaluate_many(np.column_stack([up, uv, uv]))
        return lam[:, 0], lam[:, 1]

    def with_gains(self, input_gains: InputGains | None = None,
                   output_gains: OutputGains | None = None) -> IntervalType2Schedule:
        """The same sets and footprint with other gains (None: unchanged)."""
        return dataclasses.replace(self, base=self.base.with_gains(input_gains, output_gains))

    def to_dict(self) -> dict[str, Any]:
        """The ``fuzzy.json`` document: the base's, and a ``type2`` entry.

        ``{"footprint": f, "type_reduction": "km" | "nie-tan", "sets": TYPE2_SETS}``: every
        set's width is uncertain in [σ (1 − f), σ (1 + f)].
        """
        return {**self.base.to_dict(), "type2": {
            "footprint": self.footprint, "type_reduction": self.type_reduction,
            "sets": TYPE2_SETS}}
