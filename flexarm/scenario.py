"""Scenarios: a whole experiment (arm, joints, trajectory, reference, controller, solver) in TOML.

The note's plants ship as built-in scenarios (``flexarm/scenarios/*.toml``); a user's file
uses the same schema (docs/scenarios.md). Paths inside a file are relative to the file.
Every key is checked: unknown keys, wrong types, non-finite or out-of-range numbers are
:class:`~flexarm.errors.ScenarioError` naming the file and the dotted key.

Schema (every section and key optional; defaults are the note's nominal experiment)::

    [arm]        urdf = "file.urdf", end_effector = "frame", gravity = false | true | [gx, gy, gz],
                 links.LINK = { mass = kg, length = m } (changes to the URDF's links),
                 package_dirs = ["folder", ...], allow_outside = false, locked_joints = ["j", ...]
    [joints]     model = "linear" | "nonlinear", stiffness = 500.0, motor_inertia = 1.0, ...
    [trajectory] kind = "square", side = 12.6, center = [0, 0], duration = 60.0
                 (a spatial arm: center = [x, y, z] and plane_u = [..], plane_v = [..] or
                 normal = [..]; default the horizontal plane)
                 (kind = "circle": radius, center, duration, start_angle)
    [reference]  form = "standard" | "printed" | "tracking", omega_n = 10.0, zeta = 0.9
    [controller] kind = a registered controller (fuzzy, composite, msac, pd, spong,
                 passive, plugins) and its keys; [controller.KIND] tables: the gains of
                 other kinds, used when selected
    [simulation] duration, rtol, atol, method, sample_rate, min_step, max_evaluations, elbow,
                 singularity_margin, engine, runaway_torque
    [noise]      seed, bandwidth, position_rms, velocity_rms (measurement noise)
    [disturbance] force, force_time, force_duration, torque_rms, torque_bandwidth, seed
    [actuators]  saturate, limit, knee (motor torque limits)
    [control]    rate, delay (a sampled-data controller: zero-order hold, delay)
    [sensors]    link_counts, motor_counts, velocity = "ideal" | "filtered", velocity_cutoff

([noise], [disturbance], [actuators]: :mod:`flexarm.disturbances`; [control], [sensors]:
:mod:`flexarm.sampling`; absent, the run is the note's: a continuous law on exact
measurements, no disturbance, no limits)
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flexarm.arm import Arm
from flexarm.controllers import CONTROLLERS, Controller
from flexarm.errors import FlexarmError, ScenarioError, TrajectoryError, UrdfError
from flexarm.ik import solve_ik
from flexarm.load import load_arm, urdf_path
from flexarm.parameters import (
    flat_parameters,
    parameters,
)
from flexarm.plant import FlexibleJointArm
from flexarm.reference import ReferenceModel
from flexarm.schema import (
    COMPONENT_SECTIONS,
    SECTIONS,
    SELECTORS,
    TRAJECTORY_KEYS,
    component_class,
    controller_tables,
    tuples,
    validate,
)
from flexarm.settings import SimulationSettings
from flexarm.trajectory import Circle, Plane, Trajectory, square

if TYPE_CHECKING:
    from flexarm.metrics import Metrics
    from flexarm.result import SimulationResult
    from flexarm.simulate import Run

@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes:
        data: the scenario as nested mappings (sections of the schema), validated.
        source: the file it came from (relative paths resolve against its folder), or None.
    """

    data: Mapping[str, Any] = field(default_factory=dict)
    source: Path | None = None

    def __post_init__(self) -> None:
        validate(self.data, self._where)

    @property
    def name(self) -> str:
        """The scenario's name (its ``name`` key, else the file stem)."""
        default = self.source.stem if self.source is not None else "custom"
        return str(self.data.get("name", default))

    @property
    def _where(self) -> str:
        return str(self.source) if self.source is not None else "scenario"

    def section(self, name: str) -> Mapping[str, Any]:
        """One section of the scenario (empty if absent)."""
        return self.data.get(name, {})

    def with_controller(self, kind: str) -> Scenario:
        """The same scenario with another controller kind, run with that kind's own gains.

        The ``[controller]`` section is brought to one form: ``kind``, the gains of that
        kind as plain keys (from its ``[controller.KIND]`` table and, when it was already
        the selected kind, the section's own keys), and every other kind's table. The
        previously selected kind's plain keys move into its table, so that nothing is
        lost and switching back restores them (:func:`controller_tables`).
        """
        if kind not in CONTROLLERS.names():
            raise ScenarioError(
                f"controller must be one of {', '.join(CONTROLLERS.names())}, got {kind!r}")
        data = dict(self.data)
        tables = controller_tables(self.section("controller"))
        data["controller"] = {"kind": kind, **tables.pop(kind, {}), **tables}
        return Scenario(data, self.source)

    def with_values(self, section: str, **values: Any) -> Scenario:
        """The same scenario with some keys of one section replaced (None: unchanged)."""
        data = dict(self.data)
        updated = dict(self.section(section))
        updated.update({k: v for k, v in values.items() if v is not None})
        data[section] = updated
        return Scenario(data, self.source)

    def resolve(self, relative: str) -> Path:
        """A path from the file, relative to the file's folder."""
        path = Path(relative)
        if not path.is_absolute() and self.source is not None:
            path = self.source.parent / path
        return path

    def urdf(self) -> Path:
        """The URDF file of ``[arm]`` (:func:`flexarm.load.urdf_path`).

        A path relative to the scenario file, ``flexarm:NAME`` for a shipped URDF, or the
        note's arm when ``urdf`` is absent.

        Raises:
            ScenarioError: ``flexarm:NAME`` names no shipped URDF.
        """
        spec = self.section("arm").get("urdf")
        try:
            return urdf_path(spec, self.source.parent if self.source is not None else None)
        except UrdfError as exc:
            raise ScenarioError(f"{self._where}: arm.urdf: {exc}") from exc

    def build_plant(self, arm: Arm | None = None) -> FlexibleJointArm:
        """The arm of ``[arm]`` with the joints of ``[joints]``.

        Args:
            arm: the arm, already built from an equal ``[arm]`` section and source (the
                runs of a sweep's batch share one, :func:`flexarm.sweep.worker.execute_runs`);
                default: built here.
        """
        if arm is not None:
            try:
                return FlexibleJointArm(arm, self._component("joints"))
            except FlexarmError as exc:
                raise ScenarioError(f"{self._where}: [joints]: {exc}") from exc
        arm_spec = self.section("arm")
        arm = load_arm(
            self.urdf(),
            arm_spec.get("end_effector"),
            gravity=arm_spec.get("gravity", False),
            package_dirs=[self.resolve(d) for d in arm_spec.get("package_dirs", [])],
            allow_outside=arm_spec.get("allow_outside", False),
            locked_joints=arm_spec.get("locked_joints"),
            link_changes={
                f"{link}.{name}": value
                for link, fields in arm_spec.get("links", {}).items()
                for name, value in fields.items()
            },
        )
        try:
            return FlexibleJointArm(arm, self._component("joints"))
        except FlexarmError as exc:
            raise ScenarioError(f"{self._where}: [joints]: {exc}") from exc

    def build_trajectory(self) -> Trajectory:
        """The trajectory of ``[trajectory]`` (default: the note's square)."""
        spec = self.section("trajectory")
        kind = spec.get("kind", "square")
        center = tuple(spec.get("center", (0.0, 0.0)))
        duration = spec.get("duration", 60.0)
        plane = self._plane(spec, len(center))
        try:
            if kind == "circle":
                if "radius" not in spec:
                    raise ScenarioError(
                        f"{self._where}: trajectory.radius is required for a circle"
                    )
                return Circle(spec["radius"], center, duration, spec.get("start_angle", 0.0),
                              plane)
            return square(spec.get("side", 12.6), center, duration, plane)
        except TrajectoryError as exc:
            raise ScenarioError(f"{self._where}: [trajectory]: {exc}") from exc

    def _plane(self, spec: Mapping[str, Any], size: int) -> Plane | None:
        """The plane of a 3-D path: plane_u and plane_v, or normal, or the horizontal one."""
        given = [k for k in ("plane_u", "plane_v", "normal") if k in spec]
        if size == 2:
            if given:
                raise ScenarioError(
                    f"{self._where}: trajectory.{given[0]} needs a 3-D center [x, y, z]"
                )
            return None
        try:
            if "normal" in spec:
                if "plane_u" in spec or "plane_v" in spec:
                    raise ScenarioError(
                        f"{self._where}: give trajectory.normal or plane_u and plane_v, not both"
                    )
                return Plane.from_normal(tuple(spec["normal"]))
            if ("plane_u" in spec) != ("plane_v" in spec):
                raise ScenarioError(f"{self._where}: trajectory.plane_u and plane_v go together")
            if "plane_u" in spec:
                return Plane(tuple(spec["plane_u"]), tuple(spec["plane_v"]))
            return Plane()
        except TrajectoryError as exc:
            raise ScenarioError(f"{self._where}: [trajectory]: {exc}") from exc

    def build_reference(self) -> ReferenceModel:
        """The reference model of ``[reference]``."""
        return self._component("reference")

    def build_controller(self) -> Controller:
        """The controller of ``[controller]``, with the note's gains where none are given."""
        try:
            controller: Controller = self._component("controller")
        except FlexarmError as exc:
            raise ScenarioError(f"{self._where}: [controller]: {exc}") from exc
        return controller

    def _component(self, section: str) -> Any:
        """The component of a section, built from its keys (files read, tables as groups).

        For ``[controller]``: the selected kind's keys, plain and from its
        ``[controller.KIND]`` table; the other kinds' tables are not used.
        """
        values = dict(self.section(section))
        if section == "controller":
            kind = values.get("kind", "fuzzy")
            values = {"kind": kind, **controller_tables(values).get(kind, {})}
        cls = component_class(section, values)
        if section in SELECTORS:
            values.pop(SELECTORS[section][0], None)
        declared = parameters(cls)
        kwargs: dict[str, Any] = {}
        for key, value in values.items():
            p = declared[key]
            if p.kind == "group" and p.group is not None:
                kwargs[key] = p.group(**tuples(value))
            elif p.kind == "file" and p.loader is not None:
                kwargs[key] = p.loader(self.resolve(value))
            else:
                kwargs[key] = tuple(value) if isinstance(value, list) else value
        return cls(**kwargs)

    def run(
        self, controller: Controller | None = None,
        progress: Callable[[str, float, float], None] | None = None,
    ) -> tuple[SimulationResult, Metrics]:
        """Simulate the scenario (optionally with another controller) and evaluate it.

        ``progress`` is passed to :func:`flexarm.simulate.simulate`.
        """
        from flexarm.metrics import evaluate
        from flexarm.simulate import simulate_run

        run = self.to_run(controller=controller)
        result = simulate_run(run, progress=progress)
        assert run.trajectory is not None
        return result, evaluate(result, run.trajectory)

    def to_run(self, plant: FlexibleJointArm | None = None,
               trajectory: Trajectory | None = None,
               controller: Controller | None = None) -> Run:
        """The scenario as one :class:`~flexarm.simulate.Run` (every section built).

        ``plant``, ``trajectory`` and ``controller``: already built ones to use instead
        (a sweep's batch shares its arms and paths).
        """
        from flexarm.simulate import Run

        plant = plant if plant is not None else self.build_plant()
        trajectory = trajectory if trajectory is not None else self.build_trajectory()
        return Run(plant, controller if controller is not None else self.build_controller(),
                   trajectory, self.simulation_settings(), reference=self.build_reference(),
                   q0=self.start(plant, trajectory), **self.perturbations(), **self.sampling())

    def start(self, plant: FlexibleJointArm, trajectory: Trajectory) -> np.ndarray | None:
        """The start configuration of ``arm.start``: the path's first point solved from it.

        ``arm.start`` is the seed of the inverse kinematics (an arm with six or seven
        joints reaches the first point in many ways, and the default seed may pick a
        poor one); None without it (the default seed; docs/scenarios.md).

        Raises:
            ScenarioError: a seed of the wrong length, or no solution from it.
        """
        seed = self.section("arm").get("start")
        if seed is None:
            return None
        if len(seed) != plant.arm.nq:
            raise ScenarioError(f"{self._where}: arm.start has {len(seed)} angles, the arm "
                                f"has {plant.arm.nq} joints")
        try:
            return solve_ik(plant.arm, trajectory(0.0)[0], np.asarray(seed, dtype=float))
        except FlexarmError as exc:
            raise ScenarioError(f"{self._where}: arm.start: {exc}") from exc

    def perturbations(self) -> dict[str, Any]:
        """``noise``, ``disturbance`` and ``actuators`` for :func:`flexarm.simulate.simulate`.

        Each from its section, or None where the section is absent (the note's run).
        """
        return self._optional("noise", "disturbance", "actuators")

    def _optional(self, *sections: str) -> dict[str, Any]:
        """The components of optional sections, None for those absent."""
        out: dict[str, Any] = {}
        for name in sections:
            try:
                out[name] = self._component(name) if name in self.data else None
            except FlexarmError as exc:
                raise ScenarioError(f"{self._where}: [{name}]: {exc}") from exc
        return out

    def sampling(self) -> dict[str, Any]:
        """``control`` and ``sensors`` for :func:`flexarm.simulate.simulate`.

        Each from its section, or None where absent (the note's continuous law).

        Raises:
            ScenarioError: a bad key, or a velocity cutoff at or above the Nyquist rate.
        """
        out = self._optional("control", "sensors")
        if out["sensors"] is not None:
            if out["control"] is None:
                raise ScenarioError(f"{self._where}: [sensors] needs [control]: the sensors "
                                    f"are read at the control rate (control.rate)")
            try:
                out["sensors"].check_rate(out["control"])
            except FlexarmError as exc:
                raise ScenarioError(f"{self._where}: {exc}") from exc
            given = self.section("sensors")
            if "velocity_cutoff" in given and given.get("velocity") != "filtered":
                raise ScenarioError(f"{self._where}: sensors.velocity_cutoff is the filtered "
                                    f'velocity\'s: give velocity = "filtered" with it')
        return out

    def simulation_settings(self) -> SimulationSettings:
        """The settings of ``[simulation]`` (absent keys: the defaults, written once there).

        Raises:
            SimulationSettingsError: a value the schema lets through but the settings
                refuse (rtol below 100 x machine epsilon), as :func:`flexarm.simulate`
                does for it.
        """
        return SimulationSettings.from_mapping(dict(self.section("simulation")))


