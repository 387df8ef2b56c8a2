"""The gain-schedule interface, its gains, and the type-1 fuzzy schedule (Eqs. 13-25).

A gain schedule maps the task-space tracking errors of every axis to the proportional
and derivative parameters λ_p, λ_d of Eqs. (13)-(14); the fuzzy controller
(:class:`flexarm.controllers.FuzzyAdaptiveController`) only needs :class:`GainSchedule`:

* ``lambdas(e_pos, e_vel)``: λ_p, λ_d of every axis from the errors [m], [m/s];
* ``evaluate(u_pos, u_vel)``: the same on the normalised inputs u = g e in [-1, 1]
  (the adaptation surface and curve of the note's Figs. 5-6);
* ``input_gains``, ``output_gains``: g and h of Sec. IV-A and Sec. V;
* ``with_gains(...)``: the same schedule with other gains;
* ``to_dict()``: the schedule as data (``fuzzy.json``, :mod:`.export`).

:class:`FuzzyGainSchedule` is the note's type-1 implementation on the Mamdani engine
(:mod:`.engine`); the note's own tables and calibrated sets are in :mod:`.note`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexarm.errors import FuzzyError
from flexarm.fuzzy.engine import MamdaniBank, MamdaniSystem
from flexarm.parameters import check_parameters, parameter

Gain = float | tuple[float, ...]


@dataclass(frozen=True)
class InputGains:
    """Input scaling gains g of Sec. IV-A: u = clip(g e, -1, 1), scalar or one per axis.

    Attributes:
        position: g1 = g2 [1/m] of the position errors (note: 1.5, universe ±2/3 m).
        velocity: g3 = g4 [s/m] of the velocity errors (note: 0.1, universe ±10 m/s);
            it scales u3, u4, which feed both the λ_p and the λ_d systems.
    """

    position: Gain = parameter(1.5, "1/m", "g1 = g2, position-error input gain (note: 1.5)",
                               bound="positive", per="axis")
    velocity: Gain = parameter(0.1, "s/m", "g3 = g4, velocity-error input gain (note: 0.1)",
                               bound="positive", per="axis")

    def __post_init__(self) -> None:
        check_parameters(self, FuzzyError, "input_gains.")


@dataclass(frozen=True)
class OutputGains:
    """Output scaling gains h of Eqs. (13)-(14): K_p = λ_p h_p, K_d = λ_d h_d.

    Attributes:
        position: h1 = h2 [N/m] (note: 100).
        velocity: h3 = h4 [N·s/m] (note: 270).
    """

    position: Gain = parameter(100.0, "N/m", "h1 = h2, proportional output gain (note: 100)",
                               bound="positive", per="axis")
    velocity: Gain = parameter(270.0, "N·s/m", "h3 = h4, derivative output gain (note: 270)",
                               bound="positive", per="axis")

    def __post_init__(self) -> None:
        check_parameters(self, FuzzyError, "output_gains.")


class GainSchedule(Protocol):
    """What the fuzzy adaptive controller needs from its adaptation (module docstring)."""

    name: ClassVar[str]

    @property
    def input_gains(self) -> InputGains:
        """g, the input scaling gains."""
        ...

    @property
    def output_gains(self) -> OutputGains:
        """h, the output scaling gains."""
        ...

    def lambdas(self, e_pos: ArrayLike, e_vel: ArrayLike
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(λ_p, λ_d), each of the errors' shape (..., m), from e_pos [m] and e_vel [m/s]."""
        ...

    def evaluate(self, u_pos: ArrayLike, u_vel: ArrayLike
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(λ_p, λ_d) at normalised inputs in [-1, 1] (no gains, no clipping)."""
        ...

    def with_gains(self, input_gains: InputGains | None = None,
                   output_gains: OutputGains | None = None) -> GainSchedule:
        """The same schedule with other gains (None: unchanged)."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """The schedule as plain data (``fuzzy.json``)."""
        ...


EXPORT_FORMAT = "flexarm-fuzzy/1"
"""Value of the ``format`` key of ``fuzzy.json``."""

#: The outputs of ``fuzzy.json``: output -> (inputs in the note's order, system of the
#: schedule).
OUTPUTS = {
    "lambda1": (("u1", "u3"), "position"),
    "lambda2": (("u2", "u4"), "position"),
    "lambda3": (("u3",), "velocity"),
    "lambda4": (("u4",), "velocity"),
}


@dataclass(frozen=True)
class FuzzyGainSchedule:
    """The note's decentralised type-1 fuzzy adaptation, one pair of systems for all axes.

    For each task axis with position error ``e_p`` [m] and velocity error ``e_v`` [m/s]:
    ``λ_p = position_system(clip(g_p e_p), clip(g_v e_v))`` and
    ``λ_d = velocity_system(clip(g_v e_v))``, the clip being to [-1, 1] (Eqs. 15-25); then
    ``K_p = diag(λ_p h_p)`` and ``K_d = diag(λ_d h_d)`` (Eqs. 13-14).

    Attributes:
        position_system: two inputs (position, velocity error), output λ1/λ2.
        velocity_system: one input (velocity error), output λ3/λ4.
        input_gains: g (:class:`InputGains`).
        output_gains: h (:class:`OutputGains`).

    Raises:
        FuzzyError: at construction, for systems with the wrong number of inputs.
    """

    name: ClassVar[str] = "type1"
    position_system: MamdaniSystem
    velocity_system: MamdaniSystem
    input_gains: InputGains = field(default_factory=InputGains)
    output_gains: OutputGains = field(default_factory=OutputGains)
    _bank: MamdaniBank = field(init=False, repr=False, compare=False)
    scaling: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    axis_gains: tuple[NDArray[np.float64], NDArray[np.float64]] | None = field(
        init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name, system, n in (("position_system", self.position_system, 2),
                                ("velocity_system", self.velocity_system, 1)):
            if not isinstance(system, MamdaniSystem):
                raise FuzzyError(f"{name} must be a MamdaniSystem, got {system!r}")
            if system.n_inputs != n:
                raise FuzzyError(f"{name} must have {n} input(s), got {system.n_inputs}")
        for name, cls in (("input_gains", InputGains), ("output_gains", OutputGains)):
            if not isinstance(getattr(self, name), cls):
                raise FuzzyError(f"{name} must be {cls.__name__}, got {getattr(self, name)!r}")
        # Columns of the systems' inputs: (u_pos, u_vel for λ_p, u_vel for λ_d), read from
        # (e_pos, e_vel, e_vel); both systems run in one pass of the engine.
        object.__setattr__(self, "_bank", MamdaniBank(
            (self.position_system, self.velocity_system), ((0, 1), (2,))))
        g_pos, g_vel = self.input_gains.position, self.input_gains.velocity
        if isinstance(g_pos, tuple) or isinstance(g_vel, tuple):
            # per-axis gains: the errors are scaled per axis first, the engine by 1
            axis = (np.atleast_1d(np.asarray(g_pos, dtype=float)),
                    np.atleast_1d(np.asarray(g_vel, dtype=float)))
            object.__setattr__(self, "axis_gains", axis)
            g_pos = g_vel = 1.0
        else:
            object.__setattr__(self, "axis_gains", None)
        object.__setattr__(self, "scaling", np.array(
            [[0.0, g_pos], [1.0, g_vel], [1.0, g_vel]]))

    def lambdas(self, e_pos: ArrayLike, e_vel: ArrayLike
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The proportional and derivative parameters of every axis, Eqs. (13)-(25).

        Args:
            e_pos: position errors, shape ``(m,)`` or ``(N, m)`` [m] (x_e, y_e in the note).
            e_vel: velocity errors, the same shape [m/s] (ẋ_e, ẏ_e).

        Returns:
            ``(lam_p, lam_d)``, each of the errors' shape and dimensionless: λ1, λ2 and
            λ3, λ4 of the note for m = 2.

        Raises:
            FuzzyError: for shapes that differ or are not 1-D or 2-D, per-axis gains of
                another length than m, or an error that is NaN or infinite.
        """
        return scaled_lambdas(self._bank, self.scaling, self.axis_gains, e_pos, e_vel)

    def evaluate(self, u_pos: ArrayLike, u_vel: ArrayLike
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(λ_p, λ_d) at normalised inputs u in [-1, 1], each of shape (N,)."""
        up = np.atleast_1d(np.asarray(u_pos, dtype=float)).ravel()
        uv = np.atleast_1d(np.asarray(u_vel, dtype=float)).ravel()
        lam_p = self.position_system.evaluate_many(np.column_stack([up, uv]))
        lam_d = self.velocity_system.evaluate_many(uv.reshape(-1, 1))
        return lam_p, lam_d

    def with_gains(self, input_gains: InputGains | None = None,
                   output_gains: OutputGains | None = None) -> FuzzyGainSchedule:
        """The same systems with other gains (None: unchanged); ``self`` if they are equal.

        Equal gains return this schedule itself: it is immutable, and building one compiles
        its engine's tables (paid by every controller of a sweep otherwise).
        """
        input_gains = input_gains or self.input_gains
        output_gains = output_gains or self.output_gains
        if input_gains == self.input_gains and output_gains == self.output_gains:
            return self
        return dataclasses.replace(self, input_gains=input_gains, output_gains=output_gains)

    def to_dict(self) -> dict[str, Any]:
        """The ``fuzzy.json`` document, as plain data (read back by :mod:`.export`).

        ``{"format": EXPORT_FORMAT, "lambda1": {...}, ..., "lambda4": {...}}``: per output
        of the note its inputs, gains, sets, universe, points, rules and rules of area and
        centre, every detail the engine runs.
        """
        g, h = self.input_gains, self.output_gains
        gains = {"position": ([g.position, g.velocity], h.position),
                 "velocity": ([g.velocity], h.velocity)}
        systems = {"position": self.position_system, "velocity": self.velocity_system}
        doc: dict[str, Any] = {"format": EXPORT_FORMAT}
        for key, (inputs, kind) in OUTPUTS.items():
            system = systems[kind]
            input_gains, output_gain = gains[kind]
            doc[key] = {
                "inputs": list(inputs),
                "input_gains": input_gains,
                "input_sets": [[s.to_dict() for s in sets] for sets in system.input_sets],
                "output_universe": list(system.output_universe),
                "output_points": system.output_points,
                "output_sets": [s.to_dict() for s in system.output_sets],
                "area_rule": system.area_rule,
                "center_rule": system.center_rule,
                "rules": [{"if": list(ant), "then": k} for ant, k in system.rules],
                "output_gain": output_gain,
            }
        return doc


def scaled_lambdas(bank: Any, scaling: NDArray[np.float64],
                   axis_gains: tuple[NDArray[np.float64], NDArray[np.float64]] | None,
                   e_pos: ArrayLike, e_vel: ArrayLike
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """λ_p, λ_d of a bank of the two systems (position, velocity) from the errors.

    The one path from the task errors to a schedule's λ (Eqs. 15-25), shared by the type-1
    and the interval type-2 schedules: the shapes checked, per-axis gains applied to the
    errors (scalar gains are the bank's ``scaling``), u = clip(g e) and the bank evaluated
    in one call (``bank.evaluate_scaled``), a NaN or infinite error named.

    Raises:
        FuzzyError: for shapes that differ or are not 1-D or 2-D, per-axis gains of
            another length than m, or an error that is NaN or infinite.
    """
    ep = np.asarray(e_pos, dtype=float)
    ev = np.asarray(e_vel, dtype=float)
    if ep.ndim not in (1, 2) or ep.shape != ev.shape:
        raise FuzzyError(f"e_pos and e_vel must both have shape (m,) or (N, m), got "
                         f"{ep.shape} and {ev.shape}")
    if axis_gains is not None:
        g_pos, g_vel = axis_gains
        if {g_pos.size, g_vel.size} - {1, ep.shape[-1]}:
            raise FuzzyError(f"input_gains: expected a scalar or {ep.shape[-1]} values "
                             f"(one per task axis), got {g_pos.size} and {g_vel.size}")
        with np.errstate(over="ignore"):  # a huge error saturates: inf clips to 1
            ep, ev = ep * g_pos, ev * g_vel
    # u = clip(g e) in [-1, 1] (a huge error saturates), then both systems
    lam = bank.evaluate_scaled(ep.ravel(), ev.ravel(), scaling)
    if lam is None:  # an error is NaN or infinite: name it
        _check_finite(np.asarray(e_pos, dtype=float), "e_pos")
        _check_finite(np.asarray(e_vel, dtype=float), "e_vel")
        raise FuzzyError("e_pos and e_vel must be finite")  # not reached
    return lam[0].reshape(ep.shape), lam[1].reshape(ep.shape)


def _check_finite(e: NDArray[np.float64], name: str) -> None:
    flat = e.ravel()
    bad = np.flatnonzero(~np.isfinite(flat))
    if bad.size:
        raise FuzzyError(f"{name}[{bad[0]}] must be finite, got {flat[bad[0]]}")
