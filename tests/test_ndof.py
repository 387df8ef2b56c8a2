"""Any serial revolute arm: n-link closed forms, 1-DOF, spatial arms, gravity, 3-D paths, reach."""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

from flexarm import (
    FlexibleJointArm,
    FuzzyAdaptiveController,
    LinearJoints,
    load_arm,
    shipped_urdf,
    simulate,
    square,
)
from flexarm.errors import TrajectoryError, UrdfError
from flexarm.ik import check_reachable, reach_bound, solve_ik, task_rank
from flexarm.robots import EXAMPLE_ARMS, load_example_arm
from flexarm.terms import TermsPass
from flexarm.trajectory import Circle, Plane

TINY = 1e-6  # kg·m²: rotational inertia of the point-mass URDFs
G = 9.81


def chain_urdf(lengths, masses, axis="0 0 1", tiny=TINY, kind="revolute", tool="tool_tip",
               extra=""):
    """A serial arm with a point mass at each link's distal end (tiny isotropic inertia)."""
    body = ['<?xml version="1.0"?>\n<robot name="chain"><link name="base"/>']
    parent, offset = "base", 0.0
    limit = '<limit lower="-7" upper="7" effort="1" velocity="1"/>' if kind == "revolute" else ""
    for i, (length, mass) in enumerate(zip(lengths, masses, strict=True)):
        body.append(
            f'<joint name="j{i + 1}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="l{i + 1}"/><origin xyz="{offset} 0 0"/><axis xyz="{axis}"/>'
            f"{limit}</joint>"
            f'<link name="l{i + 1}"><inertial><origin xyz="{length} 0 0"/>'
            f'<mass value="{mass}"/><inertia ixx="{tiny}" ixy="0" ixz="0" iyy="{tiny}" '
            f'iyz="0" izz="{tiny}"/></inertial></link>'
        )
        parent, offset = f"l{i + 1}", length
    body.append(
        f'<joint name="tool" type="fixed"><parent link="{parent}"/><child link="{tool}"/>'
        f'<origin xyz="{offset} 0 0"/></joint><link name="{tool}"/>{extra}</robot>'
    )
    return "".join(body)


def write(tmp_path, text, name="arm.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def planar_point_mass(q, lengths, masses, tiny=TINY):
    """Closed form of an n-link planar arm with point masses at the distal link ends.

    θ_i = q_1 + ... + q_i; the mass k sits at p_k = Σ_{i<=k} l_i (cos θ_i, sin θ_i), so
    M = Σ_k m_k J_kᵀ J_k with ∂p_k/∂q_j = Σ_{j<=i<=k} l_i (−sin θ_i, cos θ_i), plus the
    tiny I_zz of every link k on the joints j, l <= k. Returns (M, tip position).
    """
    n = len(lengths)
    theta = np.cumsum(q)
    M = np.zeros((n, n))
    for k in range(n):
        Jk = np.zeros((2, n))
        for j in range(k + 1):
            for i in range(j, k + 1):
                Jk[:, j] += lengths[i] * np.array([-np.sin(theta[i]), np.cos(theta[i])])
        M += masses[k] * Jk.T @ Jk
        M[: k + 1, : k + 1] += tiny
    tip = np.array([np.sum(np.array(lengths) * np.cos(theta)),
                    np.sum(np.array(lengths) * np.sin(theta))])
    return M, tip


def gravity_closed_form(q, lengths, masses, g=G):
    """g(q) = ∂V/∂q of point masses in a vertical plane, V = Σ m_k g y_k."""
    theta = np.cumsum(q)
    n = len(lengths)
    out = np.zeros(n)
    for k in range(n):
        for j in range(k + 1):
            arm_k = np.array(lengths[j : k + 1]) * np.cos(theta[j : k + 1])
            out[j] += masses[k] * g * np.sum(arm_k)
    return out


# ------------------------------------------------------------------- closed forms, n links


def test_shipped_three_link_arm_matches_the_closed_form(rng):
    arm = load_arm(shipped_urdf("three_link_planar.urdf"))
    assert arm.nq == 3 and arm.task.rows == (0, 1)
    assert arm.end_effector == "tool_tip"  # the default: the last link
    lengths, masses = [3.0, 3.0, 3.0], [1.005, 1.005, 1.005]
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 3)
        M, tip = planar_point_mass(q, lengths, masses)
        # tolerance: round-off on entries of O(100) kg·m²
        np.testing.assert_allclose(arm.mass_matrix(q), M, atol=1e-10)
        np.testing.assert_allclose(arm.forward_kinematics(q), tip, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_n_link_arms_match_the_closed_form(tmp_path, rng, n):
    lengths = rng.uniform(0.5, 3.0, n).round(3).tolist()
    masses = rng.uniform(0.2, 2.0, n).round(3).tolist()
    arm = load_arm(write(tmp_path, chain_urdf(lengths, masses)))
    assert arm.nq == n and arm.task.rows == (0, 1)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, n)
        dq = rng.uniform(-1, 1, n)
        M, tip = planar_point_mass(q, lengths, masses)
        np.testing.assert_allclose(arm.mass_matrix(q), M, atol=1e-10)
        np.testing.assert_allclose(arm.forward_kinematics(q), tip, atol=1e-12)
        J = arm.jacobian(q)
        assert J.shape == (2, n)
        eps = 1e-6
        fd = np.column_stack([(arm.forward_kinematics(q + eps * e)
                               - arm.forward_kinematics(q - eps * e)) / (2 * eps)
                              for e in np.eye(n)])
        np.testing.assert_allclose(J, fd, atol=1e-8)
        t = arm.terms(q, dq)
        np.testing.assert_allclose(t.M, M, atol=1e-10)
        np.testing.assert_allclose(t.velocity, J @ dq, atol=1e-12)


