"""Tests of the baselines of Sec. V: the desired joint trajectory, Tomei's PD, Spong's law."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexarm import FlexibleJointArm, LinearJoints, load_arm, simulate, square
from flexarm.controllers.base import Observation
from flexarm.controllers.joint_reference import JointReference
from flexarm.controllers.pd import PDController
from flexarm.controllers.spong import SlotineLiRegressor, SpongController
from flexarm.errors import ControllerError
from flexarm.ik import solve_ik
from flexarm.metrics import evaluate

SHORT = 20.0  # s: the first side, the first corner and 5 s of the second side


def planar_urdf(tmp_path, lengths, masses, axes=None):
    """A serial arm with uniform rods, planar about z unless other axes are given."""
    axes = ["0 0 1"] * len(lengths) if axes is None else axes
    body = ['<robot name="planar"><link name="base"/>']
    parent, offset = "base", 0.0
    for i, (length, mass, axis) in enumerate(zip(lengths, masses, axes, strict=True)):
        inertia = mass * length**2 / 12.0
        body.append(
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/>'
            f'<child link="l{i}"/><origin xyz="{offset} 0 0"/><axis xyz="{axis}"/>'
            '<limit lower="-7" upper="7" effort="1" velocity="1"/></joint>'
            f'<link name="l{i}"><inertial><origin xyz="{length / 2} 0 0"/>'
            f'<mass value="{mass}"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="{inertia}" '
            f'iyz="0" izz="{inertia}"/></inertial></link>'
        )
        parent, offset = f"l{i}", length
    body.append(
        f'<joint name="tool" type="fixed"><parent link="{parent}"/><child link="tip"/>'
        f'<origin xyz="{offset} 0 0"/></joint><link name="tip"/></robot>'
    )
    path = tmp_path / f"planar{len(lengths)}.urdf"
    path.write_text("".join(body))
    return load_arm(path)


@pytest.fixture
def arm3(tmp_path):
    """A redundant planar arm: 3 joints, 2 task coordinates."""
    return planar_urdf(tmp_path, [3.0, 2.5, 2.0], [2.0, 1.5, 1.0])


def circle(t):
    """An analytic smooth task reference p, ṗ, p̈ [m, m/s, m/s²] inside both workspaces."""
    c, r, w = np.array([3.0, 1.0]), 2.0, 0.5
    u = np.array([np.cos(w * t), np.sin(w * t)])
    du = np.array([-u[1], u[0]])
    return c + r * u, r * w * du, -r * w**2 * u


def observe(arm, t, q, dq=None, reference=circle):
    """An observation whose reference-model output is the analytic reference at t."""
    dq = np.zeros(arm.nq) if dq is None else dq
    p, v, a = reference(t)
    return Observation(
        t=t, q=q, dq=dq, qm=q.copy(), dqm=dq.copy(), arm=arm.terms(q, dq),
        y_ref=np.concatenate([p, v]), dy_ref=np.concatenate([v, a]), p_d=p, v_d=v,
    )


def start(arm):
    """A configuration on the circle's point at t = 0."""
    return solve_ik(arm, circle(0.0)[0])


@pytest.fixture(scope="module")
def runs():
    """The note's square on the nominal plant for SHORT s, PD and Spong (run once)."""
    plant = FlexibleJointArm(load_arm(), LinearJoints(500.0, 1.0))
    out = {}
    for ctrl in (PDController(), SpongController()):
        out[ctrl.name] = simulate(plant, ctrl, square(), duration=SHORT)
    return out


# -- the desired joint trajectory ----------------------------------------------------------


def test_joint_reference_starts_at_the_measured_configuration(arm, arm3):
    for a in (arm, arm3):
        q0 = start(a)
        ref = JointReference().bind(a)
        np.testing.assert_array_equal(ref.initial(observe(a, 0.0, q0)), q0)


