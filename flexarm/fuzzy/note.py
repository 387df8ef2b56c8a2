"""The note's decentralised fuzzy gain schedule (Sec. IV, Eqs. 13-25, Tables 1-2).

Per task axis (x and y in the note), a two-input system maps the normalised position and
velocity errors to the proportional parameter (lambda1, lambda2) and a one-input system
maps the normalised velocity error to the derivative parameter (lambda3, lambda4); the
controller forms ``Kp = diag(lambda_p h_p)`` and ``Kd = diag(lambda_d h_d)``
(Eqs. 13-14).

The note does not print the widths of its sets, the shape of its end sets, the quadrature
of its areas or its ninth output set. :func:`note_gain_schedule` uses the calibration
documented in ``docs/fuzzy.md``, which reproduces the note's minimum points
lambda1(0) = 0.0519 and lambda3(0) = 0.0210 to three significant figures;
:func:`build_note_schedule` builds the same system with any of those details changed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexarm.errors import FuzzyError
from flexarm.fuzzy.engine import MamdaniBank, MamdaniSystem
from flexarm.fuzzy.sets import Gauss, GaussLeftShoulder, GaussRightShoulder, MembershipSet, Sigmoid

__all__ = [
    "FuzzyGainSchedule",
    "INPUT_NAMES",
    "INPUT_SIGMA",
    "NOTE_INPUT_GAINS",
    "NOTE_OUTPUT_GAINS",
    "OUTPUT_POINTS",
    "POSITION_OUTPUT_NAMES",
    "POSITION_OUTPUT_SIGMA",
    "SIGMOID_STEEPNESS",
    "TABLE_1",
    "TABLE_2",
    "VELOCITY_OUTPUT_NAMES",
    "VELOCITY_OUTPUT_SIGMA",
    "build_note_schedule",
    "note_gain_schedule",
]

INPUT_NAMES = ("NVH", "NH", "NL", "NVL", "ZERO", "PVL", "PL", "PH", "PVH")
"""The nine linguistic values of every input, centres evenly spaced on [-1, 1]."""

POSITION_OUTPUT_NAMES = ("ZERO", "PVVL", "PVL", "PL", "PM", "PH", "PVH", "PVVH", "PMAX")
"""The nine output values of lambda1 and lambda2, centres evenly spaced on [0, 1].

