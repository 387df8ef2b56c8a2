"""flexarm's plant written as MJCF and stepped by MuJoCo: the independent engine agrees.

The model is checked term by term (mass matrix, gravity against Pinocchio), then the
motion: open loop, the same held torques on the note's arm and the three-link arm in
gravity; closed loop, a flexarm controller at 1 kHz on both engines. The tolerances come
from the engines' measured accuracy: MuJoCo's RK4 at 1e-4 s has a global error of order
h⁴ (below 1e-12 rad over these runs, measured), flexarm's RK45 runs at rtol 1e-11 for
the open-loop comparison; both are held to 1e-9 rad.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from flexarm import simulate  # noqa: E402
from flexarm.cli import main  # noqa: E402
from flexarm.controllers.base import InstantController  # noqa: E402
from flexarm.joints import LinearJoints  # noqa: E402
from flexarm.load import load_arm, shipped_urdf  # noqa: E402
from flexarm.mujoco import mjcf  # noqa: E402
from flexarm.plant import FlexibleJointArm  # noqa: E402
from flexarm.robots import load_example_arm  # noqa: E402
from flexarm.sampling import Control  # noqa: E402
from flexarm.scenario import Scenario, load_scenario  # noqa: E402

G = 9.81


@dataclass(frozen=True)
class Wave(InstantController):
    """A known open-loop torque per joint: an offset and two sines."""

    name: ClassVar[str] = "wave"

    def instant(self, obs, z):
        j = np.arange(obs.q.size)
        return 2.0 + 1.5 * np.sin((3.0 + j) * obs.t) + 0.5 * np.cos((7.0 - j) * obs.t), (), ()


def _plants():
    note = load_scenario("nominal").build_plant()
    three = FlexibleJointArm(load_arm(shipped_urdf("three_link_planar.urdf"),
                                      gravity=[0.0, -G, 0.0]),
                             LinearJoints(stiffness=500.0, motor_inertia=1.0))
    return {"note": note, "three-link in gravity": three}


def _model(plant):
    model = mujoco.MjModel.from_xml_string(mjcf(plant))
    return model, mujoco.MjData(model)


def _addresses(model, n):
    qpos = [model.joint(f"{kind}{i}").qposadr[0] for kind in ("link", "motor")
            for i in range(1, n + 1)]
    dof = [model.joint(f"{kind}{i}").dofadr[0] for kind in ("link", "motor")
           for i in range(1, n + 1)]
    return np.array(qpos), np.array(dof)


@pytest.mark.parametrize("arm_name", ["note", "three-link in gravity", "ur5", "panda"])
def test_the_mjcf_model_has_pinocchios_mass_matrix_and_gravity(arm_name, rng):
    """M(q) and g(q) of MuJoCo's model against Pinocchio's, on arms with rotated frames."""
    if arm_name in ("ur5", "panda"):
        plant = FlexibleJointArm(load_example_arm(arm_name),
                                 LinearJoints(stiffness=3000.0, motor_inertia=0.2))
    else:
        plant = _plants()[arm_name]
    n, arm = plant.n, plant.arm
    model, data = _model(plant)
    qpos, dof = _addresses(model, n)
    for _ in range(3):
        q = rng.uniform(-1.5, 1.5, n)
        data.qpos[qpos] = np.concatenate([q, q])  # springs unloaded: no tendon force
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        M = full[np.ix_(dof, dof)]
        np.testing.assert_allclose(M[:n, :n], arm.mass_matrix(q), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(np.diag(M[n:, n:]), plant.motor_inertia + 1e-12,
                                   rtol=1e-12)
        assert np.all(M[:n, n:] == 0.0)
        np.testing.assert_allclose(data.qfrc_bias[dof[:n]], arm.gravity_torque(q),
                                   rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("arm_name", ["note", "three-link in gravity"])
def test_the_same_held_torques_give_the_same_motion_on_both_engines(arm_name):
    plant = _plants()[arm_name]
    runs = {engine: simulate(plant, Wave(), duration=3.0, control=Control(rate=1000.0),
                             engine=engine, rtol=1e-11, atol=1e-13)
            for engine in ("flexarm", "mujoco")}
    flexarm_run, mujoco_run = runs["flexarm"], runs["mujoco"]
    assert mujoco_run.method == "MuJoCo RK4"
    np.testing.assert_array_equal(flexarm_run.tau, mujoco_run.tau)  # open loop: the same
    for name in ("q", "qm"):
        gap = np.abs(getattr(mujoco_run, name) - getattr(flexarm_run, name)).max()
        assert gap < 1e-9, (name, gap)  # measured: 1.5e-14 (note), 2e-12 (three-link)
    assert np.abs(mujoco_run.y[:, :2] - flexarm_run.y[:, :2]).max() < 1e-8
    assert np.abs(flexarm_run.q[-1] - flexarm_run.q[0]).max() > 0.1  # it moved


def test_samples_and_delays_off_the_step_grid_are_stepped_to_exactly():
    """Output samples at 3 kHz, a 0.25 ms delay and an end that is no multiple of 1e-4 s:
    MuJoCo steps land on each, so the engines still agree to the integrators' accuracy."""
    plant = _plants()["note"]
    runs = {engine: simulate(plant, Wave(), duration=0.05003, sample_rate=3000.0,
                             control=Control(rate=1000.0, delay=2.5e-4), engine=engine,
                             rtol=1e-11, atol=1e-13)
            for engine in ("flexarm", "mujoco")}
    assert np.array_equal(runs["flexarm"].t, runs["mujoco"].t)
    np.testing.assert_array_equal(runs["flexarm"].tau, runs["mujoco"].tau)
    for name in ("q", "dq", "qm", "dqm"):
        gap = np.abs(getattr(runs["mujoco"], name) - getattr(runs["flexarm"], name)).max()
        assert gap < 1e-10, (name, gap)