def test_one_joint_arm_task_space_and_kinematics(tmp_path):
    """The known bug: Pinocchio returns a 1-D (6,) Jacobian for a single joint."""
    arm = load_arm(write(tmp_path, chain_urdf([2.0], [1.5])))
    assert arm.nq == 1
    assert arm.task.rows == (0, 1)  # one axis is parallel to itself: planar
    q = np.array([0.3])
    np.testing.assert_allclose(arm.forward_kinematics(q), 2.0 * np.array([np.cos(0.3),
                                                                          np.sin(0.3)]))
    np.testing.assert_allclose(arm.jacobian(q), 2.0 * np.array([[-np.sin(0.3)],
                                                                [np.cos(0.3)]]))
    np.testing.assert_allclose(arm.mass_matrix(q), [[1.5 * 4.0 + TINY]])


def test_one_joint_terms(tmp_path):
    arm = load_arm(write(tmp_path, chain_urdf([2.0], [1.5])))
    t = arm.terms(np.array([0.3]), np.array([0.5]))
    assert t.J.shape == (2, 1)
    np.testing.assert_allclose(t.velocity, t.J @ [0.5])
    # the batch's pass: the 1-D Jacobians stacked into (N, 2, 1)
    many = TermsPass([arm] * 3)(np.array([[0.3], [0.1], [-0.7]]), np.array([[0.5], [0], [1]]))
    assert many.J.shape == (3, 2, 1) and many.M.shape == (3, 1, 1)
    np.testing.assert_array_equal(many.J[0], t.J)
    np.testing.assert_array_equal(many.position[0], t.position)


def test_continuous_joints_load_as_revolute(tmp_path, rng):
    lengths, masses = [2.0, 1.0], [1.0, 0.5]
    revolute = load_arm(write(tmp_path, chain_urdf(lengths, masses), "r.urdf"))
    continuous = load_arm(write(tmp_path, chain_urdf(lengths, masses, kind="continuous"), "c.urdf"))
    assert continuous.model.nq == continuous.model.nv == 2  # not Pinocchio's (cos, sin) joint
    assert 'type="revolute"' in continuous.urdf_xml and "continuous" not in continuous.urdf_xml
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 2)
        np.testing.assert_array_equal(continuous.mass_matrix(q), revolute.mass_matrix(q))


# ------------------------------------------------------------------------- task spaces


@pytest.mark.parametrize(("axis", "rows"), [("0 0 1", (0, 1)), ("0 1 0", (0, 2)),
                                            ("1 0 0", (1, 2)), ("0 0 -1", (0, 1))])
