"""Editing URDF files: link masses, lengths and inertias.

:func:`edit_urdf` changes link masses and lengths (a link's length is the distance to its
next joint, :mod:`flexarm.urdf.chain`) and writes a new file; ``flexarm urdf edit``
(:mod:`flexarm.cli.urdf`) is the same on the command line. Every file is first checked by
:mod:`flexarm.urdf.safety`.

**What an edit changes** (docs/arms.md has the derivations):

* ``LINK.mass = m'``: the mass, and the inertia tensor by m'/m (same shape, density
  scaled; the centre of mass stays).
* ``LINK.length = L'``, ratio s = L'/L, along the unit link direction d (towards the
  next joint). ``length_mode="axial"`` (default) stretches the link along d only: every
  point p of the link frame (child joint origins, the inertial origin, visual and
  collision origins) moves to p + (s − 1)(p·d) d, so the next joint lands at L' and
  lateral offsets stay; the mass distribution stretches the same way, so its second
  moment Σ = ½ tr(I) 1 − I about the centre of mass becomes S Σ S with
  S = 1 + (s − 1) d dᵀ, and I' = tr(Σ') 1 − Σ' (exact for any body; a thin rod along d
  gets I ×s² across it and the same I along it). Cylinders, capsules and box edges
  parallel to d stretch by s; spheres and meshes keep their shape.
  ``length_mode="uniform"`` scales the whole link by s in every direction (geometric
  similarity at fixed mass): every point p -> s p, I' = s² I, and all geometry sizes
  (radii, lengths, box sizes, mesh scales) by s. Use it for the shipped rod variant,
  whose tensor is isotropic (ixx = iyy = izz = m l²/12) so that "axial" would stretch a
  ball, not a rod: "uniform" keeps I_zz = m L'²/12.

The written file keeps everything else verbatim (comments, ``<transmission>``,
``<gazebo>``, attribute order, the original spelling of every number that did not
change). It is edited as XML rather than written back by yourdfpy, whose writer drops
``<transmission>`` and ``<gazebo>`` elements and rewrites every origin from a 4x4
matrix. A comment inside ``<robot>`` records the edit. The result is checked (safety
checks, physical inertias, Pinocchio parses it) before it replaces the output file
atomically.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from flexarm.errors import UrdfError
from flexarm.urdf.chain import INERTIA_KEYS, arm_tip, check_tip, inertia_index, next_joint, xyz
from flexarm.urdf.safety import (
    MAX_MAGNITUDE,
    UrdfDocument,
    inertia_tensor,
    parse_urdf,
    read_urdf,
)

#: Fields :func:`edit_urdf` can set, per link.
EDITABLE_FIELDS = ("mass", "length")
#: How a length change treats the link (module docstring).
LENGTH_MODES = ("axial", "uniform")
_ALIGNED = 1 - 1e-9  # |cos| above which a geometry axis counts as parallel to the link




def parse_changes(items: Sequence[str]) -> dict[str, float]:
    """``["link2.mass=2.0", ...]`` (command-line ``--set``) as ``{"link2.mass": 2.0}``.

    Raises:
        UrdfError: an item is not ``LINK.FIELD=NUMBER`` or a key is set twice.
    """
    changes: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        try:
            number = float(value)
        except ValueError:
            number = None
        if not sep or "." not in key or number is None:
            raise UrdfError(f"--set {item!r}: expected LINK.FIELD=NUMBER, e.g. link2.mass=2.0")
        if key in changes:
            raise UrdfError(f"--set: {key} is set twice")
        changes[key] = number
    return changes


def edit_urdf(
    in_path: str | Path,
    out_path: str | Path,
    changes: Mapping[str, float],
    *,
    length_mode: str = "axial",
    end_effector: str | None = None,
    overwrite: bool = False,
) -> dict[str, tuple[float, float]]:
    """Write a copy of a URDF with some link masses and lengths changed (module docstring).

    Args:
        in_path: the URDF to edit.
        out_path: the file to write (its folder must exist). Relative mesh paths are
            kept as written, so they resolve against the *output's* folder.
        changes: ``{"LINK.mass": kg, "LINK.length": m}``, values > 0.
        length_mode: ``"axial"`` (default) or ``"uniform"``, see the module docstring.
        end_effector: the tip link that defines which child joint ends a link; default
            :func:`default_tip`.
        overwrite: replace ``out_path`` if it exists.

    Returns:
        ``{key: (old value, new value)}`` of every change.

    Raises:
        UrdfError: the input fails a check; an unknown link or field, a value that is
            not finite and > 0, a mass change of a link without mass, a length change of
            a link without a next joint or of length 0; an output that exists (without
            ``overwrite``) or fails the checks; the message names the link and field.
    """
    doc = read_urdf(in_path)
    out = Path(out_path)
    if out.exists() and not overwrite:
        raise UrdfError(f"{out} exists; pass overwrite=True (--overwrite) to replace it")
    if not out.parent.is_dir():
        raise UrdfError(f"{out}: the folder {out.parent} does not exist")
    text, done = _edited_text(doc, changes, length_mode, check_tip(doc, end_effector))
    _check_output(text, out, "nothing written")
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UrdfError(f"{out}: cannot write: {exc}") from exc
    return done


def edit_document(
    doc: UrdfDocument,
    changes: Mapping[str, float],
    *,
    length_mode: str = "axial",
    end_effector: str | None = None,
) -> UrdfDocument:
    """:func:`edit_urdf` in memory: the checked document with the changes applied.

    It keeps ``doc.path``, so relative mesh paths still resolve against the original
    file's folder (unlike a copy written elsewhere). A scenario's ``arm.links`` table
    and sweeps over link parameters load arms this way. ``end_effector`` is the arm's
    frame: lengths run towards it if it is a link, else towards :func:`default_tip`.

    Raises:
        UrdfError: as :func:`edit_urdf`.
    """
    text, _ = _edited_text(doc, changes, length_mode, arm_tip(doc, end_effector))
    _check_output(text, doc.path, "not loaded")
    return parse_urdf(text.encode("utf-8"), doc.path)


def _edited_text(
    doc: UrdfDocument,
    changes: Mapping[str, float],
    length_mode: str,
    tip: str,
) -> tuple[str, dict[str, tuple[float, float]]]:
    """The text with the changes made (lengths towards ``tip``); ``{key: (old, new)}``."""
    if length_mode not in LENGTH_MODES:
        raise UrdfError(
            f"length_mode must be one of {', '.join(LENGTH_MODES)}, got {length_mode!r}"
        )
    parsed = _parse_keys(doc, changes)
    edits = _Edits()
    done: dict[str, tuple[float, float]] = {}
    for (link, field), value in parsed.items():
        key = f"{link}.{field}"
        if field == "mass":
            done[key] = _set_mass(doc.links[link], value, edits, f"{doc.path}: {key}")
        else:
            joint = next_joint(doc, link, tip)
            if joint is None:
                raise UrdfError(
                    f"{doc.path}: {key}: link {link!r} has no next joint (no child joint "
                    f"towards {tip!r}), so it has no length"
                )
            children = [doc.joints[j] for j in doc.child_joints(link)]
            done[key] = _set_length(
                doc.links[link], doc.joints[joint], children, value, length_mode, edits,
                f"{doc.path}: {key}",
            )
    note = "; ".join(f"{k} {old:.10g} -> {new:.10g}" for k, (old, new) in done.items())
    comment = f"<!-- edited by flexarm urdf edit ({length_mode} lengths): {note} -->"
    return edits.apply(doc, comment), done


class _Edits:
    """Attribute changes made on a document's elements, written back into its text.

    Only the changed attribute values are replaced (or, if new, inserted) in the original
    bytes; every other byte of the file stays as it was.
    """

    def __init__(self) -> None:
        self.touched: dict[tuple[ET.Element, str], None] = {}

    def set(self, element: ET.Element, attr: str, value: str) -> None:
        """Set an attribute and remember to write it."""
        element.set(attr, value)
        self.touched[(element, attr)] = None

    def apply(self, doc: UrdfDocument, comment: str) -> str:
        """The document's text with the changes, and ``comment`` after ``<robot ...>``."""
        data = doc.text.encode("utf-8")
        patches: list[tuple[int, int, bytes]] = []
        for element, attr in self.touched:
            start = doc.offsets[element]
            end = _tag_end(data, start)
            tag = data[start:end]
            value = element.get(attr, "").encode("utf-8")
            found = _attribute_value(tag, attr)
            if found is not None:
                patches.append((start + found[0], start + found[1], value))
            else:
                at = end - 2 if tag.endswith(b"/>") else end - 1
                patches.append((at, at, b" " + attr.encode() + b'="' + value + b'"'))
        root_end = _tag_end(data, doc.offsets[doc.root])
        patches.append((root_end, root_end, b"\n  " + comment.encode("utf-8")))
        for begin, stop, new in sorted(patches, reverse=True):
            data = data[:begin] + new + data[stop:]
        return data.decode("utf-8")