def test_every_sample_is_taken_where_the_grid_merged_its_marks():
    """A delay a few ulps short of a period puts arrivals next to samples: the grid merges
    such marks, and each sample is still taken at its nearest grid point (an arrival of a
    sample never taken would find no torque)."""
    scenario = load_scenario("nominal")
    result, _ = Scenario({**scenario.data, "simulation": {
        "duration": 0.03, "sample_rate": 3000.0, "engine": "mujoco"},
        "control": {"rate": 1000.0, "delay": 0.0009999999999999436}}, scenario.source).run()
    assert result.method == "MuJoCo RK4"
    held = result.tau[result.t > 0.0011]  # from the second arrival on: each a new command
    assert np.all(np.abs(held).max(axis=1) > 0) and np.unique(held, axis=0).shape[0] > 20


@pytest.mark.parametrize("kind", ["fuzzy", "pd", "spong"])
def test_a_controller_at_1khz_tracks_alike_on_both_engines(kind):
    """The RMS tracking error of flexarm's sampled run and of MuJoCo's agree to 1e-6.

    Measured over 10 s: 1e-12 relative (fuzzy, PD, Spong), the states within 4e-13 rad;
    flexarm at its default tolerances, the pieces between samples being 1 ms short.
    """
    base = load_scenario("nominal")
    scenario = Scenario({**base.data, "simulation": {"duration": 3.0},
                         "control": {"rate": 1000.0}}, base.source).with_controller(kind)
    _, ours = scenario.run()
    _, theirs = scenario.with_values("simulation", engine="mujoco").run()
    for key in ("rms_tracking_error_m", "rms_path_error_m", "max_abs_torque_Nm"):
        assert getattr(theirs, key) == pytest.approx(getattr(ours, key), rel=1e-6), key
    assert theirs.integration_method == "MuJoCo RK4"


def test_flexarm_simulate_engine_mujoco_writes_a_normal_result(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--engine", "mujoco", "--duration", "1", "--out", str(out),
                 "--html", str(tmp_path / "arm.html")]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["integration_method"] == "MuJoCo RK4"
    assert metrics["integration_reason"] == "engine"
    assert math.isfinite(metrics["rms_tracking_error_m"])
    assert (out / "timeseries.csv").stat().st_size > 0 and (out / "tracking.png").exists()
    assert (tmp_path / "arm.html").stat().st_size > 0


@pytest.mark.parametrize(("text", "message"), [
    ('[joints]\nmodel = "nonlinear"\n[simulation]\nengine = "mujoco"\n',
     r'simulation.engine = "mujoco" models linear joints \(joints.model = "linear"'),
    ('[disturbance]\nforce = 1.0\n[simulation]\nengine = "mujoco"\n',
     r'simulation.engine = "mujoco" runs without \[disturbance\]'),
    ('[simulation]\nengine = "bullet"\n', "simulation.engine must be one of flexarm, mujoco"),
    ('[simulation]\nengine = "mujoco"\nmethod = "LSODA"\n',
     r"simulation.method = 'LSODA' is for flexarm's engine"),
])
def test_what_the_mujoco_engine_cannot_model_is_one_error_line(tmp_path, capsys, text,
                                                               message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "o"
    assert main(["simulate", "--scenario", str(path), "--duration", "0.1", "--out",
                 str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1, err
    assert __import__("re").search(message, err), err
    assert not out.exists()
