"""URDF summaries and edits: the edited arm's dynamics against closed forms, errors, CLI."""

from __future__ import annotations

import argparse
import difflib
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexarm import load_arm, shipped_urdf
from flexarm.cli.urdf import register
from flexarm.errors import FlexarmError, UrdfError
from flexarm.urdf.edit import edit_urdf, parse_changes
from flexarm.urdf.safety import inertia_tensor, read_urdf
from flexarm.urdf.summary import format_summary, urdf_summary

L = 4.5
M = 1.5075
TINY = 1e-6


def two_link(q, m1, m2, l1, l2, lc1, lc2, i1, i2):
    """M(q) of a planar two-link arm: masses m at distance lc along each link, I_zz i."""
    c2 = np.cos(q[1])
    m11 = m1 * lc1**2 + i1 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + i2
    m12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
    m22 = m2 * lc2**2 + i2
    return np.array([[m11, m12], [m12, m22]])


def random_q(rng, count=10):
    return [rng.uniform(-np.pi, np.pi, 2) for _ in range(count)]


# ----------------------------------------------------------------------------- summary


def test_summary_of_the_note_arm():
    s = urdf_summary(shipped_urdf())
    json.dumps(s)  # JSON-ready
    assert s["robot"] == "two_link_planar"
    assert s["chain"] == ["joint1", "joint2"] and s["serial"]
    assert s["end_effector"] == "end_effector"
    assert s["total_mass"] == pytest.approx(2 * M)
    links = {link["name"]: link for link in s["links"]}
    assert links["link1"]["mass"] == M and links["link1"]["length"] == L
    assert links["link2"]["length"] == L and links["link2"]["next_joint"] == "tool_joint"
    assert links["link1"]["com"] == [L, 0.0, 0.0]
    assert links["link1"]["inertia"]["izz"] == TINY
    assert links["end_effector"]["length"] is None
    joints = {joint["name"]: joint for joint in s["joints"]}
    assert joints["joint2"]["xyz"] == [L, 0.0, 0.0] and joints["joint2"]["axis"] == [0, 0, 1]
    text = format_summary(s)
    assert "chain: joint1 -> joint2 (2 joints)" in text
    assert "link1" in text and "1.5075" in text


def test_summary_of_the_three_link_arm():
    s = urdf_summary(shipped_urdf("three_link_planar.urdf"))
    assert s["chain"] == ["joint1", "joint2", "joint3"] and s["end_effector"] == "tool_tip"
    assert [link["length"] for link in s["links"][1:4]] == [3.0, 3.0, 3.0]


def test_summary_of_a_branching_tree(tmp_path):
    text = shipped_urdf().read_text().replace(
        "</robot>",
        '<joint name="side" type="revolute"><parent link="link1"/><child link="s"/>'
        '<axis xyz="0 0 1"/><limit effort="1" velocity="1"/></joint><link name="s"/></robot>',
    )
    path = tmp_path / "tree.urdf"
    path.write_text(text)
    s = urdf_summary(path)
    assert not s["serial"]
    assert "other moving joints branch off" in format_summary(s)


def test_summary_unknown_end_effector():
    with pytest.raises(UrdfError, match=r"no link named 'tip'; links are: base_link, link1"):
        urdf_summary(shipped_urdf(), "tip")


# -------------------------------------------------------------------------------- edit


def test_edited_point_mass_arm_matches_the_closed_form(tmp_path, rng):
    out = tmp_path / "edited.urdf"
    done = edit_urdf(shipped_urdf(), out, {"link2.mass": 2.0, "link1.length": 3.0})
    assert done == {"link2.mass": (M, 2.0), "link1.length": (L, 3.0)}
    arm = load_arm(out)
    s = 3.0 / L
    # axial stretch of link 1's tiny isotropic tensor along x: Σ = diag(ε/2), Σ_xx -> s² ε/2,
    # so I_zz = Σ_xx + Σ_yy = ε (s² + 1) / 2; link 2's tensor scales with its mass
    i1 = TINY * (s**2 + 1) / 2
    i2 = TINY * 2.0 / M
    for q in random_q(rng):
        expected = two_link(q, M, 2.0, 3.0, L, 3.0, L, i1, i2)
        np.testing.assert_allclose(arm.mass_matrix(q), expected, atol=1e-10)
        tip = 3.0 * np.array([np.cos(q[0]), np.sin(q[0])]) + L * np.array(
            [np.cos(q[0] + q[1]), np.sin(q[0] + q[1])])
        np.testing.assert_allclose(arm.forward_kinematics(q), tip, atol=1e-12)


