"""What a sweep runs: the varied parameters, the design (grid or Monte-Carlo), the run ids.

The variations (:mod:`flexarm.sweep.variation`) say which values each varied key takes.
A grid sweep runs the full product of its axes with every controller; a random sweep
draws ``samples`` points (every distribution independently, from its own stream of
``seed`` so that the draws do not depend on the order of the variations, and a larger
``samples`` extends the same draws) and runs each point with every controller (common
random numbers: the controllers see the same plants).

Every value is rounded to 12 significant digits before it is used, so that a run's id,
the SHA-256 of the canonical JSON of everything that defines it, is the same on every
machine and every re-run. A scalar replaces a per-joint list: ``joints.stiffness=300``
sets k = 300 N·m/rad on every joint.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from flexarm.controllers import CONTROLLERS
from flexarm.errors import FlexarmError, ScenarioError
from flexarm.joints import JOINT_MODELS
from flexarm.parameters import flat_parameters
from flexarm.scenario import Scenario, numeric_keys
from flexarm.sweep.variation import MAX_RUNS, Distribution, Grid, Variation
from flexarm.urdf.chain import link_parameters
from flexarm.urdf.safety import read_urdf

_BUILTIN_PREFIX = "builtin:"
_ID_VERSION = 1


def canonical_json(data: Any) -> str:
    """The canonical JSON of plain data: sorted keys, no spaces, finite numbers only."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)


def numeric_parameters(scenario: Scenario, controller: str) -> dict[str, str]:
    """Every numeric key of ``scenario`` run with ``controller``: dotted path -> unit.

    The scenario's numeric keys (:func:`flexarm.scenario.numeric_keys`: the parameters
    its joint model, reference model and controller declare, those its trajectory kind
    reads, the simulation's); and ``arm.links.LINK.mass`` and ``arm.links.LINK.length``
    of the links of the scenario's URDF that have them
    (:func:`flexarm.urdf.chain.link_parameters`).
    """
    arm = scenario.section("arm")
    doc = read_urdf(scenario.urdf())
    return numeric_keys(scenario, controller) | {
        f"arm.links.{key}": "kg" if key.endswith(".mass") else "m"
        for key in link_parameters(doc, arm.get("end_effector"))
    }


def _describe(scenario: Scenario) -> str:
    joints = scenario.section("joints").get("model", "linear")
    trajectory = scenario.section("trajectory").get("kind", "square")
    return f"scenario {scenario.name!r} ({joints} joints, {trajectory} trajectory)"


def check_path(path: str, scenario: Scenario, controllers: Sequence[str],
               option: str = "--vary") -> str:
    """Check that ``path`` is a numeric parameter for every controller; return its unit.

    ``option`` names the command-line option in messages (``--param`` for a tune).

    Raises:
        ScenarioError: naming the valid paths, or why this one does not apply.
    """
    per_controller = {c: numeric_parameters(scenario, c) for c in controllers}
    valid = [c for c in controllers if path in per_controller[c]]
    if len(valid) == len(controllers):
        return per_controller[controllers[0]][path]
    if valid:
        others = [c for c in controllers if c not in valid]
        raise ScenarioError(
            f"{option} {path}: a parameter of the {', '.join(valid)} controller, not of "
            f"{', '.join(others)}; {_hint(option)} {','.join(valid)}"
        )
    section, _, key = path.partition(".")
    if section == "joints":
        models = [m for m, cls in JOINT_MODELS if key in flat_parameters(cls)]
        if models:
            raise ScenarioError(
                f"{option} {path}: a parameter of the {' or '.join(models)} joint model, but "
                f"{_describe(scenario)} has {scenario.section('joints').get('model', 'linear')}"
                f" joints (use --scenario nonlinear, or a file with joints.model = "
                f"\"{models[0]}\"); valid paths: {', '.join(per_controller[controllers[0]])}"
            )
    if section == "controller":
        kinds = [k for k, cls in CONTROLLERS if key in flat_parameters(cls)]
        if kinds:
            raise ScenarioError(
                f"{option} {path}: a parameter of the {' or '.join(kinds)} controller, not of "
                f"{', '.join(controllers)}; {_hint(option)} {','.join(kinds)}"
            )
    common = [p for p in per_controller[controllers[0]] if not p.startswith("controller.")]
    own = "; ".join(
        f"{', '.join(p for p in per_controller[c] if p.startswith('controller.'))} ({c})"
        for c in controllers if any(p.startswith("controller.") for p in per_controller[c])
    )
    raise ScenarioError(
        f"{option} {path}: not a numeric parameter of {_describe(scenario)}; valid paths: "
        f"{', '.join(common)}" + (f"; controller gains: {own}" if own else "")
    )


def _hint(option: str) -> str:
    """How to select other controllers, for the command that reports the path."""
    return "tune it with --controller" if option == "--param" else "sweep it with --controllers"


