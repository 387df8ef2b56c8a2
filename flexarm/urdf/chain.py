"""The kinematic chain of a URDF document: its tip, each link's next joint and length.

**Link length.** The length of a link is the distance from its frame origin (where its
parent joint sits) to its *next joint*: the child joint on the way to the end effector
(the chain's tip link, or the ``end_effector`` given), or its only child joint. For the
note's arm, ``link1.length`` is the origin of ``joint2`` (4.5 m) and ``link2.length``
that of the fixed ``tool_joint`` to the end-effector frame (4.5 m). Read by the summary
(:mod:`flexarm.urdf.summary`) and the editor (:mod:`flexarm.urdf.edit`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from flexarm.errors import UrdfError
from flexarm.urdf.safety import UrdfDocument

#: The entries of an inertia tensor, as URDF names them.
INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def default_tip(doc: UrdfDocument) -> str:
    """The chain's tip link: the last link (file order) behind the most non-fixed joints."""
    depth = {
        link: sum(doc.joint_type(j) != "fixed" for j in doc.path_to(link)) for link in doc.links
    }
    deepest = max(depth.values())
    return [link for link in doc.links if depth[link] == deepest][-1]


def next_joint(doc: UrdfDocument, link: str, tip: str) -> str | None:
    """The joint that ends ``link``: its child joint towards ``tip``, or its only child joint."""
    on_path = [j for j in doc.path_to(tip) if doc.joint_parent(j) == link]
    if on_path:
        return on_path[0]
    children = doc.child_joints(link)
    return children[0] if len(children) == 1 else None


def xyz(element: ET.Element | None, attr: str = "xyz") -> np.ndarray:
    """The three numbers of an ``xyz``-like attribute (zeros when absent)."""
    if element is None or attr not in element.attrib:
        return np.zeros(3)
    return np.array([float(v) for v in element.attrib[attr].split()])


def link_parameters(doc: UrdfDocument, end_effector: str | None = None) -> dict[str, float]:
    """The parameters :func:`flexarm.urdf.edit.edit_urdf` can change, with their values in the file.

    ``LINK.mass`` [kg] of every link with a positive mass and ``LINK.length`` [m] of
    every link whose next joint (towards ``end_effector`` if it is a link, else
    :func:`default_tip`) sits at a non-zero distance; for the note's arm link1 and link2
    mass and length.
    """
    tip = arm_tip(doc, end_effector)
    values: dict[str, float] = {}
    for name, link in doc.links.items():
        mass = link.find("inertial/mass")
        if mass is not None and float(mass.get("value", "0")) > 0:
            values[f"{name}.mass"] = float(mass.get("value", "0"))
        length = link_length(doc, name, tip)
        if length:
            values[f"{name}.length"] = length
    return values


def link_length(doc: UrdfDocument, link: str, tip: str) -> float | None:
    """Length [m] of a link (module docstring), None if it has no next joint."""
    joint = next_joint(doc, link, tip)
    if joint is None:
        return None
    return float(np.linalg.norm(xyz(doc.joints[joint].find("origin"))))


def check_tip(doc: UrdfDocument, end_effector: str | None) -> str:
    """The tip link: ``end_effector`` (a link of the file), or :func:`default_tip`."""
    if end_effector is None:
        return default_tip(doc)
    if end_effector not in doc.links:
        raise UrdfError(
            f"{doc.path}: no link named {end_effector!r}; links are: {', '.join(doc.links)}"
        )
    return end_effector


def arm_tip(doc: UrdfDocument, end_effector: str | None) -> str:
    """The tip for an arm's end-effector frame: that link, or else the default tip.

    ``load_arm`` accepts any Pinocchio frame as the end effector and checks it itself.
    """
    return end_effector if end_effector in doc.links else default_tip(doc)


def inertia_index(key: str) -> tuple[int, int]:
    """The (row, column) of an inertia entry such as ``ixy`` in the 3 x 3 tensor."""
    axes = {"x": 0, "y": 1, "z": 2}
    return axes[key[1]], axes[key[2]]