def test_link_changes_in_memory_equal_the_written_edit(tmp_path, rng):
    """load_arm(link_changes=...) is the edited file without writing it; the UR5's
    package:// meshes still resolve (the edited document keeps the original path)."""
    changes = {"link2.mass": 2.0, "link1.length": 3.0}
    edit_urdf(shipped_urdf(), tmp_path / "edited.urdf", changes)
    written, in_memory = load_arm(tmp_path / "edited.urdf"), load_arm(link_changes=changes)
    for q in random_q(rng):
        np.testing.assert_array_equal(in_memory.mass_matrix(q), written.mass_matrix(q))
        np.testing.assert_array_equal(in_memory.forward_kinematics(q),
                                      written.forward_kinematics(q))
    assert list(tmp_path.iterdir()) == [tmp_path / "edited.urdf"]
    with pytest.raises(UrdfError, match="link9.mass: no link named 'link9'"):
        load_arm(link_changes={"link9.mass": 1.0})
    from flexarm.robots import EXAMPLE_ARMS, example_robot_data_dir

    try:
        share = example_robot_data_dir()
    except UrdfError:
        return  # the UR5 half needs example-robot-data (pip install flexarm[examples])
    src = share / "example-robot-data" / "robots" / EXAMPLE_ARMS["ur5"][0]
    ur5 = load_arm(src, "tool0", package_dirs=[share], link_changes={"forearm_link.length": 0.5})
    assert ur5.urdf_xml.count(str(share)) > 0  # meshes resolved to absolute paths


def test_edited_rod_arm_uniform_matches_the_rod_closed_form(tmp_path, rng):
    out = tmp_path / "rod.urdf"
    edit_urdf(shipped_urdf("two_link_planar_rod.urdf"), out, {"link2.length": 3.0,
                                                              "link1.mass": 2.0},
              length_mode="uniform")
    arm = load_arm(out)
    for q in random_q(rng):
        expected = two_link(q, 2.0, M, L, 3.0, L / 2, 1.5, 2.0 * L**2 / 12, M * 3.0**2 / 12)
        np.testing.assert_allclose(arm.mass_matrix(q), expected, atol=1e-10)


def _point_cloud_body(rng, count=40):
    """A random rigid body as point masses: positions (N, 3) [m] in the link frame, masses."""
    return rng.uniform(-0.3, 0.3, (count, 3)) + [0.6, 0.1, -0.05], rng.uniform(0.1, 1.0, count)


def _inertia(points, masses):
    """(mass, centre of mass, inertia tensor about it) of point masses."""
    m = masses.sum()
    com = masses @ points / m
    r = points - com
    tensor = sum(mk * (rk @ rk * np.eye(3) - np.outer(rk, rk)) for mk, rk in zip(masses, r,
                                                                                 strict=True))
    return m, com, tensor


