"""HTML animations: self-contained, small, no server, right geometry; played in Chromium.

The browser test drives headless Chromium through the DevTools protocol over
``--remote-debugging-pipe`` (file descriptors 3 and 4, NUL-terminated JSON; Python's
standard library only, no TCP port). It records every request the page makes (``Network``
events, and ``Fetch`` interception that fails anything but the file itself), every console
error and uncaught exception (``Runtime``, ``Log``), and takes screenshots
(``Page.captureScreenshot``) whose pixels must show the arm's links, at two different
times of the animation, in two different places.
"""

from __future__ import annotations

import base64
import fcntl
import io
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import umsgpack  # meshcat's msgpack (a core dependency), to decode the embedded scene
from html_urls import urls_in

import flexarm.output.scene as scene
from flexarm import FuzzyAdaptiveController, load_arm, simulate, square
from flexarm.errors import ExportError
from flexarm.output.animation import deflection_scale_for, frame_times, write_html
from flexarm.result import SimulationResult

ROOT = Path(__file__).resolve().parents[2]

# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def nominal_run(nominal):
    return simulate(nominal, FuzzyAdaptiveController(), square())


@pytest.fixture(scope="module")
def short_run(nominal):
    return simulate(nominal, FuzzyAdaptiveController(), square(), duration=3.0)


@pytest.fixture(scope="module")
def nominal_html(nominal_run, arm, tmp_path_factory):
    path = tmp_path_factory.mktemp("anim") / "nominal.html"
    started = time.perf_counter()
    info = write_html(nominal_run, arm, path)
    return path, info, time.perf_counter() - started


SPATIAL_URDF = """<?xml version="1.0"?>
<robot name="spatial_no_visuals">
  <link name="base"/>
  <joint name="yaw" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.5"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/>
  </joint>
  <link name="l1"><inertial><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="shoulder" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/>
  </joint>
  <link name="l2"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="elbow" type="revolute">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="1 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/>
  </joint>
  <link name="l3"><inertial><origin xyz="0.4 0 0"/><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="tool" type="fixed">
    <parent link="l3"/><child link="tip"/><origin xyz="0.8 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
"""


@pytest.fixture(scope="module")
def spatial(tmp_path_factory):
    """A 3-DOF spatial arm without visual elements, and a made-up 4 s run of it."""
    path = tmp_path_factory.mktemp("urdf") / "spatial.urdf"
    path.write_text(SPATIAL_URDF)
    arm = load_arm(path, "tip")
    t = np.linspace(0.0, 4.0, 401)
    q = np.column_stack([0.8 * np.sin(t), 0.3 + 0.2 * t, -0.5 * t])
    qm = q + 0.02 * np.sin(3 * t)[:, None]
    return arm, _result(arm, t, q, qm)


def _result(arm, t, q, qm):
    """A SimulationResult with only what an animation reads filled in meaningfully."""
    m = arm.task.dim
    position = np.array([arm.forward_kinematics(qk) for qk in q])
    zeros = np.zeros_like(q)
    return SimulationResult(
        t=t, q=q, dq=zeros, qm=qm, dqm=zeros, tau=zeros,
        y=np.hstack([position, np.zeros((t.size, m))]), y_ref=np.zeros((t.size, 2 * m)),
        p_d=position + 0.01, v_d=np.zeros((t.size, m)), z=np.zeros((t.size, 0)), logs={},
        task_names=arm.task.names, controller="made-up", wall_time_s=0.0, rhs_evaluations=0,
    )


