"""The meshcat scene of an animation: the arm, its paths and pointers, recorded offline.

:func:`scene_html` draws a run (resampled by :mod:`flexarm.output.animation`) into a
:class:`meshcat.Visualizer` and returns the page. The arm's visual geometry comes from its
URDF, placed by Pinocchio (``buildGeomFromUrdf``); a URDF without visuals gets a fallback
drawn from the kinematic chain.

The page is recorded offline, without meshcat's server (:mod:`flexarm.output.offline`).
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from flexarm.arm import Arm
from flexarm.errors import ExportError
from flexarm.output.offline import Meshcat, OfflineWindow
from flexarm.result import SimulationResult

_LINK_RGBA = (0.20, 0.45, 0.80, 1.0)  # the shipped URDFs' link blue
_JOINT_RGBA = (0.35, 0.35, 0.35, 1.0)
_TIP_RGBA = (0.95, 0.55, 0.10, 1.0)
_POINTER_COLOR = 0xD62728  # red
_DESIRED_COLOR = 0x2CA02C  # green
_TRACE_COLOR = 0x111111  # near black
_FOV_DEG = 75.0  # meshcat's default camera (THREE.PerspectiveCamera(75, ...))
_MARGIN = 1.05  # bounding-sphere margin of the camera framing
_ROOT = "flexarm"  # meshcat node holding the whole scene, shifted to centre it
_TINY = 1e-9


# --------------------------------------------------------------------------- geometry


def _chain(arm: Arm) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Per joint j = 1..n: (j, local rotation axis, link vector to the next joint) [m].

    The link vector of the last joint points to the end-effector frame. Both are in the
    joint's own frame.
    """
    model = arm.model
    data = model.createData()
    q0 = pin.neutral(model)
    ee = model.frames[model.getFrameId(arm.end_effector)]
    out = []
    for j in range(1, model.njoints):
        J = pin.computeJointJacobian(model, data, q0, j)
        axis = J[3:, model.joints[j].idx_v].copy()
        axis /= np.linalg.norm(axis)
        if j + 1 < model.njoints:
            link = model.jointPlacements[j + 1].translation.copy()
        elif ee.parentJoint == j:
            link = ee.placement.translation.copy()
        else:
            link = np.zeros(3)
        out.append((j, axis, link))
    return out


def _reach(arm: Arm) -> float:
    """Length of the kinematic chain [m] (base to end effector); 1 m if it is degenerate."""
    model = arm.model
    total = float(np.linalg.norm(model.jointPlacements[1].translation))
    total += sum(float(np.linalg.norm(link)) for _, _, link in _chain(arm))
    return total if total > _TINY else 1.0


def _frame_aligning(direction: np.ndarray, along: str) -> np.ndarray:
    """A rotation matrix whose ``along`` axis ('x' or 'z') points along ``direction``."""
    u = direction / np.linalg.norm(direction)
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    v = np.cross(u, helper)
    v /= np.linalg.norm(v)
    w = np.cross(u, v)
    if along == "x":
        return np.column_stack([u, v, w])
    return np.column_stack([v, w, u])


def _fallback_visuals(arm: Arm) -> pin.GeometryModel:
    """Visual geometry from the kinematic chain, for a URDF without visual elements."""
    try:
        import coal
    except ImportError:  # Pinocchio < 3.4 ships the same shapes as hppfcl
        import hppfcl as coal

    model = arm.model
    reach = _reach(arm)
    r = 0.015 * reach
    geom = pin.GeometryModel()

    def add(name: str, joint: int, placement: pin.SE3, shape: Any, rgba: tuple) -> None:
        try:  # Pinocchio >= 3: (name, parent_joint, placement, geometry)
            obj = pin.GeometryObject(name, joint, placement, shape)
        except TypeError:  # older bindings: (name, parent_joint, geometry, placement)
            obj = pin.GeometryObject(name, joint, shape, placement)
        obj.meshColor = np.array(rgba)
        geom.addGeometryObject(obj)

    def cylinder(name: str, joint: int, start: np.ndarray, vector: np.ndarray) -> None:
        length = float(np.linalg.norm(vector))
        if length > _TINY:
            placement = pin.SE3(_frame_aligning(vector, "z"), start + vector / 2)
            add(name, joint, placement, coal.Cylinder(r, length), _LINK_RGBA)

    cylinder("base_to_joint1", 0, np.zeros(3), model.jointPlacements[1].translation)
    for j, axis, link in _chain(arm):
        name = model.names[j]
        disc = pin.SE3(_frame_aligning(axis, "z"), np.zeros(3))
        add(f"{name}_disc", j, disc, coal.Cylinder(2.0 * r, 3.0 * r), _JOINT_RGBA)
        cylinder(f"{name}_link", j, np.zeros(3), link)
    frame = model.frames[model.getFrameId(arm.end_effector)]
    add("end_effector_ball", frame.parentJoint, frame.placement, coal.Sphere(2.0 * r), _TIP_RGBA)
    return geom


