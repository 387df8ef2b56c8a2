"""The scenario schema: every section's keys, their kinds and ranges, and the checks.

:class:`~flexarm.scenario.Scenario` validates its data here when made; the component
sections ([joints], [controller], [reference], [noise], [disturbance], [actuators],
[control], [sensors]) take
the parameters their classes declare (:mod:`flexarm.parameters`), looked up in the
registries by ``joints.model`` and ``controller.kind``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, cast

from flexarm.controllers import CONTROLLERS
from flexarm.disturbances import Actuators, Disturbance, SensorNoise
from flexarm.errors import ScenarioError
from flexarm.ik import ELBOWS
from flexarm.joints import JOINT_MODELS
from flexarm.parameters import Bound, Kind, Parameter, check_value, parameters
from flexarm.reference import ReferenceModel
from flexarm.sampling import Control, Sensors
from flexarm.settings import ENGINES, METHODS
from flexarm.urdf.edit import EDITABLE_FIELDS

TRAJECTORIES = ("square", "circle")

# The keys of the sections the scenario itself owns: key -> (kind, range, unit). Kinds:
# "str"; "bool"; "number"; "count" (a whole number >= 1); "point" ([x, y] or [x, y, z]);
# "vector" ([x, y, z]); "gravity" (true, false or a vector); "strs" (a list of strings);
# "angles" (a list of numbers, one per joint, checked against the arm when built);
# "links". Ranges: "" (any), "positive", "nonnegative". The component sections ([joints],
# [controller], [reference]) take the parameters their classes declare
# (flexarm.parameters), looked up in the registries by joints.model and controller.kind.
SECTIONS: dict[str, dict[str, tuple[str, str, str]]] = {
    "": {"name": ("str", "", ""), "description": ("str", "", "")},
    "arm": {
        "urdf": ("str", "", ""),
        "end_effector": ("str", "", ""),
        "gravity": ("gravity", "", "m/s²"),
        "package_dirs": ("strs", "", ""),
        "allow_outside": ("bool", "", ""),
        "locked_joints": ("strs", "", ""),
        "links": ("links", "", ""),  # {LINK: {mass, length}}: flexarm.urdf.edit.edit_document
        "start": ("angles", "", "rad"),  # the IK seed of the path's first point
    },
    "joints": {},
    "trajectory": {
        "kind": ("str", "", ""),
        "side": ("number", "positive", "m"),
        "radius": ("number", "positive", "m"),
        "center": ("point", "", "m"),
        "plane_u": ("vector", "", ""),
        "plane_v": ("vector", "", ""),
        "normal": ("vector", "", ""),
        "duration": ("number", "positive", "s"),
        "start_angle": ("number", "", "rad"),
    },
    "reference": {},
    "controller": {},
    "noise": {},
    "disturbance": {},
    "actuators": {},
    "control": {},
    "sensors": {},
    "simulation": {
        "duration": ("number", "positive", "s"),
        "rtol": ("number", "positive", ""),
        "atol": ("number", "positive", ""),
        "method": ("str", "", ""),
        "sample_rate": ("number", "positive", "Hz"),
        "min_step": ("number", "positive", "s"),
        "max_evaluations": ("count", "positive", ""),
        "singularity_margin": ("number", "nonnegative", "1/rad"),
        "elbow": ("str", "", ""),
        "engine": ("str", "", ""),
        "runaway_torque": ("number", "positive", "N·m"),
    },
}
#: The numeric keys each trajectory kind reads (build_trajectory ignores the others).
TRAJECTORY_KEYS = {"square": ("side", "duration"), "circle": ("radius", "duration", "start_angle")}
#: The component of each component section: section -> (selector key, default, registry);
#: [reference] has one class and no selector.
SELECTORS = {"joints": ("model", "linear", JOINT_MODELS),
              "controller": ("kind", "fuzzy", CONTROLLERS)}
#: The component sections of one class each (no selector key): section -> class.
SINGLE_SECTIONS: dict[str, type] = {"reference": ReferenceModel, "noise": SensorNoise,
                                   "disturbance": Disturbance, "actuators": Actuators,
                                   "control": Control, "sensors": Sensors}
#: Every section whose keys a component declares.
COMPONENT_SECTIONS = ("joints", "controller", *SINGLE_SECTIONS)
_KIND_TEXT = {
    "str": "a string",
    "bool": "true or false",
    "number": "a number",
    "count": "a whole number >= 1",
    "numbers": "a number or a list of numbers",
    "point": "[x, y] in m (or [x, y, z] for a path in a plane)",
    "vector": "[x, y, z]",
    "gravity": "true, false or [gx, gy, gz] in m/s²",
    "strs": "a list of strings",
    "links": "a table of links, each a table of mass [kg] and length [m]",
    "angles": "a list of joint angles in rad, one per joint",
}


def validate(data: Mapping[str, Any], where: str) -> None:
    """Check every section and key against the schema; ScenarioError on the first problem."""
    for key, value in data.items():
        if key in SECTIONS and key:
            if not isinstance(value, Mapping):
                raise ScenarioError(f"{where}: [{key}] must be a table, got {value!r}")
            _validate_section(key, value, where)
        elif key in SECTIONS[""]:
            kind, rule, _ = SECTIONS[""][key]
            _check_value(key, kind, rule, value, where)
        else:
            sections = ", ".join(f"[{s}]" for s in SECTIONS if s)
            raise ScenarioError(f"{where}: unknown key {key!r}; sections are {sections}")
    _check_choices(data, where)


def component_class(section: str, values: Mapping[str, Any], where: str = "scenario") -> type:
    """The class a component section builds: the joint model, controller or reference model.

    Raises:
        ScenarioError: the section's ``model`` / ``kind`` is not registered.
    """
    if section in SINGLE_SECTIONS:
        return SINGLE_SECTIONS[section]
    selector, default, registry = SELECTORS[section]
    choice = values.get(selector, default)
    if not isinstance(choice, str) or choice not in registry.names():
        raise ScenarioError(f"{where}: {section}.{selector} must be one of "
                            f"{', '.join(registry.names())}, got {choice!r}")
    return registry.get(choice)


def _validate_section(section: str, values: Mapping[str, Any], where: str) -> None:
    if section not in COMPONENT_SECTIONS:
        allowed = SECTIONS[section]
        for key, value in values.items():
            if key not in allowed:
                raise ScenarioError(
                    f"{where}: unknown key {section}.{key}; allowed: {', '.join(allowed)}")
            kind, rule, _ = allowed[key]
            _check_value(f"{section}.{key}", kind, rule, value, where)
        return
    cls = component_class(section, values, where)
    declared = parameters(cls)
    selector = SELECTORS[section][0] if section in SELECTORS else None
    for key, value in values.items():
        if key == selector:
            continue
        if section == "controller" and key not in declared and key in CONTROLLERS.names():
            _check_kind_table(key, value, values, where)
            continue
        tables = ([f"[controller.{name}]" for name in CONTROLLERS.names()]
                  if section == "controller" else [])
        _check_parameter(f"{section}.{key}", declared.get(key), value, where,
                         [k for k in ([selector] if selector else []) + list(declared)] + tables)


def controller_tables(section: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The gains of every controller kind in a ``[controller]`` section: kind -> keys.

    A section may hold, beside ``kind`` and the selected kind's own keys, one table per
    registered controller kind (``[controller.spong] kv = 1.0``): the gains that kind
    runs with when selected (a sweep or tune over several controllers, ``flexarm
    simulate --controller``). The selected kind's entry merges its table and the plain
    keys (the validation refuses a key given in both).
    """
    selected = section.get("kind", "fuzzy")
    names = CONTROLLERS.names()
    own = parameters(CONTROLLERS.get(selected)) if selected in names else {}
    tables: dict[str, dict[str, Any]] = {}
    plain: dict[str, Any] = {}
    for key, value in section.items():
        if key == "kind":
            continue
        if key in names and key not in own and isinstance(value, Mapping):
            tables[key] = dict(value)
        else:
            plain[key] = value
    if plain or selected in tables:
        tables[selected] = {**tables.get(selected, {}), **plain}
    return tables