def _body_urdf(points, masses, rpy=(0.0, 0.0, 0.0)):
    from pinocchio.rpy import rpyToMatrix

    m, com, tensor = _inertia(points, masses)
    m, com = float(m), [float(c) for c in com]
    R = np.asarray(rpyToMatrix(*rpy))
    local = R.T @ tensor @ R  # the tensor in the rotated inertial frame
    v = {k: float(local[i, j]) for k, (i, j) in {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2),
                                          "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2)}.items()}
    return f"""<?xml version="1.0"?>
<robot name="body"><link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <axis xyz="0 0 1"/><limit effort="1" velocity="1"/></joint>
  <link name="a"><inertial>
    <origin xyz="{com[0]!r} {com[1]!r} {com[2]!r}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>
    <mass value="{m!r}"/><inertia ixx="{v['ixx']!r}" ixy="{v['ixy']!r}" ixz="{v['ixz']!r}"
    iyy="{v['iyy']!r}" iyz="{v['iyz']!r}" izz="{v['izz']!r}"/></inertial></link>
  <joint name="j2" type="fixed"><parent link="a"/><child link="tip"/>
    <origin xyz="1.2 0.9 0.0"/></joint>
  <link name="tip"/>
</robot>
"""


@pytest.mark.parametrize("mode", ["axial", "uniform"])
def test_length_edit_moves_the_mass_like_a_stretched_body(tmp_path, rng, mode):
    """The edited inertial equals that of the point cloud stretched the same way (exact)."""
    from pinocchio.rpy import rpyToMatrix

    points, masses = _point_cloud_body(rng)
    rpy = (0.3, -0.2, 0.7)
    src = tmp_path / "body.urdf"
    src.write_text(_body_urdf(points, masses, rpy))
    out = tmp_path / "long.urdf"
    old = np.hypot(1.2, 0.9)
    done = edit_urdf(src, out, {"a.length": 2.0}, length_mode=mode)
    assert done["a.length"] == (pytest.approx(old), 2.0)
    s, d = 2.0 / old, np.array([1.2, 0.9, 0.0]) / old
    moved = s * points if mode == "uniform" else points + (s - 1) * np.outer(points @ d, d)
    m, com, tensor = _inertia(moved, masses)
    doc = read_urdf(out)
    inertial = doc.links["a"].find("inertial")
    got_com = np.array([float(v) for v in inertial.find("origin").get("xyz").split()])
    R = np.asarray(rpyToMatrix(*rpy))
    got = R @ inertia_tensor(inertial.find("inertia")) @ R.T
    np.testing.assert_allclose(got_com, com, atol=1e-12)
    np.testing.assert_allclose(got, tensor, rtol=1e-9, atol=1e-12)
    tip = np.array([float(v) for v in doc.joints["j2"].find("origin").get("xyz").split()])
    np.testing.assert_allclose(tip, 2.0 * d, atol=1e-12)


def test_mass_edit_scales_the_inertia(tmp_path):
    out = tmp_path / "heavy.urdf"
    edit_urdf(shipped_urdf("two_link_planar_rod.urdf"), out, {"link1.mass": 3.015})
    inertia = read_urdf(out).links["link1"].find("inertial/inertia")
    np.testing.assert_allclose(inertia_tensor(inertia), 2.0 * 2.54390625 * np.eye(3))


def test_edit_keeps_everything_it_did_not_change(tmp_path):
    src = tmp_path / "arm.urdf"
    original = shipped_urdf().read_text().replace(
        "</robot>",
        "  <!-- a note -->\n  <transmission name='t1'><type>x</type></transmission>\n"
        "  <gazebo reference='link1'><mu1>0.2</mu1></gazebo>\n</robot>",
    )
    src.write_text(original)
    out = tmp_path / "out.urdf"
    edit_urdf(src, out, {"link2.mass": 2.0})
    before, after = original.splitlines(), out.read_text().splitlines()
    diff = [line for line in difflib.unified_diff(before, after, lineterm="", n=0)
            if line[:1] in "+-" and not line.startswith(("+++", "---"))]
    # the edit comment added; link 2's mass and inertia lines replaced; nothing else
    assert [line[0] for line in diff] == ["+", "-", "-", "+", "+"]
    assert "edited by flexarm urdf edit" in diff[0]
    assert '<mass value="2.0"/>' in diff[3] and "ixx=" in diff[4]
    assert "<transmission name='t1'>" in out.read_text()  # quotes and all, as written


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"link9.mass": 1.0}, r"link9\.mass: no link named 'link9'; links are: base_link, link1"),
        ({"link1.width": 1.0},
         r"link1\.width: unknown field 'width'; editable fields: mass, length"),
        ({"link1.mass": 0.0}, r"link1\.mass must be a finite number > 0 kg and at most 1e\+09, "
                              r"got 0\.0"),
        ({"link1.length": 1e200}, r"link1\.length must be a finite number > 0 m and at most "
                                  r"1e\+09, got 1e\+200"),  # its inertia overflowed
        ({"link1.length": -1.0}, r"link1\.length must be a finite number > 0 m"),
        ({"link1.mass": float("nan")}, r"link1\.mass must be a finite number > 0 kg"),
        ({"end_effector.mass": 1.0}, r"end_effector\.mass: the link has no <inertial>"),
        ({"end_effector.length": 1.0}, r"end_effector\.length: link 'end_effector' has no "
                                       r"next joint"),
        ({"base_link.length": 1.0}, r"base_link\.length: the link's next joint 'joint1' sits at "
                                    r"its origin \(length 0 m\)"),
        ({"mass": 1.0}, r"'mass': expected LINK\.FIELD"),
        ({}, r"no change given"),
    ],
)
def test_edit_errors_name_the_link_and_field(tmp_path, changes, match):
    out = tmp_path / "out.urdf"
    with pytest.raises(UrdfError, match=match):
        edit_urdf(shipped_urdf(), out, changes)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_edit_refuses_to_overwrite_and_bad_options(tmp_path):
    out = tmp_path / "out.urdf"
    out.write_text("keep me")
    with pytest.raises(UrdfError, match=r"exists; pass overwrite=True"):
        edit_urdf(shipped_urdf(), out, {"link1.mass": 2.0})
    assert out.read_text() == "keep me"
    edit_urdf(shipped_urdf(), out, {"link1.mass": 2.0}, overwrite=True)
    assert load_arm(out).mass_matrix(np.zeros(2))[1, 1] == pytest.approx(M * L**2 + TINY)
    with pytest.raises(UrdfError, match=r"length_mode must be one of axial, uniform"):
        edit_urdf(shipped_urdf(), tmp_path / "x.urdf", {"link1.mass": 2.0}, length_mode="y")
    with pytest.raises(UrdfError, match=r"the folder .*nowhere does not exist"):
        edit_urdf(shipped_urdf(), tmp_path / "nowhere" / "x.urdf", {"link1.mass": 2.0})