Table 1 uses eight of them; the ninth, PVVH ("positive very very high", the note's name
list), sits between PVH and PMAX and no rule concludes it."""

VELOCITY_OUTPUT_NAMES = ("ZERO", "PL", "PM", "PH", "PMAX")
"""The five output values of lambda3 and lambda4, centres evenly spaced on [0, 1]."""

TABLE_1: tuple[tuple[str, ...], ...] = (
    # u_vel:  NVH     NH      NL     NVL     ZERO    PVL    PL     PH      PVH
    ("PMAX", "PMAX", "PVH", "PH", "PM", "PH", "PVH", "PMAX", "PMAX"),  # u_pos NVH
    ("PMAX", "PMAX", "PH", "PM", "PL", "PM", "PH", "PMAX", "PMAX"),  # NH
    ("PVH", "PH", "PM", "PL", "PVL", "PL", "PM", "PH", "PVH"),  # NL
    ("PH", "PM", "PL", "PVL", "PVVL", "PVL", "PL", "PM", "PH"),  # NVL
    ("PM", "PL", "PVL", "PVVL", "ZERO", "PVVL", "PVL", "PL", "PM"),  # ZERO
    ("PH", "PM", "PL", "PVL", "PVVL", "PVL", "PL", "PM", "PH"),  # PVL
    ("PVH", "PH", "PM", "PL", "PVL", "PL", "PM", "PH", "PVH"),  # PL
    ("PMAX", "PMAX", "PH", "PM", "PL", "PM", "PH", "PMAX", "PMAX"),  # PH
    ("PMAX", "PMAX", "PVH", "PH", "PM", "PH", "PVH", "PMAX", "PMAX"),  # PVH
)
"""Table 1, the 81 rules of lambda1 (u1, u3) and lambda2 (u2, u4): row = position-error
value, column = velocity-error value (the table is symmetric, so the order is moot)."""

TABLE_2: tuple[str, ...] = ("PMAX", "PH", "PM", "PL", "ZERO", "PL", "PM", "PH", "PMAX")
"""Table 2, the 9 rules of lambda3 (u3) and lambda4 (u4), one per input value."""

NOTE_INPUT_GAINS = (1.5, 0.1)
"""Input scaling gains: g1 = g2 = 1.5 [1/m] (position universe +-2/3 m) and
g3 = g4 = 0.1 [s/m] (velocity universe +-10 m/s), Sec. IV-A."""

NOTE_OUTPUT_GAINS = (100.0, 270.0)
"""Output scaling gains h1 = h2 = 100 [N/m] and h3 = h4 = 270 [N*s/m], Sec. V."""

OUTPUT_POINTS = 100
"""Points sampling every output set on [0, 1], Sec. IV-C."""

INPUT_SIGMA = 0.08148
"""Calibrated width of every input set (fitted to lambda3(0) = 0.0210; docs/fuzzy.md)."""

POSITION_OUTPUT_SIGMA = 1.0 / 24.0
"""Width of the nine lambda1/lambda2 output sets: one third of their spacing 1/8."""

VELOCITY_OUTPUT_SIGMA = 1.0 / 12.0
"""Width of the five lambda3/lambda4 output sets: one third of their spacing 1/4."""

SIGMOID_STEEPNESS = 12.5
"""Slope times set spacing of sigmoid end sets when they are asked for: the authors'
laboratory code uses a = 25 for sets spaced 0.5 apart."""


@dataclass(frozen=True)
class FuzzyGainSchedule:
    """The note's decentralised fuzzy adaptation, one pair of systems shared by all axes.

    For each task axis with position error ``e_p`` [m] and velocity error ``e_v`` [m/s]:
    ``lambda_p = position_system(clip(g_p e_p), clip(g_v e_v))`` and
    ``lambda_d = velocity_system(clip(g_d e_v))``, the clip being to [-1, 1]; then
    ``Kp = diag(lambda_p h_p)`` and ``Kd = diag(lambda_d h_d)`` (Eqs. 13-14).

    Attributes:
        position_system: two inputs (position, velocity error), output lambda1/lambda2.
        velocity_system: one input (velocity error), output lambda3/lambda4.
        position_input_gains: ``(g_p [1/m], g_v [s/m])``, the input gains of the position
            system (g1, g3 in the note).
        velocity_input_gain: ``g_d`` [s/m], the input gain of the velocity system (g3).
        position_output_gain: ``h_p`` [N/m] (h1 = h2).
        velocity_output_gain: ``h_d`` [N*s/m] (h3 = h4).

    Raises:
        FuzzyError: at construction, for systems with the wrong number of inputs or
            gains that are not finite and > 0.
    """

    position_system: MamdaniSystem
    velocity_system: MamdaniSystem
    position_input_gains: tuple[float, float]
    velocity_input_gain: float
    position_output_gain: float
    velocity_output_gain: float
    _bank: MamdaniBank = field(init=False, repr=False, compare=False)
    _scaling: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name, system, n in (("position_system", self.position_system, 2),
                                ("velocity_system", self.velocity_system, 1)):
            if not isinstance(system, MamdaniSystem):
                raise FuzzyError(f"{name} must be a MamdaniSystem, got {system!r}")
            if system.n_inputs != n:
                raise FuzzyError(f"{name} must have {n} input(s), got {system.n_inputs}")
        try:
            g = tuple(self.position_input_gains)
        except TypeError:
            g = ()
        if len(g) != 2:
            raise FuzzyError(f"position_input_gains must be a pair (g_pos, g_vel), got "
                             f"{self.position_input_gains!r}")
        g = (_positive("position_input_gains[0]", g[0]),
             _positive("position_input_gains[1]", g[1]))
        object.__setattr__(self, "position_input_gains", g)
        for name in ("velocity_input_gain", "position_output_gain", "velocity_output_gain"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        # Columns of the normalised input matrix: (u_pos, u_vel for lambda_p, u_vel for
        # lambda_d), read from (e_pos, e_vel, e_vel) with their gains; both systems run in
        # one pass.
        object.__setattr__(self, "_bank", MamdaniBank(
            (self.position_system, self.velocity_system), ((0, 1), (2,))))
        # (source: 0 e_pos, 1 e_vel; gain) of each column
        object.__setattr__(self, "_scaling", np.array(
            [[0.0, g[0]], [1.0, g[1]], [1.0, self.velocity_input_gain]]))

    def lambdas(self, e_pos: ArrayLike, e_vel: ArrayLike
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The proportional and derivative parameters of every axis, Eqs. (13)-(25).

        Args:
            e_pos: position errors, shape ``(m,)`` [m] (x_e, y_e in the note).
            e_vel: velocity errors, shape ``(m,)`` [m/s] (xdot_e, ydot_e).

        Returns:
            ``(lam_p, lam_d)``, each shape ``(m,)`` and dimensionless: lambda1, lambda2 and
            lambda3, lambda4 of the note for m = 2.

        Raises:
            FuzzyError: for shapes that differ or are not 1-D, or an error that is NaN or
                infinite.
        """
        ep = np.asarray(e_pos, dtype=float)
        ev = np.asarray(e_vel, dtype=float)
        if ep.ndim != 1 or ep.shape != ev.shape:
            raise FuzzyError(f"e_pos and e_vel must both have shape (m,), got {ep.shape} and "
                             f"{ev.shape}")
        # u = clip(g e) in [-1, 1] (a huge error saturates), then both systems
        lam = self._bank._evaluate_scaled(ep, ev, self._scaling)
        if lam is None:  # an error is NaN or infinite: name it
            _check_finite(ep, "e_pos")
            _check_finite(ev, "e_vel")
            raise FuzzyError("e_pos and e_vel must be finite")  # not reached
        return lam[0], lam[1]


