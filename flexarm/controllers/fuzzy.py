"""The note's direct fuzzy adaptive composite controller, Eqs. (11)-(14).

    τ = Jᵀ(q) K_e(t) e_y + K_v (q̇ − q̇_m),     K_e = [K_p(t)  K_d(t)]          (Eqs. 11-12)
    K_p = diag(λ_p,i h_p),  K_d = diag(λ_d,i h_d),  one λ pair per task axis   (Eqs. 13-14)

The composite law itself, its fast term and its two extensions (null-space damping,
gravity feed-forward) are :class:`~flexarm.controllers.composite.TaskComposite`; this
controller supplies the gains. The λ come from the fuzzy adaptation of Sec. IV
(:mod:`flexarm.fuzzy`), evaluated afresh at every instant from the current error: the
adaptation is memoryless, so the controller has no internal state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from flexarm.controllers.base import CONTROLLERS
from flexarm.controllers.composite import TaskComposite
from flexarm.errors import ControllerError, FuzzyError
from flexarm.fuzzy import (
    TYPE_REDUCTIONS,
    FuzzyGainSchedule,
    GainSchedule,
    InputGains,
    IntervalType2Schedule,
    OutputGains,
    build_note_schedule,
    load_fuzzy_export,
    note_gain_schedule,
)
from flexarm.fuzzy.engine import AREA_RULES
from flexarm.fuzzy.note import SET_FAMILIES
from flexarm.fuzzy.type2 import TypeReduction
from flexarm.parameters import group, parameter


@CONTROLLERS.register
@dataclass(frozen=True)
class FuzzyAdaptiveController(TaskComposite):
    """Direct fuzzy adaptive composite controller of the note.

    Attributes:
        schedule: the fuzzy gain adaptation (:class:`~flexarm.fuzzy.GainSchedule`: rule
            bases, sets, input gains g, output gains h); default the note's. In a
            scenario, a ``fuzzy.json`` file (``flexarm fuzzy-export``).
        input_gains: g (:class:`~flexarm.fuzzy.InputGains`); given, it replaces the
            schedule's; afterwards it is the schedule's (note: 1.5 1/m, 0.1 s/m).
        output_gains: h (:class:`~flexarm.fuzzy.OutputGains`), likewise (note: 100 N/m,
            270 N·s/m).
        kv, null_damping, gravity_feedforward: the composite law's
            (:class:`~flexarm.controllers.composite.TaskComposite`).
        sets: the reading of the set shapes the note does not print
            (:data:`flexarm.fuzzy.note.SET_FAMILIES`); not ``"calibrated"``, it rebuilds
            the note's schedule with it.
        area_rule: the quadrature of the areas of Eq. (25), ``"trapezoid"`` or ``"sum"``.
        adaptation: ``"type1"`` (the note's sets) or ``"type2"``: the same rule bases with
            interval type-2 sets (:class:`~flexarm.fuzzy.IntervalType2Schedule`, the
            note's future work). A schedule read from a type-2 ``fuzzy.json`` is type-2
            with its own footprint unless ``"type2"`` is given here, which sets them.
        footprint: f in [0, 1) of the type-2 sets (widths σ (1 ± f)); 0 gives the type-1
            schedule exactly. Only with ``adaptation = "type2"``.
        type_reduction: ``"km"`` (Karnik–Mendel) or ``"nie-tan"`` (type-2 only).
    """

    name: ClassVar[str] = "fuzzy"
    reads_dynamics: ClassVar[bool] = False  # Eq. (11) and the schedule: no M, h
    schedule: GainSchedule = parameter(
        None, doc="the fuzzy adaptation as data (a fuzzy.json of flexarm fuzzy-export); "
        "default the note's", kind="file", loader=load_fuzzy_export,
        default_factory=note_gain_schedule)
    input_gains: InputGains | None = group(
        InputGains, "input gains g; a key not given is the note's", default=None)
    output_gains: OutputGains | None = group(
        OutputGains, "output gains h; a key not given is the note's", default=None)
    sets: str = parameter(
        "calibrated", doc="reading of the unprinted sets: calibrated, sigmoid (the authors' "
        "lab code) or sigma12 (σ = 1/12 everywhere); rebuilds the note's schedule",
        choices=tuple(SET_FAMILIES))
    area_rule: Literal["trapezoid", "sum"] = parameter(
        "trapezoid", doc="areas of Eq. (25): trapezoid or sum (rebuilds the note's schedule)",
        choices=AREA_RULES)
    adaptation: str = parameter(
        "type1", doc="type1: the note's sets; type2: interval type-2 sets (footprint)",
        choices=("type1", "type2"))
    footprint: float = parameter(
        0.0, "", "f in [0, 1): type-2 set widths σ (1 ± f); 0 is type-1 (type2 only)",
        bound="nonnegative")
    type_reduction: TypeReduction = parameter(
        "km", doc="type-2 reduction: km (Karnik–Mendel) or nie-tan", choices=TYPE_REDUCTIONS)
    #: h of the position and velocity systems [N/m, N·s/m], (m,) each
    _hp: np.ndarray = field(init=False, repr=False, compare=False)
    _hv: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        schedule = self.schedule
        if (self.sets, self.area_rule) != ("calibrated", "trapezoid"):
            if schedule != note_gain_schedule():
                raise ControllerError("fuzzy: give a schedule, or sets/area_rule (which build "
                                      "the note's schedule with that reading), not both")
            schedule = build_note_schedule(**SET_FAMILIES[self.sets],  # type: ignore[arg-type]
                                           area_rule=self.area_rule)
        schedule = self._adapted(schedule.with_gains(self.input_gains, self.output_gains))
        object.__setattr__(self, "schedule", schedule)
        object.__setattr__(self, "input_gains", schedule.input_gains)
        object.__setattr__(self, "output_gains", schedule.output_gains)
        h = schedule.output_gains
        object.__setattr__(self, "_hp", np.asarray(h.position, dtype=float))
        object.__setattr__(self, "_hv", np.asarray(h.velocity, dtype=float))

    def _adapted(self, schedule: GainSchedule) -> GainSchedule:
        """The schedule of ``adaptation``: type-1 as given, or its type-2 version."""
        if self.adaptation == "type2":
            core = schedule.base if isinstance(schedule, IntervalType2Schedule) else schedule
            if not isinstance(core, FuzzyGainSchedule):
                raise ControllerError(
                    f"fuzzy.adaptation = type2 needs a type-1 fuzzy schedule to widen, got "
                    f"{type(core).__name__}")
            try:
                return IntervalType2Schedule(core, self.footprint, self.type_reduction)
            except FuzzyError as exc:
                raise ControllerError(f"fuzzy.footprint: {exc}") from None
        if isinstance(schedule, IntervalType2Schedule):  # a type-2 fuzzy.json
            object.__setattr__(self, "adaptation", "type2")
            object.__setattr__(self, "footprint", schedule.footprint)
            object.__setattr__(self, "type_reduction", schedule.type_reduction)
        elif self.footprint != 0.0 or self.type_reduction != "km":
            raise ControllerError(
                "fuzzy.footprint and fuzzy.type_reduction apply to adaptation = type2 only "
                "(set controller.adaptation = \"type2\")")
        return schedule

    def __repr__(self) -> str:
        """The parameters; the schedule by its kind and size (the gains are its g and h).

        The readings (``sets``, ``area_rule``) and the type-2 keys are shown only where they
        differ from their defaults.
        """
        s = self.schedule
        systems: list[Any] = [getattr(s, name, None) for name in ("position_system",
                                                                   "velocity_system")]
        rules = " + ".join(str(len(x.rules)) for x in systems if hasattr(x, "rules"))
        size = f", {rules} rules" if rules else ""
        optional = {"sets": "calibrated", "area_rule": "trapezoid", "adaptation": "type1",
                    "footprint": 0.0, "type_reduction": "km"}
        extra = "".join(f", {key}={getattr(self, key)!r}" for key, default in optional.items()
                        if getattr(self, key) != default)
        return (f"FuzzyAdaptiveController(schedule={type(s).__name__}({s.name!r}{size}), "
                f"input_gains={self.input_gains!r}, output_gains={self.output_gains!r}, "
                f"kv={self.kv!r}, null_damping={self.null_damping!r}, "
                f"gravity_feedforward={self.gravity_feedforward!r}{extra})")

    def task_gains(self, e_pos: np.ndarray, e_vel: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """K_p = λ_p h_p, K_d = λ_d h_d (Eqs. 13-14) and the λ for the log."""
        lam_p, lam_d = self.schedule.lambdas(e_pos, e_vel)
        return lam_p * self._hp, lam_d * self._hv, (lam_p, lam_d)

    def extra_log_names(self, m: int) -> tuple[str, ...]:
        """λ_1..λ_2m (positions, then velocities, the note's order)."""
        return tuple(f"lambda{i + 1}" for i in range(2 * m))
