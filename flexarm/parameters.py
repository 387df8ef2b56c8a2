"""Declared parameters: a component's fields carry their unit, range and meaning.

Every component (controller, joint model, reference model, fuzzy adaptation) declares
each of its parameters once, on its own dataclass field, with :func:`parameter` (or
:func:`group` for a nested table of parameters)::

    kp: float | tuple[float, ...] = parameter(
        3025.0, "N·m/rad", "K_p, motor-side stiffness (note: 3025)", bound="positive",
        per="joint")

and checks them in ``__post_init__`` with :func:`check_parameters`, which raises the
component's own error class. The scenario loader, the generated table of
docs/scenarios.md, sweep paths and tuning paths all read :func:`parameters`; nothing
outside a component lists its fields. :func:`check_value` is the one check of a single
value, used for scenario files (with :class:`~flexarm.errors.ScenarioError`) and for
constructors alike.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from flexarm.errors import FlexarmError

Bound = Literal["", "positive", "nonnegative"]
Per = Literal["", "joint", "axis"]
Kind = Literal["number", "numbers", "bool", "str", "choice", "file", "group"]

_METADATA_KEY = "flexarm"
_BOUND_TEXT = {"positive": "> 0", "nonnegative": ">= 0"}


@dataclass(frozen=True)
class Parameter:
    """What a component's field means, for loaders, docs, sweeps and tuning.

    Attributes:
        name: the field's name, which is also its scenario key.
        kind: ``"number"``, ``"numbers"`` (a number or one per joint or task axis),
            ``"bool"``, ``"str"``, ``"choice"`` (one of :attr:`choices`), ``"file"`` (a
            path in a scenario, read by :attr:`loader`) or ``"group"`` (a nested table of
            the parameters of :attr:`group`).
        unit: the unit, e.g. ``"N·m/rad"`` (empty if dimensionless).
        doc: one line of meaning.
        default: the default value (what docs show).
        bound: ``"positive"`` (> 0), ``"nonnegative"`` (>= 0) or ``""`` (any finite).
        per: ``"joint"`` or ``"axis"`` for per-joint or per-task-axis values, else ``""``.
        choices: the allowed strings of a ``"choice"``.
        loader: for a ``"file"``: reads the file's path into the field's value.
        group: for a ``"group"``: the dataclass whose parameters form the table.
    """

    name: str
    kind: Kind
    unit: str
    doc: str
    default: Any
    bound: Bound = ""
    per: Per = ""
    choices: tuple[str, ...] = ()
    loader: Callable[[Any], Any] | None = None
    group: type | None = None

    @property
    def tunable(self) -> bool:
        """Whether this is a number a sweep or a tuner may vary."""
        return self.kind in ("number", "numbers")


def parameter(
    default: Any,
    unit: str = "",
    doc: str = "",
    *,
    bound: Bound = "",
    per: Per = "",
    choices: tuple[str, ...] = (),
    kind: Kind | None = None,
    loader: Callable[[Any], Any] | None = None,
    default_factory: Callable[[], Any] | None = None,
    kw_only: bool = False,
) -> Any:
    """A dataclass field declared as a parameter (see the module docstring).

    The kind follows from the default unless given: a bool is ``"bool"``, a string with
    ``choices`` a ``"choice"``, a number ``"numbers"`` if ``per`` is set, else
    ``"number"``.
    """
    value = default_factory() if default_factory is not None else default
    if kind is None:
        if isinstance(value, bool):
            kind = "bool"
        elif choices:
            kind = "choice"
        elif isinstance(value, str):
            kind = "str"
        else:
            kind = "numbers" if per else "number"
    meta = {_METADATA_KEY: Parameter("", kind, unit, doc, value, bound, per, choices, loader)}
    if default_factory is not None:
        return dataclasses.field(default_factory=default_factory, metadata=meta, kw_only=kw_only)
    return dataclasses.field(default=default, metadata=meta, kw_only=kw_only)


def group(cls: type, doc: str, *, default: Any = dataclasses.MISSING,
          kw_only: bool = False) -> Any:
    """A field holding a nested dataclass of parameters (a TOML table in a scenario)."""
    meta = {_METADATA_KEY: Parameter("", "group", "", doc, None, group=cls)}
    if default is dataclasses.MISSING:
        return dataclasses.field(default_factory=cls, metadata=meta, kw_only=kw_only)
    return dataclasses.field(default=default, metadata=meta, kw_only=kw_only)


def parameters(cls: type) -> dict[str, Parameter]:
    """The declared parameters of a component class, by name, in field order.

    A new dict each call (the caller may change it) of the class's :class:`Parameter`
    objects, which are frozen and made once per dataclass (:func:`_declared`): every
    component built checks its parameters through here, ~10 times per run of a sweep.
    A class that is not (yet) a dataclass has none, and is not remembered: ``@dataclass``
    turns a class into one in place.
    """
    if not dataclasses.is_dataclass(cls):
        return {}
    return dict(_declared(cls))


#: :func:`_declared`'s results by class, held no longer than the class.
_DECLARED: weakref.WeakKeyDictionary[type, tuple[tuple[str, Parameter], ...]] = (
    weakref.WeakKeyDictionary())


def _declared(cls: type) -> tuple[tuple[str, Parameter], ...]:
    """(name, parameter) of each declared field of the dataclass ``cls``.

    Made once per class (a dataclass's fields are fixed when the class is made).
    """
    found = _DECLARED.get(cls)
    if found is None:
        found = tuple((f.name, dataclasses.replace(declared, name=f.name))
                      for f in dataclasses.fields(cls)
                      if (declared := f.metadata.get(_METADATA_KEY)) is not None)
        _DECLARED[cls] = found
    return found


def flat_parameters(cls: type, prefix: str = "") -> dict[str, Parameter]:
    """The parameters of a class and of its groups, by dotted path (``a.b``)."""
    flat: dict[str, Parameter] = {}
    for name, p in parameters(cls).items():
        if p.kind == "group" and p.group is not None:
            flat.update(flat_parameters(p.group, f"{prefix}{name}."))
        else:
            flat[f"{prefix}{name}"] = p
    return flat


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_)


def _describe(p: Parameter) -> str:
    if p.kind == "bool":
        return "true or false"
    if p.kind in ("str", "file"):
        return "a string"
    if p.kind == "choice":
        return f"one of {', '.join(p.choices)}"
    if p.kind == "group":
        return "a table"
    many = {"joint": " or one per joint", "axis": " or one per task axis"}.get(p.per, "")
    return f"a number{many}" if p.kind == "numbers" else "a number"


def check_value(value: Any, p: Parameter, name: str, error: type[FlexarmError]) -> Any:
    """Check one value against its declaration; return it (a list as a tuple).

    Args:
        value: the value.
        p: its declaration.
        name: the name to print, e.g. ``"pd.kp"`` or ``"nominal.toml: controller.kp"``.
        error: the error class to raise.

    Raises:
        error: naming the value, what is allowed and the unit.
    """
    if p.kind == "bool":
        if not isinstance(value, bool | np.bool_):
            raise error(f"{name} must be true or false, got {value!r}")
        return bool(value)
    if p.kind in ("str", "file"):
        if not isinstance(value, str):
            raise error(f"{name} must be a string, got {value!r}")
        return value
    if p.kind == "choice":
        if not isinstance(value, str) or value not in p.choices:
            raise error(f"{name} must be one of {', '.join(p.choices)}, got {value!r}")
        return value
    if p.kind == "group":
        return value
    many = p.kind == "numbers" and not _is_number(value)
    if many:
        items = value.tolist() if isinstance(value, np.ndarray) else value
        if isinstance(value, np.ndarray) and value.ndim != 1:
            items = None
        if not isinstance(items, list | tuple) or not items or not all(
                _is_number(v) for v in items):
            raise error(f"{name} must be {_describe(p)}, got {value!r}")
    elif not _is_number(value):
        raise error(f"{name} must be {_describe(p)}, got {value!r}")
    else:
        items = [value]
    for k, v in enumerate(items):
        where = f"{name} ({p.per or 'entry'} {k + 1})" if many else name
        if not math.isfinite(v):
            raise error(f"{where} must be finite, got {v}")
        if p.bound == "positive" and not v > 0 or p.bound == "nonnegative" and not v >= 0:
            limit = f"{_BOUND_TEXT[p.bound]} {p.unit}".rstrip()
            raise error(f"{where} must be {limit}, got {v:g}")
    # lists become tuples (hashable); arrays (a model broadcast to its joints) stay arrays
    return tuple(float(v) for v in items) if isinstance(value, list) else value


def check_parameters(component: Any, error: type[FlexarmError], prefix: str = "") -> None:
    """Check every declared parameter of a component instance (its ``__post_init__``).

    Lists are stored back as tuples, so that frozen components stay hashable and compare
    by value.

    Args:
        component: the dataclass instance.
        error: the error class to raise.
        prefix: what names the component in messages, e.g. ``"pd."``.
    """
    for name, p in parameters(type(component)).items():
        value = getattr(component, name)
        if p.kind == "group" and value is not None and dataclasses.is_dataclass(value):
            check_parameters(value, error, f"{prefix}{name}.")
            continue
        if p.kind in ("group", "file") or (value is None and p.default is None):
            continue
        checked = check_value(value, p, f"{prefix}{name}", error)
        if checked is not value:
            object.__setattr__(component, name, checked)


def per_joint(value: float | tuple[float, ...] | np.ndarray, n: int, name: str,
              error: type[FlexarmError], what: str = "joint") -> np.ndarray:
    """A scalar or per-joint (per-axis) value as an array of shape (n,).

    Raises:
        error: the value has neither one entry nor n.
    """
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.ndim != 1 or arr.size not in (1, n):
        raise error(f"{name}: expected a scalar or {n} values (one per {what}), got {arr.size}")
    return np.broadcast_to(arr, (n,)).copy()



def check_sizes(component: Any, n: int, error: type[FlexarmError], prefix: str = "",
                per: Per = "joint") -> None:
    """Check every per-joint (or per-axis) parameter has one value or n (at bind time).

    Raises:
        error: naming the parameter and the sizes.
    """
    for name, p in parameters(type(component)).items():
        value = getattr(component, name)
        if p.kind == "group" and value is not None and dataclasses.is_dataclass(value):
            check_sizes(value, n, error, f"{prefix}{name}.", per)
        elif p.kind == "numbers" and p.per == per:
            per_joint(value, n, f"{prefix}{name}", error, per)


def describe(component: Any) -> str:
    """``Name(key=value unit, ...)``: a component's declared parameters, for people.

    Per-joint arrays whose entries are equal print as one number, other arrays as lists;
    a nested group prints as its own :func:`describe`. Undeclared fields are left out.
    """
    parts = []
    for name, p in parameters(type(component)).items():
        value = getattr(component, name)
        if p.kind == "group" and dataclasses.is_dataclass(value):
            text = describe(value)
        elif isinstance(value, (np.ndarray, list, tuple)) and p.kind in ("number", "numbers"):
            flat = np.ravel(np.asarray(value, dtype=float))
            text = (f"{flat[0]:g}" if flat.size and np.all(flat == flat[0])
                    else "[" + ", ".join(f"{v:g}" for v in flat) + "]")
        elif isinstance(value, float):
            text = f"{value:g}"
        else:
            text = repr(value)
        parts.append(f"{name}={text}{' ' + p.unit if p.unit and p.kind != 'group' else ''}")
    return f"{type(component).__name__}({', '.join(parts)})"