def test_planar_task_rows_follow_the_joint_axes(tmp_path, axis, rows):
    arm = load_arm(write(tmp_path, chain_urdf([1.0, 1.0], [1.0, 1.0], axis=axis)))
    assert arm.task.rows == rows


SPATIAL = """<?xml version="1.0"?>
<robot name="spatial"><link name="base"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="a"/>
    <axis xyz="0 0 1"/><limit lower="-7" upper="7" effort="1" velocity="1"/></joint>
  <link name="a"><inertial><origin xyz="0 0 0.2"/><mass value="2"/>
    <inertia ixx="0.02" iyy="0.02" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>
    <limit lower="-7" upper="7" effort="1" velocity="1"/></joint>
  <link name="b"><inertial><origin xyz="0.5 0 0"/><mass value="1.5"/>
    <inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="elbow" type="revolute"><parent link="b"/><child link="c"/>
    <origin xyz="1.0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-7" upper="7" effort="1" velocity="1"/></joint>
  <link name="c"><inertial><origin xyz="0.4 0 0"/><mass value="1"/>
    <inertia ixx="0.01" iyy="0.05" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="camera_mount" type="fixed"><parent link="b"/><child link="camera"/>
    <origin xyz="0.3 0 0.1"/></joint>
  <link name="camera"><inertial><mass value="0.2"/>
    <inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="tool" type="fixed"><parent link="c"/><child link="tip"/>
    <origin xyz="0.8 0 0"/></joint>
  <link name="tip"/>
</robot>
"""


def test_spatial_arm_has_a_3d_task_and_consistent_dynamics(tmp_path, rng):
    arm = load_arm(write(tmp_path, SPATIAL))
    assert arm.task.rows == (0, 1, 2) and arm.task.names == ("x", "y", "z")
    assert arm.end_effector == "tip"  # the fixed side branch (camera) is not the tip
    eps = 1e-6
    for _ in range(5):
        q, dq = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-1, 1, 3)
        fd = np.column_stack([(arm.forward_kinematics(q + eps * e)
                               - arm.forward_kinematics(q - eps * e)) / (2 * eps)
                              for e in np.eye(3)])
        np.testing.assert_allclose(arm.jacobian(q), fd, atol=1e-8)
        mdot = (arm.mass_matrix(q + eps * dq) - arm.mass_matrix(q - eps * dq)) / (2 * eps)
        N = mdot - 2 * arm.coriolis_matrix(q, dq)
        np.testing.assert_allclose(N, -N.T, atol=1e-6)
    # the camera's mass rides on the shoulder link: M changes when it is removed
    light = load_arm(write(tmp_path, SPATIAL.replace('<mass value="0.2"/>', '<mass value="0"/>')
                           .replace('ixx="1e-4" iyy="1e-4" izz="1e-4"', 'ixx="0" iyy="0" izz="0"'),
                           "light.urdf"))
    q = np.array([0.1, 0.2, 0.3])
    assert arm.mass_matrix(q)[1, 1] > light.mass_matrix(q)[1, 1]


def test_end_effector_default_and_choice(tmp_path):
    path = write(tmp_path, SPATIAL)
    assert load_arm(path, "camera").end_effector == "camera"
    with pytest.raises(UrdfError, match=r"no frame named 'tool_tip'; frames are: .*tip"):
        load_arm(path, "tool_tip")


# ----------------------------------------------------------------------------- errors


BRANCH = """<joint name="side" type="revolute"><parent link="l1"/><child link="s"/>
  <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="s"><inertial><mass value="1"/>
  <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>"""


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (chain_urdf([1.0, 1.0], [1.0, 1.0], extra=BRANCH), r"only serial chains"),
        (chain_urdf([1.0, 1.0], [1.0, 1.0]).replace('type="revolute"', 'type="planar"', 1),
         r"joint 'j1' is planar"),
    ],
)
def test_arms_flexarm_cannot_model(tmp_path, text, match):
    with pytest.raises(UrdfError, match=match):
        load_arm(write(tmp_path, text))


