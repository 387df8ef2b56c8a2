"""The benchmark's arms: each a scenario with its joints and its default path (docs/benchmark.md).

* ``note``: the note's two-link arm, its nominal joints (k = 500 N·m/rad, J_m = 1 kg·m²,
  Sec. V) and its 12.6 m square in 60 s;
* ``three-link``: the shipped redundant arm (``urdf/three_link_planar.urdf``, the note's
  9 m reach in three links) with the note's joints and square;
* ``ur5``, ``panda``: the arms of example-robot-data in gravity (6 and 7 joints), each on a
  0.1 m circle in the horizontal plane in 10 s, starting at a usual working pose.

**Their joints are this benchmark's choice, not identified values** (we found no published
identification of these arms' joint stiffness we could read): k = 2000 N·m/rad and
J_m = 0.2 kg·m² on every joint, an elastic frequency √(k/J_m) = 100 rad/s, that of the
tests' UR5 (k = 500, J_m = 0.05), where the springs of the shoulder deflect by a few
hundredths of a radian under the arm's weight. A user with identified values passes a
scenario file (``--arm FILE``), whose joints and path are used as they are.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flexarm.errors import ScenarioError, UrdfError
from flexarm.robots import EXAMPLE_ARMS, example_robot_data_dir, load_example_arm
from flexarm.scenario import Scenario, load_scenario
from flexarm.sweep.spec import plain_data

ARMS = ("note", "three-link", "ur5", "panda")
#: Joints of the example arms (module docstring).
EXAMPLE_JOINTS = {"model": "linear", "stiffness": 2000.0, "motor_inertia": 0.2}
#: Start poses [rad] (the IK seed of the circle's first point): the tests' UR5 pose and
#: the Panda's "ready" pose of its makers' examples.
STARTS = {"ur5": [0.0, -1.2, 1.5, -1.8, -1.57, 0.0],
          "panda": [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]}
_NOTE = {"form": "standard", "omega_n": 10.0, "zeta": 0.9}


#: A run whose commanded torque exceeds this many times the URDF's largest effort has run
#: away (``simulation.runaway_torque``): it stops and fails as a divergence does, instead
#: of taking ever smaller steps until its state reaches the divergence bound (a tune's
#: diverging trial cost up to 30 times a converging one). A trial between the effort and
#: this is still run to its end, infeasible with its torque excess as its constraint.
RUNAWAY_FACTOR = 10.0


def arm_scenario(arm: str | Path | Scenario) -> Scenario:
    """The scenario of one benchmark arm: a name of :data:`ARMS`, a TOML file, a Scenario.

    With ``simulation.runaway_torque`` at :data:`RUNAWAY_FACTOR` x :func:`torque_limit`
    unless the scenario gives its own (or runs on MuJoCo, which has no such check).

    Raises:
        ScenarioError: an unknown name or a bad file, or a URDF without effort limits;
            UrdfError: example-robot-data is not installed (``pip install
            flexarm[examples]``) for ``ur5`` or ``panda``.
    """
    scenario = _arm(arm)
    simulation = scenario.section("simulation")
    if "runaway_torque" in simulation or simulation.get("engine") == "mujoco":
        return scenario  # its own bound; MuJoCo's engine has none
    return scenario.with_values("simulation",
                                runaway_torque=RUNAWAY_FACTOR * torque_limit(scenario))


def _arm(arm: str | Path | Scenario) -> Scenario:
    if isinstance(arm, Scenario):
        return arm
    text = str(arm)
    if text in ("note", "three-link"):
        data = plain_data(load_scenario("nominal").data)
        data["name"] = text
        if text == "three-link":
            data.update(description="the shipped three-link planar arm, the note's joints "
                        "and square", arm={"urdf": "flexarm:three_link_planar"})
        return Scenario(data)
    if text in EXAMPLE_ARMS:
        return _example(text)
    if text.endswith(".toml") or Path(text).is_file():
        return load_scenario(text)
    raise ScenarioError(f"--arm {text!r}: choose one of {', '.join(ARMS)} or give a scenario "
                        "file (.toml)")


def _example(name: str) -> Scenario:
    relative, tool, locked = EXAMPLE_ARMS[name]
    try:
        share = example_robot_data_dir()
    except UrdfError as exc:
        raise UrdfError(f"--arm {name}: {exc}") from exc
    arm = load_example_arm(name)
    start = np.asarray(STARTS[name])
    corner = arm.forward_kinematics(start)
    section: dict[str, Any] = {"urdf": str(share / "example-robot-data" / "robots" / relative),
                               "end_effector": tool, "gravity": True,
                               "package_dirs": [str(share)], "start": STARTS[name]}
    if locked:
        section["locked_joints"] = list(locked)
    return Scenario({
        "name": name,
        "description": f"{name} of example-robot-data in gravity, k = 2000 N·m/rad, "
                       "J_m = 0.2 kg·m² (the benchmark's joints, docs/benchmark.md)",
        "arm": section,
        "joints": dict(EXAMPLE_JOINTS),
        "trajectory": {"kind": "circle", "radius": 0.1, "duration": 10.0,
                       "center": [float(corner[0] - 0.1), float(corner[1]), float(corner[2])],
                       "plane_u": [1.0, 0.0, 0.0], "plane_v": [0.0, 1.0, 0.0]},
        "reference": dict(_NOTE),
        "controller": {"kind": "fuzzy"},
    })


def torque_limit(scenario: Scenario) -> float:
    """The largest actuator effort of the arm's URDF [N·m]: the tune's torque constraint.

    One number for the arm (a tune's limit is on the peak |τ| over the joints); the
    held-out ``limits`` condition saturates every joint at its own effort.
    """
    efforts = np.asarray(scenario.build_plant().arm.model.effortLimit, dtype=float)
    finite = efforts[np.isfinite(efforts) & (efforts > 0)]
    if not finite.size:
        raise ScenarioError(f"{scenario.name}: the URDF gives no effort limits; the benchmark "
                            "needs them (the torque constraint and the limits condition)")
    return float(finite.max())
