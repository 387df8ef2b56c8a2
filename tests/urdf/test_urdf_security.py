"""Untrusted URDFs: no entity, DTD or network access, capped sizes, physical inertias,
mesh paths inside the allowed folders, and a fuzz test (only UrdfError or a valid arm)."""

from __future__ import annotations

import re
import socket
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexarm import load_arm, shipped_urdf
from flexarm.errors import UrdfError
from flexarm.urdf.safety import MAX_DEPTH, MAX_ELEMENTS, MAX_FILE_BYTES, MAX_JOINTS

SHIPPED = shipped_urdf().read_text()
SECRET = "SECRET-7f3a9c-do-not-leak"


@pytest.fixture
def secret(tmp_path):
    path = tmp_path / "secret.txt"
    path.write_text(SECRET)
    return path


def write(folder, text, name="arm.urdf"):
    path = folder / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def with_doctype(doctype, body=SHIPPED):
    return body.replace('<?xml version="1.0"?>', '<?xml version="1.0"?>\n' + doctype, 1)


def all_entry_points(path, tmp_path):
    """Every library call that reads a URDF: each must refuse the file."""
    from flexarm.urdf.edit import edit_urdf
    from flexarm.urdf.summary import urdf_summary

    calls = [lambda: load_arm(path), lambda: urdf_summary(path),
             lambda: edit_urdf(path, tmp_path / "edited.urdf", {"link1.mass": 2.0})]
    messages = []
    for call in calls:
        with pytest.raises(UrdfError) as info:
            call()
        messages.append(str(info.value))
    assert not (tmp_path / "edited.urdf").exists()
    return messages


# ------------------------------------------------------------------------ entities, DTD


def test_external_entity_reads_no_local_file(tmp_path, secret):
    text = with_doctype(f'<!DOCTYPE robot [<!ENTITY xxe SYSTEM "file://{secret}">]>')
    text = text.replace('name="joint1"', 'name="&xxe;"').replace("link1_blue", "&xxe;")
    for message in all_entry_points(write(tmp_path, text), tmp_path):
        assert "DOCTYPE" in message
        assert SECRET not in message


def test_internal_entity_is_refused_too(tmp_path):
    text = with_doctype('<!DOCTYPE robot [<!ENTITY j "joint1">]>').replace('"joint1"', '"&j;"')
    with pytest.raises(UrdfError, match="DOCTYPE"):
        load_arm(write(tmp_path, text))


def test_undeclared_entity_is_not_well_formed(tmp_path):
    with pytest.raises(UrdfError, match=r"not well-formed XML: undefined entity"):
        load_arm(write(tmp_path, SHIPPED.replace('name="joint1"', 'name="&xxe;"')))


def test_billion_laughs_fails_fast(tmp_path):
    entities = '<!ENTITY lol "lol">' + "".join(
        f'<!ENTITY lol{i} "{("&lol" + (str(i - 1) if i > 1 else "") + ";") * 10}">'
        for i in range(1, 10)
    )
    text = with_doctype(f"<!DOCTYPE robot [{entities}]>").replace('name="joint1"',
                                                                   'name="&lol9;"')
    path = write(tmp_path, text)
    start = time.perf_counter()
    with pytest.raises(UrdfError, match="DOCTYPE"):
        load_arm(path)
    assert time.perf_counter() - start < 1.0  # s: refused at the DOCTYPE, nothing expanded


def test_external_dtd_and_parameter_entities_open_no_connection(tmp_path, secret):
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.setblocking(False)
    url = f"http://127.0.0.1:{server.getsockname()[1]}/evil.dtd"
    try:
        for doctype in (
            f'<!DOCTYPE robot SYSTEM "{url}">',
            f'<!DOCTYPE robot [<!ENTITY % remote SYSTEM "{url}"> %remote;]>',
            f'<!DOCTYPE robot [<!ENTITY % file SYSTEM "file://{secret}">]>',
        ):
            for message in all_entry_points(write(tmp_path, with_doctype(doctype)), tmp_path):
                assert SECRET not in message
        with pytest.raises(BlockingIOError):
            server.accept()  # nobody connected
    finally:
        server.close()