def visual_model(arm: Arm, where: str) -> tuple[pin.GeometryModel, bool]:
    """The URDF's visuals, or the chain fallback if it has none (flag True)."""
    try:
        # the checked text of load_arm: mesh paths already resolved and kept inside the
        # URDF's folder and package directories (flexarm.urdf.safety)
        visuals = pin.buildGeomFromUrdfString(arm.model, arm.urdf_xml, pin.GeometryType.VISUAL)
    except (RuntimeError, ValueError, OSError) as exc:
        raise ExportError(
            f"{where}: cannot load the visuals of {arm.urdf}: {_loader_message(str(exc))}"
        ) from exc
    if visuals.ngeoms == 0:
        return _fallback_visuals(arm), True
    return visuals, False


def _loader_message(text: str) -> str:
    """The mesh loader's reason without its C++ location.

    coal reports ``From file: .../assimp.cpp in function: void
    coal::internal::Loader::load(const std::string&) at line: 91 message: Could not load
    resource PATH <assimp's reason> Hint: the mesh directory may be wrong.`` over
    several lines; the user needs the file and assimp's reason (the path is already
    checked to exist, so the hint misleads).
    """
    text = " ".join(text.split())
    match = re.search(r"\bmessage:\s*(.*)$", text)
    if match:
        text = match.group(1)
    text = re.sub(r"\s*Hint: the mesh directory may be wrong\.?", "", text)
    match = re.match(r"Could not load resource (\S+)\s*(.*)$", text)
    if match:
        path, reason = match.groups()
        text = f"mesh {path}: {reason.rstrip('.') or 'cannot be read'}"
    return text


# --------------------------------------------------------------------------- the page


_OVERLAY = """<div id="flexarm-legend">
<b>{title}</b><br>
<span class="swatch" style="background:#2ca02c"></span>desired path, green ball: desired
point p<sub>d</sub>(t)<br>
<span class="swatch" style="background:#111111"></span>end-effector trace<br>
<span class="swatch" style="background:#d62728"></span>motor-side pointer per joint at
q + {scale:g}&middot;(q<sub>m</sub> &minus; q): joint deflection exaggerated &times;{scale:g}
(largest |q<sub>m</sub> &minus; q| = {max_deflection:.3g} rad)<br>
<span id="flexarm-time">t = {t0:.2f} s</span> &middot; {speed:g}&times; real time &middot;
play, pause, scrub: Animations (top right) &middot; drag to orbit, scroll to zoom
</div>
<script>
(function () {{
  var t0 = {t0!r}, speed = {speed!r};
  var animator = viewer.animator;
  viewer.gui.open();
  if (viewer.gui.__folders.Scene) {{ viewer.gui.__folders.Scene.close(); }}
  var match = /(?:^#|&)t=([0-9.eE+-]+)/.exec(window.location.hash);
  if (match) {{
    animator.pause();
    animator.seek((parseFloat(match[1]) - t0) / speed);
    animator.display_progress((parseFloat(match[1]) - t0) / speed);
  }}
  var label = document.getElementById("flexarm-time");
  function tick() {{
    var clip = 0;
    for (var i = 0; i < animator.actions.length; i++) {{
      clip = Math.max(clip, animator.actions[i].time);
    }}
    label.textContent = "t = " + (t0 + clip * speed).toFixed(2) + " s";
    requestAnimationFrame(tick);
  }}
  tick();
  window.flexarmReady = true;
}})();
</script>"""


@dataclass(frozen=True)
class _Pointer:
    """The motor-side pointer of joint ``joint``, in that joint's frame.

    Attributes:
        joint: Pinocchio joint index (1..n).
        axis: unit rotation axis in the joint frame.
        local: 4x4 pose of the pointer (a box along its x) at zero deflection.
        length: pointer length [m].
    """

    joint: int
    axis: np.ndarray
    local: np.ndarray
    length: float


