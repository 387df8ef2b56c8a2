"""Shipped data by name: ``flexarm:NAME`` in scenarios, load_arm, the URDF commands and
sweeps; an unknown name is an error that lists the shipped ones."""

from __future__ import annotations

import pytest

import flexarm
from flexarm.cli import main
from flexarm.errors import ScenarioError, UrdfError
from flexarm.load import shipped_urdf, shipped_urdf_names, urdf_path
from flexarm.scenario import Scenario, load_scenario
from flexarm.sweep import numeric_parameters


def test_names_are_the_shipped_files():
    assert shipped_urdf_names() == ("three_link_planar", "two_link_planar",
                                    "two_link_planar_rod")
    for name in shipped_urdf_names():
        assert urdf_path(f"flexarm:{name}") == shipped_urdf(f"{name}.urdf")
        assert urdf_path(f"flexarm:{name}.urdf") == shipped_urdf(name)
    assert urdf_path(None) == shipped_urdf()


@pytest.mark.parametrize("name", ["nope", "../two_link_planar", "", "two_link_planar.xml"])
def test_unknown_names_list_the_shipped_ones(name):
    with pytest.raises(UrdfError, match=r"no shipped URDF named .*; available: "
                                        r"three_link_planar, two_link_planar, "
                                        r"two_link_planar_rod"):
        urdf_path(f"flexarm:{name}")


def test_scenario_names_a_shipped_urdf_wherever_it_is(tmp_path):
    path = tmp_path / "sub" / "three.toml"
    path.parent.mkdir()
    path.write_text('[arm]\nurdf = "flexarm:three_link_planar"\n')
    plant = load_scenario(path).build_plant()
    assert plant.n == 3 and plant.arm.urdf == shipped_urdf("three_link_planar.urdf")
    # a plain relative path stays relative to the scenario file
    (tmp_path / "sub" / "mine.urdf").write_bytes(shipped_urdf().read_bytes())
    path.write_text('[arm]\nurdf = "mine.urdf"\n')
    assert load_scenario(path).build_plant().arm.urdf == tmp_path / "sub" / "mine.urdf"


def test_unknown_shipped_name_in_a_scenario_names_the_file_and_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[arm]\nurdf = "flexarm:four_link"\n')
    with pytest.raises(ScenarioError, match=rf"{path}: arm.urdf: no shipped URDF named "
                                            r"'four_link'; available: three_link_planar"):
        load_scenario(path).build_plant()


def test_load_arm_and_sweeps_take_the_name():
    arm = flexarm.load_arm("flexarm:two_link_planar_rod")
    assert arm.urdf == shipped_urdf("two_link_planar_rod.urdf")
    base = load_scenario("nominal")
    scenario = Scenario({**base.data, "arm": {"urdf": "flexarm:three_link_planar"}},
                        base.source)
    paths = numeric_parameters(scenario, "fuzzy")
    assert "arm.links.link3.mass" in paths  # the three-link arm's links are sweep paths


def test_urdf_commands_take_the_name(tmp_path, capsys):
    assert main(["urdf", "show", "flexarm:three_link_planar"]) == 0
    assert "chain: joint1 -> joint2 -> joint3" in capsys.readouterr().out
    out = tmp_path / "heavy.urdf"
    assert main(["urdf", "edit", "flexarm:two_link_planar", str(out), "--set",
                 "link2.mass=2.5"]) == 0
    assert "link2.mass: 1.5075 -> 2.5 kg" in capsys.readouterr().out
    assert main(["urdf", "show", "flexarm:nope"]) == 2
    assert "error: no shipped URDF named 'nope'" in capsys.readouterr().err
