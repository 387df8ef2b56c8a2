"""flexarm's elastic-joint plant in MuJoCo, run by a flexarm controller at its rate.

The optional extra ``mujoco`` (``pip install "flexarm[mujoco]"``). :func:`mjcf` writes a
plant with linear joints as MJCF:

* the links as bodies with the URDF's masses, centres of mass and inertias (Pinocchio's
  model, fixed joints merged; the shipped "point masses" carry their 1e-6 kg·m²), each
  revolute joint a hinge about its axis;
* each motor a hinge on the world body whose ``armature`` is J_m, on a body of
  negligible mass (1e-9 kg, 1e-12 kg·m²: the rotor's kinetic energy is ½ J_m q̇_m² to
  1e-12 relative), coupled to its link by a fixed tendon of length q_m,i − q_i with
  stiffness k_i: the spring torque k (q_m − q) of Eqs. (1)-(2) on both;
* gravity as the scenario's, contacts off, MuJoCo's RK4.

:func:`run_mujoco` steps that model with the run's sampled-data blocks
(:class:`~flexarm.sampled.Sampler`: the sensors, the
:class:`~flexarm.runtime.ControllerRuntime`, the delay and the hold), on a grid of
MuJoCo steps of at most :data:`STEP` that lands on every sample, arrival and output
sample (:func:`_grid`), and returns a normal flexarm result. The held torque is constant
over each MuJoCo step, which is exact for a zero-order hold, and a delay of any length
arrives on its own instant. Of the settings, MuJoCo reads the duration and the output
rate; the integrator's (method, tolerances, budgets) are flexarm's.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np
import pinocchio as pin

from flexarm.drive import Outcome, Prepared
from flexarm.errors import FlexarmError, SimulationError, SimulationSettingsError
from flexarm.joints import LinearJoints
from flexarm.loop import BLOW_UP, failure, sample
from flexarm.plant import FlexibleJointArm
from flexarm.sampled import nearest
from flexarm.trajectory import Hold, apart

#: The largest MuJoCo step [s]: RK4's error at 1e-4 s is below 1e-10 rad on the note's arm
#: over 5 s (docs/sampled.md).
STEP = 1e-4
_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
         "JointModelRZ": (0.0, 0.0, 1.0)}


def import_mujoco() -> Any:
    """The ``mujoco`` package, or one error saying how to install it."""
    try:
        import mujoco
    except ImportError as exc:
        raise SimulationSettingsError(
            'simulation.engine = "mujoco" needs MuJoCo: pip install "flexarm[mujoco]"'
        ) from exc
    return mujoco


def check_plant(plant: FlexibleJointArm) -> None:
    """What MuJoCo can model: linear joints (its tendon springs are linear)."""
    if not isinstance(plant.joints, LinearJoints):
        raise SimulationSettingsError(
            f'simulation.engine = "mujoco" models linear joints (joints.model = "linear": a '
            f"tendon spring per joint), got {type(plant.joints).__name__}")
    if plant.coupling_terms is not None:
        raise SimulationSettingsError(
            'simulation.engine = "mujoco" models motors without inertial coupling to the links')


def mjcf(plant: FlexibleJointArm, step: float = STEP) -> str:
    """The plant as an MJCF document (module docstring), with a MuJoCo step of ``step`` s."""
    check_plant(plant)
    model = plant.arm.model
    joints = plant.joints
    assert isinstance(joints, LinearJoints)
    stiffness = np.broadcast_to(joints.stiffness, (plant.n,))
    children: dict[int, list[int]] = {}
    for i in range(1, model.njoints):
        children.setdefault(int(model.parents[i]), []).append(i)

    def body(i: int, depth: int) -> list[str]:
        joint = model.joints[i]
        kind = joint.shortname()
        axis: tuple[float, ...]
        if kind in _AXES:
            axis = _AXES[kind]
        elif kind == "JointModelRevoluteUnaligned":
            axis = tuple(float(a) for a in joint.extract().axis)
        else:
            raise SimulationSettingsError(
                f'simulation.engine = "mujoco" writes revolute joints; joint {model.names[i]!r} '
                f"is a {kind}")
        placement, inertia = model.jointPlacements[i], model.inertias[i]
        quat = pin.Quaternion(placement.rotation)
        I = inertia.inertia  # noqa: E741 - the inertia tensor about the centre of mass
        pad = "  " * depth
        lines = [
            f"{pad}<body name={quoteattr(f'link_{i}')} pos=\"{_v(placement.translation)}\" "
            f'quat="{_v([quat.w, quat.x, quat.y, quat.z])}">',
            f'{pad}  <joint name="link{i}" type="hinge" axis="{_v(axis)}" limited="false"/>',
            f'{pad}  <inertial pos="{_v(inertia.lever)}" mass="{float(inertia.mass)!r}" '
            f'fullinertia="{_v([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>']
        for child in children.get(i, []):
            lines += body(child, depth + 1)
        return [*lines, f"{pad}</body>"]

    links = [line for root in children.get(0, []) for line in body(root, 2)]
    rotors = [
        f'    <body name="rotor_{i}"><joint name="motor{i}" type="hinge" axis="0 0 1" '
        f'armature="{float(plant.motor_inertia[i - 1])!r}" limited="false"/>'
        f'<inertial pos="0 0 0" mass="1e-9" diaginertia="1e-12 1e-12 1e-12"/></body>'
        for i in range(1, plant.n + 1)]
    springs = [
        f'    <fixed name="spring{i}" stiffness="{float(stiffness[i - 1])!r}" '
        f'springlength="0"><joint joint="motor{i}" coef="1"/>'
        f'<joint joint="link{i}" coef="-1"/></fixed>' for i in range(1, plant.n + 1)]
    return "\n".join([
        f"<mujoco model={quoteattr(model.name or 'flexarm')}>",
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{step!r}" integrator="RK4" gravity="{_v(plant.arm.gravity)}">',
        '    <flag contact="disable"/>',
        "  </option>",
        "  <worldbody>", *links, *rotors, "  </worldbody>",
        "  <tendon>", *springs, "  </tendon>",
        "</mujoco>", ""])


def run_mujoco(p: Prepared) -> Outcome:
    """A prepared sampled run (:func:`flexarm.simulate.prepare`) stepped by MuJoCo."""
    try:
        result = _run(p)
    except FlexarmError as exc:
        return Outcome(None, exc, "MuJoCo RK4", False, "engine")
    return Outcome(result, None, "MuJoCo RK4", False, "engine")


def _run(p: Prepared) -> Any:
    mujoco = import_mujoco()
    clock = time.perf_counter()
    plant, sampler = p.blocks.plant, p.sampler
    assert sampler is not None, "a MuJoCo run is a sampled run"
    n, duration, samples = plant.n, p.duration, p.problem.samples
    grid = _grid(np.concatenate([[0.0, duration], sampler.times, sampler.arrivals, samples]),
                 duration)
    model = mujoco.MjModel.from_xml_string(mjcf(plant))
    data = mujoco.MjData(model)
    links = [model.joint(f"link{i}") for i in range(1, n + 1)]
    motors = [model.joint(f"motor{i}") for i in range(1, n + 1)]
    qpos = np.array([j.qposadr[0] for j in links] + [j.qposadr[0] for j in motors])
    qvel = np.array([j.dofadr[0] for j in links] + [j.dofadr[0] for j in motors])
    count = grid.size - 1
    x0 = p.problem.y0[: 4 * n]
    data.qpos[qpos] = np.concatenate([x0[:n], x0[2 * n : 3 * n]])
    data.qvel[qvel] = np.concatenate([x0[n : 2 * n], x0[3 * n :]])
    held = sampler.start(grid, x0, events=False)  # the grid lands on every sample
    due = nearest(grid, samples)  # each output sample's grid point (one of them)
    X = np.empty((samples.size, 4 * n))
    perturbations, next_out = p.blocks.perturbations, 0
    for i in range(count + 1):
        pos, vel = data.qpos[qpos], data.qvel[qvel]
        x = np.concatenate([pos[:n], vel[:n], pos[n:], vel[n:]])
        if not np.abs(x).max() < BLOW_UP:
            raise SimulationError(failure("the run diverged", float(grid[i]), x, plant))
        while next_out < samples.size and due[next_out] == i:
            X[next_out] = x
            next_out += 1
        if i == count:
            break
        if i:
            held = sampler.at_cut(i, x)
        tau = held if perturbations is None else perturbations.apply(held)
        data.qfrc_applied[qvel[n:]] = tau
        model.opt.timestep = grid[i + 1] - grid[i]
        mujoco.mj_step(model, data)
        if p.progress is not None and i % 10_000 == 0:
            p.progress("integrating", float(grid[i]))
    # RK4 evaluates the dynamics four times a step
    result = sample(p.blocks, samples, X, 4 * count, progress=p.progress, held=sampler.record())
    desired = p.blocks.desired
    return dataclasses.replace(
        result, wall_time_s=time.perf_counter() - clock, method="MuJoCo RK4",
        method_reason="engine", plant=plant,
        trajectory=None if isinstance(desired, Hold) else desired)


def _grid(marks: np.ndarray, duration: float) -> np.ndarray:
    """The times MuJoCo steps to: every mark, each gap cut in equal steps of at most STEP.

    The marks are the samples, arrivals, output samples and the ends; marks closer than
    16 ulps of the duration (a sample's k T against an output sample's k (D / N)) are one.
    """
    marks = np.unique(marks[(marks >= 0.0) & (marks <= duration)])
    keep = np.concatenate([[True], apart(marks[:-1], marks[1:], duration)])
    marks = marks[keep]
    marks[-1] = duration
    gaps = np.diff(marks)
    counts = np.maximum(np.ceil(gaps / STEP - 1e-9), 1).astype(int)
    starts = np.repeat(marks[:-1], counts)
    index = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.append(starts + np.repeat(gaps / counts, counts) * index, duration)


def _v(values: Any) -> str:
    return " ".join(repr(float(v)) for v in values)
