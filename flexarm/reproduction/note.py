"""The note's published numbers, and the overlays drawn for its arm.

The note tests robustness on one arm, the two-link space arm of
``urdf/two_link_planar.urdf`` (README.md, "The note, made precise", "Arm"), at two joint
stiffnesses, and prints the fuzzy controller's overshoot at both (Figs. 7 and 10). Those
numbers mean something only for that arm: ``flexarm sweep-report`` passes
:func:`note_overlay` to the sweep report, which draws them (:func:`note_marks`) only when
:func:`is_note_arm` says the sweep ran on it, and :mod:`.claims` checks our runs against
them. The sweep report itself knows nothing of the note.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from flexarm.load import load_arm, shipped_urdf

#: The two plants of the note's robustness test (Sec. V): stiffness k [N·m/rad] -> label.
NOTE_STIFFNESS = {500.0: "note: nominal, k = 500", 200.0: "note: uncertain, k = 200"}
#: The note's fuzzy overshoot [m] at its two stiffnesses k [N·m/rad] (Figs. 7 and 10).
NOTE_FUZZY_OVERSHOOT = {500.0: 0.089, 200.0: 0.108}


def is_note_arm(definition: Mapping[str, Any]) -> bool:
    """Whether a sweep ran on the note's own arm, so that the note's numbers apply.

    True when the base scenario's ``[arm]`` is the note's arm and no variation changes it:

    * ``arm.urdf`` absent (the default, :func:`flexarm.load.shipped_urdf`) or a file with
      exactly the shipped file's content (the repository's ``urdf/two_link_planar.urdf``);
    * no ``arm.links`` changes, no locked joints, no ``arm.end_effector`` other than the
      default frame;
    * gravity off: absent, ``false`` or a zero vector (the note's arm is a space robot);
    * no varied path under ``arm.`` (a link mass or length sweep changes the arm).

    Args:
        definition: a sweep's definition, as :meth:`flexarm.sweep.SweepSpec.definition`
            returns it and the results store keeps it (``base``: the base scenario as
            plain data, ``source``: where its relative paths resolve, ``variations``).
    """
    arm = definition.get("base", {}).get("arm", {})
    if any(str(v.get("path", "")).startswith("arm.") for v in definition.get("variations", [])):
        return False
    if arm.get("links") or arm.get("locked_joints") or not _gravity_off(arm.get("gravity")):
        return False
    if "urdf" in arm and not _is_shipped_urdf(_resolve(definition, str(arm["urdf"]))):
        return False
    if "end_effector" in arm:
        return bool(arm["end_effector"] == load_arm().end_effector)
    return True


def _gravity_off(value: Any) -> bool:
    """Whether an ``arm.gravity`` value (absent, a bool or [gx, gy, gz]) means no gravity."""
    if value is None or value is False:
        return True
    return isinstance(value, list) and all(g == 0 for g in value)


def _resolve(definition: Mapping[str, Any], relative: str) -> Path:
    """A path of the base scenario, resolved as :meth:`flexarm.scenario.Scenario.resolve`."""
    from flexarm.sweep.spec import source_path

    path = Path(relative)
    source = source_path(str(definition.get("source", "")))
    if not path.is_absolute() and source is not None:
        path = source.parent / path
    return path


def _is_shipped_urdf(path: Path) -> bool:
    """Whether ``path`` holds exactly the note's shipped URDF (False if unreadable)."""
    try:
        return path.read_bytes() == shipped_urdf().read_bytes()
    except OSError:
        return False


def note_marks(axes: Sequence[Any], paths: Sequence[str], metric: str,
               controllers: Sequence[str], definition: Mapping[str, Any],
               fuzzy_color: str | None = None) -> None:
    """Draw the note's two plants on stiffness axes, and its fuzzy overshoot there.

    On every axis whose parameter is ``joints.stiffness``: dashed vertical lines at the
    note's k = 500 and 200 N·m/rad (:data:`NOTE_STIFFNESS`) and, for the overshoot
    metric of a sweep with the fuzzy controller on linear joints, the note's overshoots
    (:data:`NOTE_FUZZY_OVERSHOOT`) as stars. Call it only for a sweep on the note's arm
    (:func:`is_note_arm`).

    Args:
        axes: matplotlib axes, one per entry of ``paths``.
        paths: the parameter (dotted scenario path) on each axis's x axis.
        metric: the plotted metric (a key of ``metrics.json``).
        controllers: the controllers plotted on these axes (stars only with ``fuzzy``).
        definition: the sweep's definition (its base scenario's joint model).
        fuzzy_color: the colour of the fuzzy controller's curve, for the stars.
    """
    linear = definition["base"].get("joints", {}).get("model", "linear") == "linear"
    for ax, path in zip(axes, paths, strict=False):
        if path != "joints.stiffness":
            continue
        for k, label in NOTE_STIFFNESS.items():
            ax.axvline(k, color="0.4", ls="--", lw=1)
            ax.text(k, 0.98, f" {label}", transform=ax.get_xaxis_transform(), rotation=90,
                    va="top", ha="right", fontsize=7, color="0.3")
        if metric == "overshoot_m" and "fuzzy" in controllers and linear:
            ks = list(NOTE_FUZZY_OVERSHOOT)
            ax.plot(ks, [NOTE_FUZZY_OVERSHOOT[k] for k in ks], "*", color=fuzzy_color,
                    mec="k", ms=13, label="note: fuzzy (Figs. 7, 10)")


def note_overlay(axes: Sequence[Any], paths: Sequence[str], metric: str,
                 controllers: Sequence[str], definition: Mapping[str, Any],
                 fuzzy_color: str | None = None) -> None:
    """The sweep report's overlay of the note (:data:`flexarm.sweep.report.Overlay`).

    :func:`note_marks` on a sweep of the note's own arm (:func:`is_note_arm`), nothing on
    any other: another arm's plots carry no number of the note.
    """
    if is_note_arm(definition):
        note_marks(axes, paths, metric, controllers, definition, fuzzy_color)