def _commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a page, decoded."""
    block = html.split("var commands = [", 1)[1].split("];", 1)[0]
    blobs = re.findall(r'"([A-Za-z0-9+/=]+)"', block)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


# ----------------------------------------------------------------------------- no browser


def test_frame_times_subsample_the_run_to_the_playback_rate():
    t = np.linspace(0.0, 60.0, 6001)
    assert frame_times(t, 30.0, 1.0).size == 1801
    fast = frame_times(t, 30.0, 2.0)
    assert fast.size == 901 and fast[1] == pytest.approx(2.0 / 30.0) and fast[-1] == 60.0
    assert frame_times(t, 7.0, 1.0)[-1] <= 60.0  # never extrapolates past the run


def test_automatic_deflection_scale_is_a_1_2_5_factor():
    assert deflection_scale_for(np.full(100, 0.01)) == 20.0  # 0.25 rad / 0.01 rad = 25
    assert deflection_scale_for(np.full(100, 0.05)) == 5.0
    assert deflection_scale_for(np.zeros(100)) == 1.0  # a rigid run is drawn as it is
    assert deflection_scale_for(np.full(100, 1.0)) == 1.0  # never shrinks a deflection


def test_html_makes_no_request_of_any_kind(nominal_html):
    path, _, _ = nominal_html
    page = path.read_text(encoding="utf-8")

    class Tags(HTMLParser):
        def __init__(self):
            super().__init__()
            self.found = []

        def handle_starttag(self, tag, attrs):
            self.found.append((tag, dict(attrs)))

    tags = Tags()
    tags.feed(page)
    assert {t for t, _ in tags.found} <= {"html", "head", "meta", "title", "style", "body",
                                          "div", "script", "b", "br", "span", "sub"}
    for tag, attrs in tags.found:  # no src=, href=, srcset=, ... anywhere
        assert not {"src", "href", "srcset", "data", "poster", "action"} & set(attrs), tag
    styles = re.findall(r"<style>(.*?)</style>", page, flags=re.S)
    assert styles and not any(re.search(r"url\(|@import|@font-face", s) for s in styles)
    # Every URL-like string in the file: the XHTML namespace (an identifier for
    # createElementNS, never fetched) and meshcat's default websocket address inside
    # Viewer.connect(), which the page never calls (a live viewer's index.html does).
    urls = urls_in(page)
    assert urls == {"http://www.w3.org/1999/xhtml", "ws://${location.host}"}
    assert ".connect(" not in page.split("var viewer = new MeshCat.Viewer", 1)[1]
    assert "fetch(" not in page.split("var viewer = new MeshCat.Viewer", 1)[1]


def test_60_s_run_at_30_fps_is_well_under_10_mb(nominal_html):
    path, info, seconds = nominal_html
    size = path.stat().st_size
    print(f"\n60 s nominal run at 30 fps: {size / 1e6:.2f} MB, {info.frames} frames, "
          f"exported in {seconds:.2f} s")
    assert info.frames == 1801 and info.duration_s == pytest.approx(60.0)
    assert info.size_bytes == size
    assert path.stat().st_mode & 0o777 == 0o644  # readable by others: it is meant to be shared
    assert size < 10e6, f"{size / 1e6:.2f} MB"
    assert size < 4e6, f"{size / 1e6:.2f} MB: the budget of this design is ~2 MB"


def test_scene_is_the_urdf_arm_and_pointers_show_the_scaled_deflection(nominal_html, nominal_run):
    path, info, _ = nominal_html
    commands = _commands(path.read_text(encoding="utf-8"))
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    for name in ("base_link_0", "link1_0", "link1_1", "link2_0", "link2_1", "end_effector_0"):
        assert f"/meshcat/flexarm/arm/visuals/{name}" in objects
    assert {"/meshcat/flexarm/elasticity/joint1", "/meshcat/flexarm/elasticity/joint2",
            "/meshcat/flexarm/paths/desired", "/meshcat/flexarm/paths/trace"} <= objects
    assert not info.fallback_geometry and info.deflection_scale == 10.0
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert "/meshcat/flexarm/arm/visuals/base_link_0" not in clips  # fixed to the base
    assert all(c["fps"] == 30.0 for c in clips.values())

    def yaw(path_, k):  # rotation about z [rad] of an animated node at frame k
        (track,) = [t for t in clips[path_]["tracks"] if t["name"] == ".quaternion"]
        x, y, z, w = track["keys"][k]["value"]
        assert abs(x) < 1e-6 and abs(y) < 1e-6  # planar arm: rotations about z only
        return 2 * np.arctan2(z, w)

    k = 600  # frame 600 is t = 20 s, sample 2000 of the 100 Hz result
    q, qm = nominal_run.q[2000], nominal_run.qm[2000]
    link1 = yaw("/meshcat/flexarm/arm/visuals/link1_1", k)  # the disc: no own rotation
    link2 = yaw("/meshcat/flexarm/arm/visuals/link2_1", k)
    assert link1 == pytest.approx(q[0], abs=1e-6)
    assert link2 == pytest.approx(q[0] + q[1], abs=1e-6)
    # the pointer of joint j is at q_j + s (q_m,j − q_j) relative to the parent link
    pointer1 = yaw("/meshcat/flexarm/elasticity/joint1", k)
    pointer2 = yaw("/meshcat/flexarm/elasticity/joint2", k)
    assert pointer1 - link1 == pytest.approx(10.0 * (qm[0] - q[0]), abs=1e-5)
    assert pointer2 - link2 == pytest.approx(10.0 * (qm[1] - q[1]), abs=1e-5)


def _children() -> set[int]:
    """Pids of this process's children (Linux /proc)."""
    me, kids = os.getpid(), set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == me:
                kids.add(int(entry))
    return kids