# ---------------------------------------------------------------------------- size caps


def test_file_size_cap(tmp_path):
    path = write(tmp_path, SHIPPED.replace("</robot>", " " * MAX_FILE_BYTES + "</robot>"))
    with pytest.raises(UrdfError, match=rf"URDF files are limited to {MAX_FILE_BYTES} bytes"):
        load_arm(path)


def test_element_count_cap(tmp_path):
    many = "<visual/>" * (MAX_ELEMENTS + 1)
    path = write(tmp_path, SHIPPED.replace("<link name=\"base_link\">",
                                           f'<link name="base_link">{many}'))
    with pytest.raises(UrdfError, match=rf"more than {MAX_ELEMENTS} XML elements"):
        load_arm(path)


@pytest.mark.parametrize("depth", [MAX_DEPTH + 1, 200_000])
def test_depth_cap_without_recursion_error(tmp_path, depth):
    nested = "<a>" * depth + "</a>" * depth
    path = write(tmp_path, SHIPPED.replace("</robot>", nested + "</robot>"))
    with pytest.raises(UrdfError, match=rf"nest deeper than {MAX_DEPTH} levels"):
        load_arm(path)


def test_joint_count_cap(tmp_path):
    body = ['<robot name="r"><link name="l0"><inertial><mass value="1"/>'
            '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>']
    for i in range(MAX_JOINTS + 1):
        body.append(f'<joint name="j{i}" type="fixed"><parent link="l{i}"/>'
                    f'<child link="l{i + 1}"/></joint><link name="l{i + 1}"/>')
    with pytest.raises(UrdfError, match=rf"more than {MAX_JOINTS} joints"):
        load_arm(write(tmp_path, "".join(body) + "</robot>"))


def test_not_utf8(tmp_path):
    with pytest.raises(UrdfError, match="not UTF-8"):
        load_arm(write(tmp_path, SHIPPED.encode().replace(b"joint1", b"joint\xff", 1)))


# ----------------------------------------------------------------------------- numbers


LINK2_INERTIA = '<inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>'


def link2(old, new):
    """The shipped URDF with the first `old` after link2's start replaced by `new`."""
    start = SHIPPED.index('<link name="link2">')
    return SHIPPED[:start] + SHIPPED[start:].replace(old, new, 1)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (link2('<mass value="1.5075"/>', '<mass value="-1"/>'),
         r"link 'link2': mass must be >= 0 kg, got -1"),
        (link2(LINK2_INERTIA, LINK2_INERTIA.replace('izz="1e-06"', 'izz="-1e-06"')),
         r"link 'link2': inertia tensor is not positive definite"),
        (link2(LINK2_INERTIA, '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="3"/>'),
         r"link 'link2': principal moments .* violate the triangle inequality"),
        (link2('<mass value="1.5075"/>', '<mass value="0"/>'),
         r"link 'link2': mass is 0 kg but the inertia tensor is not zero"),
        (link2(LINK2_INERTIA, ""), r"link 'link2': <inertial> needs <inertia>"),
        (link2('<mass value="1.5075"/>', '<mass value="nan"/>'),
         r"link 'link2': <mass> value must be 1 decimal number\(s\), got 'nan'"),
        (link2('<mass value="1.5075"/>', '<mass value="1e400"/>'),
         r"link 'link2': <mass> value = '1e400' is out of range"),
        (link2('<mass value="1.5075"/>', '<mass value="2e9"/>'), r"out of range"),
        (link2('<mass value="1.5075"/>', '<mass value="1_000"/>'), r"decimal number"),
        (SHIPPED.replace('<origin xyz="4.5 0 0" rpy="0 0 0"/>\n    <axis',
                         '<origin xyz="4.5 0" rpy="0 0 0"/>\n    <axis'),
         r"joint 'joint2': <origin> xyz must be 3 decimal number\(s\), got '4.5 0'"),
        (SHIPPED.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', 1),
         r"joint 'joint1': axis xyz must be a non-zero vector"),
    ],
)
def test_unphysical_or_absurd_numbers_name_the_link(tmp_path, text, match):
    with pytest.raises(UrdfError, match=match):
        load_arm(write(tmp_path, text))


