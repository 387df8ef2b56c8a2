"""Loading an arm: a URDF file, checked, edited and locked, as a Pinocchio model and an Arm.

Any serial arm of revolute (or continuous) joints loads (:func:`load_arm`, docs/arms.md):
fixed joints and side branches of fixed joints are allowed, other joint types only when
locked. The file is read once and checked by :mod:`flexarm.urdf.safety` (no DTD, capped
sizes, physical inertias, mesh paths inside the allowed folders) before Pinocchio parses
that same text. The note's arm is a space robot: gravity is off unless asked for. The
URDFs flexarm ships are named ``flexarm:NAME`` (:func:`shipped_urdf`, :func:`urdf_path`).
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from flexarm.arm import Arm
from flexarm.errors import UrdfError
from flexarm.urdf.edit import edit_document
from flexarm.urdf.safety import UrdfDocument, read_urdf, resolve_mesh

#: The note's arm, with point masses at the distal link ends (README.md, "The note, made
#: precise", "Arm").
DEFAULT_URDF = "two_link_planar.urdf"

_REVOLUTE = {"JointModelRZ", "JointModelRY", "JointModelRX", "JointModelRevoluteUnaligned"}
#: Joint types an arm may have (others only when locked); continuous joints become
#: revolute joints with a ±1e9 rad range (same dynamics, one angle per joint).
ARM_JOINT_TYPES = ("revolute", "continuous", "fixed")
_CONTINUOUS_RANGE = "1e9"  # rad
#: Standard gravity [m/s²] along −z when ``load_arm(gravity=True)`` (Pinocchio's default).
STANDARD_GRAVITY = 9.81


#: The prefix that names data flexarm ships: ``"flexarm:three_link_planar"`` is the shipped
#: ``three_link_planar.urdf`` wherever flexarm is installed (:func:`urdf_path`).
SHIPPED_PREFIX = "flexarm:"


def shipped_urdf(name: str = DEFAULT_URDF) -> Path:
    """Path of a URDF shipped with flexarm (``urdf/`` of the source tree).

    Args:
        name: file name, e.g. ``"two_link_planar.urdf"`` or ``"two_link_planar_rod.urdf"``;
            the ``.urdf`` suffix may be left out (``"three_link_planar"``).

    Raises:
        UrdfError: no shipped URDF has that name.
    """
    folder = resources.files("flexarm") / "urdf" / "files"
    file_name = name if name.endswith(".urdf") else f"{name}.urdf"
    path = Path(str(folder / file_name))
    if "/" in name or "\\" in name or not path.is_file():
        available = sorted(p.stem for p in Path(str(folder)).glob("*.urdf"))
        raise UrdfError(f"no shipped URDF named {name!r}; available: {', '.join(available)}")
    return path


def shipped_urdf_names() -> tuple[str, ...]:
    """Names of the shipped URDFs, as ``flexarm:NAME`` takes them (file stems)."""
    folder = Path(str(resources.files("flexarm") / "urdf" / "files"))
    return tuple(sorted(p.stem for p in folder.glob("*.urdf")))


def urdf_path(urdf: str | Path | None, relative_to: Path | None = None) -> Path:
    """The file a URDF reference names: a path, or ``flexarm:NAME`` for a shipped URDF.

    Args:
        urdf: ``None`` (the note's arm), ``"flexarm:NAME"`` (:func:`shipped_urdf`, e.g.
            ``"flexarm:three_link_planar"``), or a path.
        relative_to: the folder a relative path is relative to (a scenario file's
            folder); default the working directory.

    Raises:
        UrdfError: ``flexarm:NAME`` names no shipped URDF.
    """
    if urdf is None:
        return shipped_urdf()
    if isinstance(urdf, str) and urdf.startswith(SHIPPED_PREFIX):
        return shipped_urdf(urdf[len(SHIPPED_PREFIX):])
    path = Path(urdf)
    if relative_to is not None and not path.is_absolute():
        path = relative_to / path
    return path


def load_arm(
    urdf: str | Path | None = None,
    end_effector: str | None = None,
    *,
    gravity: bool | Sequence[float] = False,
    package_dirs: Iterable[str | Path] = (),
    allow_outside: bool = False,
    locked_joints: Mapping[str, float] | Iterable[str] | None = None,
    link_changes: Mapping[str, float] | None = None,
) -> Arm:
    """Load a serial revolute arm from a URDF into Pinocchio.

    Args:
        urdf: path of the URDF, or ``"flexarm:NAME"`` for a URDF flexarm ships
            (:func:`urdf_path`); ``None`` loads the note's arm (``urdf/two_link_planar.urdf``).
        end_effector: name of the frame whose origin is the end effector (a link, or any
            Pinocchio frame); ``None`` takes the last link moved by the last joint (the
            tip link of the shipped URDFs, ``tool0`` of a UR5).
        gravity: ``False`` (default, the note's space robot), ``True`` for standard
            gravity −9.81 m/s² along the world z axis, or a vector ``[gx, gy, gz]`` [m/s²].
            With gravity on, ``Arm.terms(q, dq).h`` includes g(q).
        package_dirs: folders that hold the packages of ``package://`` mesh paths (the
            folder *containing* the package folder, as for ROS). The URDF's own folder is
            always searched.
        allow_outside: accept mesh paths that resolve outside the URDF's folder and the
            package directories (refused by default: an untrusted URDF could otherwise
            make an animation embed any file of the disk).
        locked_joints: joints to freeze, by name, with Pinocchio's
            ``buildReducedModel``: a mapping name -> position [rad or m], or just names
            (held at 0). Use it for the fingers (prismatic) of a gripper.
        link_changes: link masses and lengths to change before loading,
            ``{"link2.mass": 2.0, "link1.length": 3.0}`` [kg, m], exactly as
            ``flexarm urdf edit`` changes them (:func:`flexarm.urdf.edit.edit_document`;
            lengths towards ``end_effector`` if it is a link); nothing is written.

    Returns:
        The arm.

    Raises:
        UrdfError: the file is missing, unsafe or malformed (:mod:`flexarm.urdf.safety`);
            a joint is neither revolute, continuous nor fixed (and not locked); the
            actuated joints do not form one chain; a joint moves no mass; the
            end-effector frame does not exist (the message lists the frames that do) or
            does not move; a mesh path is a URL or outside the allowed folders; a
            package directory does not exist; ``gravity`` is not a 3-vector; a link
            change names no link or field, or its value is not > 0.
    """
    g = _gravity_vector(gravity)
    path = urdf_path(urdf)
    dirs = tuple(Path(d).expanduser() for d in package_dirs)
    for folder in dirs:
        if not folder.is_dir():
            raise UrdfError(f"package_dirs: {str(folder)!r} is not a folder")
    doc = read_urdf(path)
    if link_changes:
        doc = edit_document(doc, link_changes, end_effector=end_effector)
    locked = _locked(doc, locked_joints)
    for name, joint in doc.joints.items():
        kind = doc.joint_type(name)
        if kind not in ARM_JOINT_TYPES and name not in locked:
            raise UrdfError(
                f"{path}: joint {name!r} is {kind}; only revolute, continuous and fixed "
                "joints are supported (freeze others with locked_joints=)"
            )
        mimic = joint.find("mimic")
        if mimic is not None and kind != "fixed" and name not in locked:
            # urdfdom reads <mimic> but Pinocchio's default model ignores it: the joint
            # would silently become a free one
            raise UrdfError(
                f"{path}: joint {name!r} mimics joint {mimic.get('joint')!r}; flexarm drives "
                "every joint by its own motor through its own spring, so a coupled joint "
                f"cannot be modelled (freeze it with locked_joints=[{name!r}])"
            )
    xml = _pinocchio_xml(doc, dirs, allow_outside)
    try:
        model = pin.buildModelFromXML(xml)
    except Exception as exc:  # urdfdom's errors surface as several exception types
        raise UrdfError(f"{path}: Pinocchio cannot parse this URDF: {exc}") from exc
    if locked:
        model = _lock(model, locked, path)
    _check_chain(model, doc, path)
    frame = _end_effector(model, end_effector, path)
    model.gravity.linear[:] = g
    return Arm(model, path, frame, package_dirs=dirs, urdf_xml=xml)


def _locked(
    doc: UrdfDocument, locked_joints: Mapping[str, float] | Iterable[str] | None
) -> dict[str, float | None]:
    """Locked joints by name -> position (None: held at 0), names checked."""
    if locked_joints is None:
        return {}
    if isinstance(locked_joints, str):
        locked_joints = [locked_joints]
    if isinstance(locked_joints, Mapping):
        locked: dict[str, float | None] = {}
        for key, value in locked_joints.items():
            try:
                locked[str(key)] = float(value)
            except (TypeError, ValueError):
                raise UrdfError(
                    f"{doc.path}: locked_joints: {key!r} must be a position in rad or m, "
                    f"got {value!r}"
                ) from None
    else:
        locked = {str(name): None for name in locked_joints}
    for name, value in locked.items():
        if name not in doc.joints:
            raise UrdfError(
                f"{doc.path}: locked_joints: no joint named {name!r}; joints are: "
                f"{', '.join(doc.joints)}"
            )
        if doc.joint_type(name) == "fixed":
            raise UrdfError(f"{doc.path}: locked_joints: joint {name!r} is already fixed")
        if value is not None and not np.isfinite(value):
            raise UrdfError(f"{doc.path}: locked_joints: {name!r} must be finite, got {value}")
    return locked


def _pinocchio_xml(doc: UrdfDocument, package_dirs: tuple[Path, ...], allow_outside: bool) -> str:
    """The checked text for Pinocchio: continuous joints as revolute, meshes absolute.

    Unchanged files (no continuous joint, no mesh) pass through verbatim.
    """
    meshes = [(name, m) for name, link in doc.links.items() for m in link.iter("mesh")]
    continuous = [j for j in doc.joints if doc.joint_type(j) == "continuous"]
    if not meshes and not continuous:
        return doc.text
    root = copy.deepcopy(doc.root)
    links = {link.get("name"): link for link in root.findall("link")}
    for name, link in links.items():
        for mesh in link.iter("mesh"):
            resolved = resolve_mesh(
                mesh.get("filename", ""), doc.path.parent, package_dirs, allow_outside,
                where=f"{doc.path}: link {name!r}: ",
            )
            mesh.set("filename", str(resolved))
    for joint in root.findall("joint"):
        if joint.get("type") == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit")
            limit.set("lower", "-" + _CONTINUOUS_RANGE)
            limit.set("upper", _CONTINUOUS_RANGE)
            limit.attrib.setdefault("effort", _CONTINUOUS_RANGE)
            limit.attrib.setdefault("velocity", _CONTINUOUS_RANGE)
    return ET.tostring(root, encoding="unicode")


def _lock(model: pin.Model, locked: dict[str, float | None], path: Path) -> pin.Model:
    """The model with the locked joints frozen (``pin.buildReducedModel``)."""
    q_ref = pin.neutral(model)
    ids = []
    for name, value in locked.items():
        j = model.getJointId(name)
        ids.append(j)
        if value is not None:
            if model.nqs[j] != 1:
                raise UrdfError(
                    f"{path}: locked_joints: {name!r} has {model.nqs[j]} coordinates; "
                    "give it by name only (held at its neutral configuration)"
                )
            q_ref[model.idx_qs[j]] = value
    return pin.buildReducedModel(model, ids, q_ref)


def _check_chain(model: pin.Model, doc: UrdfDocument, path: Path) -> None:
    """Revolute joints in one chain, each moving some mass, M(q) positive definite."""
    if model.nq == 0:
        raise UrdfError(f"{path}: the URDF has no actuated joint")
    for j in range(1, model.njoints):
        shortname = model.joints[j].shortname()
        if shortname not in _REVOLUTE:
            raise UrdfError(
                f"{path}: joint {model.names[j]!r} is {shortname}; only revolute joints "
                "(and fixed ones) are supported"
            )
        if model.parents[j] != j - 1:
            raise UrdfError(
                f"{path}: joint {model.names[j]!r} hangs off {model.names[model.parents[j]]!r}, "
                "not the previous joint; only serial chains are supported"
            )
    for j in range(1, model.njoints):
        if sum(model.inertias[k].mass for k in range(j, model.njoints)) <= 0.0:
            name = model.names[j]
            child = doc.joint_child(name) if name in doc.joints else name
            raise UrdfError(
                f"{path}: joint {name!r} moves no mass: link {child!r} and the links after "
                "it have no <inertial> (M(q) would be singular)"
            )
    q = 0.4 + 0.7 * np.arange(model.nq)  # a generic configuration (q = 0 is often singular)
    M = pin.crba(model, model.createData(), q)
    M = np.triu(M) + np.triu(M, 1).T
    eig = np.linalg.eigvalsh(M)
    if not eig[0] > 1e-12 * max(eig[-1], 1.0):
        raise UrdfError(
            f"{path}: M(q) is singular at q = {np.round(q, 3).tolist()} rad (smallest "
            f"eigenvalue {eig[0]:.3g} kg·m²): some joint moves only mass on its own axis; "
            "give the links after it an <inertial> with a positive-definite inertia"
        )


def _end_effector(model: pin.Model, name: str | None, path: Path) -> str:
    """The end-effector frame: the given one (checked) or the last link of the chain."""
    frames = [f.name for f in model.frames[1:]]
    last = model.njoints - 1
    if name is None:
        moved = [f for f in model.frames if f.parentJoint == last]
        links = [f.name for f in moved if f.type == pin.FrameType.BODY]
        return links[-1] if links else moved[-1].name
    if not model.existFrame(name):
        raise UrdfError(f"{path}: no frame named {name!r}; frames are: {', '.join(frames)}")
    if model.frames[model.getFrameId(name)].parentJoint == 0:
        raise UrdfError(
            f"{path}: frame {name!r} is fixed to the base (no joint moves it); choose a "
            f"frame of the chain: {', '.join(f.name for f in model.frames if f.parentJoint)}"
        )
    return name


def _gravity_vector(gravity: bool | Sequence[float]) -> np.ndarray:
    """The gravity acceleration [m/s²] of ``load_arm(gravity=...)``."""
    if gravity is True:
        return np.array([0.0, 0.0, -STANDARD_GRAVITY])
    if gravity is False or gravity is None:
        return np.zeros(3)
    try:
        g = np.asarray(gravity, dtype=float)
    except (TypeError, ValueError):
        g = np.full(1, np.nan)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise UrdfError(
            f"gravity must be True, False or [gx, gy, gz] in m/s², got {gravity!r}"
        )
    return g
