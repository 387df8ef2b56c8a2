"""The MSAC composite controller (flexarm/controllers/msac.py)."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm import simulate, square
from flexarm.controllers import CONTROLLERS, Observation
from flexarm.controllers.msac import MSACController
from flexarm.errors import ControllerError
from flexarm.metrics import evaluate


def random_observation(nominal, rng):
    q = rng.uniform(-1, 1, 2) + [0.0, 1.2]
    dq, qm, dqm = rng.normal(0, 0.3, 2), q + rng.normal(0, 0.01, 2), rng.normal(0, 0.3, 2)
    y_ref = np.concatenate([nominal.arm.forward_kinematics(q) + rng.normal(0, 0.2, 2),
                            rng.normal(0, 0.5, 2)])
    return Observation(0.3, q, dq, qm, dqm, nominal.arm.terms(q, dq), y_ref,
                       rng.normal(0, 1, 4), rng.uniform(-6, 6, 2), rng.normal(0, 0.8, 2))


def test_msac_is_registered():
    assert CONTROLLERS.get("msac") is MSACController


def test_without_adaptation_it_is_the_fixed_gain_law(nominal, rng):
    """adaptive = false: τ = Jᵀ K_e0 (e_p + α e_v) + K_v (q̇ − q̇_m), and K_I stays K_0."""
    law = MSACController(adaptive=False, ke=17.0, alpha=0.7, kv=30.0).bind(nominal, square())
    for _ in range(20):
        obs = random_observation(nominal, rng)
        z = law.initial_state(obs)
        # even a state moved away from K_0 is not adapted further
        tau, dz, _ = law.instant(obs, z)
        e = obs.error
        expected = obs.arm.J.T @ (17.0 * (e[:2] + 0.7 * e[2:])) + 30.0 * (obs.dq - obs.dqm)
        np.testing.assert_allclose(tau, expected, rtol=1e-13, atol=1e-12)
        np.testing.assert_array_equal(dz, 0.0)


@pytest.mark.slow
def test_fixed_gain_run_is_eq_11_with_constant_gains(nominal):
    law = MSACController(adaptive=False)
    r = simulate(nominal, law, square(), duration=20.0)
    np.testing.assert_array_equal(r.z, np.broadcast_to(r.z[0], r.z.shape))
    assert np.all(r.logs["Kp1"] == 20.0) and np.all(r.logs["Kd2"] == 20.0)
    for i in (300, 1500):
        J = nominal.arm.jacobian(r.q[i])
        e = r.y_ref[i] - r.y[i]
        tau = J.T @ (20.0 * (e[:2] + e[2:])) + 35.0 * (r.dq[i] - r.dqm[i])
        np.testing.assert_allclose(r.tau[i], tau, rtol=1e-10, atol=1e-9)


def test_adaptation_law_is_sac_with_sigma_modification(nominal, rng):
    law = MSACController(gamma_e=3.0, gamma_ff=0.2, proportional=0.5, sigma=0.4, ke=10.0,
                         alpha=0.5).bind(nominal, square())
    obs = random_observation(nominal, rng)
    z = law.initial_state(obs) + rng.normal(0, 1, 20)
    tau, dz, _ = law.instant(obs, z)
    e = obs.error
    e_z = e[:2] + 0.5 * e[2:]
    r = np.concatenate([e_z, obs.y_ref, obs.p_d, obs.v_d])
    T = np.diag([3.0] * 2 + [0.2] * 8)
    K0 = np.hstack([10.0 * np.eye(2), np.zeros((2, 8))])
    K_I = z.reshape(2, 10)
    K = K_I + 0.5 * np.outer(e_z, r) @ T
    np.testing.assert_allclose(dz.reshape(2, 10), np.outer(e_z, r) @ T - 0.4 * (K_I - K0),
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tau, obs.arm.J.T @ (K @ r) + 35.0 * (obs.dq - obs.dqm),
                               rtol=1e-12, atol=1e-10)


@pytest.mark.slow
def test_adaptation_raises_the_gains_and_lowers_the_overshoot(nominal):
    fixed = simulate(nominal, MSACController(adaptive=False), square(), duration=20.0)
    adapted = simulate(nominal, MSACController(), square(), duration=20.0)
    # K_e grows from 20 N/m at the corner (measured 28.1 N/m), and the overshoot falls
    # from 0.410 m (fixed) to 0.293 m
    assert max(adapted.logs["Kp1"].max(), adapted.logs["Kp2"].max()) > 25.0
    assert (evaluate(adapted, square()).overshoot_m
            < 0.8 * evaluate(fixed, square()).overshoot_m)


def test_msac_errors(nominal):
    with pytest.raises(ControllerError, match="msac.alpha must be > 0 s"):
        MSACController(alpha=0.0)
    with pytest.raises(ControllerError, match="msac.sigma must be >= 0 1/s"):
        MSACController(sigma=-1.0)
    with pytest.raises(ControllerError, match=r"msac.kv: expected a scalar or 2 values"):
        MSACController(kv=(1.0, 2.0, 3.0)).bind(nominal, square())
