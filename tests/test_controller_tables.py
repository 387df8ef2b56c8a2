"""[controller.KIND] tables: each controller kind runs with its own gains from one scenario."""

from __future__ import annotations

import pytest

from flexarm.errors import ScenarioError
from flexarm.scenario import Scenario, load_scenario
from flexarm.schema import controller_tables
from flexarm.sweep.spec import SweepSpec
from flexarm.sweep.variation import Grid

TOML = """
[controller]
kind = "fuzzy"
kv = 30.0
[controller.output_gains]
position = 150.0
[controller.spong]
kv = 1.0
kd = 0.5
[controller.pd]
kp = 400.0
"""


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "gains.toml"
    path.write_text(TOML, encoding="utf-8")
    return load_scenario(path)


def test_each_kind_runs_with_its_own_table(scenario):
    fuzzy = scenario.build_controller()
    assert fuzzy.kv == 30.0 and fuzzy.output_gains.position == 150.0
    spong = scenario.with_controller("spong").build_controller()
    assert (spong.kv, spong.kd, spong.lam) == (1.0, 0.5, 1.0)  # lam: not given, the note's
    pd = scenario.with_controller("pd").build_controller()
    assert (pd.kp, pd.kd) == (400.0, 1000.0)
    assert scenario.with_controller("passive").build_controller().name == "passive"


def test_switching_kinds_keeps_every_kinds_gains(scenario):
    spong = scenario.with_controller("spong")
    assert spong.section("controller") == {
        "kind": "spong", "kv": 1.0, "kd": 0.5, "pd": {"kp": 400.0},
        "fuzzy": {"kv": 30.0, "output_gains": {"position": 150.0}}}
    back = spong.with_controller("pd").with_controller("fuzzy")
    assert back.build_controller() == scenario.build_controller()
    assert controller_tables(back.section("controller"))["spong"] == {"kv": 1.0, "kd": 0.5}


def test_the_selected_kind_may_use_its_own_table_but_not_both():
    s = Scenario({"controller": {"kind": "spong", "spong": {"kv": 2.0}}})
    assert s.build_controller().kv == 2.0
    assert s.with_controller("spong").section("controller") == {"kind": "spong", "kv": 2.0}
    with pytest.raises(ScenarioError, match="controller.kv and controller.spong.kv both given"):
        Scenario({"controller": {"kind": "spong", "kv": 3.0, "spong": {"kv": 2.0}}})


@pytest.mark.parametrize("controller, message", [
    ({"spong": {"kp": 1.0}},
     "unknown key controller.spong.kp; allowed: joint_reference, lam, kd, kv"),
    ({"spong": {"kv": -1.0}}, "controller.spong.kv must be >= 0 N·m·s/rad, got -1"),
    ({"spong": 3}, "controller.spong must be a table of the spong controller's parameters"),
    ({"bogus": {"kv": 1.0}}, "unknown key controller.bogus; allowed: kind, kv, .*schedule, .*"
                             r"\[controller.spong\]"),
])
def test_bad_tables_name_the_key(controller, message):
    with pytest.raises(ScenarioError, match=message):
        Scenario({"controller": controller})


def test_a_multi_controller_sweep_runs_each_law_with_its_own_gains(scenario):
    spec = SweepSpec(scenario, ("fuzzy", "pd", "spong"), (Grid("joints.stiffness", 300, 300, 1),),
                     duration=1.0)
    built = {run.controller: Scenario(run.scenario).build_controller() for run in spec.runs()}
    assert built["fuzzy"].kv == 30.0
    assert built["pd"].kp == 400.0
    assert built["spong"].kv == 1.0  # not the default 35
    # varying controller.kv in a spong sweep sets the kind being run
    spec = SweepSpec(scenario, ("spong",), (Grid("controller.kv", 2.0, 4.0, 2),), duration=1.0)
    assert [Scenario(r.scenario).build_controller().kv for r in spec.runs()] == [2.0, 4.0]


@pytest.mark.parametrize("kind, gains", [
    ("fuzzy", {"input_gains.position", "input_gains.velocity", "output_gains.position",
               "output_gains.velocity", "kv", "null_damping", "footprint"}),
    ("composite", {"kp", "kd", "kv", "null_damping"}),
    ("pd", {"kp", "kd", "stiffness", "joint_reference.gain"}),
    ("spong", {"lam", "kd", "kv", "adaptation_gain", "initial_estimate_scale",
               "joint_reference.gain"}),
])
def test_every_gain_is_a_sweep_and_tune_path(kind, gains):
    from flexarm.sweep.spec import numeric_parameters

    paths = {p[len("controller."):] for p in numeric_parameters(load_scenario("nominal"), kind)
             if p.startswith("controller.")}
    assert paths == gains


def test_the_baselines_clik_gain_is_a_scenario_key():
    s = Scenario({"controller": {"kind": "spong", "joint_reference": {"gain": 5.0}}})
    assert s.build_controller().joint_reference.gain == 5.0
    with pytest.raises(ScenarioError, match="controller.joint_reference.gain must be > 0 1/s"):
        Scenario({"controller": {"kind": "pd", "joint_reference": {"gain": 0.0}}})