def _check_kind_table(kind: str, value: Any, section: Mapping[str, Any], where: str) -> None:
    """``[controller.KIND]``: the gains of controller KIND, checked against its declaration."""
    dotted = f"controller.{kind}"
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where}: {dotted} must be a table of the {kind} controller's "
                            f"parameters, got {value!r}")
    inner = parameters(CONTROLLERS.get(kind))
    selected = section.get("kind", "fuzzy") == kind
    for key, item in value.items():
        _check_parameter(f"{dotted}.{key}", inner.get(key), item, where, list(inner))
        if selected and key in section:
            raise ScenarioError(f"{where}: controller.{key} and {dotted}.{key} both given for "
                                f"the selected controller {kind!r}; keep one")


def _check_parameter(dotted: str, p: Parameter | None, value: Any, where: str,
                     allowed: list[str]) -> None:
    """One key of a component section against the component's declaration."""
    if p is None:
        raise ScenarioError(f"{where}: unknown key {dotted}; allowed: {', '.join(allowed)}")
    if p.kind != "group" or p.group is None:
        check_value(value, p, f"{where}: {dotted}", ScenarioError)
        return
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where}: {dotted} must be a table, got {value!r}")
    inner = parameters(p.group)
    for key, item in value.items():
        _check_parameter(f"{dotted}.{key}", inner.get(key), item, where, list(inner))