@pytest.mark.parametrize("which", ["note", "redundant"])
def test_clik_error_decays_at_rate_kappa_and_velocity_is_dq_d(arm, arm3, which):
    """ė = −κ e exactly, so an initial offset decays as e^{−κt}; q̇_d = d q_d/dt."""
    a = arm if which == "note" else arm3
    ref = JointReference(gain=3.0).bind(a)
    q0 = start(a) + 0.02  # off the reference: e(0) ≠ 0
    t = np.linspace(0.0, 2.0, 401)
    sol = solve_ivp(
        lambda s, x: ref.velocity(observe(a, s, x), x)[0], (0, 2.0), q0,
        t_eval=t, rtol=1e-11, atol=1e-12, method="DOP853",
    )
    samples = list(zip(t, sol.y.T, strict=True))
    e = np.array([ref.target(observe(a, s, x), x).task_error for s, x in samples])
    # the integration's own error is ~1e-10; 1e-8 m leaves a margin of 100
    np.testing.assert_allclose(e, np.exp(-3.0 * t)[:, None] * e[0], atol=1e-8)
    # central differences of the sampled q_d: O(dt²) ≈ 1e-7 rad/s for dt = 5 ms
    fd = (sol.y[:, 2:] - sol.y[:, :-2]) / (t[2] - t[0])
    dq = np.array([ref.velocity(observe(a, s, x), x)[0] for s, x in samples[1:-1]])
    np.testing.assert_allclose(fd.T, dq, atol=1e-5)