def test_edit_of_an_example_robot_data_arm(tmp_path):
    from flexarm.robots import EXAMPLE_ARMS, example_robot_data_dir

    try:
        share = example_robot_data_dir()
    except UrdfError:
        pytest.skip("example-robot-data is not installed (pip install flexarm[examples])")
    src = share / "example-robot-data" / "robots" / EXAMPLE_ARMS["ur5"][0]
    out = tmp_path / "ur5_long.urdf"
    edit_urdf(src, out, {"forearm_link.length": 0.5, "upper_arm_link.mass": 10.0})
    arm = load_arm(out, "tool0", package_dirs=[share])
    before = load_arm(src, "tool0", package_dirs=[share])
    q = np.array([0.1, -1.0, 1.2, 0.3, 0.2, 0.1])
    assert arm.mass_matrix(q)[1, 1] > before.mass_matrix(q)[1, 1]  # heavier and longer
    assert "<transmission" in out.read_text()  # yourdfpy's writer would have dropped these


# --------------------------------------------------------------------------------- CLI


def cli(argv):
    """A parser like flexarm.cli's, with only the urdf commands, run as main() runs them."""
    parser = argparse.ArgumentParser(prog="flexarm")
    parser.add_argument("--debug", action="store_true")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    register(sub)
    args = parser.parse_args(argv)
    args.run(args)


def test_cli_show(capsys):
    cli(["urdf", "show", str(shipped_urdf())])
    assert "chain: joint1 -> joint2" in capsys.readouterr().out
    cli(["urdf", "show", str(shipped_urdf()), "--json"])
    assert json.loads(capsys.readouterr().out)["chain"] == ["joint1", "joint2"]


def test_cli_edit(tmp_path, capsys, rng):
    out = tmp_path / "e.urdf"
    cli(["urdf", "edit", str(shipped_urdf()), str(out), "--set", "link2.mass=2.0",
         "--set", "link1.length=3.0"])
    printed = capsys.readouterr().out
    assert "link2.mass: 1.5075 -> 2 kg" in printed and "link1.length: 4.5 -> 3 m" in printed
    q = rng.uniform(-1, 1, 2)
    s = 3.0 / L
    expected = two_link(q, M, 2.0, 3.0, L, 3.0, L, TINY * (s**2 + 1) / 2, TINY * 2.0 / M)
    np.testing.assert_allclose(load_arm(out).mass_matrix(q), expected, atol=1e-10)
    with pytest.raises(UrdfError, match="exists"):
        cli(["urdf", "edit", str(shipped_urdf()), str(out), "--set", "link2.mass=2.0"])
    cli(["urdf", "edit", str(shipped_urdf()), str(out), "--set", "link2.mass=2.5",
         "--overwrite", "--length-mode", "uniform"])


@pytest.mark.parametrize(
    ("items", "match"),
    [
        (["link2.mass"], r"expected LINK\.FIELD=NUMBER"),
        (["link2mass=2"], r"expected LINK\.FIELD=NUMBER"),
        (["link2.mass=heavy"], r"expected LINK\.FIELD=NUMBER"),
        (["link2.mass=1", "link2.mass=2"], r"link2\.mass is set twice"),
    ],
)
def test_cli_set_syntax_errors(items, match):
    with pytest.raises(UrdfError, match=match):
        parse_changes(items)
    assert issubclass(UrdfError, FlexarmError)  # main() prints it and exits with 2


def test_dotted_link_names_split_at_the_last_dot():
    assert parse_changes(["arm.v2.link.mass=1.5"]) == {"arm.v2.link.mass": 1.5}


@settings(max_examples=200, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(
    st.sampled_from(["link1.mass", "link2.mass", "link1.length", "link2.length",
                     "base_link.length", "end_effector.mass", "link1.width", "nope.mass"]),
    st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-3, 3),
              st.sampled_from(["2", "heavy", None])),
    max_size=3))
def test_edit_fuzz(tmp_path, changes):
    """Any changes: a UrdfError and no file, or a URDF that loads as an arm or is refused
    by load_arm with a UrdfError (a 1e-265 kg link makes M(q) singular)."""
    out = tmp_path / "fuzz.urdf"
    out.unlink(missing_ok=True)
    try:
        edit_urdf(shipped_urdf(), out, changes, overwrite=True)
    except UrdfError as exc:
        assert str(exc) and not out.exists()
        return
    try:
        load_arm(out)
    except UrdfError as exc:
        assert str(exc)