_ATTRIBUTE = re.compile(rb"""([^\s=<>/]+)\s*=\s*("[^"]*"|'[^']*')""")


def _attribute_value(tag: bytes, attr: str) -> tuple[int, int] | None:
    """Span of an attribute's value (inside the quotes) in a start tag, or None.

    Attributes are scanned in order, each with its whole quoted value, so text inside
    another attribute's value is never taken for an attribute.
    """
    for found in _ATTRIBUTE.finditer(tag):
        if found.group(1) == attr.encode():
            return found.start(2) + 1, found.end(2) - 1
    return None


def _tag_end(data: bytes, start: int) -> int:
    """Index just past the ``>`` that closes the start tag beginning at ``start``."""
    quote = None
    for i in range(start, len(data)):
        c = data[i : i + 1]
        if quote:
            if c == quote:
                quote = None
        elif c in (b'"', b"'"):
            quote = c
        elif c == b">":
            return i + 1
    raise UrdfError("unterminated start tag")  # cannot happen for well-formed XML


def _parse_keys(doc: UrdfDocument, changes: Mapping[str, float]) -> dict[tuple[str, str], float]:
    parsed: dict[tuple[str, str], float] = {}
    if not changes:
        raise UrdfError("no change given; expected e.g. {'link2.mass': 2.0}")
    for key, value in changes.items():
        link, _, field = str(key).rpartition(".")
        if not link:
            raise UrdfError(f"{key!r}: expected LINK.FIELD with FIELD one of {EDITABLE_FIELDS}")
        if link not in doc.links:
            raise UrdfError(f"{doc.path}: {key}: no link named {link!r}; links are: "
                            f"{', '.join(doc.links)}")
        if field not in EDITABLE_FIELDS:
            raise UrdfError(f"{key}: unknown field {field!r}; editable fields: "
                            f"{', '.join(EDITABLE_FIELDS)}")
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = float("nan")
        if not (np.isfinite(number) and 0 < number <= MAX_MAGNITUDE):
            unit = "kg" if field == "mass" else "m"
            raise UrdfError(f"{key} must be a finite number > 0 {unit} and at most "
                            f"{MAX_MAGNITUDE:g}, got {value!r}")
        parsed[(link, field)] = number
    return parsed