@pytest.mark.parametrize("which", ["note", "redundant"])
def test_joint_acceleration_is_the_derivative_of_the_velocity(arm, arm3, which):
    """q̈_d against a central difference of q̇_d along the CLIK flow (with a task error)."""
    a = arm if which == "note" else arm3
    ref = JointReference(gain=7.0).bind(a)
    rng = np.random.default_rng(7)
    for t in (0.3, 2.1, 5.0):
        q = solve_ik(a, circle(t)[0], seed=start(a)) + 0.03 * rng.normal(size=a.nq)
        target = ref.target(observe(a, t, q), q)
        h = 1e-5
        plus = ref.velocity(observe(a, t + h, q + h * target.dq), q + h * target.dq)[0]
        minus = ref.velocity(observe(a, t - h, q - h * target.dq), q - h * target.dq)[0]
        # truncation O(h²) ~ 1e-10, rounding ~ 1e-16/h ~ 1e-11
        np.testing.assert_allclose(target.ddq, (plus - minus) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(target.dq, ref.velocity(observe(a, t, q), q)[0], atol=1e-14)


def test_joint_reference_tracks_the_reference_model_along_the_note_run(runs):
    for name, r in runs.items():
        # the run starts on the square: q_d(0) = q(0)
        np.testing.assert_array_equal(r.z[0, :2], r.q[0])
        np.testing.assert_array_equal(r.logs["qd1"], r.z[:, 0])
        # Ω(q_d) follows p_m up to the integrator's error (rtol 1e-4, atol 1e-6 rad on q_d,
        # i.e. ~9e-6 m at the 9 m reach per local error; measured 7e-8 m for Spong under
        # RK45; for PD under LSODA, whose steps follow rounding, 3e-6 m and, after a change
        # of the reference model's rounding alone (its derivative entry by entry instead
        # of a matrix product), 1.1e-5 m)
        assert r.logs["ik_error"].max() < 3e-5, name


# -- Tomei's PD --------------------------------------------------------------------------------


def test_pd_tracks_the_square_with_overshoot(runs):
    pd, spong = evaluate(runs["pd"], square()), evaluate(runs["spong"], square())
    # the arm follows the square: measured max path error 0.33675 m; margin 3e-4 m = 3x the
    # integrator's error of this number (9.7e-5 m: LSODA at the default rtol 1e-4 x (1 + δ),
    # |δ| <= 1e-3, against rtol 1e-7, atol 1e-9) ...
    assert pd.max_path_error_m < 0.33676 + 3e-4
    # ... but overshoots the first corner far more than the model-based law (0.34 vs
    # 0.04 m measured; the note: "significant overshoots at each direction change")
    assert pd.overshoot_per_corner_m[0] > 3 * spong.overshoot_per_corner_m[0]
    assert np.all(np.isfinite(runs["pd"].tau))


def test_pd_forms_differ_only_by_the_velocity_feedforward(arm, nominal):
    """Tomei's regulation law and the tracking form differ by K_d q̇_d, nothing else."""
    q = start(arm)
    held = lambda t: (circle(0.0)[0], np.zeros(2), np.zeros(2))  # noqa: E731
    z = q + np.array([0.01, -0.02])  # q_d off the point: q̇_d = J⁻¹ κ e ≠ 0
    for reference in (held, circle):
        obs = observe(arm, 0.0, q, dq=np.array([0.1, -0.2]), reference=reference)
        tracking = PDController().bind(nominal, None)
        regulation = PDController(form="regulation").bind(nominal, None)
        dq_d = tracking.clik.velocity(obs, z)[0]
        np.testing.assert_allclose(
            tracking.instant(obs, z)[0] - regulation.instant(obs, z)[0], 1000.0 * dq_d, atol=1e-9
        )
    # at rest on the held point q̇_d = 0 and the two laws coincide
    obs = observe(arm, 0.0, q, reference=held)
    np.testing.assert_allclose(
        tracking.instant(obs, q)[0], regulation.instant(obs, q)[0], rtol=0, atol=1e-9
    )


def test_pd_per_joint_gains(arm, nominal):
    q = start(arm)
    obs = observe(arm, 0.0, q)
    z = q + np.array([0.01, 0.0])
    scalar = PDController().bind(nominal, None).instant(obs, z)[0]
    tuple_ = PDController(kp=(3025.0, 3025.0), kd=(1000.0, 1000.0)).bind(nominal, None)
    np.testing.assert_allclose(tuple_.instant(obs, z)[0], scalar)


# -- Spong's composite controller ----------------------------------------------------------


@pytest.mark.parametrize("which", ["note", "rod", "redundant"])
def test_regressor_reproduces_the_slow_model(arm, rod_arm, arm3, rng, which):
    """Y θ = (M + J_m) q̈_r + C(q, q̇) q̇_r, C Pinocchio's Christoffel matrix."""
    a = {"note": arm, "rod": rod_arm, "redundant": arm3}[which]
    jm = np.linspace(0.5, 1.5, a.nq)
    Y = SlotineLiRegressor(a, jm)
    assert Y.size == 11 * a.nq
    for _ in range(5):
        q, dq, dq_r, ddq_r = rng.normal(size=(4, a.nq)) * [[3.0], [1.0], [1.0], [2.0]]
        expected = (a.mass_matrix(q) + np.diag(jm)) @ ddq_r + a.coriolis_matrix(q, dq) @ dq_r
        np.testing.assert_allclose(Y(q, dq, dq_r, ddq_r) @ Y.true_parameters, expected,
                                   rtol=0, atol=1e-10)


def test_slow_term_makes_the_rigid_model_dissipative(arm, nominal, rng):
    """On (M + J_m) q̈ + C q̇ = τ_s: d/dt ½ σᵀ(M + J_m)σ = −σᵀ K_d σ (Ṁ − 2C skew)."""
    ctrl = SpongController(kd=(2.0, 5.0), kv=0.0).bind(nominal, None)
    Mbar = lambda q: arm.mass_matrix(q) + np.eye(2)  # noqa: E731 (J_m = 1)
    for _ in range(5):
        q, dq = rng.normal(size=2), rng.normal(size=2)
        t = rng.uniform(0, 10)
        q_d = solve_ik(arm, circle(t)[0], seed=q)
        obs = observe(arm, t, q, dq)
        obs = Observation(**{**obs.__dict__, "dqm": dq})  # no fast torque
        target = ctrl.clik.target(obs, q_d)
        tau_s = ctrl.instant(obs, q_d)[0]
        ddq = np.linalg.solve(Mbar(q), tau_s - arm.coriolis_matrix(q, dq) @ dq)
        sigma = (dq - target.dq) + (q - q_d)
        dsigma = (ddq - target.ddq) + (dq - target.dq)
        h = 1e-6
        dM = (arm.mass_matrix(q + h * dq) - arm.mass_matrix(q - h * dq)) / (2 * h)
        dV = sigma @ Mbar(q) @ dsigma + 0.5 * sigma @ dM @ sigma
        # finite-difference Ṁ: error ~1e-9 relative; the values are O(1..100)
        np.testing.assert_allclose(dV, -sigma @ np.diag([2.0, 5.0]) @ sigma, rtol=1e-6,
                                   atol=1e-7)


def test_spong_tracks_the_square_on_the_nominal_plant(runs):
    r = runs["spong"]
    m = evaluate(r, square())
    # measured: 0.042859 m overshoot (also the max path error), 0.050889 m from y_m at most
    # (the spring's lag at the corner); the integrator's error of each is 1.9e-7 m (RK45 at
    # the default rtol 1e-4 x (1 + δ), |δ| <= 1e-3, against rtol 1e-7, atol 1e-9): the margin
    # is the 1e-6 m floor (atol) rather than 3x that error
    assert m.overshoot_per_corner_m[0] < 0.042859 + 1e-6
    assert m.max_path_error_m < 0.042859 + 1e-6
    assert np.linalg.norm(r.position - r.y_ref[:, :2], axis=1).max() < 0.050890 + 1e-6


def test_spong_on_a_near_rigid_plant_tracks_the_reference_model(arm, runs):
    """k = 10⁴ N·m/rad is close to the slow model the law is designed for."""
    stiff = FlexibleJointArm(arm, LinearJoints(1e4, 1.0))
    r = simulate(stiff, SpongController(), square(), duration=SHORT)
    deviation = np.linalg.norm(r.position - r.y_ref[:, :2], axis=1)
    nominal = np.linalg.norm(runs["spong"].position - runs["spong"].y_ref[:, :2], axis=1)
    # singular perturbation: the deviation shrinks like 1/k (2.3 mm here, 51 mm at k = 500);
    # measured 2.33876 mm, integrator's error 1.1e-8 m (as above): margin the 1e-6 m floor
    assert deviation.max() < 2.3388e-3 + 1e-6
    assert deviation.max() < 0.1 * nominal.max()


def test_adaptive_with_true_estimates_equals_exact_law(arm, nominal, rng):
    exact = SpongController().bind(nominal, None)
    adaptive = SpongController(adaptive=True, initial_estimate_scale=1.0).bind(nominal, None)
    q, dq = start(arm), rng.normal(size=2)
    obs = observe(arm, 1.0, q, dq)
    z0 = adaptive.initial_state(obs)
    assert adaptive.state_size == 2 + 22 == z0.size
    np.testing.assert_allclose(
        adaptive.instant(obs, z0)[0], exact.instant(obs, z0[:2])[0], rtol=1e-12, atol=1e-10
    )


def test_adaptive_mode_learns_on_the_nominal_plant(nominal):
    """θ̂ stays bounded and the tracking error falls side after side (50 % low start)."""
    adaptive = simulate(nominal, SpongController(adaptive=True), square())
    frozen = simulate(nominal, SpongController(adaptive=True, adaptation_gain=1e-12), square())
    t = adaptive.t
    sides = [(t >= a) & (t < a + 15.0) for a in (0.0, 15.0, 30.0, 45.0)]
    true_norm = np.linalg.norm(SlotineLiRegressor(nominal.arm, np.ones(2)).true_parameters)
    assert adaptive.logs["theta_norm"].max() < 1.5 * true_norm
    err = [adaptive.logs["joint_error"][s].max() for s in sides]
    model = [adaptive.logs["model_error"][s].max() for s in sides]
    still = [frozen.logs["joint_error"][s].max() for s in sides]
    # measured: joint error per side 0.174, 0.187, 0.151, 0.111 rad (frozen: 0.19..0.27);
    # slow-model torque error 13, 40, 32, 23 N·m (frozen: 13, 47, 47, 46)
    assert err[3] < 0.75 * err[1]
    assert model[3] < 0.75 * model[1]
    assert err[3] < 0.6 * still[3]


# -- validation ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: PDController(kp=-1.0), r"pd\.kp must be > 0 N·m/rad, got -1"),
        (lambda: PDController(kp=0.0), r"pd\.kp"),
        (lambda: PDController(kd=(1.0, float("nan"))), r"pd\.kd \(joint 2\) must be finite"),
        (lambda: PDController(form="tomei"), r"pd\.form must be one of"),
        (lambda: PDController(kd="high"), r"pd\.kd must be a number or one per joint"),
        (lambda: SpongController(lam=0.0), r"spong\.lam must be > 0 1/s"),
        (lambda: SpongController(kd=-2.0), r"spong\.kd must be >= 0 N·m·s/rad, got -2"),
        (lambda: SpongController(kv=(35.0, -1.0)), r"spong\.kv \(joint 2\) must be >= 0"),
        (lambda: SpongController(adaptation_gain=0.0), r"adaptation_gain must be > 0, got 0"),
        (lambda: SpongController(initial_estimate_scale=-0.5), r"initial_estimate_scale"),
        (lambda: SpongController(adaptive=1), r"spong\.adaptive must be true or false, got 1"),
        (lambda: JointReference(gain=0.0), r"joint_reference\.gain must be > 0 1/s, got 0"),
        (lambda: PDController(joint_reference=JointReference(gain=-1.0)), r"joint_reference\.gain"),
    ],
)
def test_invalid_parameters_raise(make, match):
    with pytest.raises(ControllerError, match=match):
        make()


