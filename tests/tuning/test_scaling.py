"""The scaling rule: the note's gains on the note's arm, its groups held on other arms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import flexarm
from flexarm.scenario import Scenario, load_scenario
from flexarm.tuning import scaled_gains, scales


def _groups(gains, sc):
    """The dimensionless groups of flexarm.tuning.scaling's docstring."""
    w, lam, L = sc.elastic_frequency, sc.task_inertia_kg, sc.path_size_m
    kv = np.atleast_1d(gains["controller.kv"])
    ratio = kv / (2 * np.sqrt(np.asarray(sc.stiffness) * np.asarray(sc.motor_inertia)))
    assert np.ptp(ratio) < 1e-12 * ratio.max()  # one damping ratio on every joint
    return {
        "p": gains["controller.output_gains.position"] / (lam * w**2),
        "d": gains["controller.output_gains.velocity"] / (lam * w),
        "gp": gains["controller.input_gains.position"] * L,
        "gv": gains["controller.input_gains.velocity"] * L * w,
        "v": float(ratio[0]),
    }


@pytest.mark.parametrize("controller, expected", [
    ("fuzzy", {"controller.input_gains.position": 1.5, "controller.input_gains.velocity": 0.1,
               "controller.output_gains.position": 100.0,
               "controller.output_gains.velocity": 270.0, "controller.kv": 35.0}),
    ("pd", {"controller.kp": 3025.0, "controller.kd": 1000.0}),
    ("spong", {"controller.lam": 1.0, "controller.kd": 2.0, "controller.kv": 35.0}),
])
def test_the_rule_on_the_notes_arm_returns_the_notes_gains(controller, expected):
    got = scaled_gains(load_scenario("nominal"), controller)
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=1e-12), key


def test_the_notes_groups_and_scales():
    sc = scales(load_scenario("nominal"))
    assert sc.elastic_frequency == pytest.approx(np.sqrt(500.0))
    assert sc.path_size_m == pytest.approx(12.6)
    assert sc.path_speed == pytest.approx(4 * 12.6 / 60.0, rel=1e-9)
    assert sc.reach_m == pytest.approx(9.0)
    g = _groups(scaled_gains(load_scenario("nominal")), sc)
    # the numbers docs/tuning.md quotes
    assert g["p"] == pytest.approx(0.01579, rel=1e-3)
    assert g["d"] == pytest.approx(0.9529, rel=1e-3)
    assert g["gp"] == pytest.approx(18.9) and g["gv"] == pytest.approx(28.17, rel=1e-3)
    assert g["v"] == pytest.approx(0.7826, rel=1e-3)


def test_the_rule_holds_the_groups_on_other_arms_and_plants():
    note = load_scenario("nominal")
    reference = _groups(scaled_gains(note), scales(note))
    three = Scenario({"arm": {"urdf": str(flexarm.shipped_urdf("three_link_planar.urdf"))},
                      "joints": {"stiffness": 2000.0, "motor_inertia": 0.5},
                      "trajectory": {"kind": "circle", "radius": 2.0, "center": [3.0, 1.0],
                                     "duration": 20.0}})
    other = _groups(scaled_gains(three), scales(three))
    for key, value in reference.items():
        assert other[key] == pytest.approx(value, rel=1e-12), key
    # four times stiffer joints: ω_f doubles, so h_p x4, h_d x2, K_v x2, g_v / 2
    stiff = note.with_values("joints", stiffness=2000.0)
    base, s4 = scaled_gains(note), scaled_gains(stiff)
    assert s4["controller.output_gains.position"] == pytest.approx(
        4 * base["controller.output_gains.position"])
    assert s4["controller.output_gains.velocity"] == pytest.approx(
        2 * base["controller.output_gains.velocity"])
    assert s4["controller.kv"] == pytest.approx(2 * base["controller.kv"])
    assert s4["controller.input_gains.velocity"] == pytest.approx(
        base["controller.input_gains.velocity"] / 2)


def test_joints_that_differ_get_one_fast_gain_each():
    s = load_scenario("nominal").with_values("joints", stiffness=[500.0, 125.0])
    kv = scaled_gains(s)["controller.kv"]
    assert kv == pytest.approx((35.0, 17.5))
    assert scales(s).elastic_frequency == pytest.approx(np.sqrt(125.0))  # the slowest joint


