"""Self-contained HTML animations of a run: the arm moving along its path, in meshcat.

:func:`write_html` turns a :class:`~flexarm.result.SimulationResult` into one HTML file
that opens offline in any browser and plays with meshcat's animation controls (play,
pause, reset, time scrubber, playback rate). The scene shows

* the arm's visual geometry from its URDF, placed by Pinocchio (``buildGeomFromUrdf`` and
  :class:`pinocchio.visualize.MeshcatVisualizer`); a URDF without visuals gets a fallback
  drawn from the kinematic chain (cylinders between successive joint origins, a disc at
  each joint, a sphere at the end effector);
* the desired path (green) and the end-effector trace (black) as lines, and the desired
  point p_d(t) as a moving green ball;
* the joint elasticity: a thin red pointer per joint at the motor-side angle, drawn
  beside the link at q with the deflection exaggerated, at angle q + s (q_m − q); the
  scale s is printed in the legend (the note's nominal arm deflects by 0.015 rad at the
  95th percentile, 0.07 rad at most).

How the file stays self-contained: meshcat's ``static_html()`` normally asks meshcat's
ZMQ server for the scene, and meshcat 0.3.2's server binds its HTTP file server on *all*
network interfaces (``tornado`` ``listen(port)`` without an address; measured with
``ss -ltnp``: ``0.0.0.0:7000`` and ``[::]:7000``). flexarm starts no server: the
:class:`meshcat.Visualizer` is given an in-memory window (:class:`_OfflineWindow`) that
records each command, msgpack-encoded as meshcat's client would send it to the server
(floats in single precision), and whose
``static_html()`` assembles the page the server would: meshcat's ``main.min.js`` inlined,
then the commands replayed. The commands are embedded as base64 and decoded with
``atob`` (the server's page fetches one ``data:`` URL per command instead). Opening the
file requests nothing but the file itself and two 5x5 GIFs written out as ``data:`` URLs
in the stylesheet of meshcat's control panel (dat.GUI). No process, no socket, nothing to
shut down.

Size: one key frame per ``1/fps`` s of playback (``speed`` simulated seconds per playback
second), only moving objects animated, floats packed in single precision (≈ 7 digits:
sub-millimetre on a 10 m arm). The note's 60 s run at 30 fps is about 2 MB.
"""

from __future__ import annotations

import base64
import html
import math
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from flexarm.arm import Arm
from flexarm.errors import ExportError, missing_dependency
from flexarm.output.results import atomic_path
from flexarm.result import SimulationResult

#: Target of the automatic deflection scale: the 95th percentile of |q_m − q| is drawn
#: at about this angle [rad] (≈ 14°), on a 1-2-5 scale of whole factors >= 1.
DEFLECTION_TARGET = 0.25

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
#: At ~0.7 kB per key frame (docs/animation.md) this is a 70 MB page, about what a
#: browser still plays smoothly; the limit stops a mistyped fps from filling memory.
MAX_FRAMES = 100_000


@dataclass(frozen=True)
class AnimationInfo:
    """What :func:`write_html` wrote.

    Attributes:
        path: the HTML file.
        frames: number of key frames.
        fps: key frames per second of playback [1/s].
        speed: simulated seconds per second of playback.
        duration_s: playback length [s].
        deflection_scale: the factor s of the motor pointers, drawn at q + s (q_m − q).
        fallback_geometry: True if the URDF had no visuals and the chain was drawn instead.
        size_bytes: size of the file [bytes].
    """

    path: Path
    frames: int
    fps: float
    speed: float
    duration_s: float
    deflection_scale: float
    fallback_geometry: bool
    size_bytes: int