def source_label(scenario: Scenario) -> str:
    """``builtin:NAME`` for a built-in scenario, else the absolute path of its file."""
    if scenario.source is None:
        return ""
    builtin = Path(str(resources.files("flexarm") / "scenarios")).resolve()
    source = scenario.source.resolve()
    if source.parent == builtin:
        return f"{_BUILTIN_PREFIX}{source.stem}"
    return str(source)


def source_path(label: str) -> Path | None:
    """The scenario file of a :func:`source_label`, in this Python's flexarm."""
    if not label:
        return None
    if label.startswith(_BUILTIN_PREFIX):
        name = label[len(_BUILTIN_PREFIX):]
        return Path(str(resources.files("flexarm") / "scenarios" / f"{name}.toml"))
    return Path(label)


def plain_data(data: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of scenario data as plain JSON types (dicts, lists, str, numbers)."""
    return json.loads(canonical_json(data))


def set_value(data: dict[str, Any], path: str, value: float) -> None:
    """Set the dotted ``path`` of plain scenario data in place (tables made as needed).

    ``arm.links.LINK.mass`` is two tables deeper than ``joints.stiffness``.
    """
    *tables, key = path.split(".")
    node = data
    for name in tables:
        node = node.setdefault(name, {})
    node[key] = value


@dataclass(frozen=True)
class Run:
    """One simulation of a sweep, as plain data (what a worker receives).

    Attributes:
        id: the run id, hex SHA-256 (first 32 digits) of the canonical JSON of ``source``,
            ``scenario``, ``controller`` and ``parameters``.
        seq: position in the design (grid order or sample index, then controller).
        controller: the controller kind.
        parameters: the varied values, as (dotted path, value) pairs in variation order.
        scenario: the run's whole scenario mapping (the base scenario with the
            controller and the values applied); it may be invalid (a value the
            scenario's validation rejects), which makes the run fail.
        source: :func:`source_label` of the base scenario (resolves relative paths).
        sample: the sample index in the random design, or None.
    """

    id: str
    seq: int
    controller: str
    parameters: tuple[tuple[str, float], ...]
    scenario: Mapping[str, Any] = field(repr=False)
    source: str
    sample: int | None = None

    @property
    def values(self) -> dict[str, float]:
        """The varied values by dotted path."""
        return dict(self.parameters)

    @classmethod
    def of(cls, source: str, scenario: dict[str, Any], controller: str, seq: int,
           parameters: tuple[tuple[str, float], ...] = (), tag: str = "",
           sample: int | None = None) -> Run:
        """The run of a scenario mapping, its id from :func:`run_id` (``tag`` after it)."""
        return cls(id=run_id(source, scenario, controller, dict(parameters)) + tag, seq=seq,
                   controller=controller, parameters=parameters, scenario=scenario,
                   source=source, sample=sample)

    @classmethod
    def as_given(cls, scenario: Scenario, seq: int, tag: str = "") -> Run:
        """The run of ``scenario`` as it is (no varied values), ``tag`` after its id."""
        data = plain_data(scenario.data)
        return cls.of(source_label(scenario), data, str(data["controller"]["kind"]), seq,
                      tag=tag)


def run_id(source: str, scenario: Mapping[str, Any], controller: str,
           parameters: Mapping[str, float]) -> str:
    """The stable id of a run (see :class:`Run`)."""
    text = canonical_json({"v": _ID_VERSION, "source": source, "scenario": scenario,
                           "controller": controller, "parameters": dict(parameters)})
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:32]


@dataclass(frozen=True)
class SweepSpec:
    """A whole sweep: base scenario, controllers, variations and design.

    Attributes:
        scenario: the base scenario.
        controllers: the controller kinds, each run at every point.
        variations: the varied parameters, distinct paths.
        samples: number of random points (random design), or None (grid design).
        seed: seed of the random design (recorded; ignored by a grid).
        duration: simulated time [s] of every run (sets ``simulation.duration``), or
            None (the scenario's).

    Raises:
        ScenarioError: unknown controller or path, repeated path, a distribution in a
            grid, a range in a random design, bad counts; a base scenario that does
            not build. These are pre-flight errors: nothing runs.
    """

    scenario: Scenario
    controllers: tuple[str, ...]
    variations: tuple[Variation, ...] = ()
    samples: int | None = None
    seed: int = 0
    duration: float | None = None

    def __post_init__(self) -> None:
        if not self.controllers:
            raise ScenarioError("--controllers: give at least one controller")
        for c in self.controllers:
            if c not in CONTROLLERS.names():
                raise ScenarioError(
                    f"--controllers: unknown controller {c!r}; choose from "
                    f"{', '.join(CONTROLLERS.names())}"
                )
        if len(set(self.controllers)) != len(self.controllers):
            raise ScenarioError(
                f"--controllers: repeated controller in {','.join(self.controllers)}"
            )
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ScenarioError(f"--duration must be > 0 s, got {self.duration}")
        if self.samples is not None and not 1 <= self.samples <= MAX_RUNS:
            raise ScenarioError(f"--samples must be in 1..{MAX_RUNS}, got {self.samples}")
        if self.size > MAX_RUNS:
            counts = " x ".join(
                [str(v.count) for v in self.variations if isinstance(v, Grid) and v.count > 1]
                if self.samples is None else [str(self.samples)]
            )
            raise ScenarioError(
                f"the sweep has {self.size} runs ({counts} points x {len(self.controllers)} "
                f"controller{'s' if len(self.controllers) > 1 else ''}); a sweep holds at "
                f"most {MAX_RUNS} (split it into several)"
            )
        paths = [v.path for v in self.variations]
        for path in paths:
            if paths.count(path) > 1:
                raise ScenarioError(f"--vary {path}: given more than once")
            check_path(path, self.scenario, self.controllers)
        for v in self.variations:
            if self.samples is None and isinstance(v, Distribution):
                raise ScenarioError(
                    f"--vary {v.text()}: a distribution needs the random design (--samples N)"
                )
            if self.samples is not None and isinstance(v, Grid) and v.count > 1:
                raise ScenarioError(
                    f"--vary {v.text()}: a range is a grid axis; with --samples give a "
                    f"distribution such as {v.path}=uniform:{v.start:g}:{v.stop:g}"
                )
        if self.samples is not None and not any(
            isinstance(v, Distribution) for v in self.variations
        ):
            raise ScenarioError(
                "--samples needs at least one distribution, e.g. "
                "--vary joints.stiffness=uniform:100:1000"
            )
        for c in self.controllers:
            base = self._base(c)
            try:
                base.build_plant()
                base.build_trajectory()
                base.build_reference()
                base.build_controller()
            except FlexarmError as exc:
                raise ScenarioError(f"the base scenario does not build with {c}: {exc}") from exc

    @property
    def design(self) -> str:
        """``"grid"`` or ``"random"``."""
        return "grid" if self.samples is None else "random"

    @property
    def size(self) -> int:
        """Number of runs: product of the axis counts (or samples) × controllers."""
        if self.samples is not None:
            points = self.samples
        else:
            points = math.prod(v.count for v in self.variations if isinstance(v, Grid))
        return points * len(self.controllers)

    def _base(self, controller: str) -> Scenario:
        scenario = self.scenario.with_controller(controller)
        if self.duration is not None:
            scenario = scenario.with_values("simulation", duration=float(self.duration))
        return scenario

    def points(self) -> list[tuple[tuple[str, float], ...]]:
        """The design's points, each as (path, value) pairs in variation order."""
        paths = [v.path for v in self.variations]
        if self.samples is None:
            axes = [v.values for v in self.variations if isinstance(v, Grid)]
            return [tuple(zip(paths, combo, strict=True)) for combo in itertools.product(*axes)]
        columns = [
            v.sample(self.seed, self.samples) if isinstance(v, Distribution)
            else (v.values[0],) * self.samples
            for v in self.variations
        ]
        if not columns:
            return [()] * self.samples
        return [tuple(zip(paths, row, strict=True)) for row in zip(*columns, strict=True)]

    def runs(self) -> list[Run]:
        """Every run of the sweep, in design order (points, then controllers)."""
        source = source_label(self.scenario)
        bases = {c: plain_data(self._base(c).data) for c in self.controllers}
        runs: list[Run] = []
        for index, point in enumerate(self.points()):
            for c in self.controllers:
                data = copy.deepcopy(bases[c])
                for path, value in point:
                    set_value(data, path, value)
                runs.append(Run.of(source, data, c, len(runs), point,
                                   sample=index if self.samples is not None else None))
        if len({r.id for r in runs}) < len(runs):
            raise ScenarioError("the design has repeated points; make the values distinct")
        return runs

    def definition(self) -> dict[str, Any]:
        """The sweep as plain data: what the results store records and compares."""
        return {
            "scenario": self.scenario.name,
            "source": source_label(self.scenario),
            "base": plain_data(self.scenario.data),
            "controllers": list(self.controllers),
            "variations": [_variation_data(v) for v in self.variations],
            "design": self.design,
            "samples": self.samples,
            "seed": self.seed if self.samples is not None else None,
            "duration": self.duration,
            "units": {v.path: check_path(v.path, self.scenario, self.controllers)
                      for v in self.variations},
        }


def _variation_data(v: Variation) -> dict[str, Any]:
    if isinstance(v, Grid):
        return {"path": v.path, "grid": [v.start, v.stop, v.count], "text": v.text()}
    return {"path": v.path, "distribution": [v.kind, v.a, v.b], "text": v.text()}