def tuples(values: Mapping[str, Any]) -> dict[str, Any]:
    """TOML lists (per-joint values) as tuples, which frozen dataclasses keep hashable."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}


def _check_value(dotted: str, kind: str, rule: str, value: Any, where: str) -> None:
    """One key of a section the scenario owns (:data:`SECTIONS`)."""
    name = f"{where}: {dotted}"
    if kind == "links":
        _check_links(dotted, value, where)
        return
    if kind in ("bool", "str", "number", "count"):
        number = "number" if kind == "count" else kind
        declared = Parameter(dotted, cast(Kind, number), "", "", None, bound=cast(Bound, rule))
        check_value(value, declared, name, ScenarioError)
        # a count may come as a float of integral value (a sweep's numbers are floats)
        if kind == "count" and not (float(value).is_integer() and value >= 1):
            raise ScenarioError(f"{name} must be {_KIND_TEXT[kind]}, got {value!r}")
        return
    if kind == "angles":
        if not (isinstance(value, list) and value and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in value)):
            raise ScenarioError(f"{name} must be {_KIND_TEXT[kind]}, got {value!r}")
        return
    if kind == "strs":
        if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise ScenarioError(f"{name} must be {_KIND_TEXT[kind]}, got {value!r}")
        return
    if kind == "gravity" and isinstance(value, bool):
        return
    sizes = (2, 3) if kind == "point" else (3,)  # point, vector, gravity as a vector
    if not (isinstance(value, list) and len(value) in sizes):
        raise ScenarioError(f"{name} must be {_KIND_TEXT[kind]}, got {value!r}")
    numbers = Parameter(dotted, "numbers", "", _KIND_TEXT[kind], None, bound=cast(Bound, rule),
                        per="axis")
    try:
        check_value(value, numbers, name, ScenarioError)
    except ScenarioError as exc:
        if "must be finite" in str(exc):
            raise
        raise ScenarioError(f"{name} must be {_KIND_TEXT[kind]}, got {value!r}") from None


def _check_links(dotted: str, value: Any, where: str) -> None:
    """``arm.links``: per link a table of ``mass`` and ``length``, each > 0.

    The link names are checked against the URDF when the arm is built.
    """
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where}: {dotted} must be {_KIND_TEXT['links']}, got {value!r}")
    for link, fields in value.items():
        if not isinstance(fields, Mapping):
            raise ScenarioError(
                f"{where}: {dotted}.{link} must be a table of mass and length, got {fields!r}"
            )
        for field_name, number in fields.items():
            if field_name not in EDITABLE_FIELDS:
                raise ScenarioError(f"{where}: unknown key {dotted}.{link}.{field_name}; "
                                    f"allowed: {', '.join(EDITABLE_FIELDS)}")
            _check_value(f"{dotted}.{link}.{field_name}", "number", "positive", number, where)


def _check_choices(data: Mapping[str, Any], where: str) -> None:
    for section, key, choices in (
        ("trajectory", "kind", TRAJECTORIES),
        ("simulation", "method", METHODS),
        ("simulation", "elbow", tuple(ELBOWS)),
        ("simulation", "engine", ENGINES),
    ):
        value = data.get(section, {}).get(key)
        if value is not None and value not in choices:
            raise ScenarioError(
                f"{where}: {section}.{key} must be one of {', '.join(choices)}, got {value!r}"
            )