def _pointers(arm: Arm, reach: float) -> list[_Pointer]:
    """One pointer per joint: along its link (across the axis), lifted along the axis.

    The pointer's z is the joint axis, so turning it about z turns it about the joint. A
    link along its own axis (or of zero length) gets a pointer 0.3 reach long across it.
    """
    out = []
    for j, axis, link in _chain(arm):
        across = link - axis * float(axis @ link)
        length = 0.6 * float(np.linalg.norm(across))
        if length < 0.05 * reach:
            across, length = _frame_aligning(axis, "z")[:, 0], 0.3 * reach
        x = across / np.linalg.norm(across)
        local = np.eye(4)
        local[:3, :3] = np.column_stack([x, np.cross(axis, x), axis])
        local[:3, 3] = x * length / 2 + axis * 0.04 * reach
        out.append(_Pointer(j, axis, local, length))
    return out


@dataclass(frozen=True)
class _Frames:
    """Link-side kinematics at every key frame (N frames).

    Attributes:
        joints: world poses of the joint frames oMi, (N, njoints, 4, 4).
        visuals: world poses of the visual geometries oMg, (N, ngeoms, 4, 4).
        tip: end-effector position [m], (N, 3).
        desired: desired position [m], (N, 3): the tip with its task rows replaced by p_d.
    """

    joints: np.ndarray
    visuals: np.ndarray
    tip: np.ndarray
    desired: np.ndarray


def _kinematics(arm: Arm, visuals: pin.GeometryModel, q: np.ndarray, p_d: np.ndarray) -> _Frames:
    model = arm.model
    data, visual_data = model.createData(), pin.GeometryData(visuals)
    ee = model.getFrameId(arm.end_effector)
    joints = np.empty((len(q), model.njoints, 4, 4))
    poses = np.empty((len(q), visuals.ngeoms, 4, 4))
    tip = np.empty((len(q), 3))
    for k, qk in enumerate(q):
        pin.forwardKinematics(model, data, qk)
        pin.updateGeometryPlacements(model, data, visuals, visual_data)
        joints[k] = [data.oMi[j].homogeneous for j in range(model.njoints)]
        poses[k] = [visual_data.oMg[g].homogeneous for g in range(visuals.ngeoms)]
        tip[k] = pin.updateFramePlacement(model, data, ee).translation
    desired = tip.copy()
    desired[:, list(arm.task.rows)] = p_d
    return _Frames(joints, poses, tip, desired)


def _bounding_sphere(
    frames: _Frames, pointers: list[_Pointer], reach: float
) -> tuple[np.ndarray, float]:
    """Centre and radius [m] of everything drawn over the run (joints, tips, paths)."""
    points = [frames.tip, frames.desired, frames.joints[:, :, :3, 3].reshape(-1, 3)]
    for p in pointers:
        origin, rotation = frames.joints[:, p.joint, :3, 3], frames.joints[:, p.joint, :3, :3]
        points.append(origin + p.length * (rotation @ p.local[:3, 0]))
    cloud = np.concatenate(points)
    centre = (cloud.min(axis=0) + cloud.max(axis=0)) / 2
    radius = max(float(np.linalg.norm(cloud - centre, axis=1).max()), 0.1 * reach)
    return centre, radius * _MARGIN + 0.05 * reach