def test_missing_inertial_names_the_joint_and_link(tmp_path):
    text = chain_urdf([1.0, 1.0], [1.0, 1.0])
    start = text.index('<link name="l2">')
    end = text.index("</link>", start) + len("</link>")
    text = text[:start] + '<link name="l2"/>' + text[end:]
    with pytest.raises(UrdfError, match=r"joint 'j2' moves no mass: link 'l2' .* no <inertial>"):
        load_arm(write(tmp_path, text))


def test_mass_on_a_joint_axis_only_is_a_singular_arm(tmp_path):
    # link 2's mass sits on joint 2's axis and its inertia is tiny: a point on the axis
    text = chain_urdf([1.0, 1e-12], [1.0, 1.0], tiny=1e-30)
    with pytest.raises(UrdfError, match=r"M\(q\) is singular"):
        load_arm(write(tmp_path, text))


def test_locked_joints(tmp_path, rng):
    text = chain_urdf([1.0, 1.0, 0.5], [1.0, 1.0, 0.5])
    path = write(tmp_path, text)
    two = load_arm(path, locked_joints={"j3": 0.0})
    assert two.nq == 2 and two.joint_names == ("j1", "j2")
    bent = load_arm(path, locked_joints={"j3": np.pi / 2})
    q = np.array([0.0, 0.0])
    np.testing.assert_allclose(bent.forward_kinematics(q), [2.0, 0.5], atol=1e-12)
    with pytest.raises(UrdfError, match=r"locked_joints: no joint named 'j9'; joints are: j1"):
        load_arm(path, locked_joints=["j9"])
    with pytest.raises(UrdfError, match=r"locked_joints: joint 'tool' is already fixed"):
        load_arm(path, locked_joints=["tool"])
    with pytest.raises(UrdfError, match=r"locked_joints: 'j3' must be a position"):
        load_arm(path, locked_joints={"j3": "bent"})


def test_missing_package_dir(tmp_path):
    with pytest.raises(UrdfError, match=r"package_dirs: '.*nowhere' is not a folder"):
        load_arm(package_dirs=[tmp_path / "nowhere"])


def test_prismatic_joint_can_be_locked(tmp_path):
    text = chain_urdf([1.0, 1.0], [1.0, 1.0]).replace(
        '<joint name="j2" type="revolute"', '<joint name="j2" type="prismatic"')
    with pytest.raises(UrdfError, match=r"joint 'j2' is prismatic"):
        load_arm(write(tmp_path, text))
    arm = load_arm(write(tmp_path, text), locked_joints={"j2": 0.25})
    assert arm.nq == 1 and arm.joint_names == ("j1",)
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, np.zeros(1))
    tip = data.oMf[arm.model.getFrameId("tool_tip")].translation
    np.testing.assert_allclose(tip, [2.0, 0.0, 0.25], atol=1e-12)  # slid 0.25 m along z


def test_mimic_joint_is_refused_unless_locked(tmp_path):
    """A <mimic> joint was loaded as a free joint with its own motor: wrong physics."""
    text = chain_urdf([1.0, 1.0, 1.0], [1.0, 1.0, 1.0]).replace(
        '<joint name="j3" type="revolute"><parent link="l2"/>',
        '<joint name="j3" type="revolute"><parent link="l2"/><mimic joint="j2"/>')
    with pytest.raises(UrdfError, match=r"joint 'j3' mimics joint 'j2'; flexarm drives every "
                                        r"joint by its own motor.*locked_joints=\['j3'\]"):
        load_arm(write(tmp_path, text))
    arm = load_arm(write(tmp_path, text), locked_joints=["j3"])
    assert arm.joint_names == ("j1", "j2")


# ----------------------------------------------------------------------------- gravity


