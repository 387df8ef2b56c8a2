"""What a tune is: scenarios, parameter ranges, the objective and how it is aggregated.

A parameter range names a numeric scenario key by its dotted path, as a sweep does
(:func:`flexarm.sweep.spec.check_path`), with the interval the tuner searches::

    PATH=LOW:HIGH          uniform on [LOW, HIGH]
    PATH=LOW:HIGH:log      log-uniform on [LOW, HIGH] (0 < LOW)

The objective is one scalar metric of ``metrics.json`` (:class:`flexarm.metrics.Metrics`,
default ``rms_path_error_m``), or for inverse calibration
``target:METRIC=VALUE[,METRIC=VALUE...]``: the root mean square of the relative errors
(m_i − v_i) / |v_i| of the named metrics, to be minimised (0: every metric at its value).

A trial is one parameter set, run on every scenario; its value is the worst (largest,
the default) or the mean objective over them. A trial is infeasible, with the reason
recorded, when a run fails (diverges, leaves the workspace, ...), when a run's peak
torque exceeds the torque limit, or when the objective is undefined for a run (an
overshoot of a run that reaches no corner).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from flexarm.errors import ScenarioError
from flexarm.metrics import Metrics
from flexarm.scenario import Scenario
from flexarm.sweep.spec import Run, check_path, plain_data, set_value, source_label
from flexarm.sweep.variation import parse_number, rounded, split_option

Aggregate = Literal["worst", "mean"]
AGGREGATES: tuple[Aggregate, ...] = ("worst", "mean")
DEFAULT_OBJECTIVE = "rms_path_error_m"
TARGET_PREFIX = "target:"
#: Definition version stored with a study (a change of meaning bumps it).
DEFINITION_VERSION = 1


def scalar_metrics() -> tuple[str, ...]:
    """The scalar metrics of a run (the keys of ``metrics.json`` an objective may name).

    The scalar fields of :class:`~flexarm.metrics.Metrics` and the gain extremes a
    controller that logs gains adds (``Kp_min``, ``Kp_max``, ``Kd_min``, ``Kd_max``).
    """
    scalar = [f.name for f in dataclasses.fields(Metrics)
              if f.type in ("float", "int", "float | None")]
    return tuple(scalar) + ("Kp_min", "Kp_max", "Kd_min", "Kd_max")


@dataclass(frozen=True)
class ParamRange:
    """One tuned parameter: a dotted scenario path and its search interval.

    Attributes:
        path: the dotted scenario key (``controller.output_gains.position``).
        low: lower end, in the key's unit.
        high: upper end, > low.
        log: search log-uniformly (then low > 0).
    """

    path: str
    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        where = f"--param {self.text()}"
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise ScenarioError(f"{where}: LOW and HIGH must be finite")
        if not self.low < self.high:
            raise ScenarioError(f"{where}: LOW must be < HIGH, got {self.low:g} and "
                                f"{self.high:g}")
        if self.log and not self.low > 0:
            raise ScenarioError(f"{where}: a log range needs LOW > 0, got {self.low:g}")

    def text(self) -> str:
        """The ``--param`` form of the range."""
        return f"{self.path}={self.low:g}:{self.high:g}" + (":log" if self.log else "")

    def clip(self, value: float) -> float:
        """``value`` moved into [low, high]."""
        return min(max(float(value), self.low), self.high)


def parse_param(text: str) -> ParamRange:
    """A range from its ``--param`` text, ``PATH=LOW:HIGH[:log]``.

    Raises:
        ScenarioError: another form, a bad number, LOW >= HIGH, a log range with LOW <= 0.
    """
    form = "expected PATH=LOW:HIGH or PATH=LOW:HIGH:log"
    path, parts, where = split_option("--param", text, form)
    if len(parts) == 3 and parts[2] != "log":
        raise ScenarioError(f"{where}: the third field must be 'log', got {parts[2]!r}; {form}")
    if len(parts) not in (2, 3):
        raise ScenarioError(f"{where}: {form}")
    return ParamRange(path, parse_number(parts[0], where), parse_number(parts[1], where),
                      log=len(parts) == 3)


@dataclass(frozen=True)
class Objective:
    """What a run is judged by: one metric, or the distance of several to target values.

    Attributes:
        metric: the metric to minimise (None for a target objective).
        targets: (metric, value) pairs of a target objective.
    """

    metric: str | None = DEFAULT_OBJECTIVE
    targets: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        names = scalar_metrics()
        for name in ([self.metric] if self.metric else []) + [m for m, _ in self.targets]:
            if name not in names:
                raise ScenarioError(f"--objective {self.text()}: unknown metric {name!r}; "
                                    f"choose from {', '.join(names)}")
        if (self.metric is None) == (not self.targets):
            raise ScenarioError("--objective: give one metric or target:METRIC=VALUE,...")
        for name, value in self.targets:
            if value == 0:
                raise ScenarioError(f"--objective {self.text()}: the target of {name} must "
                                    "not be 0 (the distance is relative to it)")
        if len({m for m, _ in self.targets}) < len(self.targets):
            raise ScenarioError(f"--objective {self.text()}: a metric is named twice")

    def text(self) -> str:
        """The ``--objective`` form."""
        if self.metric is not None:
            return self.metric
        return TARGET_PREFIX + ",".join(f"{m}={v:g}" for m, v in self.targets)

    @property
    def metrics(self) -> tuple[str, ...]:
        """The metrics the objective reads."""
        return (self.metric,) if self.metric is not None else tuple(m for m, _ in self.targets)

    def value(self, metrics: Mapping[str, Any]) -> float | str:
        """The objective of one run's metrics, or the reason it is undefined (a str)."""
        values = {}
        for name in self.metrics:
            v = metrics.get(name)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                why = "no corner reached" if name.startswith("overshoot") else \
                    "the controller does not log it" if name[:2] in ("Kp", "Kd") else "absent"
                return f"{name} is undefined ({why})"
            values[name] = float(v)
        if self.metric is not None:
            return values[self.metric]
        squares = [((values[m] - v) / abs(v)) ** 2 for m, v in self.targets]
        return math.sqrt(sum(squares) / len(squares))