def scene_html(
    mc: Meshcat,
    arm: Arm,
    result: SimulationResult,
    times: np.ndarray,
    q: np.ndarray,
    qm: np.ndarray,
    p_d: np.ndarray,
    fps: float,
    speed: float,
    scale: float,
    title: str | None,
    where: str,
) -> tuple[str, bool]:
    """The page, and whether the fallback geometry was drawn.

    The motor pointers are drawn at q + s (q_m − q) with s = ``scale``.
    """
    model = arm.model
    visuals, fallback = visual_model(arm, where)
    reach = _reach(arm)
    pointers = _pointers(arm, reach)
    frames = _kinematics(arm, visuals, q, p_d)
    deflection = qm - q
    centre, radius = _bounding_sphere(frames, pointers, reach)

    window = OfflineWindow(mc.umsgpack, mc.main_js)
    vis = mc.meshcat.Visualizer(window=window)
    scene = vis[_ROOT]  # everything of ours, shifted so that orbiting turns about its centre
    shift = np.eye(4)
    shift[:3, 3] = -centre
    scene.set_transform(shift)
    for helper in ("/Grid", "/Axes"):  # meshcat's floor grid and axes: at the world origin
        vis[helper].set_property("position", (-centre).tolist())
    vis["/Background"].set_property("top_color", [0.98, 0.98, 0.98])
    vis["/Background"].set_property("bottom_color", [0.80, 0.80, 0.82])
    _place_camera(vis, arm, radius)

    viz = mc.pinocchio_visualizer(model, None, visuals)
    viz.initViewer(viewer=scene)
    viz.loadViewerModel(rootNodeName="arm")
    moving = [  # geometry fixed to the base keeps the placement loadViewerModel gave it
        (viz.getViewerNodeName(obj, pin.GeometryType.VISUAL), g, np.diag([*obj.meshScale, 1.0]))
        for g, obj in enumerate(visuals.geometryObjects)
        if obj.parentJoint != 0
    ]
    g_ = mc.geometry
    width = 0.012 * reach
    for p in pointers:
        scene[f"elasticity/{model.names[p.joint]}"].set_object(
            g_.Box([p.length, width, width]), g_.MeshPhongMaterial(color=_POINTER_COLOR)
        )
    scene["paths/desired"].set_object(_line(g_, frames.desired, _DESIRED_COLOR))
    scene["paths/trace"].set_object(_line(g_, frames.tip, _TRACE_COLOR))
    scene["paths/desired_point"].set_object(
        g_.Sphere(0.02 * reach), g_.MeshPhongMaterial(color=_DESIRED_COLOR)
    )

    def poses(k: int) -> Iterator[tuple[str, np.ndarray]]:
        """Node name and pose of every moving object at frame k."""
        for name, g, scaling in moving:
            yield name, frames.visuals[k, g] @ scaling
        for p in pointers:
            turn = np.eye(4)  # q_m drawn at q + s (q_m − q): a turn about the joint axis
            turn[:3, :3] = pin.exp3(p.axis * (scale * deflection[k, model.idx_qs[p.joint]]))
            yield f"elasticity/{model.names[p.joint]}", frames.joints[k, p.joint] @ turn @ p.local

    for name, pose in poses(0):  # the still picture before playing (or of a 1-sample run)
        scene[name].set_transform(pose)
    scene["paths/desired_point"].set_property("position", frames.desired[0].tolist())
    if len(times) > 1:
        anim = mc.animation.Animation(default_framerate=fps)
        for k in range(len(times)):
            with anim.at_frame(scene, k) as frame:
                for name, pose in poses(k):
                    frame[name].set_transform(pose)
                frame["paths/desired_point"].set_property(
                    "position", "vector3", frames.desired[k].tolist()
                )
        vis.set_animation(anim, play=True, repetitions=1)

    window.title = title or _default_title(result, times)
    window.overlay = _OVERLAY.format(
        title=html.escape(window.title),
        scale=scale,
        max_deflection=float(np.abs(deflection).max()) if deflection.size else 0.0,
        t0=float(times[0]),
        speed=float(speed),
    )
    return vis.static_html(), fallback


def _line(g_: Any, points: np.ndarray, color: int) -> Any:
    return g_.Line(
        g_.PointsGeometry(points.T.astype(np.float32)),
        g_.LineBasicMaterial(color=color, linewidth=2),
    )


def _place_camera(vis: Any, arm: Arm, radius: float) -> None:
    """Frame the bounding sphere: above a planar arm's plane, tilted 20°; else oblique."""
    rows = arm.task.rows
    if len(rows) == 2:
        normal = np.zeros(3)
        normal[3 - sum(rows)] = 1.0  # the coordinate missing from the task rows
        tilt = np.zeros(3)
        tilt[rows[1]] = -1.0
        view = math.cos(math.radians(20)) * normal + math.sin(math.radians(20)) * tilt
    else:
        view = np.array([1.0, -1.0, 0.8]) / np.linalg.norm([1.0, -1.0, 0.8])
    distance = radius / math.sin(math.radians(_FOV_DEG / 2))
    x, y, z = (view * distance).tolist()
    # meshcat's camera sits in /Cameras/default/rotated, which maps three.js's y-up
    # coordinates (x, y, z) onto the world's z-up ones as (x, -z, y).
    camera = vis["/Cameras/default/rotated/<object>"]
    camera.set_property("position", [x, z, -y])
    camera.set_property("far", max(100.0, 4.0 * distance))


def _default_title(result: SimulationResult, times: np.ndarray) -> str:
    span = float(times[-1] - times[0])
    return f"flexarm: {result.controller} controller, {span:g} s run"
