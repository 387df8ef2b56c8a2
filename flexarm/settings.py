"""How a run is integrated and sampled: :class:`SimulationSettings`, the defaults written once.

Read by :func:`flexarm.simulate.simulate`, :func:`flexarm.batch.simulate_many`, the
scenario loader (``[simulation]``), sweeps and tuning. The tolerances were chosen by
measurement (docs/simulation.md): on the nominal fuzzy run they keep the end-effector path
within 1 mm of a rtol 1e-10 run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from flexarm.errors import SimulationSettingsError
from flexarm.ik import ELBOWS, SINGULARITY_MARGIN

#: The integration methods: Dormand–Prince 5(4) (``"RK45"``, flexarm's batched
#: integrator, :mod:`flexarm.integrate`) and the others of scipy's ``solve_ivp``.
METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
#: The engines a run can be simulated by: flexarm's own (:mod:`flexarm.drive`) and
#: MuJoCo (:mod:`flexarm.mujoco`, the optional extra ``mujoco``).
ENGINES = ("flexarm", "mujoco")
#: The most output samples of one run (docs/simulation.md has the memory per sample).
MAX_SAMPLES = 1_000_000
_SMALLEST_NORMAL = float(np.finfo(float).tiny)
_RTOL_FLOOR = 100 * np.finfo(float).eps  # scipy raises a smaller rtol to this, warning


@dataclass(frozen=True)
class SimulationSettings:
    """The integration and sampling of one run (``[simulation]`` in a scenario).

    Attributes:
        duration: simulated time [s]; None: the trajectory's duration (60 s without one).
        rtol: relative tolerance of the integrator (> 0).
        atol: absolute tolerance of the integrator (> 0).
        method: one of :data:`METHODS`; None: the controller's ``integration_method``.
        sample_rate: output samples per second [Hz].
        min_step: the smallest mean time advance per right-hand-side evaluation [s],
            over windows of 10 000 evaluations; a slower run has a collapsed step size
            (a loop too stiff or discontinuous for the method) and stops.
        singularity_margin: how far from singular configurations the trajectory must
            stay (:func:`flexarm.ik.check_reachable`; 0 turns the check off).
        elbow: the branch of the default start, ``"positive"`` or ``"negative"``.
        max_evaluations: a budget of right-hand-side evaluations (an integer >= 1; a
            float of integral value, TOML's ``2e5``, is taken as that integer), or None.
        engine: ``"flexarm"``, or ``"mujoco"``: the plant written as MJCF and stepped by
            MuJoCo, the controller at its rate (:mod:`flexarm.mujoco`).
        runaway_torque: a commanded motor torque [N·m] beyond which the run has run away
            and stops, failing as a divergence does (any joint, at any evaluation of the
            right-hand side, before the actuators' limits; > 0), or None. A law that
            commands it has lost the arm: the state would take many more, ever smaller,
            steps to reach the divergence bound (``flexarm benchmark`` sets it to 10 x the
            URDF's largest effort).

    Raises:
        SimulationSettingsError: a value out of its range (the field and what is allowed).
    """

    duration: float | None = None
    rtol: float = 1e-4
    atol: float = 1e-6
    method: str | None = None
    sample_rate: float = 100.0  # Hz
    min_step: float = 1e-6  # s per evaluation
    singularity_margin: float = SINGULARITY_MARGIN
    elbow: str = "positive"
    max_evaluations: int | None = None
    engine: str = "flexarm"
    runaway_torque: float | None = None

    def __post_init__(self) -> None:
        for name, unit in (("rtol", ""), ("atol", ""), ("sample_rate", " Hz"),
                           ("min_step", " s")):
            _positive(name, getattr(self, name), unit)
        margin = self.singularity_margin
        if not (_number(margin) and np.isfinite(margin) and margin >= 0):
            raise SimulationSettingsError(
                f"singularity_margin must be a finite number >= 0, got {margin!r}")
        if self.duration is not None:
            _positive("duration", self.duration, " s")
            if self.duration < _SMALLEST_NORMAL:  # subnormal: scipy's Radau fails on NaN steps
                raise SimulationSettingsError(
                    f"duration must be >= {_SMALLEST_NORMAL:.3g} s (the smallest normal "
                    f"float), got {self.duration}")
        if self.rtol < _RTOL_FLOOR:
            raise SimulationSettingsError(
                f"rtol must be >= {_RTOL_FLOOR:.3g} (100 x machine epsilon, the least the "
                f"integrators resolve), got {self.rtol:g}")
        if self.method is not None and self.method not in METHODS:
            raise SimulationSettingsError(
                f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.engine not in ENGINES:
            raise SimulationSettingsError(
                f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.elbow not in ELBOWS:
            raise SimulationSettingsError(
                f"elbow must be one of {', '.join(ELBOWS)}, got {self.elbow!r}")
        object.__setattr__(self, "max_evaluations", _budget(self.max_evaluations))
        if self.runaway_torque is not None:
            _positive("runaway_torque", self.runaway_torque, " N·m")

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> SimulationSettings:
        """The settings of a ``[simulation]`` section (absent keys: the defaults)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})

    def samples(self, duration: float) -> np.ndarray:
        """The output sample times [s] of a run of ``duration``: both ends included.

        Raises:
            SimulationSettingsError: more than :data:`MAX_SAMPLES` samples.
        """
        product = duration * self.sample_rate  # a float first: 1e308 x 10 is inf
        if not product < MAX_SAMPLES - 0.5:  # round(product) + 1 samples > MAX_SAMPLES
            rate = (MAX_SAMPLES - 1) / duration
            quantum = 10.0 ** (math.floor(math.log10(rate)) - 3)  # 4 digits, rounded down
            count = (f"{round(product) + 1}" if product < 1e15 else
                     f"{product:.3g}" if math.isfinite(product) else "over 1.8e308")
            raise SimulationSettingsError(
                f"duration {duration:g} s at sample_rate {self.sample_rate:g} Hz is {count} "
                f"output samples; at most {MAX_SAMPLES}: ask for fewer, at most "
                f"{math.floor(rate / quantum) * quantum:.4g} Hz (--sample-rate, "
                "simulation.sample_rate in a scenario), or a shorter duration")
        return np.linspace(0.0, duration, max(int(round(product)), 1) + 1)


def budget_message(max_evaluations: int) -> str:
    """What a run that exceeded its budget says."""
    return (f"the run exceeded its budget of max_evaluations = {max_evaluations} "
            "right-hand-side evaluations (simulation.max_evaluations)")


def _number(value: Any) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool)


def _positive(name: str, value: Any, unit: str) -> None:
    if not (_number(value) and np.isfinite(value) and value > 0):
        raise SimulationSettingsError(f"{name} must be > 0{unit}, got {value!r}")


def _budget(max_evaluations: Any) -> int | None:
    if max_evaluations is None:
        return None
    if not (_number(max_evaluations) and float(max_evaluations).is_integer()
            and max_evaluations >= 1):
        raise SimulationSettingsError(
            f"max_evaluations must be an integer >= 1 (a budget of right-hand-side "
            f"evaluations), got {max_evaluations!r}")
    return int(max_evaluations)