# ------------------------------------------------------------------------------- tree


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (SHIPPED.replace('<link name="link2">', '<link name="link1">'),
         r"two links are named 'link1'"),
        (SHIPPED.replace('name="joint2"', 'name="joint1"'), r"two joints are named 'joint1'"),
        (SHIPPED.replace('<child link="link2"/>', '<child link="link9"/>'),
         r"joint 'joint2': its child link 'link9' does not exist"),
        (SHIPPED.replace('<child link="end_effector"/>', '<child link="link1"/>'),
         r"link 'link1' is already the child of joint 'joint1'"),
        (SHIPPED.replace("</robot>", '<link name="orphan"/></robot>'),
         r"links 'base_link', 'orphan' without a parent joint"),
        (SHIPPED.replace('type="revolute"', 'type="hinge"', 1),
         r"joint 'joint1': type 'hinge' is not one of revolute"),
        (SHIPPED.replace('<limit lower="-6.283185307179586" upper="6.283185307179586" '
                         'effort="1000" velocity="10"/>', "", 1),
         r"joint 'joint1': a revolute joint needs <limit effort=\.\.\. velocity=\.\.\.>"),
        ("<?xml version='1.0'?><model name='x'/>", r"the root element is <model>"),
        ("<robot name='r'/>", r"has no <link>"),
    ],
)
def test_malformed_trees(tmp_path, text, match):
    with pytest.raises(UrdfError, match=match):
        load_arm(write(tmp_path, text))


def test_cycle_is_reported(tmp_path):
    text = """<robot name="r"><link name="base"/><link name="a"/><link name="b"/>
      <joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>
      <joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint></robot>"""
    with pytest.raises(UrdfError, match=r"links 'a', 'b' are not connected to the root link "
                                        r"'base' \(the joints form a cycle\)"):
        load_arm(write(tmp_path, text))


# -------------------------------------------------------------------------- mesh paths


def with_mesh(filename):
    return SHIPPED.replace(
        '<geometry><sphere radius="0.2"/></geometry>',
        f'<geometry><mesh filename="{filename}"/></geometry>',
    )


@pytest.fixture
def layout(tmp_path, secret):
    """robot/arm.urdf with robot/meshes/tip.stl, a package folder pkgs/tools, and a secret."""
    robot = tmp_path / "robot"
    (robot / "meshes").mkdir(parents=True)
    (robot / "meshes" / "tip.stl").write_text("solid tip\nendsolid tip\n")
    (tmp_path / "pkgs" / "tools" / "meshes").mkdir(parents=True)
    (tmp_path / "pkgs" / "tools" / "meshes" / "tip.stl").write_text("solid t\nendsolid t\n")
    (robot / "link.stl").symlink_to(secret)
    return robot, tmp_path / "pkgs", secret


def test_meshes_inside_the_folder_and_packages_resolve(layout):
    robot, pkgs, _ = layout
    arm = load_arm(write(robot, with_mesh("meshes/tip.stl")))
    assert f'filename="{robot / "meshes" / "tip.stl"}"' in arm.urdf_xml
    arm = load_arm(write(robot, with_mesh("package://tools/meshes/tip.stl")), package_dirs=[pkgs])
    assert f'filename="{pkgs / "tools" / "meshes" / "tip.stl"}"' in arm.urdf_xml
    assert arm.package_dirs == (pkgs,)
    arm = load_arm(write(robot, with_mesh(f"file://{robot}/meshes/tip.stl")))
    assert str(robot / "meshes" / "tip.stl") in arm.urdf_xml


@pytest.mark.parametrize(
    "filename",
    ["../secret.txt", "meshes/../../secret.txt", "link.stl", "{secret}", "file://{secret}",
     "package://tools/../../secret.txt", "package://robot/../secret.txt"],
)
def test_meshes_outside_are_refused_unless_allowed(layout, filename):
    robot, pkgs, secret = layout
    path = write(robot, with_mesh(filename.format(secret=secret)))
    with pytest.raises(UrdfError, match=r"link 'end_effector': mesh .* resolves to .*secret\.txt, "
                                        r"outside the URDF's folder .* allow_outside=True"):
        load_arm(path, package_dirs=[pkgs])
    arm = load_arm(path, package_dirs=[pkgs], allow_outside=True)
    assert str(secret) in arm.urdf_xml