def builtin_names() -> tuple[str, ...]:
    """Names of the built-in scenarios (the note's plants)."""
    folder = Path(str(resources.files("flexarm") / "scenarios"))
    return tuple(sorted(p.stem for p in folder.glob("*.toml")))


#: A scenario is a few dozen lines; the cap keeps a wrong path (a log, a data file) from
#: being read into memory whole.
MAX_SCENARIO_BYTES = 1 << 20


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name (``"nominal"``, ``"soft"``) or a TOML file by path.

    Raises:
        ScenarioError: unknown name, unreadable file, invalid TOML or invalid content.
    """
    text_name = str(name_or_path)
    if text_name in builtin_names():
        path = Path(str(resources.files("flexarm") / "scenarios" / f"{text_name}.toml"))
    else:
        path = Path(name_or_path)
        if path.is_dir():
            raise ScenarioError(f"{text_name!r} is a folder; give a scenario file (.toml)")
        if not path.is_file():
            raise ScenarioError(
                f"no scenario file {text_name!r} and no built-in scenario of that name "
                f"(built-in: {', '.join(builtin_names())})"
            )
        if path.stat().st_size > MAX_SCENARIO_BYTES:
            raise ScenarioError(
                f"{path}: {path.stat().st_size} bytes; scenario files are limited to "
                f"{MAX_SCENARIO_BYTES} bytes"
            )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML: {exc}") from exc
    except RecursionError:  # tomllib recurses once per nested array or inline table
        raise ScenarioError(f"{path}: invalid TOML: it nests too deeply") from None
    return Scenario(data, path)


def numeric_keys(scenario: Scenario, controller: str | None = None) -> dict[str, str]:
    """Every numeric key of a scenario (run with ``controller``): dotted path -> unit.

    The scenario's own numeric keys (the trajectory's only those its kind reads), and
    the numeric parameters the joint model, the reference model and the controller
    declare (groups as dotted paths: ``controller.output_gains.position``). These are
    the paths sweeps and tuning vary.
    """
    trajectory = scenario.section("trajectory").get("kind", "square")
    keys: dict[str, str] = {}
    for section, table in SECTIONS.items():
        if not section:
            continue
        if section in COMPONENT_SECTIONS:
            values = dict(scenario.section(section))
            if section == "controller" and controller is not None:
                values = {"kind": controller}
            cls = component_class(section, values, scenario._where)
            keys.update({f"{section}.{path}": p.unit for path, p in flat_parameters(cls).items()
                         if p.tunable})
            continue
        for key, (kind, _, unit) in table.items():
            if kind not in ("number", "count"):
                continue
            if section == "trajectory" and key not in TRAJECTORY_KEYS.get(trajectory, (key,)):
                continue
            keys[f"{section}.{key}"] = unit
    return keys