def parse_objective(text: str | None) -> Objective:
    """An objective from its ``--objective`` text (module docstring).

    Raises:
        ScenarioError: an unknown metric, a malformed target list, a zero target.
    """
    if text is None:
        return Objective()
    text = text.strip()
    if not text.startswith(TARGET_PREFIX):
        return Objective(text)
    pairs = []
    body = text[len(TARGET_PREFIX):]
    for item in body.split(","):
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ScenarioError(f"--objective {text!r}: expected target:METRIC=VALUE"
                                "[,METRIC=VALUE...]")
        pairs.append((name.strip(), parse_number(value.strip(), f"--objective {text}")))
    return Objective(None, tuple(pairs))


@dataclass(frozen=True)
class TuneSpec:
    """A whole tune.

    Attributes:
        scenarios: the plants (each run with every trial's parameters), distinct names.
        params: the tuned parameters, distinct paths, each a numeric key of every
            scenario.
        objective: what a run is judged by.
        aggregate: ``"worst"`` (largest objective over the scenarios) or ``"mean"``.
        torque_limit: a run whose peak |τ| exceeds it [N·m] makes the trial infeasible
            (None: no limit).
        min_coverage: a run whose ``path_coverage`` is below it makes the trial
            infeasible (None: no floor). An overshoot objective rewards an arm that stops
            short of a corner, and a path error one that stalls near the path: the floor
            keeps such trials out of the best (docs/tuning.md).
        duration: simulated time of every run [s] (sets ``simulation.duration``), or
            None (each scenario's own).
        controller: the controller kind every scenario runs (None: each scenario's).
        seed: seed of the sampler.
        sampler: ``"tpe"`` (Optuna's multivariate TPE, the default) or ``"random"``.

    Raises:
        ScenarioError: any bad part; nothing runs.
    """

    scenarios: tuple[Scenario, ...]
    params: tuple[ParamRange, ...]
    objective: Objective = field(default_factory=Objective)
    aggregate: Aggregate = "worst"
    torque_limit: float | None = None
    min_coverage: float | None = None
    duration: float | None = None
    controller: str | None = None
    seed: int = 0
    sampler: str = "tpe"
    _bases: tuple[Scenario, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.scenarios:
            raise ScenarioError("--scenario: give at least one scenario")
        if not self.params:
            raise ScenarioError("--param: give at least one parameter to tune")
        if self.aggregate not in AGGREGATES:
            raise ScenarioError(f"--aggregate must be one of {', '.join(AGGREGATES)}, "
                                f"got {self.aggregate!r}")
        if self.sampler not in ("tpe", "random"):
            raise ScenarioError(f"--sampler must be tpe or random, got {self.sampler!r}")
        if self.torque_limit is not None and not (math.isfinite(self.torque_limit)
                                                  and self.torque_limit > 0):
            raise ScenarioError(f"--torque-limit must be > 0 N·m, got {self.torque_limit}")
        if self.min_coverage is not None and not 0 < self.min_coverage <= 1:
            raise ScenarioError(f"--min-coverage must be in (0, 1], got {self.min_coverage}")
        if self.duration is not None and not (math.isfinite(self.duration)
                                              and self.duration > 0):
            raise ScenarioError(f"--duration must be > 0 s, got {self.duration}")
        names = [s.name for s in self.scenarios]
        for name in names:
            if names.count(name) > 1:
                raise ScenarioError(f"--scenario: two scenarios are named {name!r}; give them "
                                    "distinct name keys (best/NAME.toml is one file each)")
        paths = [p.path for p in self.params]
        for path in paths:
            if paths.count(path) > 1:
                raise ScenarioError(f"--param {path}: given more than once")
        bases = []
        for scenario in self.scenarios:
            base = scenario
            if self.controller is not None:
                base = base.with_controller(self.controller)
            else:  # the one form of [controller] (its kind's gains as plain keys)
                base = base.with_controller(str(base.section("controller").get("kind",
                                                                               "fuzzy")))
            if self.duration is not None:
                base = base.with_values("simulation", duration=float(self.duration))
            kind = str(base.section("controller")["kind"])
            for p in self.params:
                check_path(p.path, base, (kind,), option="--param")
            bases.append(base)
        object.__setattr__(self, "_bases", tuple(bases))

    @property
    def bases(self) -> tuple[Scenario, ...]:
        """The scenarios as run: controller and duration applied."""
        return self._bases

    def runs(self, values: Mapping[str, float], tag: str = "") -> list[Run]:
        """One run per scenario with the parameters set to ``values`` (rounded)."""
        runs = []
        point = tuple((p.path, rounded(values[p.path])) for p in self.params)
        for index, base in enumerate(self.bases):
            data = plain_data(base.data)
            for path, value in point:
                set_value(data, path, value)
            runs.append(Run.of(source_label(base), data, str(data["controller"]["kind"]),
                               index, point, tag))
        return runs

    def baseline_runs(self) -> list[Run]:
        """One run per scenario as given: its own values of the tuned paths (before tuning)."""
        return [Run.as_given(base, index, "-baseline") for index, base in enumerate(self.bases)]

    def scenario_with(self, index: int, values: Mapping[str, float]) -> Scenario:
        """Scenario ``index`` as run, with the parameters set to ``values`` (rounded)."""
        data = copy.deepcopy(plain_data(self.bases[index].data))
        for p in self.params:
            set_value(data, p.path, rounded(values[p.path]))
        return Scenario(data, self.bases[index].source)

    def definition(self) -> dict[str, Any]:
        """The tune as plain data: what the study records and compares on a resume."""
        return {
            "version": DEFINITION_VERSION,
            "scenarios": [{"name": s.name, "source": source_label(s), "content": plain_data(s.data)}
                          for s in self.bases],
            "params": [{"path": p.path, "low": p.low, "high": p.high, "log": p.log}
                       for p in self.params],
            "objective": self.objective.text(),
            "aggregate": self.aggregate,
            "torque_limit": self.torque_limit,
            # only when set: a study made before the floor existed keeps its definition
            **({} if self.min_coverage is None else {"min_coverage": self.min_coverage}),
            "duration": self.duration,
            "controller": self.controller,
            "seed": self.seed,
            "sampler": self.sampler,
        }


def make_spec(scenarios: Sequence[Any], params: Any, **options: Any) -> TuneSpec:
    """A :class:`TuneSpec` from friendlier inputs (the library's :func:`flexarm.tune`).

    Args:
        scenarios: :class:`~flexarm.scenario.Scenario` objects, built-in names or paths.
        params: ``{"PATH": (LOW, HIGH)}`` or ``(LOW, HIGH, "log")`` values,
            :class:`ParamRange` objects, or ``"PATH=LOW:HIGH[:log]"`` strings.
        options: the other fields; ``objective`` may be its text.
    """
    from flexarm.scenario import load_scenario

    loaded = tuple(s if isinstance(s, Scenario) else load_scenario(s) for s in scenarios)
    ranges: list[ParamRange] = []
    items = params.items() if isinstance(params, Mapping) else [(None, p) for p in params]
    for path, spec in items:
        if isinstance(spec, ParamRange):
            ranges.append(spec)
        elif isinstance(spec, str):
            ranges.append(parse_param(spec if path is None else f"{path}={spec}"))
        else:
            if path is None or not isinstance(spec, Sequence) or len(spec) not in (2, 3):
                raise ScenarioError(f"params: expected PATH: (LOW, HIGH[, 'log']), got "
                                    f"{path!r}: {spec!r}")
            if len(spec) == 3 and spec[2] != "log":
                raise ScenarioError(f"params: {path}: the third entry must be 'log', got "
                                    f"{spec[2]!r}")
            ranges.append(ParamRange(str(path), float(spec[0]), float(spec[1]),
                                     log=len(spec) == 3))
    objective = options.pop("objective", None)
    if not isinstance(objective, Objective):
        objective = parse_objective(objective)
    return TuneSpec(loaded, tuple(ranges), objective, **options)