@pytest.mark.parametrize(
    ("ctrl", "match"),
    [
        (PDController(kp=(1.0, 2.0, 3.0)), r"pd\.kp: expected a scalar or 2 values"),
        (SpongController(kv=(1.0, 2.0, 3.0)), r"spong\.kv: expected a scalar or 2"),
        (SpongController(adaptive=True, adaptation_gain=(1.0, 2.0)),
         r"adaptation_gain \(Γ\): expected a scalar or 22 values"),
    ],
)
def test_gain_length_is_checked_at_bind(nominal, ctrl, match):
    with pytest.raises(ControllerError, match=match):
        ctrl.bind(nominal, square())


def test_unbound_controller_says_to_bind(arm):
    q = start(arm)
    with pytest.raises(ControllerError, match=r"not bound to a plant; call bind"):
        PDController().instant(observe(arm, 0.0, q), q)[0]
    with pytest.raises(ControllerError, match=r"regressor exists only"):
        SpongController().regressor  # noqa: B018


@pytest.mark.parametrize("ctrl", [PDController(), SpongController(),
                                  SpongController(adaptive=True, initial_estimate_scale=1.0)],
                         ids=["pd", "spong", "spong-adaptive-exact"])
def test_baselines_hold_the_arm_against_gravity(ctrl):
    """In a vertical plane, at the static equilibrium, each baseline holds the arm still."""
    arm = load_arm(gravity=[0.0, -9.81, 0.0])
    plant = FlexibleJointArm(arm, LinearJoints(500.0, 1.0))
    q0 = solve_ik(arm, np.array([6.3, -6.3]))
    r = simulate(plant, ctrl, None, duration=2.0, q0=q0)  # qm0: springs preloaded
    drift = np.max(np.linalg.norm(r.position - r.position[0], axis=1))
    assert drift < 1e-6  # m: g(q_d) (and the offset K⁻¹ g) carry the weight exactly


