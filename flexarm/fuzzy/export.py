"""The fuzzy schedule as data: ``fuzzy.json``, the adaptation surface and curve.

``fuzzy.json`` holds one entry per output of the note, ``lambda1`` .. ``lambda4``, with
the inputs in the note's order ((u1, u3), (u2, u4), u3, u4) and every detail the engine
runs: sets, universe, points, rules, quadrature, centre rule, gains. Reading it back with
:func:`load_fuzzy_export` gives a schedule equal to the one written, so the file is
exactly the definition the controller runs. ``surface.csv`` and ``curve.csv`` sample the
nonlinear adaptation surface and curve of the note's Figs. 5 and 6.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flexarm.errors import ExportError, FuzzyError
from flexarm.fuzzy.engine import AREA_RULES, CENTER_RULES, MamdaniSystem
from flexarm.fuzzy.schedule import (
    EXPORT_FORMAT,
    OUTPUTS,
    FuzzyGainSchedule,
    GainSchedule,
    InputGains,
    OutputGains,
)
from flexarm.fuzzy.sets import set_from_dict
from flexarm.fuzzy.type2 import TYPE2_SETS, TYPE_REDUCTIONS, IntervalType2Schedule
from flexarm.parameters import Parameter, check_value

__all__ = [
    "EXPORT_FORMAT",
    "adaptation_curve",
    "adaptation_surface",
    "load_fuzzy_export",
    "schedule_from_dict",
    "schedule_to_dict",
    "write_fuzzy_export",
]

_ENTRY_KEYS = ("inputs", "input_gains", "input_sets", "output_universe", "output_points",
               "output_sets", "area_rule", "center_rule", "rules", "output_gain")


def adaptation_surface(schedule: GainSchedule, n: int = 41
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The nonlinear adaptation surface of lambda1/lambda2 (the note's Fig. 5).

    Args:
        schedule: the schedule whose position system is sampled.
        n: grid points per normalised input, >= 2.

    Returns:
        ``(u_pos, u_vel, lam)``, each shape ``(n, n)`` with ``indexing="ij"``:
        ``lam[i, j]`` is lambda at normalised position error ``u_pos[i, j]`` and velocity
        error ``u_vel[i, j]`` on [-1, 1]^2. The physical errors are ``u / g`` [m], [m/s].

    Raises:
        FuzzyError: if ``n`` is not an integer >= 2.
    """
    u = np.linspace(-1.0, 1.0, _grid_size(n))
    u_pos, u_vel = np.meshgrid(u, u, indexing="ij")
    lam = schedule.evaluate(u_pos.ravel(), u_vel.ravel())[0]
    return u_pos, u_vel, lam.reshape(u_pos.shape)