def _fmt(value: float) -> str:
    """A number as text: 15 significant digits (drops round-off such as 0.07999999999999999)."""
    return repr(float(f"{value:.15g}") + 0.0)


def _set_numbers(element: ET.Element, attr: str, values: np.ndarray, edits: _Edits) -> None:
    """Write numbers into an attribute, keeping the original spelling of unchanged ones."""
    old = element.get(attr, "").split()
    new = [_fmt(v) for v in values]
    if len(old) == len(new):
        # keep a number that changed only by round-off (an untouched axis of a tensor)
        new = [
            o if abs(float(o) - v) <= 1e-14 * abs(v) else n
            for o, n, v in zip(old, new, values, strict=True)
        ]
    if new != old:
        edits.set(element, attr, " ".join(new))


def _set_mass(link: ET.Element, mass: float, edits: _Edits, where: str) -> tuple[float, float]:
    inertial = link.find("inertial")
    element = None if inertial is None else inertial.find("mass")
    if inertial is None or element is None:
        raise UrdfError(f"{where}: the link has no <inertial>; add one to give it a mass")
    old = float(element.get("value", "0"))
    if old <= 0:
        raise UrdfError(
            f"{where}: the link's mass is {old:g} kg, so its inertia cannot be scaled; "
            "give it an <inertial> with a mass and an inertia first"
        )
    _set_numbers(element, "value", np.array([mass]), edits)
    inertia = inertial.find("inertia")
    if inertia is not None:
        _write_tensor(inertia, inertia_tensor(inertia) * (mass / old), edits)
    return old, mass


def _write_tensor(inertia: ET.Element, tensor: np.ndarray, edits: _Edits) -> None:
    for key in INERTIA_KEYS:
        _set_numbers(inertia, key, np.array([tensor[inertia_index(key)]]), edits)