def _sockets() -> int:
    count = 0
    for fd in os.listdir("/proc/self/fd"):
        try:
            count += os.readlink(f"/proc/self/fd/{fd}").startswith("socket:")
        except OSError:
            pass
    return count


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_export_starts_no_server_process_and_leaves_nothing_behind(
    short_run, arm, tmp_path, monkeypatch
):
    import meshcat.visualizer

    write_html(short_run, arm, tmp_path / "warm.html")  # meshcat imported, zmq context made
    spawned = []
    real_popen = subprocess.Popen.__init__

    def spy(self, *args, **kwargs):
        spawned.append(args[0] if args else kwargs.get("args"))
        real_popen(self, *args, **kwargs)

    def no_server(*args, **kwargs):
        raise AssertionError("the meshcat server must not be started")

    monkeypatch.setattr(subprocess.Popen, "__init__", spy)
    monkeypatch.setattr(meshcat.visualizer, "start_zmq_server_as_subprocess", no_server)
    kids, sockets = _children(), _sockets()

    write_html(short_run, arm, tmp_path / "ok.html")
    assert (tmp_path / "ok.html").is_file()

    def boom(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(scene, "_place_camera", boom)
    with pytest.raises(RuntimeError, match="boom"):
        write_html(short_run, arm, tmp_path / "failed.html")
    assert not (tmp_path / "failed.html").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.html", "warm.html"]  # no .tmp
    assert spawned == []
    assert _children() == kids
    assert _sockets() == sockets


def test_fallback_geometry_for_a_urdf_without_visuals(spatial, tmp_path):
    arm, result = spatial
    info = write_html(result, arm, tmp_path / "spatial.html", fps=25.0, speed=2.0)
    assert info.fallback_geometry
    assert info.frames == 51  # 4 s at 2x real time, 25 fps: 2 s of playback
    assert info.deflection_scale == 10.0  # 95th percentile of |0.02 sin 3t| ~ 0.02 rad
    commands = _commands((tmp_path / "spatial.html").read_text(encoding="utf-8"))
    objects = {c["path"].rsplit("/", 1)[1] for c in commands if c["type"] == "set_object"}
    assert {"base_to_joint1", "yaw_disc", "yaw_link", "shoulder_disc", "shoulder_link",
            "elbow_disc", "elbow_link", "end_effector_ball"} <= objects
    assert {"yaw", "shoulder", "elbow"} <= objects  # one motor pointer per joint
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    assert len(anim["animations"][0]["clip"]["tracks"][0]["keys"]) == 51


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"fps": 0}, "fps must be a finite number > 0 frames/s, got 0"),
        ({"fps": -30.0}, "fps must be a finite number > 0 frames/s, got -30.0"),
        ({"fps": float("nan")}, "fps must be a finite number > 0"),
        ({"fps": "fast"}, "fps must be a finite number > 0 frames/s, got 'fast'"),
        ({"fps": "30"}, "fps must be a finite number > 0 frames/s, got '30'"),
        ({"speed": 0.0}, "speed must be a finite number > 0 simulated s per playback s"),
        ({"speed": float("inf")}, "speed must be a finite number > 0"),
        ({"deflection_scale": -1.0}, "deflection_scale must be a finite number > 0"),
    ],
)
def test_bad_arguments_raise_export_error_naming_the_file(short_run, arm, tmp_path, kwargs,
                                                          message):
    target = tmp_path / "bad.html"
    with pytest.raises(ExportError, match=re.escape(message)) as err:
        write_html(short_run, arm, target, **kwargs)
    assert str(target) in str(err.value)
    assert not target.exists()


