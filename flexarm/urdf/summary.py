"""What a URDF describes: :func:`urdf_summary` and its text, :func:`format_summary`.

:func:`urdf_summary` reads a URDF with yourdfpy (optional extra ``urdf``), after the
checks of :mod:`flexarm.urdf.safety`, and reports its joints, links, masses, inertias,
link lengths (:mod:`flexarm.urdf.chain`) and the kinematic chain; ``flexarm urdf show``
(:mod:`flexarm.cli.urdf`) prints it.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from flexarm.errors import UrdfError, missing_dependency
from flexarm.urdf.chain import INERTIA_KEYS, check_tip, inertia_index, link_length, next_joint
from flexarm.urdf.safety import UrdfDocument, read_urdf


def urdf_summary(path: str | Path, end_effector: str | None = None) -> dict[str, Any]:
    """What a URDF describes: joints, links, masses, inertias, link lengths, the chain.

    Read with yourdfpy after the checks of :mod:`flexarm.urdf.safety`.

    Args:
        path: the URDF file.
        end_effector: the tip link for link lengths and the chain; default
            :func:`default_tip`.

    Returns:
        A JSON-ready dict: ``file``, ``robot``, ``links`` (``name``, ``mass`` [kg],
        ``com`` [m] and ``inertia`` [kg·m²] in the inertial frame (``inertia_rpy``
        [rad]), ``length`` [m], ``next_joint``), ``joints`` (``name``, ``type``,
        ``parent``, ``child``, ``xyz`` [m], ``rpy`` [rad], ``axis``), ``end_effector``,
        ``chain`` (the non-fixed joints from the root to the end effector), ``serial``
        (every non-fixed joint is on the chain) and ``total_mass`` [kg].

    Raises:
        UrdfError: the file fails a check, yourdfpy cannot read it, yourdfpy is not
            importable (a broken install), or the end effector is unknown.
    """
    doc = read_urdf(path)
    tip = check_tip(doc, end_effector)
    robot = _yourdfpy_robot(doc)
    links = []
    for link in robot.links:
        inertial = link.inertial
        entry: dict[str, Any] = {"name": link.name, "mass": 0.0, "com": None, "inertia": None}
        if inertial is not None and inertial.mass is not None:
            origin = np.eye(4) if inertial.origin is None else np.asarray(inertial.origin)
            tensor = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(inertial.inertia)
            entry.update(
                mass=float(inertial.mass),
                com=origin[:3, 3].tolist(),
                inertia_rpy=_rpy(origin),
                inertia={k: float(tensor[inertia_index(k)]) for k in INERTIA_KEYS},
            )
        entry["next_joint"] = next_joint(doc, link.name, tip)
        entry["length"] = link_length(doc, link.name, tip)
        links.append(entry)
    joints = []
    for joint in robot.joints:
        origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin)
        joints.append(
            {
                "name": joint.name,
                "type": joint.type,
                "parent": joint.parent,
                "child": joint.child,
                "xyz": origin[:3, 3].tolist(),
                "rpy": _rpy(origin),
                "axis": None if joint.type == "fixed" or joint.axis is None
                else np.asarray(joint.axis, dtype=float).tolist(),
            }
        )
    chain = [j for j in doc.path_to(tip) if doc.joint_type(j) != "fixed"]
    moving = [j for j in doc.joints if doc.joint_type(j) != "fixed"]
    return {
        "file": str(doc.path),
        "robot": robot.name,
        "links": links,
        "joints": joints,
        "end_effector": tip,
        "chain": chain,
        "serial": len(chain) == len(moving),
        "total_mass": float(sum(entry["mass"] for entry in links)),
    }


def _rpy(transform: np.ndarray) -> list[float]:
    """Roll, pitch, yaw [rad] of a 4x4 transform (no ``-0``)."""
    return (np.asarray(pin.rpy.matrixToRpy(transform[:3, :3])) + 0.0).tolist()


def _yourdfpy_robot(doc: UrdfDocument) -> Any:
    """yourdfpy's model of a checked document (parsed from the checked text)."""
    try:
        import yourdfpy
    except ImportError as exc:
        raise UrdfError(f"URDF summaries: {missing_dependency('yourdfpy', exc)}") from exc
    try:
        urdf = yourdfpy.URDF.load(
            io.BytesIO(doc.text.encode("utf-8")),
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
        )
    except Exception as exc:  # a third-party parser on untrusted input
        raise UrdfError(f"{doc.path}: yourdfpy cannot read this URDF: {exc}") from exc
    return urdf.robot


def format_summary(summary: Mapping[str, Any]) -> str:
    """A :func:`urdf_summary` as text for a terminal."""
    chain = summary["chain"]
    lines = [
        f"robot {summary['robot']!r} ({summary['file']})",
        f"chain: {' -> '.join(chain) if chain else '(no moving joint)'} "
        f"({len(chain)} joints{'' if summary['serial'] else '; other moving joints branch off'})",
        f"end effector: {summary['end_effector']}; total mass {summary['total_mass']:.6g} kg",
        "",
        f"{'link':<24} {'mass [kg]':>10} {'length [m]':>11}  "
        "centre of mass [m]        inertia ixx iyy izz ixy ixz iyz [kg·m²]",
    ]
    for link in summary["links"]:
        length = "-" if link["length"] is None else f"{link['length']:.6g}"
        if link["inertia"] is None:
            com = inertia = "-"
        else:
            com = " ".join(f"{v:.4g}" for v in link["com"])
            inertia = " ".join(
                f"{link['inertia'][k]:.4g}" for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
            )
        lines.append(f"{link['name']:<24} {link['mass']:>10.6g} {length:>11}  {com:<25} {inertia}")
    lines += ["", f"{'joint':<24} {'type':<10} parent -> child, origin xyz [m] rpy [rad], axis"]
    for joint in summary["joints"]:
        xyz = " ".join(f"{v:.6g}" for v in joint["xyz"])
        rpy = " ".join(f"{v:.6g}" for v in joint["rpy"])
        axis = ""
        if joint["axis"] is not None:
            axis = ", axis " + " ".join(f"{v:.4g}" for v in joint["axis"])
        lines.append(
            f"{joint['name']:<24} {joint['type']:<10} {joint['parent']} -> {joint['child']}, "
            f"xyz {xyz} rpy {rpy}{axis}"
        )
    return "\n".join(lines)


__all__ = ["format_summary", "urdf_summary"]