@pytest.mark.parametrize("filename", ["http://example.com/tip.stl", "ftp://x/tip.stl",
                                      "https://127.0.0.1/tip.stl"])
def test_mesh_urls_are_refused(layout, filename):
    robot, _, _ = layout
    with pytest.raises(UrdfError, match=r"only package://, file:// and plain paths .* does not "
                                        r"fetch URLs"):
        load_arm(write(robot, with_mesh(filename)), allow_outside=True)


def test_missing_mesh_inside_is_not_an_error_for_the_dynamics(layout):
    robot, _, _ = layout
    arm = load_arm(write(robot, with_mesh("meshes/nothing.stl")))
    assert str(robot / "meshes" / "nothing.stl") in arm.urdf_xml  # the animation reports it


# -------------------------------------------------------------------------------- fuzz


NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e-?\d+)?")
STRANGE = ["nan", "inf", "-inf", "1e400", "-0", "", "1 2", "0x10", "1e9", "-1e9", "1e-320",
           "&amp;", "&xxe;", "<", '"', "1,5"]
ALPHABET = list("<>/=\"'&;!?[]-. #%0123456789eExyz\n") + ["\x00", "\xff", "é", "]]>", "<!--"]


@st.composite
def mutated_urdf(draw):
    """The shipped URDF after a few byte-, token- and line-level mutations."""
    text = SHIPPED
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["delete", "insert", "number", "line_drop", "line_dup",
                                   "truncate", "swap"]))
        if op in ("delete", "insert"):
            i = draw(st.integers(0, len(text)))
            if op == "delete":
                text = text[:i] + text[i + draw(st.integers(1, 40)):]
            else:
                piece = "".join(draw(st.lists(st.sampled_from(ALPHABET), min_size=1, max_size=8)))
                text = text[:i] + piece + text[i:]
        elif op == "number":
            spans = [m.span() for m in NUMBER.finditer(text)] or [(0, 0)]
            a, b = draw(st.sampled_from(spans))
            value = draw(st.one_of(
                st.sampled_from(STRANGE),
                st.floats(allow_nan=True, allow_infinity=True).map(repr),
                st.integers(-10**12, 10**12).map(str),
            ))
            text = text[:a] + value + text[b:]
        elif op in ("line_drop", "line_dup", "swap"):
            lines = text.split("\n")
            if not lines:
                continue
            i = draw(st.integers(0, len(lines) - 1))
            if op == "line_drop":
                del lines[i]
            elif op == "line_dup":
                lines.insert(i, lines[i])
            else:
                j = draw(st.integers(0, len(lines) - 1))
                lines[i], lines[j] = lines[j], lines[i]
            text = "\n".join(lines)
        else:
            text = text[: draw(st.integers(0, len(text)))]
    return text.encode("utf-8", "surrogatepass")


def _check(data, reader):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.urdf"
        path.write_bytes(data)
        start = time.perf_counter()
        try:
            result = reader(path)
        except UrdfError as exc:
            assert str(exc)
            result = None
        assert time.perf_counter() - start < 5.0  # s: no hang
    return result


@settings(max_examples=400, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(mutated_urdf(), st.binary(max_size=2000)))
def test_load_arm_fuzz(data):
    """Mutations of the note's URDF and random bytes: a UrdfError or a working arm."""
    arm = _check(data, load_arm)
    if arm is not None:
        q, dq = np.full(arm.nq, 0.3), np.full(arm.nq, -0.2)
        terms = arm.terms(q, dq)
        assert terms.M.shape == (arm.nq, arm.nq) and np.all(np.isfinite(terms.M))
        assert np.all(np.isfinite(arm.forward_kinematics(q)))


@settings(max_examples=150, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(mutated_urdf())
def test_urdf_summary_fuzz(data):
    """The yourdfpy reader behind ``flexarm urdf show``: a UrdfError or a summary."""
    from flexarm.urdf.summary import urdf_summary

    summary = _check(data, urdf_summary)
    assert summary is None or isinstance(summary["links"], list)