def write_html(
    result: SimulationResult,
    arm: Arm,
    path: str | Path,
    fps: float = 30.0,
    speed: float = 1.0,
    *,
    deflection_scale: float | None = None,
    title: str | None = None,
) -> AnimationInfo:
    """Write a self-contained HTML animation of a run (meshcat, offline, no server).

    Args:
        result: the simulated run; ``result.q`` and ``result.qm`` must have ``arm.nq``
            columns.
        arm: the arm that was simulated (its URDF supplies the geometry).
        path: the HTML file to write (atomically; parent folders are created).
        fps: key frames per second of playback [1/s], > 0; the run is resampled to it.
        speed: simulated seconds per second of playback, > 0 (2.0 plays twice as fast).
        deflection_scale: factor s of the motor pointers, drawn at q + s (q_m − q); > 0.
            ``None`` picks a 1-2-5 factor that draws the 95th percentile of the
            deflection at about :data:`DEFLECTION_TARGET` rad.
        title: first line of the legend; default names the controller and the run length.

    Returns:
        What was written (frames, the deflection scale used, the file size).

    Raises:
        ExportError: meshcat does not import (a broken install), a bad
            argument, a result that does not fit the arm, a URDF whose visuals cannot be
            loaded, or a file that cannot be written; the message names the file.
    """
    path = Path(path)
    where = f"cannot write the animation {path}"
    page, frames, fps, speed, scale, fallback = _page(
        result, arm, fps, speed, deflection_scale, title, where
    )
    with atomic_path(path) as tmp:
        try:
            tmp.write_text(page, encoding="utf-8")
        except OSError as exc:
            raise ExportError(f"{where}: {exc}") from exc
    return AnimationInfo(
        path=path,
        frames=frames,
        fps=fps,
        speed=speed,
        duration_s=(frames - 1) / fps,
        deflection_scale=scale,
        fallback_geometry=fallback,
        size_bytes=path.stat().st_size,
    )


def html_page(
    result: SimulationResult,
    arm: Arm,
    fps: float = 30.0,
    speed: float = 1.0,
    *,
    deflection_scale: float | None = None,
    title: str | None = None,
) -> str:
    """The page :func:`write_html` writes, as a string (for a notebook's inline display).

    Arguments and errors as for :func:`write_html` (the messages say "cannot build the
    animation" instead of naming a file).
    """
    page, *_ = _page(result, arm, fps, speed, deflection_scale, title,
                     "cannot build the animation")
    return page


def _page(
    result: SimulationResult,
    arm: Arm,
    fps: float,
    speed: float,
    deflection_scale: float | None,
    title: str | None,
    where: str,
) -> tuple[str, int, float, float, float, bool]:
    """(page, frames, fps, speed, deflection scale, fallback geometry) of a run."""
    fps = _positive(fps, "fps", "frames/s", where)
    speed = _positive(speed, "speed", "simulated s per playback s", where)
    if deflection_scale is not None:
        deflection_scale = _positive(deflection_scale, "deflection_scale", "(a factor)", where)
    times, q, qm, p_d = _resample(result, arm, fps, speed, where)
    modules = _import_meshcat(where)
    page, scale, fallback = _scene_html(
        modules, arm, result, times, q, qm, p_d, fps, speed, deflection_scale, title, where
    )
    return page, len(times), fps, speed, scale, fallback


def check_animation(
    arm: Arm, path: str | Path, duration: float, fps: float = 30.0, speed: float = 1.0
) -> None:
    """Everything :func:`write_html` would refuse that is known before the run.

    ``fps`` and ``speed`` in range, the key frames of a ``duration`` s run within
    :data:`MAX_FRAMES`, meshcat importable, and the URDF's visuals (meshes included)
    loadable: a command that simulates and then animates calls this first, so that a bad
    mesh is refused before the run and before any output is written or replaced.

    Raises:
        ExportError: as :func:`write_html`, naming the file.
    """
    where = f"cannot write the animation {Path(path)}"
    fps = _positive(fps, "fps", "frames/s", where)
    speed = _positive(speed, "speed", "simulated s per playback s", where)
    _check_frames(duration, fps, speed, where)
    _import_meshcat(where)
    _visual_model(arm, where)


def _frame_count(span: float, fps: float, speed: float) -> float:
    """How many key frames :func:`frame_times` gives over ``span`` s.

    Both ends and every ``speed / fps`` s; infinite where the count is beyond any float
    (a span of 1e10 s at an fps / speed of 1e300).
    """
    step = speed / fps
    frames = span / step + 1e-9 if step > 0 else math.inf
    return math.floor(frames) + 1 if math.isfinite(frames) else math.inf


