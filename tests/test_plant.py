"""The flexible-joint plant, Eqs. (1)-(2): energy, the rigid limit, parameter checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexarm import (
    FlexibleJointArm,
    InstantController,
    LinearJoints,
    PassiveController,
    load_arm,
    simulate,
)
from flexarm.errors import JointModelError


def test_unforced_undamped_plant_conserves_energy(nominal):
    q0 = np.array([0.3, -0.8])
    result = simulate(
        nominal,
        PassiveController(),
        None,
        duration=5.0,
        q0=q0,
        dq0=np.array([0.4, -0.3]),
        qm0=q0 + np.array([0.05, -0.02]),
        dqm0=np.array([-0.2, 0.6]),
        rtol=1e-10,
        atol=1e-12,
    )
    states = np.hstack([result.q, result.dq, result.qm, result.dqm])
    energy = np.array([nominal.energy(x) for x in states])
    # the integrator's local error at rtol 1e-10 accumulates to ~1e-9 relative drift
    assert np.ptp(energy) / energy[0] < 1e-7
    assert np.all(result.tau == 0.0)


def test_unforced_undamped_plant_in_gravity_conserves_energy():
    """The note's arm in a vertical plane (gravity −y; gravity=True is along its joint axes
    and does no work), falling freely for 3 s: the links swing by up to 2.7 rad and
    206 J pass between the gravity potential and the kinetic and spring energies. Without
    V_g the "total" would drift by those 206 J; with it, E stays constant to what the
    integrator allows. Measured peak-to-peak drift of E over the 3 s: 1.2e-4 J at
    rtol 1e-6 / atol 1e-8, 1.3e-6 J at 1e-8 / 1e-10, 1.3e-8 J at 1e-10 / 1e-12 (it
    scales with the tolerance, so it is the integrator's); the bound is 8x the last."""
    arm = load_arm(gravity=[0.0, -9.81, 0.0])
    plant = FlexibleJointArm(arm, LinearJoints(500.0, 1.0))
    q0 = np.array([0.3, -0.8])
    result = simulate(
        plant,
        PassiveController(),
        None,
        duration=3.0,
        q0=q0,
        dq0=np.array([0.4, -0.3]),
        qm0=q0 + np.array([0.05, -0.02]),
        dqm0=np.array([-0.2, 0.6]),
        rtol=1e-10,
        atol=1e-12,
    )
    states = np.hstack([result.q, result.dq, result.qm, result.dqm])
    energy = np.array([plant.energy(x) for x in states])
    gravity = np.array([arm.potential_energy(q) for q in result.q])
    assert np.ptp(gravity) > 200.0  # the check has something to find
    assert np.ptp(energy) < 1e-7  # J
    assert np.all(result.tau == 0.0)


def test_gravity_potential_is_zero_without_gravity_and_the_potential_of_g(arm, rng):
    """V_g = 0 on the note's space arm; in gravity ∂V_g/∂q = g(q) (central differences,
    step 1e-6 rad: truncation ~1e-11, rounding ~1e-8 N·m at V_g ~ 100 J)."""
    assert arm.potential_energy(np.array([0.3, 0.4])) == 0.0
    vertical = load_arm(gravity=[0.0, -9.81, 0.0])
    eps = 1e-6
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 2)
        dV = [(vertical.potential_energy(q + eps * e) - vertical.potential_energy(q - eps * e))
              / (2 * eps) for e in np.eye(2)]
        np.testing.assert_allclose(dV, vertical.gravity_torque(q), atol=1e-6)
    # point masses: V_g = m g (y1 + y2) with g = 9.81 m/s² along −y
    q = np.array([0.3, 0.4])
    y = 4.5 * np.sin(q[0]) + np.array([0.0, 4.5 * np.sin(q[0] + q[1])])
    assert vertical.potential_energy(q) == pytest.approx(1.5075 * 9.81 * np.sum(y), rel=1e-12)


def test_springs_exchange_energy_between_motor_and_link(nominal):
    q0 = np.zeros(2)
    result = simulate(
        nominal, PassiveController(), None, duration=1.0, q0=q0, qm0=q0 + 0.1, rtol=1e-9, atol=1e-11
    )
    assert np.max(np.abs(result.dq)) > 0.01  # the loaded springs set the links moving
    assert np.max(np.abs(result.dqm)) > 0.1


def test_derivative_is_eqs_1_and_2(nominal, rng):
    arm = nominal.arm
    for _ in range(10):
        x = rng.normal(size=8)
        tau = rng.normal(size=2) * 10
        q, dq, qm, dqm = x[:2], x[2:4], x[4:6], x[6:]
        M, C = arm.mass_matrix(q), arm.coriolis_matrix(q, dq)
        ddq = np.linalg.solve(M, 500.0 * (qm - q) - C @ dq)
        ddqm = tau - 500.0 * (qm - q)
        np.testing.assert_allclose(
            nominal.derivative(x, tau), np.concatenate([dq, ddq, dqm, ddqm]), atol=1e-10
        )


def rigid_response(arm, jm, tau, q0, duration):
    """The rigid arm with the motor inertia on the link: (M + J_m) q̈ + C q̇ = τ."""

    def rhs(t, x):
        q, dq = x[:2], x[2:]
        acc = np.linalg.solve(arm.mass_matrix(q) + np.diag(jm), tau - arm.nonlinear_effects(q, dq))
        return np.concatenate([dq, acc])

    sol = solve_ivp(
        rhs,
        (0, duration),
        np.concatenate([q0, np.zeros(2)]),
        rtol=1e-10,
        atol=1e-12,
        dense_output=True,
    )
    return sol.sol


class ConstantTorque(InstantController):
    def instant(self, obs, z):
        return np.array([20.0, -5.0]), (), ()


def test_very_stiff_springs_recover_the_rigid_arm(arm):
    q0 = np.array([0.2, 0.9])
    rigid = rigid_response(arm, np.ones(2), np.array([20.0, -5.0]), q0, 2.0)
    errors = []
    for k in (1e4, 1e6):
        plant = FlexibleJointArm(arm, LinearJoints(k, 1.0))
        result = simulate(
            plant,
            ConstantTorque(),
            None,
            duration=2.0,
            q0=q0,
            rtol=1e-10,
            atol=1e-12,
            method="DOP853",
            sample_rate=20,
        )
        errors.append(np.max(np.abs(result.q - rigid(result.t)[:2].T)))
    # the deflection needed to carry the torque is τ/k, so the error shrinks like 1/k
    assert errors[1] < 1e-4
    assert errors[1] < errors[0] / 30


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"stiffness": -5.0}, r"stiffness( \(joint 1\))? must be > 0 N·m/rad, got -5"),
        ({"stiffness": [500.0, 0.0]}, r"stiffness( \(joint 2\))? must be > 0"),
        ({"motor_inertia": float("nan")}, r"motor_inertia must be finite, got nan"),
    ],
)
def test_bad_joint_parameters(kwargs, message):
    with pytest.raises(JointModelError, match=message):
        LinearJoints(**kwargs)


def test_per_joint_length_must_match(arm):
    with pytest.raises(JointModelError,
                       match=r"stiffness: expected a scalar or 2 values \(one per joint\)"):
        FlexibleJointArm(arm, LinearJoints([1.0, 2.0, 3.0]))