@pytest.mark.slow
def test_the_rule_gets_the_ur5_close_before_any_search():
    """docs/tuning.md: on the UR5's 10 cm circle the rule's start is ~75x better than the
    note's gains (measured over 10 s: 2.6 mm against 19.6 cm RMS path error); here 5 s
    (the issue's 8 cm)."""
    try:
        arm = flexarm.load_example_arm("ur5")
    except flexarm.FlexarmError as exc:
        pytest.skip(str(exc))
    from flexarm.robots import example_robot_data_dir

    share = example_robot_data_dir()
    q0 = np.array([0.0, -1.2, 1.5, -1.8, -1.57, 0.0])
    centre = arm.forward_kinematics(q0) - [0.1, 0.0, 0.0]
    data = {"arm": {"urdf": str(share / "example-robot-data/robots/ur_description/urdf/"
                                         "ur5_robot.urdf"),
                    "package_dirs": [str(share)], "gravity": True},
            "joints": {"stiffness": 500.0, "motor_inertia": 0.05},
            "trajectory": {"kind": "circle", "radius": 0.1,
                           "center": [float(c) for c in centre], "duration": 10.0},
            "simulation": {"duration": 5.0}}
    note = Scenario(data)
    scaled = note
    for path, value in scaled_gains(note).items():
        section, *keys = path.split(".")
        table = dict(scaled.section(section))
        node = table
        for k in keys[:-1]:
            node[k] = dict(node.get(k, {}))
            node = node[k]
        node[keys[-1]] = value
        scaled = Scenario({**scaled.data, section: table})
    before = note.run()[1].rms_path_error_m
    after = scaled.run()[1].rms_path_error_m
    assert before > 0.05  # the note's gains: about 8 cm
    assert after < before / 20
    assert after < 0.005


THREE_LINK = Path(__file__).resolve().parents[2] / "examples/tuning/three_link/nominal.toml"


def test_the_null_damping_rule_on_the_redundant_arm():
    """I_n = n̂ᵀ (M + J_m) n̂ along the unit null vector of J at the start, and the rule's
    K_null = 5 % of the Routh bound K_v I_n / J_m,n; no null damping on the note's arm."""
    from flexarm.ik import solve_ik
    from flexarm.tuning.scaling import NULL_DAMPING_FRACTION

    three = load_scenario(THREE_LINK)
    sc = scales(three)
    arm = three.build_plant().arm
    q0 = solve_ik(arm, three.build_trajectory()(0.0)[0])
    J = arm.jacobian(q0)
    n = np.cross(J[0], J[1])  # the null vector of a 2 x 3 Jacobian, independently of svd
    n /= np.linalg.norm(n)
    assert sc.null_inertia_kgm2 == pytest.approx(n @ arm.mass_matrix(q0) @ n + 1.0, rel=1e-12)
    assert sc.null_motor_inertia_kgm2 == pytest.approx(1.0, rel=1e-12)  # J_m = 1 on every joint
    gains = scaled_gains(three)
    kv = gains["controller.kv"]
    assert gains["controller.null_damping"] == pytest.approx(
        NULL_DAMPING_FRACTION * kv * sc.null_inertia_kgm2, rel=1e-12)
    assert 3.0 < gains["controller.null_damping"] < 4.0  # docs/tuning.md: 3.5 N·m·s/rad
    assert scales(load_scenario("nominal")).null_inertia_kgm2 is None
    assert "controller.null_damping" not in scaled_gains(load_scenario("nominal"))


@pytest.mark.slow
def test_the_routh_bound_on_null_damping_separates_stable_from_diverging():
    """The two-mass model's bound K_v I_n / J_m,n (69.7 N·m·s/rad with the note's K_v) holds
    on the whole closed loop: 0.7 of it tracks as without it, 1.5 of it diverges (measured
    on 20 s: 0.8 x tracks, 1.2 x has its torque grow to 41 N·m, 1.5 x diverges at 5.1 s)."""
    from flexarm.errors import SimulationError

    three = load_scenario(THREE_LINK)
    bound = scales(three).null_damping_bound(35.0)
    assert bound == pytest.approx(69.7, abs=0.05)
    short = three.with_values("simulation", duration=8.0)
    _, stable = short.with_values("controller", null_damping=0.7 * bound).run()
    _, free = short.run()
    assert stable.max_abs_torque_Nm < 1.5 * free.max_abs_torque_Nm
    assert stable.rms_path_error_m < 1.5 * free.rms_path_error_m
    # the scenario's budget (50 000 evaluations) would cut the diverging run short near
    # where it diverges (5.2 s, at dq_m ~ 6e5 rad/s): lifted, so the divergence is seen
    over = short.with_values("controller", null_damping=1.5 * bound)
    with pytest.raises(SimulationError, match="diverged"):
        over.with_values("simulation", max_evaluations=10**6).run()