def test_gravity_is_off_by_default_and_standard_when_on(arm):
    assert not arm.has_gravity
    np.testing.assert_array_equal(arm.gravity_torque(np.array([0.3, 0.4])), [0.0, 0.0])
    on = load_arm(gravity=True)
    np.testing.assert_array_equal(on.gravity, [0.0, 0.0, -9.81])
    # the note's arm is horizontal (axes along z): gravity along z does no work
    np.testing.assert_allclose(on.gravity_torque(np.array([0.3, 0.4])), [0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("bad", [[0.0, 9.81], "down", [0.0, np.nan, 1.0]])
def test_bad_gravity_vector(bad):
    with pytest.raises(UrdfError, match=r"gravity must be True, False or \[gx, gy, gz\]"):
        load_arm(gravity=bad)


def test_note_arm_in_a_vertical_plane_has_the_closed_form_gravity(rng):
    """Gravity along −y makes the x-y plane vertical: h at rest is g(q) of point masses."""
    arm = load_arm(gravity=[0.0, -G, 0.0])
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 2)
        g = gravity_closed_form(q, [4.5, 4.5], [1.5075, 1.5075])
        # round-off on torques of O(100) N·m
        np.testing.assert_allclose(arm.terms(q, np.zeros(2)).h, g, atol=1e-10)
        np.testing.assert_allclose(arm.gravity_torque(q), g, atol=1e-10)
        dq = rng.uniform(-1, 1, 2)
        np.testing.assert_allclose(arm.nonlinear_effects(q, dq),
                                   arm.coriolis_matrix(q, dq) @ dq + g, atol=1e-10)


def test_vertical_plane_urdf_with_standard_gravity(tmp_path, rng):
    # axes along −y: the arm moves in the x-z plane; standard gravity (−z) acts in it
    text = chain_urdf([4.5, 4.5], [1.5075, 1.5075], axis="0 -1 0")
    arm = load_arm(write(tmp_path, text), gravity=True)
    assert arm.task.rows == (0, 2) and arm.task.names == ("x", "z")
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 2)
        g = gravity_closed_form(q, [4.5, 4.5], [1.5075, 1.5075])
        np.testing.assert_allclose(arm.terms(q, np.zeros(2)).h, g, atol=1e-10)
        # g = ∂V/∂q, V = the links' potential energy (Pinocchio's computePotentialEnergy)
        eps = 1e-6
        V = arm.potential_energy
        dV = [(V(q + eps * e) - V(q - eps * e)) / (2 * eps) for e in np.eye(2)]
        np.testing.assert_allclose(arm.gravity_torque(q), dV, atol=1e-6)


# ------------------------------------------------------------------------ trajectories


def test_plane_axes_are_orthonormalised_and_from_normal():
    p = Plane((2.0, 0.0, 0.0), (1.0, 1.0, 0.0))
    np.testing.assert_allclose(p.u, [1, 0, 0])
    np.testing.assert_allclose(p.v, [0, 1, 0])
    for n in ([0, 0, 1], [1, 0, 0], [1, 2, 3]):
        q = Plane.from_normal(tuple(n))
        np.testing.assert_allclose(q.normal, np.array(n) / np.linalg.norm(n), atol=1e-12)
        np.testing.assert_allclose(np.dot(q.u, q.v), 0.0, atol=1e-12)
    with pytest.raises(TrajectoryError, match="must not be parallel"):
        Plane((1.0, 0.0, 0.0), (2.0, 0.0, 0.0))
    with pytest.raises(TrajectoryError, match="normal must be a non-zero 3-vector"):
        Plane.from_normal((0.0, 0.0, 0.0))


def test_square_and_circle_in_a_3d_plane():
    plane = Plane.from_normal((1.0, 0.0, 0.0))  # the y-z plane
    c = (0.5, 0.1, 0.4)
    sq = square(0.2, c, 8.0, plane)
    assert sq.dim == 3
    p, _ = sq.sample(np.array([0.0, 2.0, 4.0, 6.0]))
    np.testing.assert_allclose(p[:, 0], 0.5)  # stays in the plane x = 0.5
    np.testing.assert_allclose(np.linalg.norm(p - c, axis=1), 0.1 * np.sqrt(2))
    circle = Circle(0.15, c, 6.0, plane=plane)
    assert circle.dim == 3
    t = np.linspace(0.01, 5.99, 200)
    p, v = circle.sample(t)
    np.testing.assert_allclose(circle.path_distance(p), 0.0, atol=1e-12)
    fd = (circle.sample(t + 1e-6)[0] - circle.sample(t - 1e-6)[0]) / 2e-6
    np.testing.assert_allclose(v, fd, atol=1e-6)
    # counter-clockwise about the normal: (p − c) × v is along +n
    assert np.all(np.cross(p - np.array(c), v) @ plane.normal > 0)
    np.testing.assert_allclose(circle.path_distance(np.array([[0.6, 0.1, 0.55]])),
                               [np.hypot(0.1, 0.0)], atol=1e-12)
    with pytest.raises(TrajectoryError, match="center must be"):
        square(1.0, (0.0, 0.0), plane=plane)
    with pytest.raises(TrajectoryError, match="center must be"):
        Circle(1.0, (0.0, 0.0, 0.0))