def test_absurd_frame_counts_are_refused_before_anything_is_built(short_run, arm, tmp_path):
    target = tmp_path / "x.html"
    with pytest.raises(ExportError, match=r"3 s at fps = 1e\+06 and speed = 1 is 3000001 key "
                                          r"frames; at most 100000 \(lower fps or raise speed"):
        write_html(short_run, arm, target, fps=1e6)
    assert not target.exists()


def test_cli_animate_refuses_to_replace_a_file_unless_overwrite(tmp_path, capsys):
    from flexarm.cli import main

    page = tmp_path / "run.html"
    argv = ["animate", "--duration", "0.5", "--fps", "10", "--out", str(page)]
    assert main(argv) == 0
    assert "animation: 6 frames at 10 fps" in capsys.readouterr().out
    first = page.read_bytes()
    assert main(argv) == 2
    assert capsys.readouterr().err == f"error: {page} exists; choose another file or --overwrite\n"
    assert page.read_bytes() == first
    assert main([*argv, "--overwrite"]) == 0
    assert main(["animate", "--duration", "0.5", "--out", str(tmp_path)]) == 2
    assert "is a folder; give a file name" in capsys.readouterr().err


def test_cli_simulate_checks_its_html_before_the_run(tmp_path, capsys):
    from flexarm.cli import main

    page = tmp_path / "old.html"
    page.write_text("an earlier animation")
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "0.5", "--out", str(out), "--html", str(page)]) == 2
    assert "old.html exists; choose another file or --overwrite" in capsys.readouterr().err
    assert not out.exists() and page.read_text() == "an earlier animation"
    argv = ["simulate", "--duration", "0.5", "--out", str(out), "--html", str(page), "--overwrite"]
    assert main(argv) == 0
    assert page.read_bytes().startswith(b"<!DOCTYPE html>") and (out / "metrics.json").exists()