def test_slotine_li_regressor_includes_gravity(rng):
    arm = load_arm(gravity=[0.0, -9.81, 0.0])
    jm = np.array([1.0, 2.0])
    Y = SlotineLiRegressor(arm, jm)
    for _ in range(5):
        q, dq, dq_r, ddq_r = (rng.uniform(-1, 1, 2) for _ in range(4))
        expected = ((arm.mass_matrix(q) + np.diag(jm)) @ ddq_r
                    + arm.coriolis_matrix(q, dq) @ dq_r + arm.gravity_torque(q))
        np.testing.assert_allclose(Y(q, dq, dq_r, ddq_r) @ Y.true_parameters, expected,
                                   atol=1e-10)


def test_task_larger_than_joint_space_is_refused(tmp_path):
    # joint axes z and y are not parallel: the task is the 3-D position, m = 3 > n = 2
    spatial = planar_urdf(tmp_path, [2.0, 1.0], [1.0, 1.0], axes=["0 0 1", "0 1 0"])
    plant = FlexibleJointArm(spatial, LinearJoints(500.0, 1.0))
    with pytest.raises(ControllerError, match=r"3 coordinates \(x, y, z\) but the arm has only 2"):
        SpongController().bind(plant, None)


def test_singular_jacobian_is_reported(arm):
    ref = JointReference().bind(arm)
    q = np.zeros(2)  # stretched out: det J = l1 l2 sin q2 = 0
    with pytest.raises(ControllerError, match=r"singular at t = 0 s, q_d = \[0\. 0\.\]"):
        ref.velocity(observe(arm, 0.0, q), q)


def test_rod_arm_is_supported(rod_arm):
    plant = FlexibleJointArm(rod_arm, LinearJoints(500.0, 1.0))
    r = simulate(plant, SpongController(), square(), duration=2.0)
    assert r.z.shape == (201, 2)
    assert r.logs["ik_error"].max() < 1e-6