# --------------------------------------------------------------------------- reachability


def test_reach_bound_of_the_note_arm(arm):
    centre, radius = reach_bound(arm)
    np.testing.assert_array_equal(centre, [0.0, 0.0])
    assert radius == 9.0


def test_note_square_is_reachable(arm):
    q = check_reachable(arm, square())
    assert q.shape == (200 + 3, 2)  # 200 samples plus the 3 inner corners
    np.testing.assert_allclose(arm.forward_kinematics(q[0]), [6.3, -6.3], atol=1e-9)


def test_square_beyond_the_reach_names_the_point(arm):
    with pytest.raises(TrajectoryError, match=r"leaves the workspace at t = 0 s: point "
                                              r"\[9\.5, -9\.5\] m is not reachable: it is "
                                              r"13\.43.* beyond its reach of 9 m"):
        check_reachable(arm, square(side=19.0))


def test_hole_in_the_workspace_is_found_by_inverse_kinematics(tmp_path):
    # l1 = 3, l2 = 1: no point closer than 2 m to the base is reachable
    arm = load_arm(write(tmp_path, chain_urdf([3.0, 1.0], [1.0, 1.0])))
    with pytest.raises(TrajectoryError, match=r"leaves the workspace at t = .* s: point .* "
                                              r"is not reachable"):
        check_reachable(arm, Circle(2.5, (1.5, 0.0), 10.0), samples=50)


def two_link_smallest_singular_value(point, length=4.5):
    """σ_min of the l1 = l2 = l arm's task Jacobian at a point, in closed form.

    σ_min σ_max = |det J| = l² |sin q2| and σ_min² + σ_max² = ‖J‖_F² = l² + 2 l² (1 + cos q2),
    with cos q2 from the law of cosines (either elbow branch gives the same values).
    """
    l2 = length**2
    c2 = (np.dot(point, point) - 2 * l2) / (2 * l2)
    det, frob2 = l2 * np.sqrt(1 - c2**2), l2 + 2 * l2 * (1 + c2)
    return np.sqrt((frob2 - np.sqrt(frob2**2 - 4 * det**2)) / 2)


def singular_point(message):
    match = re.search(r"point \[(.*?)\] m needs q = .* smallest singular value is (\S+) m/rad",
                      message)
    return np.array([float(v) for v in match.group(1).split(",")]), float(match.group(2))


def test_stretched_out_corner_is_flagged_as_near_singular(arm):
    """Side 12.727 m puts the first corner 1.5 mm inside the 9 m reach: a straight elbow."""
    with pytest.raises(TrajectoryError) as info:
        check_reachable(arm, square(side=12.727))
    message = str(info.value)
    assert message.startswith("the trajectory passes near a singular configuration at t = 0 s: "
                              "point [6.3635, -6.3635] m needs q = [")
    point, smallest = singular_point(message)
    assert smallest == pytest.approx(two_link_smallest_singular_value(point), rel=2e-3)
    assert smallest < 0.01 * 9.0 and "below singularity_margin 0.01 x the reach 9 m" in message
    # the same corner passes with the check off, and side 12.72 (σ_min / R = 0.0158) passes
    # the default margin but not a margin of 0.02
    check_reachable(arm, square(side=12.727), singularity_margin=0.0)
    check_reachable(arm, square(side=12.72))
    with pytest.raises(TrajectoryError, match="near a singular configuration"):
        check_reachable(arm, square(side=12.72), singularity_margin=0.02)