def test_unwritable_paths_raise_export_error(short_run, arm, tmp_path):
    (tmp_path / "a_file").write_text("")
    with pytest.raises(ExportError, match=r"cannot write .*a_file/x\.html"):
        write_html(short_run, arm, tmp_path / "a_file" / "x.html")  # parent is a file
    (tmp_path / "a_dir").mkdir()
    with pytest.raises(ExportError, match=r"cannot write .*a_dir"):
        write_html(short_run, arm, tmp_path / "a_dir")  # the destination is a folder
    assert sorted(p.name for p in (tmp_path / "a_dir").iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_dir", "a_file"]


def test_result_that_does_not_fit_the_arm(short_run, spatial, tmp_path):
    arm3, _ = spatial
    with pytest.raises(ExportError, match=r"result\.q has shape \(301, 2\), expected \(301, 3\)"):
        write_html(short_run, arm3, tmp_path / "x.html")
    broken = replace(short_run, qm=np.where(short_run.t[:, None] > 1.0, np.nan, short_run.qm))
    with pytest.raises(ExportError, match=r"result\.qm is not finite at t = 1\.01 s"):
        write_html(broken, load_arm(), tmp_path / "x.html")


def test_urdf_whose_visuals_cannot_be_loaded(spatial, tmp_path):
    _, result = spatial
    broken = SPATIAL_URDF.replace(
        '<link name="tip"/>',
        '<link name="tip"><visual><geometry><mesh filename="missing.stl"/></geometry></visual>'
        "</link>",
    )
    (tmp_path / "broken.urdf").write_text(broken)
    arm = load_arm(tmp_path / "broken.urdf", "tip")
    with pytest.raises(ExportError, match=r"visuals of .*broken\.urdf.*missing\.stl"):
        write_html(result, arm, tmp_path / "x.html")
    assert not (tmp_path / "x.html").exists()


def test_one_sample_is_a_still_picture(short_run, arm, tmp_path):
    still = replace(short_run, t=short_run.t[:1], q=short_run.q[:1], qm=short_run.qm[:1],
                    p_d=short_run.p_d[:1])
    info = write_html(still, arm, tmp_path / "still.html")
    commands = _commands((tmp_path / "still.html").read_text(encoding="utf-8"))
    assert info.frames == 1 and info.duration_s == 0.0
    assert not [c for c in commands if c["type"] == "set_animation"]
    placed = {c["path"] for c in commands if c["type"] == "set_transform"}
    assert "/meshcat/flexarm/arm/visuals/link2_0" in placed


def test_times_must_increase(short_run, arm, tmp_path):
    backwards = replace(short_run, t=short_run.t[::-1].copy())
    with pytest.raises(ExportError, match="times t must be finite and increase strictly"):
        write_html(backwards, arm, tmp_path / "x.html")


def test_missing_meshcat_says_how_to_repair_the_install(short_run, arm, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "meshcat", None)
    with pytest.raises(ExportError, match=r"dependency of flexarm: reinstall flexarm, or pip "
                                          r"install meshcat") as err:
        write_html(short_run, arm, tmp_path / "x.html")
    assert str(tmp_path / "x.html") in str(err.value)


def test_example_writes_the_nominal_animation(tmp_path):
    out = tmp_path / "nominal.html"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, str(ROOT / "examples" / "animate_nominal.py"), str(out)],
                         env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert out.stat().st_size > 1e6 and str(out) in run.stdout


# ----------------------------------------------------------------------------- the browser


#: Where Chromium is when it is not on PATH: Debian's package (apt-get install chromium)
#: puts its wrapper in /usr/bin and the binary in /usr/lib/chromium; other distributions'.
CHROMIUM_PATHS = ("/usr/bin/chromium", "/usr/lib/chromium/chromium", "/usr/bin/chromium-browser",
                  "/snap/bin/chromium", "/usr/bin/google-chrome")


def _chromium() -> str:
    """The headless browser: $CHROMIUM, then PATH, then the usual install paths."""
    chosen = os.environ.get("CHROMIUM")
    if chosen:
        return chosen
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    for path in CHROMIUM_PATHS:
        if os.access(path, os.X_OK):
            return path
    if os.environ.get("CI") == "true":
        pytest.fail("CI must run the browser test: install chromium (apt-get install chromium)")
    pytest.skip("headless Chromium is not installed (apt-get install chromium)")