def _check_frames(span: float, fps: float, speed: float, where: str) -> None:
    """The key frames of ``span`` s within :data:`MAX_FRAMES`.

    Raises:
        ExportError: too many key frames.
    """
    frames = _frame_count(span, fps, speed)
    if frames > MAX_FRAMES:
        count = (f"{frames}" if frames < 1e15 else
                 f"{frames:.3g}" if math.isfinite(frames) else "over 1.8e308")
        raise ExportError(
            f"{where}: {span:g} s at fps = {fps:g} and speed = {speed:g} is {count} key "
            f"frames; at most {MAX_FRAMES} (lower fps or raise speed)")


def frame_times(t: np.ndarray, fps: float, speed: float) -> np.ndarray:
    """Simulated times [s] of the key frames: from t[0] every ``speed / fps`` s up to t[-1]."""
    step = speed / fps
    return t[0] + step * np.arange(int(_frame_count(t[-1] - t[0], fps, speed)))


def deflection_scale_for(deflection: np.ndarray) -> float:
    """The automatic factor s of the motor pointers (see :data:`DEFLECTION_TARGET`).

    Args:
        deflection: joint deflections q_m − q [rad], any shape.

    Returns:
        The largest of 1, 2, 5, 10, 20, 50, ... that draws the 95th percentile of
        |q_m − q| at no more than :data:`DEFLECTION_TARGET` rad; 1 for a rigid run.
    """
    typical = float(np.percentile(np.abs(deflection), 95)) if deflection.size else 0.0
    if typical * 1e6 <= DEFLECTION_TARGET:
        return 1.0
    wanted = DEFLECTION_TARGET / typical
    scale = 1.0
    for decade in range(7):
        for mantissa in (1, 2, 5):
            candidate = mantissa * 10.0**decade
            if candidate <= wanted:
                scale = candidate
    return scale


# --------------------------------------------------------------------------- checks


def _positive(value: Any, name: str, unit: str, where: str) -> float:
    """``value`` as a float, if it is a finite number > 0 (not a string)."""
    number = math.nan
    if not isinstance(value, (str, bytes)):
        try:
            number = float(value)
        except (TypeError, ValueError):
            pass
    if not (math.isfinite(number) and number > 0):
        raise ExportError(f"{where}: {name} must be a finite number > 0 {unit}, got {value!r}")
    return number