def test_circle_through_the_base_is_flagged_as_folded(arm):
    """A 2 m circle through the base folds the elbow to π there (at t = 5 s): the check
    stops at the first IK sample closer than σ_min = 0.09 m, which folded is about |p|."""
    with pytest.raises(TrajectoryError) as info:
        check_reachable(arm, Circle(1.0, (1.0, 0.0), 10.0))
    message = str(info.value)
    t = float(re.search(r"configuration at t = (\S+) s", message).group(1))
    point, smallest = singular_point(message)
    assert 4.8 < t < 5.0 and np.linalg.norm(point) < 0.09
    assert smallest == pytest.approx(two_link_smallest_singular_value(point), rel=2e-3)
    assert smallest == pytest.approx(np.linalg.norm(point), rel=2e-3)


def test_tilted_planar_arm_is_checked_in_the_directions_it_spans(tmp_path):
    """Joint axes along (0, 1, 1)/√2: a planar arm with a 3-D task, J of rank 2 everywhere.

    Its third singular value is 0 at every configuration; the check measures the second,
    so a square in the arm's plane passes and one that stretches the arm out does not.
    """
    arm = load_arm(write(tmp_path, chain_urdf([3.0, 3.0, 3.0], [1.5, 1.5, 1.5],
                                              axis="0 0.70710678 0.70710678")))
    assert arm.task.dim == 3 and task_rank(arm) == 2
    plane = Plane((1.0, 0.0, 0.0), (0.0, 0.70710678, -0.70710678))
    check_reachable(arm, square(4.0, (5.0, 0.0, 0.0), 20.0, plane))
    with pytest.raises(TrajectoryError, match=r"singular value 2 \(the arm moves its end "
                                              r"effector in only 2 of the task's 3 directions"):
        check_reachable(arm, square(12.727, (0.0, 0.0, 0.0), 20.0, plane))


def test_near_singular_path_stops_simulate_before_integrating(nominal):
    with pytest.raises(TrajectoryError, match="near a singular configuration at t = 0 s"):
        simulate(nominal, FuzzyAdaptiveController(), square(side=12.727))


def test_reachability_argument_errors(arm):
    with pytest.raises(TrajectoryError, match="3 coordinates but the arm's task has 2"):
        check_reachable(arm, Circle(1.0, (0, 0, 0), plane=Plane()))
    with pytest.raises(TrajectoryError, match="samples must be an integer >= 2"):
        check_reachable(arm, square(), samples=1)
    with pytest.raises(TrajectoryError, match="singularity_margin must be >= 0, got -0.1"):
        check_reachable(arm, square(), singularity_margin=-0.1)


# ---------------------------------------------------------------------- closed loop, n > m


def test_fuzzy_controller_runs_the_redundant_three_link_arm():
    arm = load_arm(shipped_urdf("three_link_planar.urdf"))
    plant = FlexibleJointArm(arm, LinearJoints(500.0, 1.0))
    r = simulate(plant, FuzzyAdaptiveController(), square(), duration=5.0)
    assert r.q.shape == (501, 3)
    # tracking: measured max path error 0.197906 m; margin 5e-6 m = 3x the integrator's
    # error of this number (1.5e-6 m: the default rtol 1e-4 x (1 + δ), |δ| <= 1e-3, against
    # rtol 1e-7, atol 1e-9)
    assert np.max(square().path_distance(r.position)) < 0.19791 + 5e-6


# ------------------------------------------------------------------ example-robot-data arms


def _example(name):
    try:
        return load_example_arm(name)
    except UrdfError as exc:
        if "not installed" in str(exc):
            pytest.skip("example-robot-data is not installed (pip install flexarm[examples])")
        raise


@pytest.mark.parametrize("name", sorted(EXAMPLE_ARMS))
def test_example_robot_data_arm_loads_in_gravity(name, rng):
    arm = _example(name)
    n = {"ur5": 6, "panda": 7}[name]
    assert arm.nq == n and arm.task.dim == 3
    assert arm.end_effector == EXAMPLE_ARMS[name][1]
    np.testing.assert_array_equal(arm.gravity, [0.0, 0.0, -9.81])
    for _ in range(5):
        q = rng.uniform(-2, 2, n)
        M = arm.mass_matrix(q)
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M)[0] > 0
        np.testing.assert_allclose(arm.terms(q, np.zeros(n)).h, arm.gravity_torque(q), atol=1e-10)
        assert np.linalg.norm(arm.gravity_torque(q)) > 1.0  # N·m: gravity acts
    # the meshes resolved inside the package, as absolute paths Pinocchio can load
    visuals = pin.buildGeomFromUrdfString(arm.model, arm.urdf_xml, pin.GeometryType.VISUAL)
    assert visuals.ngeoms > 0