class DevTools:
    """Chromium's DevTools protocol over --remote-debugging-pipe, standard library only."""

    def __init__(self, binary: str, profile: Path, allowed_file: str):
        self.allowed_file = allowed_file
        self.requests: list[str] = []  # every URL the page asked for
        self.blocked: list[str] = []
        self.errors: list[str] = []  # console errors, exceptions, error log entries
        self.session = None
        self.events: list[str] = []
        self._id = 0
        self._buffer = b""
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()

        def remap():  # the browser reads commands on fd 3 and writes replies on fd 4
            high_r = fcntl.fcntl(to_browser_r, fcntl.F_DUPFD_CLOEXEC, 10)  # clear of 3, 4
            high_w = fcntl.fcntl(from_browser_w, fcntl.F_DUPFD_CLOEXEC, 10)
            os.dup2(high_r, 3)
            os.dup2(high_w, 4)

        flags = [
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={profile}", "--enable-unsafe-swiftshader",  # software WebGL
            "--disable-dev-shm-usage", "--mute-audio", "--hide-scrollbars",
            "--host-resolver-rules=MAP * ~NOTFOUND", "--window-size=1280,720",
            "--remote-debugging-pipe", "about:blank",
        ]
        self.proc = subprocess.Popen(  # preexec_fn: only the two dup2 calls, before exec
            [binary, *flags], preexec_fn=remap, close_fds=False, start_new_session=True,
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        os.close(to_browser_r)
        os.close(from_browser_w)

    def close(self):
        try:
            self.send("Browser.close", timeout=5)
        except (OSError, RuntimeError, TimeoutError):  # it is killed below anyway
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        try:  # the browser's own helpers (zygote, GPU, renderer) share its process group
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait()
        os.close(self._to_browser)
        os.close(self._from_browser)

    def _write(self, method, params, session):
        self._id += 1
        message = {"id": self._id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._to_browser, json.dumps(message).encode() + b"\0")
        return self._id

    def _read(self, deadline):
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._from_browser], [], [], left)[0]:
                raise TimeoutError("no answer from Chromium")
            chunk = os.read(self._from_browser, 1 << 20)
            if not chunk:
                raise RuntimeError("Chromium closed the DevTools pipe")
            self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(raw)

    def send(self, method, params=None, timeout=30.0, session=True):
        ident = self._write(method, params, self.session if session else None)
        deadline = time.monotonic() + timeout
        while True:
            message = self._read(deadline)
            if message.get("id") == ident:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            if "method" in message:
                self._event(message)

    def wait_for(self, condition, timeout=30.0):
        deadline = time.monotonic() + timeout
        while not condition():
            self._event(self._read(deadline))

    def _event(self, message):
        method, params = message.get("method"), message.get("params", {})
        self.events.append(method)
        if method == "Network.requestWillBeSent":
            self.requests.append(params["request"]["url"])
        elif method == "Network.webSocketCreated":
            self.requests.append(params["url"])
        elif method == "Fetch.requestPaused":
            url = params["request"]["url"]
            if url.split("#")[0] == self.allowed_file:
                self._write("Fetch.continueRequest", {"requestId": params["requestId"]},
                            self.session)
            else:
                self.blocked.append(url)
                self._write("Fetch.failRequest", {"requestId": params["requestId"],
                                                  "errorReason": "BlockedByClient"}, self.session)
        elif method == "Runtime.consoleAPICalled" and params["type"] in ("error", "assert"):
            self.errors.append("console: " + " ".join(
                str(a.get("value", a.get("description", ""))) for a in params["args"]))
        elif method == "Runtime.exceptionThrown":
            details = params["exceptionDetails"]
            self.errors.append("exception: " + details.get("exception", {}).get(
                "description", details.get("text", "")))
        elif method == "Log.entryAdded" and params["entry"]["level"] == "error":
            self.errors.append(f"log ({params['entry']['source']}): {params['entry']['text']}")

    def open(self, url):
        self.events = []
        target = self.send("Target.createTarget", {"url": "about:blank"}, session=False)
        attached = self.send("Target.attachToTarget",
                             {"targetId": target["targetId"], "flatten": True}, session=False)
        self.session = attached["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable")
        self.send("Network.emulateNetworkConditions", {
            "offline": True, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1})
        self.send("Fetch.enable", {"patterns": [{"urlPattern": "*"}]})
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": 1280, "height": 720, "deviceScaleFactor": 1, "mobile": False})
        self.send("Page.navigate", {"url": url})
        self.wait_for(lambda: "Page.loadEventFired" in self.events)

    def evaluate(self, expression):
        result = self.send("Runtime.evaluate", {"expression": expression, "awaitPromise": True,
                                                "returnByValue": True})
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def screenshot(self):
        """RGB array (720, 1280, 3) of the page after the next rendered frames."""
        import matplotlib.image

        self.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
        png = base64.b64decode(self.send("Page.captureScreenshot", {"format": "png"})["data"])
        return matplotlib.image.imread(io.BytesIO(png), format="png")[..., :3]


def _link_mask(rgb):
    """Pixels of the link blue (0.20, 0.45, 0.80) under meshcat's Phong lighting."""
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return (b - r > 0.25) & (b - g > 0.15) & (b > 0.35)