def _rotation(origin: ET.Element | None) -> np.ndarray:
    rpy = xyz(origin, "rpy")
    return np.asarray(pin.rpy.rpyToMatrix(*rpy))


def _set_length(
    link: ET.Element,
    joint: ET.Element,
    children: list[ET.Element],
    length: float,
    mode: str,
    edits: _Edits,
    where: str,
) -> tuple[float, float]:
    """Stretch (axial) or scale (uniform) a link so that its next joint sits at ``length``."""
    offset = xyz(joint.find("origin"))
    old = float(np.linalg.norm(offset))
    if old == 0:
        raise UrdfError(
            f"{where}: the link's next joint {joint.get('name')!r} sits at its origin "
            "(length 0 m), so there is no length to scale"
        )
    s = length / old
    d = offset / old

    def move(p: np.ndarray) -> np.ndarray:
        return s * p if mode == "uniform" else p + (s - 1.0) * (p @ d) * d

    for child in children:
        origin = child.find("origin")
        if origin is not None and "xyz" in origin.attrib:  # else it sits at the link origin
            _set_numbers(origin, "xyz", move(xyz(origin)), edits)
    inertial = link.find("inertial")
    if inertial is not None:
        origin = inertial.find("origin")
        if origin is not None and "xyz" in origin.attrib:
            _set_numbers(origin, "xyz", move(xyz(origin)), edits)
        inertia = inertial.find("inertia")
        if inertia is not None:
            tensor = inertia_tensor(inertia)
            if mode == "uniform":
                tensor = s**2 * tensor
            else:
                di = _rotation(origin).T @ d
                sigma = 0.5 * np.trace(tensor) * np.eye(3) - tensor
                stretch = np.eye(3) + (s - 1.0) * np.outer(di, di)
                sigma = stretch @ sigma @ stretch
                tensor = np.trace(sigma) * np.eye(3) - sigma
            _write_tensor(inertia, tensor, edits)
    for shape in [*link.findall("visual"), *link.findall("collision")]:
        origin = shape.find("origin")
        if origin is not None and "xyz" in origin.attrib:
            _set_numbers(origin, "xyz", move(xyz(origin)), edits)
        _scale_geometry(shape.find("geometry"), _rotation(origin).T @ d, s, mode, edits)
    return old, length


def _scale_geometry(
    geometry: ET.Element | None, d: np.ndarray, s: float, mode: str, edits: _Edits
) -> None:
    """Geometry sizes for a length change; ``d`` is the link direction in the shape's frame."""
    if geometry is None:
        return
    along = np.abs(d) > _ALIGNED  # which local axis (if any) is the link direction
    for shape in geometry:
        tag = shape.tag
        if tag == "box" and "size" in shape.attrib:
            factor = np.full(3, s) if mode == "uniform" else np.where(along, s, 1.0)
            _set_numbers(shape, "size", xyz(shape, "size") * factor, edits)
        elif tag in ("cylinder", "capsule"):
            if mode == "uniform" or along[2]:
                _scale_number(shape, "length", s, edits)
            if mode == "uniform":
                _scale_number(shape, "radius", s, edits)
        elif mode == "uniform" and tag == "sphere":
            _scale_number(shape, "radius", s, edits)
        elif mode == "uniform" and tag == "mesh":
            scale = xyz(shape, "scale") if "scale" in shape.attrib else np.ones(3)
            _set_numbers(shape, "scale", scale * s, edits)


def _scale_number(element: ET.Element, attr: str, s: float, edits: _Edits) -> None:
    if attr in element.attrib:
        _set_numbers(element, attr, np.array([float(element.get(attr, "0")) * s]), edits)


def _check_output(text: str, out: Path, outcome: str) -> None:
    """The edited text passes the safety checks and Pinocchio parses it."""
    try:
        parse_urdf(text.encode("utf-8"), out)
    except UrdfError as exc:
        raise UrdfError(f"the edited URDF would be invalid, {outcome}: {exc}") from exc
    try:
        pin.buildModelFromXML(text)
    except Exception as exc:  # urdfdom's errors surface as several exception types
        raise UrdfError(f"{out}: Pinocchio cannot parse the edited URDF, {outcome}: "
                        f"{exc}") from exc


__all__ = ["EDITABLE_FIELDS", "LENGTH_MODES", "edit_document", "edit_urdf", "parse_changes"]