def test_example_arm_reaches_a_circle_in_a_tilted_plane():
    arm = _example("ur5")
    q0 = np.array([0.0, -1.2, 1.5, -1.8, -1.57, 0.0])
    centre = arm.forward_kinematics(q0)
    circle = Circle(0.1, tuple(centre - [0.1, 0.0, 0.0]), 10.0,
                    plane=Plane.from_normal((0.0, 1.0, 1.0)))
    q = check_reachable(arm, circle, samples=40, seed=q0)
    for qk, t in zip(q, np.linspace(0, 10, 40), strict=False):
        np.testing.assert_allclose(arm.forward_kinematics(qk), circle(t)[0], atol=1e-9)
    with pytest.raises(TrajectoryError, match="beyond its reach"):
        check_reachable(arm, Circle(2.0, tuple(centre), 10.0, plane=Plane()))


def test_unknown_example_arm():
    with pytest.raises(UrdfError, match=r"no example arm named 'kuka'; choose one of"):
        load_example_arm("kuka")


def test_solve_ik_on_a_spatial_arm(tmp_path):
    arm = load_arm(write(tmp_path, SPATIAL))
    target = np.array([0.8, 0.3, 0.9])
    np.testing.assert_allclose(arm.forward_kinematics(solve_ik(arm, target)), target, atol=1e-9)


# ----------------------------------------- controller extensions (skipped until applied)

_EXTENDED = hasattr(FuzzyAdaptiveController(), "null_damping")
_pending = pytest.mark.skipif(not _EXTENDED, reason="the fuzzy controller's null-space "
                              "damping and gravity feed-forward are not applied yet")


@_pending
def test_fuzzy_null_space_damping_is_zero_for_the_note_arm_and_damps_self_motion():
    from flexarm.metrics import evaluate

    note = FlexibleJointArm(load_arm(), LinearJoints(500.0, 1.0))
    a = simulate(note, FuzzyAdaptiveController(), square(), duration=5.0)
    b = simulate(note, FuzzyAdaptiveController(null_damping=20.0), square(), duration=5.0)
    np.testing.assert_array_equal(a.q, b.q)  # n == m: the term is skipped, bit for bit
    arm = load_arm(shipped_urdf("three_link_planar.urdf"))
    plant = FlexibleJointArm(arm, LinearJoints(500.0, 1.0))

    def self_motion(r):
        J = arm.jacobian(r.q[-1])
        return np.linalg.norm((np.eye(3) - np.linalg.pinv(J) @ J) @ r.dq[-1])

    free = simulate(plant, FuzzyAdaptiveController(), square())
    damped = simulate(plant, FuzzyAdaptiveController(null_damping=20.0), square())
    assert self_motion(damped) < 0.05 * self_motion(free)
    # still tracking: measured RMS path error 0.0828091 m; integrator's error 2.6e-7 m (as
    # above), so the margin is the 1e-6 m floor (atol) rather than 3x that error
    assert evaluate(damped, square()).rms_path_error_m < 0.082810 + 1e-6


@_pending
def test_fuzzy_gravity_feedforward_holds_the_arm():
    arm = load_arm(gravity=[0.0, -G, 0.0])
    plant = FlexibleJointArm(arm, LinearJoints(500.0, 1.0))
    q0 = solve_ik(arm, np.array([6.3, -6.3]))
    held = simulate(plant, FuzzyAdaptiveController(), None, duration=2.0, q0=q0)
    fell = simulate(plant, FuzzyAdaptiveController(gravity_feedforward=False), None,
                    duration=2.0, q0=q0)
    assert np.max(np.linalg.norm(held.position - held.position[0], axis=1)) < 1e-6
    assert np.max(np.linalg.norm(fell.position - fell.position[0], axis=1)) > 0.1