def _centroid(mask):
    rows, cols = np.nonzero(mask)
    return np.array([rows.mean(), cols.mean()])


def test_animation_plays_offline_in_headless_chromium(nominal_html, spatial, tmp_path):
    binary = _chromium()
    path, _, _ = nominal_html
    arm3, result3 = spatial
    spatial_html = tmp_path / "spatial.html"
    write_html(result3, arm3, spatial_html)

    shots, texts = {}, {}
    for page, at, later in ((path, 5.0, 35.0), (spatial_html, 0.5, 3.0)):
        url = page.resolve().as_uri()
        browser = DevTools(binary, tmp_path / f"profile-{page.stem}", allowed_file=url)
        try:
            browser.open(f"{url}#t={at}")
            browser.wait_for(lambda b=browser: b.evaluate("window.flexarmReady === true"))
            texts[page.stem] = browser.evaluate(
                "document.getElementById('flexarm-legend').textContent")
            assert browser.evaluate("viewer.animator.actions.length") > 0
            # screenshots of the WebGL canvas alone: overlays hidden
            browser.evaluate("document.getElementById('flexarm-legend').style.display='none';"
                             "viewer.gui.domElement.style.display='none'")
            early = browser.screenshot()
            browser.evaluate(f"viewer.animator.seek({later})")
            late = browser.screenshot()
            shots[page.stem] = (early, late)
            errors, requests, blocked = browser.errors, browser.requests, browser.blocked
        finally:
            browser.close()
        assert browser.proc.poll() is not None
        assert errors == [], errors
        assert blocked == [], blocked
        # The only requests: the file itself, and data: URLs written out in it (dat.GUI's
        # stylesheet in meshcat's main.min.js has two 5x5 GIFs): nothing leaves the file.
        text = page.read_text(encoding="utf-8")
        others = [u for u in requests if u.split("#")[0] != url]
        assert [u for u in others if not (u.startswith("data:") and u in text)] == [], requests
        assert len(others) <= 4, requests

    assert "10·(qm − q)" in texts["nominal"] and "exaggerated ×10" in texts["nominal"]
    for name, (early, late) in shots.items():
        assert early.shape == (720, 1280, 3)
        background = np.median(early.reshape(-1, 3), axis=0)
        assert np.all(background > 0.75), f"{name}: not the light background: {background}"
        links_early, links_late = _link_mask(early), _link_mask(late)
        # the links cover a few thousand pixels; a blank or failed canvas has none
        assert links_early.sum() > 500, f"{name}: {links_early.sum()} link pixels"
        assert links_late.sum() > 500, f"{name}: {links_late.sum()} link pixels"
        # the arm moved between the two times
        moved = np.linalg.norm(_centroid(links_early) - _centroid(links_late))
        assert moved > 20, f"{name}: the links' centroid moved {moved:.1f} px"
        assert (links_early != links_late).sum() > 500


def test_browser_harness_sees_requests_and_errors(tmp_path):
    """The harness above is not blind: a page that reaches out and fails is caught."""
    binary = _chromium()
    page = tmp_path / "bad.html"
    page.write_text('<img src="https://cdn.example/x.png"><script>console.error("boom");'
                    'fetch("http://192.0.2.1/y").catch(() => 0);'
                    'new WebSocket("ws://127.0.0.1:9/"); throw new Error("uncaught")</script>')
    url = page.as_uri()
    browser = DevTools(binary, tmp_path / "profile", allowed_file=url)
    try:
        browser.open(url)
        browser.evaluate("new Promise(r => setTimeout(r, 300))")
    finally:
        browser.close()
    assert browser.requests[0] == url
    assert {"https://cdn.example/x.png", "http://192.0.2.1/y", "ws://127.0.0.1:9/"} <= set(
        browser.requests)
    assert set(browser.blocked) == {"https://cdn.example/x.png", "http://192.0.2.1/y"}
    assert "console: boom" in browser.errors
    assert any(e.startswith("exception: Error: uncaught") for e in browser.errors)