def _resample(
    result: SimulationResult, arm: Arm, fps: float, speed: float, where: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """q, q_m and p_d linearly interpolated at :func:`frame_times`."""
    t = np.asarray(result.t, dtype=float)
    n, m = arm.nq, arm.task.dim
    arrays = {"q": result.q, "qm": result.qm, "p_d": result.p_d}
    widths = {"q": n, "qm": n, "p_d": m}
    if t.ndim != 1 or t.size == 0:
        raise ExportError(f"{where}: the result has no samples (t has shape {t.shape})")
    if not (np.isfinite(t).all() and np.all(np.diff(t) > 0)):
        raise ExportError(f"{where}: the result's times t must be finite and increase strictly")
    for name, arr in arrays.items():
        arr = np.asarray(arr)
        if arr.shape != (t.size, widths[name]):
            raise ExportError(
                f"{where}: result.{name} has shape {arr.shape}, expected ({t.size}, "
                f"{widths[name]}) for this arm ({n} joints, task {', '.join(arm.task.names)})"
            )
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            raise ExportError(
                f"{where}: result.{name} is not finite at t = {t[np.argmax(bad)]:g} s"
            )
    _check_frames(t[-1] - t[0], fps, speed, where)
    times = frame_times(t, fps, speed)

    def interp(arr: np.ndarray) -> np.ndarray:
        arr = np.asarray(arr, dtype=float)
        return np.column_stack([np.interp(times, t, arr[:, j]) for j in range(arr.shape[1])])

    return times, interp(result.q), interp(result.qm), interp(result.p_d)


@dataclass(frozen=True)
class _Meshcat:
    """The lazily imported meshcat pieces."""

    meshcat: Any
    geometry: Any
    animation: Any
    umsgpack: Any
    pinocchio_visualizer: Any
    main_js: str


def _import_meshcat(where: str) -> _Meshcat:
    try:
        with warnings.catch_warnings():
            # meshcat 0.3.2 imports zmq.eventloop.ioloop, deprecated since pyzmq 17.
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat
            import meshcat.animation
            import meshcat.geometry
            import umsgpack
            from pinocchio.visualize import MeshcatVisualizer
    except ImportError as exc:
        raise ExportError(f"{where}: {missing_dependency('meshcat', exc)}") from exc
    js_path = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    try:
        main_js = js_path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ExportError(f"{where}: meshcat's viewer script is missing: {exc}") from exc
    if "</script" in main_js.lower():
        raise ExportError(f"{where}: {js_path} cannot be inlined (it contains '</script')")
    return _Meshcat(
        meshcat, meshcat.geometry, meshcat.animation, umsgpack, MeshcatVisualizer, main_js
    )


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


def _visual_model(arm: Arm, where: str) -> tuple[pin.GeometryModel, bool]:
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


class _OfflineWindow:
    """A meshcat window that records commands in memory instead of talking to a server.

    It stands in for :class:`meshcat.visualizer.ViewerWindow` (``meshcat.Visualizer``
    only calls ``send`` and ``get_scene``): ``send`` packs a command with msgpack, as the
    server would receive it (floats in single precision), and ``get_scene`` builds the
    page the server's ``static_html()`` would, with the commands replayed from base64
    instead of fetched from ``data:`` URLs, and ``overlay`` (HTML) appended to the body.
    """

    def __init__(self, umsgpack: Any, main_js: str) -> None:
        self._umsgpack = umsgpack
        self._main_js = main_js
        self.commands: list[bytes] = []
        self.overlay = ""
        self.title = "flexarm"

    def send(self, command: Any) -> None:
        self.commands.append(
            self._umsgpack.packb(command.lower(), force_float_precision="single")
        )

    def get_scene(self) -> str:
        blobs = ",\n".join(f'"{base64.b64encode(c).decode("ascii")}"' for c in self.commands)
        return _PAGE.format(
            title=html.escape(self.title),
            main_js=self._main_js,
            commands=blobs,
            overlay=self.overlay,
        )


_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#flexarm-legend {{ position: absolute; left: 12px; top: 12px; max-width: 46em;
  padding: 8px 12px; background: rgba(255, 255, 255, 0.85); border-radius: 4px;
  font: 13px/1.45 sans-serif; color: #222; pointer-events: none; }}
#flexarm-legend .swatch {{ display: inline-block; width: 1.6em; height: 0.35em;
  vertical-align: middle; margin-right: 0.4em; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{main_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var commands = [
{commands}
  ];
  for (var i = 0; i < commands.length; i++) {{
    var text = atob(commands[i]);
    var bytes = new Uint8Array(text.length);
    for (var k = 0; k < text.length; k++) {{ bytes[k] = text.charCodeAt(k); }}
    viewer.handle_command_bytearray(bytes);
  }}
}})();
</script>
{overlay}
</body>
</html>
"""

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


def _scene_html(
    mc: _Meshcat,
    arm: Arm,
    result: SimulationResult,
    times: np.ndarray,
    q: np.ndarray,
    qm: np.ndarray,
    p_d: np.ndarray,
    fps: float,
    speed: float,
    deflection_scale: float | None,
    title: str | None,
    where: str,
) -> tuple[str, float, bool]:
    """The page, the deflection scale used and whether the fallback geometry was drawn."""
    model = arm.model
    visuals, fallback = _visual_model(arm, where)
    reach = _reach(arm)
    pointers = _pointers(arm, reach)
    frames = _kinematics(arm, visuals, q, p_d)
    deflection = qm - q
    scale = deflection_scale_for(deflection) if deflection_scale is None else deflection_scale
    centre, radius = _bounding_sphere(frames, pointers, reach)

    window = _OfflineWindow(mc.umsgpack, mc.main_js)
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
    return vis.static_html(), float(scale), fallback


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