def adaptation_curve(schedule: GainSchedule, n: int = 201
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The nonlinear adaptation curve of lambda3/lambda4 (the note's Fig. 6).

    Args:
        schedule: the schedule whose velocity system is sampled.
        n: points on the normalised input [-1, 1], >= 2.

    Returns:
        ``(u_vel, lam)``, each shape ``(n,)``.

    Raises:
        FuzzyError: if ``n`` is not an integer >= 2.
    """
    u = np.linspace(-1.0, 1.0, _grid_size(n))
    return u, schedule.evaluate(np.zeros_like(u), u)[1]


def write_fuzzy_export(schedule: GainSchedule, out_dir: str | os.PathLike[str],
                       surface_points: int = 41, curve_points: int = 201) -> dict[str, Path]:
    """Write ``fuzzy.json``, ``surface.csv`` and ``curve.csv`` into ``out_dir``.

    Each file is written to a temporary file in ``out_dir`` and moved into place, so no
    half-written file is ever left under its final name.

    Args:
        schedule: the schedule to export.
        out_dir: directory, created if missing.
        surface_points: grid points per input of ``surface.csv`` (columns
            ``u_pos,u_vel,lambda``).
        curve_points: points of ``curve.csv`` (columns ``u_vel,lambda``).

    Returns:
        The written paths by kind: ``"json"``, ``"surface"``, ``"curve"``.

    Raises:
        FuzzyError: for bad grid sizes.
        ExportError: if a file cannot be written.
    """
    u_pos, u_vel, lam = adaptation_surface(schedule, surface_points)
    u_curve, lam_curve = adaptation_curve(schedule, curve_points)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"cannot create export directory '{out}': {exc}") from exc
    document = json.dumps(schedule.to_dict(), indent=2) + "\n"
    surface = _csv(("u_pos", "u_vel", "lambda"), (u_pos.ravel(), u_vel.ravel(), lam.ravel()))
    curve = _csv(("u_vel", "lambda"), (u_curve, lam_curve))
    paths = {"json": out / "fuzzy.json", "surface": out / "surface.csv",
             "curve": out / "curve.csv"}
    for kind, text in (("json", document), ("surface", surface), ("curve", curve)):
        _write_atomic(paths[kind], text)
    return paths


def schedule_to_dict(schedule: GainSchedule) -> dict[str, Any]:
    """The ``fuzzy.json`` document of a schedule, as plain data: ``schedule.to_dict()``.

    ``{"format": EXPORT_FORMAT, "lambda1": {...}, ..., "lambda4": {...}}``; an interval
    type-2 schedule has its type-1 sets there and a ``"type2"`` entry
    (:meth:`flexarm.fuzzy.type2.IntervalType2Schedule.to_dict`).
    """
    return schedule.to_dict()


#: The note's fuzzy.json is 28 kB; a file far larger is not a fuzzy system.
MAX_EXPORT_BYTES = 1 << 20


def load_fuzzy_export(path: str | os.PathLike[str]
                      ) -> FuzzyGainSchedule | IntervalType2Schedule:
    """Read a ``fuzzy.json`` back into the schedule it describes, validating it all.

    ``lambda1`` and ``lambda2`` must describe the same system (the schedule shares one
    position system across axes), as must ``lambda3`` and ``lambda4``.

    Args:
        path: the ``fuzzy.json`` file.

    Returns:
        The schedule.

    Raises:
        FuzzyError: naming the file and the field path (e.g.
            ``lambda1.input_sets[0][2].sigma``) of the first bad value.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_EXPORT_BYTES:
            raise FuzzyError(f"fuzzy export '{p}': {size} bytes; the limit is "
                             f"{MAX_EXPORT_BYTES} bytes (the note's system is 28 kB)")
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FuzzyError(f"cannot read fuzzy export '{p}': {exc}") from exc
    except RecursionError:  # json's decoder recurses once per nested [ or {
        raise FuzzyError(f"cannot read fuzzy export '{p}': it nests too deeply") from None
    try:
        return schedule_from_dict(doc)
    except FuzzyError as exc:
        raise FuzzyError(f"{p}: {exc}") from None


def schedule_from_dict(doc: object) -> FuzzyGainSchedule | IntervalType2Schedule:
    """The schedule of a ``fuzzy.json`` document (see :func:`load_fuzzy_export`).

    Args:
        doc: the parsed document.

    Returns:
        The schedule: interval type-2 when the document has a ``type2`` entry.

    Raises:
        FuzzyError: naming the field path of the first bad value.
    """
    if not isinstance(doc, Mapping):
        raise FuzzyError(f"expected a JSON object at the top level, got {type(doc).__name__}")
    if doc.get("format") != EXPORT_FORMAT:
        raise FuzzyError(f"format: must be {EXPORT_FORMAT!r}, got {doc.get('format')!r}")
    unknown = sorted(str(k) for k in doc if k not in ("format", "type2") and k not in OUTPUTS)
    if unknown:
        raise FuzzyError(f"unknown top-level key(s) {unknown}; expected {list(OUTPUTS)} "
                         "and optionally type2")
    parsed = {}
    for key, (inputs, _) in OUTPUTS.items():
        if key not in doc:
            raise FuzzyError(f"{key}: missing")
        parsed[key] = _entry(doc[key], key, inputs)
    for a, b in (("lambda1", "lambda2"), ("lambda3", "lambda4")):
        if parsed[a] != parsed[b]:
            raise FuzzyError(f"{b}: must describe the same system and gains as {a} (one "
                             "system serves every axis)")
    (pos, (gp, gv), hp), (vel, (gd,), hd) = parsed["lambda1"], parsed["lambda3"]
    if gd != gv:
        raise FuzzyError(f"lambda3.input_gains[0]: must equal lambda1.input_gains[1] ({gv!r}): "
                         f"one gain g3 scales the velocity error for both systems, got {gd!r}")
    try:
        base = FuzzyGainSchedule(pos, vel, InputGains(gp, gv), OutputGains(hp, hd))
    except FuzzyError as exc:
        raise FuzzyError(f"lambda1: {exc}") from None
    if "type2" not in doc:
        return base
    return _type2_from_dict(doc["type2"], base)


def _type2_from_dict(entry: object, base: FuzzyGainSchedule) -> IntervalType2Schedule:
    """The ``type2`` entry of a document on its type-1 schedule."""
    if not isinstance(entry, Mapping):
        raise FuzzyError(f"type2: expected an object, got {type(entry).__name__}")
    unknown = sorted(str(k) for k in entry if k not in ("footprint", "type_reduction", "sets"))
    if unknown:
        raise FuzzyError(f"type2: unknown key(s) {unknown}")
    for key in ("footprint", "type_reduction"):
        if key not in entry:
            raise FuzzyError(f"type2.{key}: missing")
    if entry.get("sets", TYPE2_SETS) != TYPE2_SETS:
        raise FuzzyError(f"type2.sets: must be {TYPE2_SETS!r}, got {entry['sets']!r}")
    if entry["type_reduction"] not in TYPE_REDUCTIONS:
        raise FuzzyError(f"type2.type_reduction: must be one of {TYPE_REDUCTIONS}, got "
                         f"{entry['type_reduction']!r}")
    footprint = _number(entry["footprint"], "type2.footprint")
    try:
        return IntervalType2Schedule(base, footprint, entry["type_reduction"])
    except FuzzyError as exc:
        raise FuzzyError(f"type2: {exc}") from None


def _entry(entry: object, path: str, inputs: tuple[str, ...]
           ) -> tuple[MamdaniSystem, tuple[float, ...], float]:
    if not isinstance(entry, Mapping):
        raise FuzzyError(f"{path}: expected an object, got {type(entry).__name__}")
    missing = [k for k in _ENTRY_KEYS if k not in entry]
    if missing:
        raise FuzzyError(f"{path}.{missing[0]}: missing")
    unknown = sorted(str(k) for k in entry if k not in _ENTRY_KEYS)
    if unknown:
        raise FuzzyError(f"{path}: unknown key(s) {unknown}")
    if entry["inputs"] != list(inputs):
        raise FuzzyError(f"{path}.inputs: must be {list(inputs)}, got {entry['inputs']!r}")
    gains = _list(entry["input_gains"], f"{path}.input_gains", len(inputs))
    input_gains = tuple(_gain(g, f"{path}.input_gains[{i}]") for i, g in enumerate(gains))
    in_sets = _list(entry["input_sets"], f"{path}.input_sets", len(inputs))
    input_sets = tuple(
        tuple(set_from_dict(s, f"{path}.input_sets[{i}][{j}]")
              for j, s in enumerate(_list(sets, f"{path}.input_sets[{i}]")))
        for i, sets in enumerate(in_sets))
    universe = _list(entry["output_universe"], f"{path}.output_universe", 2)
    lo, hi = (_number(v, f"{path}.output_universe[{i}]") for i, v in enumerate(universe))
    points = entry["output_points"]
    if isinstance(points, bool) or not isinstance(points, int):
        raise FuzzyError(f"{path}.output_points: must be an integer, got {points!r}")
    output_sets = tuple(set_from_dict(s, f"{path}.output_sets[{k}]")
                        for k, s in enumerate(_list(entry["output_sets"], f"{path}.output_sets")))
    for key, allowed in (("area_rule", AREA_RULES), ("center_rule", CENTER_RULES)):
        if entry[key] not in allowed:
            raise FuzzyError(f"{path}.{key}: must be one of {allowed}, got {entry[key]!r}")
    rules = []
    for r, rule in enumerate(_list(entry["rules"], f"{path}.rules")):
        where = f"{path}.rules[{r}]"
        if not isinstance(rule, Mapping) or set(rule) != {"if", "then"}:
            raise FuzzyError(f"{where}: must be an object with keys 'if' and 'then', got "
                             f"{rule!r}")
        ant = _list(rule["if"], f"{where}.if", len(inputs))
        for i, a in enumerate((*ant, rule["then"])):
            if isinstance(a, bool) or not isinstance(a, int):
                field = f"if[{i}]" if i < len(ant) else "then"
                raise FuzzyError(f"{where}.{field}: must be an integer, got {a!r}")
        rules.append((tuple(ant), rule["then"]))
    try:
        system = MamdaniSystem(input_sets=input_sets, output_universe=(lo, hi),
                               output_points=points, output_sets=output_sets,
                               rules=tuple(rules), area_rule=entry["area_rule"],
                               center_rule=entry["center_rule"])
    except FuzzyError as exc:
        raise FuzzyError(f"{path}: {exc}") from None
    output_gain = _gain(entry["output_gain"], f"{path}.output_gain")
    return system, input_gains, output_gain


def _list(value: object, path: str, length: int | None = None) -> list[Any]:
    if not isinstance(value, list):
        raise FuzzyError(f"{path}: expected a list, got {type(value).__name__}")
    if length is not None and len(value) != length:
        raise FuzzyError(f"{path}: expected {length} entries, got {len(value)}")
    return value


_NUMBER = Parameter("", "number", "", "", 0.0)
_POSITIVE = Parameter("", "number", "", "", 1.0, bound="positive")


def _number(value: object, path: str) -> float:
    return float(check_value(value, _NUMBER, f"{path}:", FuzzyError))


def _positive(value: object, path: str) -> float:
    return float(check_value(value, _POSITIVE, f"{path}:", FuzzyError))


def _gain(value: object, path: str) -> Any:
    """A gain: a number > 0, or a list of them (one per task axis) as a tuple."""
    if isinstance(value, list):
        return tuple(_positive(v, f"{path}[{k}]") for k, v in enumerate(value))
    return _positive(value, path)


def _grid_size(n: object) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 2:
        raise FuzzyError(f"grid size must be an integer >= 2, got {n!r}")
    return int(n)


def _csv(header: tuple[str, ...], columns: tuple[NDArray[np.float64], ...]) -> str:
    rows = (",".join(repr(float(v)) for v in row) for row in zip(*columns, strict=True))
    return ",".join(header) + "\n" + "\n".join(rows) + "\n"


def _write_atomic(path: Path, text: str) -> None:
    tmp = None
    try:
        with tempfile.NamedTemporaryFile("w", encoding="utf-8", dir=path.parent,
                                         prefix=f".{path.name}.", suffix=".tmp",
                                         delete=False) as f:
            tmp = Path(f.name)
            f.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise ExportError(f"cannot write '{path}': {exc}") from exc