def _positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise FuzzyError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise FuzzyError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _check_finite(e: NDArray[np.float64], name: str) -> None:
    bad = np.flatnonzero(~np.isfinite(e))
    if bad.size:
        raise FuzzyError(f"{name}[{bad[0]}] must be finite, got {e[bad[0]]}")


def _evenly_spaced_sets(names: tuple[str, ...], lo: float, hi: float, sigma: float,
                        end_sets: str, steepness: float) -> tuple[MembershipSet, ...]:
    centers = np.linspace(lo, hi, len(names))
    spacing = (hi - lo) / (len(names) - 1)
    inner = tuple(Gauss(n, float(c), sigma) for n, c in zip(names[1:-1], centers[1:-1],
                                                            strict=True))
    if end_sets == "shoulder":
        first: MembershipSet = GaussLeftShoulder(names[0], lo, sigma)
        last: MembershipSet = GaussRightShoulder(names[-1], hi, sigma)
    elif end_sets == "sigmoid":
        a = steepness / spacing
        first = Sigmoid(names[0], -a, lo + 0.5 * spacing)
        last = Sigmoid(names[-1], a, hi - 0.5 * spacing)
    else:
        raise FuzzyError(f"end sets must be 'shoulder' or 'sigmoid', got {end_sets!r}")
    return (first, *inner, last)


def build_note_schedule(
    *,
    input_sigma: float = INPUT_SIGMA,
    position_output_sigma: float = POSITION_OUTPUT_SIGMA,
    velocity_output_sigma: float = VELOCITY_OUTPUT_SIGMA,
    input_end_sets: Literal["shoulder", "sigmoid"] = "shoulder",
    output_end_sets: Literal["shoulder", "sigmoid"] = "shoulder",
    sigmoid_steepness: float = SIGMOID_STEEPNESS,
    area_rule: Literal["trapezoid", "sum"] = "trapezoid",
    center_rule: Literal["parameter", "centroid"] = "parameter",
    output_points: int = OUTPUT_POINTS,
    input_gains: tuple[float, float] = NOTE_INPUT_GAINS,
    output_gains: tuple[float, float] = NOTE_OUTPUT_GAINS,
) -> FuzzyGainSchedule:
    """The note's schedule (Sec. IV, Tables 1-2) with its unprinted details as arguments.

    The defaults are the calibrated values of :func:`note_gain_schedule`.

    Args:
        input_sigma: width of all input sets (dimensionless, on [-1, 1]).
        position_output_sigma: width of the nine lambda1/lambda2 output sets (on [0, 1]).
        velocity_output_sigma: width of the five lambda3/lambda4 output sets (on [0, 1]).
        input_end_sets: ``"shoulder"`` -- Gaussian shoulders that saturate at -1 and +1;
            ``"sigmoid"`` -- sigmoids through 0.5 midway to the neighbouring centre.
        output_end_sets: the same choice for ZERO and PMAX on [0, 1].
        sigmoid_steepness: slope of sigmoid end sets times the set spacing.
        area_rule: quadrature of the areas in Eq. (25), ``"trapezoid"`` or ``"sum"``.
        center_rule: ``b_i`` of Eq. (25), ``"parameter"`` or ``"centroid"``.
        output_points: points sampling each output set (100 in the note).
        input_gains: ``(g_pos [1/m], g_vel [s/m])``; g_vel feeds both systems.
        output_gains: ``(h_p [N/m], h_d [N*s/m])``.

    Returns:
        The schedule.

    Raises:
        FuzzyError: for any invalid detail, naming it.
    """
    in_sets = _evenly_spaced_sets(INPUT_NAMES, -1.0, 1.0, input_sigma, input_end_sets,
                                  sigmoid_steepness)
    pos_out = _evenly_spaced_sets(POSITION_OUTPUT_NAMES, 0.0, 1.0, position_output_sigma,
                                  output_end_sets, sigmoid_steepness)
    vel_out = _evenly_spaced_sets(VELOCITY_OUTPUT_NAMES, 0.0, 1.0, velocity_output_sigma,
                                  output_end_sets, sigmoid_steepness)
    pos_index = {n: k for k, n in enumerate(POSITION_OUTPUT_NAMES)}
    vel_index = {n: k for k, n in enumerate(VELOCITY_OUTPUT_NAMES)}
    position = MamdaniSystem(
        input_sets=(in_sets, in_sets),
        output_universe=(0.0, 1.0),
        output_points=output_points,
        output_sets=pos_out,
        rules=tuple(((j, k), pos_index[name])
                    for j, row in enumerate(TABLE_1) for k, name in enumerate(row)),
        area_rule=area_rule,
        center_rule=center_rule,
    )
    velocity = MamdaniSystem(
        input_sets=(in_sets,),
        output_universe=(0.0, 1.0),
        output_points=output_points,
        output_sets=vel_out,
        rules=tuple(((j,), vel_index[name]) for j, name in enumerate(TABLE_2)),
        area_rule=area_rule,
        center_rule=center_rule,
    )
    g_pos, g_vel = input_gains
    h_p, h_d = output_gains
    return FuzzyGainSchedule(
        position_system=position,
        velocity_system=velocity,
        position_input_gains=(g_pos, g_vel),
        velocity_input_gain=g_vel,
        position_output_gain=h_p,
        velocity_output_gain=h_d,
    )


@cache
def note_gain_schedule() -> FuzzyGainSchedule:
    """The note's calibrated schedule (Sec. IV; calibration in docs/fuzzy.md).

    Nine input sets on [-1, 1] of width :data:`INPUT_SIGMA` with Gaussian-shoulder end
    sets; nine (lambda1, lambda2) and five (lambda3, lambda4) output sets on [0, 1], each
    of width one third of its spacing, sampled on 100 points; trapezoid areas, ``b_i``
    the set's centre; g = (1.5, 0.1), h = (100, 270). It gives lambda1(0) = lambda2(0) =
    0.051898 and lambda3(0) = lambda4(0) = 0.021020 (the note: 0.0519 and 0.0210).

    The result is immutable and built from constants only, so it is cached.
    """
    return build_note_schedule()
