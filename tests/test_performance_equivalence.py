"""Every speed-up against the straightforward implementation it replaced (docs/performance.md).

The references below are the code as it was before each optimisation, kept here: the
numpy fuzzy engine against the compiled kernel, ``np.linalg.solve`` on the full inertia
matrix against the small and block solves, the single-purpose Pinocchio calls against
``Arm.terms``, and the original right-hand side (``A x + B u``, ``plant.derivative``,
``Observation.error``) against the lean one. Tolerances are per case, with the reason.
No test here times anything: speed lives in ``benchmarks/``.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import flexarm.fuzzy
from flexarm import (
    FlexibleJointArm,
    FuzzyAdaptiveController,
    LinearJoints,
    NonlinearJoints,
    PDController,
    ReferenceModel,
    SpongController,
    simulate,
    square,
)
from flexarm.arm import ArmTerms
from flexarm.controllers.base import Observation, law_at, observation_row
from flexarm.errors import FuzzyError, SimulationError
from flexarm.fuzzy import (
    Gauss,
    GaussLeftShoulder,
    GaussRightShoulder,
    MamdaniSystem,
    Sigmoid,
    note_gain_schedule,
    tables,
)
from flexarm.loop import Blocks, ClosedLoop
from flexarm.plant import _solve_small

NOTE = note_gain_schedule()
# Both fuzzy implementations read the same tables; they differ by the order of the sums
# over the rules and by the numpy engine's key offsets (comparisons exact to ulp(2 K)),
# which moves a lambda by ~1e-14 at most; 1e-12 leaves a margin of ~100x.
FUZZY_EXACT = 1e-12


@pytest.fixture(scope="module")
def compiled():
    """The compiled kernel module; skip where numba does not import (as the engine does)."""
    try:
        from flexarm.fuzzy import kernel
    except Exception as exc:
        pytest.skip(f"numba does not import: {exc}")
    return kernel


def _random_system(rng):
    """A system with every set type, 1-3 inputs, random rules and output grid."""
    def random_set(name):
        kind = rng.integers(4)
        c = float(rng.uniform(-1.0, 1.0))
        if kind == 3:
            return Sigmoid(name, float(rng.choice([-1, 1]) * rng.uniform(2.0, 60.0)), c)
        return (Gauss, GaussLeftShoulder, GaussRightShoulder)[kind](
            name, c, float(rng.uniform(0.02, 0.5)))

    n_inputs = int(rng.integers(1, 4))
    input_sets = tuple(tuple(random_set(f"S{j}") for j in range(int(rng.integers(1, 5))))
                       for _ in range(n_inputs))
    output_sets = tuple(random_set(f"O{k}") for k in range(int(rng.integers(1, 5))))
    combos = np.array(np.meshgrid(*[range(len(s)) for s in input_sets], indexing="ij"))
    combos = combos.reshape(n_inputs, -1).T
    rules = tuple((tuple(int(a) for a in ant), int(rng.integers(len(output_sets))))
                  for ant in combos if rng.random() < 0.8) or ((tuple(combos[0]), 0),)
    return MamdaniSystem(
        input_sets=input_sets, output_universe=(-1.0, 1.0),
        output_points=int(rng.integers(2, 150)), output_sets=output_sets, rules=rules,
        area_rule=str(rng.choice(["trapezoid", "sum"])),
        center_rule=str(rng.choice(["parameter", "centroid"])))


# -- the fuzzy engine: compiled kernel against the numpy engine --------------------------------


@pytest.mark.parametrize("seed", range(25))
def test_compiled_kernel_equals_the_numpy_engine_on_random_systems(compiled, seed):
    rng = np.random.default_rng(seed)
    try:
        system = _random_system(rng)
    except FuzzyError:  # an output set with no mass on the grid: nothing to compare
        pytest.skip("degenerate random system")
    t = system.tables
    X = rng.uniform(-1.5, 1.5, (200, system.n_inputs))
    X[:3] = [[-np.inf], [np.inf], [0.0]]
    ref = tables.run_numpy(t, X)
    fast = tables.run_compiled(compiled, t, X)
    if ref is None:  # some row fires no rule: both must say so
        assert fast is None
        return
    assert fast is not None and fast.shape == ref.shape
    assert np.abs(fast - ref).max() <= FUZZY_EXACT


def test_compiled_kernel_reports_what_the_numpy_engine_reports(compiled):
    system = MamdaniSystem(
        input_sets=((Gauss("Z", 0.0, 0.1), Sigmoid("P", 30.0, 1.0)),),
        output_universe=(0.0, 1.0), output_points=10,
        output_sets=(Gauss("LO", 0.0, 0.3), Gauss("HI", 1.0, 0.3)),
        rules=(((0,), 0), ((1,), 1)))
    t = system.tables
    for X in (np.array([[np.nan]]), np.array([[-50.0]]), np.zeros((0, 1))):
        ref, fast = tables.run_numpy(t, X), tables.run_compiled(compiled, t, X)
        assert (ref is None) == (fast is None)
        if ref is not None:
            assert fast.shape == ref.shape == (X.shape[0], 1)
    # the public API raises the same error either way
    with pytest.raises(FuzzyError, match="input 0 is NaN"):
        system.evaluate(np.nan)
    with pytest.raises(FuzzyError, match="no rule fires"):
        system.evaluate(-50.0)


def test_the_notes_lambdas_are_the_same_with_and_without_numba(compiled, monkeypatch):
    monkeypatch.setattr(tables, "kernel_module", lambda: compiled)
    rng = np.random.default_rng(7)
    e_pos = np.concatenate([rng.normal(0, 0.1, 500), [0.0, 1e300, -1e300, 2.0, -2.0]])
    e_vel = np.concatenate([rng.normal(0, 2.0, 500), [0.0, -1e300, 1e300, 30.0, -30.0]])
    lam_fast = NOTE.lambdas(e_pos, e_vel)
    monkeypatch.setattr(tables, "kernel_module", lambda: None)
    assert tables.active_kernel() == "numpy"
    lam_ref = NOTE.lambdas(e_pos, e_vel)
    for fast, ref in zip(lam_fast, lam_ref, strict=True):
        assert np.abs(fast - ref).max() <= FUZZY_EXACT
    # and the same errors for non-finite inputs
    with pytest.raises(FuzzyError, match=r"e_vel\[1\] must be finite, got inf"):
        NOTE.lambdas([0.0, 0.0], [0.0, np.inf])


def test_nonfinite_errors_are_named_on_the_compiled_path(compiled, monkeypatch):
    monkeypatch.setattr(tables, "kernel_module", lambda: compiled)
    assert tables.active_kernel() == "numba"
    with pytest.raises(FuzzyError, match=r"e_pos\[0\] must be finite, got nan"):
        NOTE.lambdas([np.nan], [0.0])


def test_kernel_choice_by_environment(monkeypatch):
    choose = tables.kernel_module.__wrapped__
    monkeypatch.setenv("FLEXARM_FUZZY_KERNEL", "numpy")
    assert choose() is None
    monkeypatch.setenv("FLEXARM_FUZZY_KERNEL", "fortran")
    with pytest.raises(FuzzyError, match=r"FLEXARM_FUZZY_KERNEL must be one of \('numba', "
                                         r"'numpy'\) or unset, got 'fortran'"):
        choose()
    # as without numba: the kernel module does not import
    monkeypatch.setitem(sys.modules, "flexarm.fuzzy.kernel", None)
    monkeypatch.delattr(flexarm.fuzzy, "kernel", raising=False)
    monkeypatch.setenv("FLEXARM_FUZZY_KERNEL", "numba")
    with pytest.raises(FuzzyError, match=r"numba does not import .*pip install numba"):
        choose()
    monkeypatch.delenv("FLEXARM_FUZZY_KERNEL")
    assert choose() is None  # unset: the numpy fallback, silently


# -- the plant: small and block solves against np.linalg.solve on the full system -------------


def _reference_accelerations(plant, terms, x, tau):
    """plant.accelerations as it was: one np.linalg.solve of [[M, S], [Sᵀ, J_m]]."""
    q, dq, qm, dqm = plant.split(x)
    spring = plant.joints.spring_torque(qm - q, dqm - dq)
    link_rhs = spring - terms.h
    motor_rhs = tau - spring - plant.joints.motor_friction(dqm)
    S = plant.joints.coupling()
    if S is None:
        return np.linalg.solve(terms.M, link_rhs), motor_rhs / plant.joints.motor_inertia
    n = plant.n
    full = np.block([[terms.M, S], [S.T, np.diag(plant.joints.motor_inertia)]])
    acc = np.linalg.solve(full, np.concatenate([link_rhs, motor_rhs]))
    return acc[:n], acc[n:]


@pytest.mark.parametrize("joints", [LinearJoints(500.0, 1.0), LinearJoints([200.0, 800.0], 0.3),
                                    NonlinearJoints(), NonlinearJoints(gear_ratio=[50.0, 80.0])])
def test_plant_accelerations_equal_the_full_solve(arm, joints, rng):
    plant = FlexibleJointArm(arm, joints)
    for _ in range(50):
        x = rng.normal(0.0, 1.0, 8)
        tau = rng.normal(0.0, 30.0, 2)
        terms = arm.terms(x[:2], x[2:4])
        got = plant.accelerations(terms, x, tau)
        ref = _reference_accelerations(plant, terms, x, tau)
        for g, r in zip(got, ref, strict=True):
            # cond(M) < 1e3 here: agreement to ~1e-13 relative; 1e-11 is a wide margin
            np.testing.assert_allclose(g, r, rtol=1e-11, atol=1e-11 * np.abs(r).max())


def test_small_solve_equals_numpy_and_raises_like_it(rng):
    for n in (1, 2, 3, 5):
        for _ in range(30):
            A = rng.normal(size=(n, n)) + n * np.eye(n)
            b = rng.normal(size=n)
            np.testing.assert_allclose(_solve_small(A, b), np.linalg.solve(A, b), rtol=1e-12,
                                       atol=1e-13)
    for n in (1, 2, 3):
        with pytest.raises(np.linalg.LinAlgError):
            _solve_small(np.ones((n, n)) if n > 1 else np.zeros((1, 1)), np.ones(n))


# -- the arm: Arm.terms against the single-purpose calls --------------------------------------


def test_arm_terms_equal_the_single_purpose_methods(arm, rod_arm, rng):
    for a in (arm, rod_arm):
        for _ in range(50):
            q, dq = rng.uniform(-3.0, 3.0, 2), rng.normal(0.0, 2.0, 2)
            terms = a.terms(q, dq)
            assert isinstance(terms, ArmTerms)
            # CRBA and computeAllTerms sum in different orders: ~1e-14 of |M| ~ 100 kg·m²
            np.testing.assert_allclose(terms.M, a.mass_matrix(q), rtol=1e-13, atol=1e-12)
            np.testing.assert_array_equal(terms.M, terms.M.T)
            np.testing.assert_allclose(terms.h, a.nonlinear_effects(q, dq), rtol=1e-13,
                                       atol=1e-12)
            np.testing.assert_array_equal(terms.J, a.jacobian(q))
            np.testing.assert_allclose(terms.position, a.forward_kinematics(q), atol=1e-14)
            np.testing.assert_array_equal(terms.velocity, a.jacobian(q) @ dq)


def test_arm_terms_own_their_arrays(arm):
    """Nothing returned may alias Pinocchio's data, which the next call overwrites."""
    first = arm.terms(np.array([0.1, 0.2]), np.array([0.3, 0.4]))
    kept = {name: getattr(first, name).copy() for name in ("M", "h", "J", "position")}
    arm.terms(np.array([1.1, -0.7]), np.array([-2.0, 1.0]))
    for name, value in kept.items():
        np.testing.assert_array_equal(getattr(first, name), value)


# -- the closed loop: the lean right-hand side against the original one -----------------------


def _loop(plant, controller, reference=None):
    """The closed loop of one run (N = 1) with a bound controller."""
    return ClosedLoop([Blocks(plant, controller.bind(plant, square()), square(),
                              reference or ReferenceModel())])


def _derivative(loop, t, x):
    return loop.derivative(np.array([t]), x[None])[0]


def _reference_rhs(loop, t, x):
    """The single run's right-hand side as it was: A x + B u, plant.derivative, three
    concatenations, one instant."""
    blocks = loop.blocks[0]
    plant, controller = blocks.plant, blocks.controller
    A, B = blocks.reference.matrices(plant.arm.task.dim)
    a, b = plant.state_size, plant.state_size + A.shape[0]
    x_plant, x_ref, z = x[:a], x[a:b], x[b:]
    q, dq, qm, dqm = plant.split(x_plant)
    p_d, v_d = blocks.desired(t)
    dx_ref = A @ x_ref + B @ np.concatenate([p_d, v_d])
    obs = Observation(t=t, q=q, dq=dq, qm=qm, dqm=dqm, arm=plant.arm.terms(q, dq),
                      y_ref=x_ref, dy_ref=dx_ref, p_d=p_d, v_d=v_d)
    e = obs.error  # the fuzzy torque as it was, from Observation.error
    if isinstance(controller, FuzzyAdaptiveController):
        c, m = controller, e.size // 2
        lam_p, lam_d = c.schedule.lambdas(e[:m], e[m:])
        kp = lam_p * c.schedule.output_gains.position
        kd = lam_d * c.schedule.output_gains.velocity
        tau = obs.arm.J.T @ (kp * e[:m] + kd * e[m:]) + np.asarray(c.kv) * (dq - dqm)
        dz = np.zeros(0)
    else:
        tau, dz = _separate_torque_and_derivative(controller, obs, z)
    dx_plant = plant.derivative(x_plant, tau, obs.arm)
    return np.concatenate([dx_plant, obs.dy_ref, dz])


def _separate_torque_and_derivative(c, obs, z):
    """The joint-space baselines' torque and ż as they were: each computed on its own
    (q̇_d twice for PD, the target and the regressor twice for adaptive Spong)."""
    n = c.clik.n
    if isinstance(c, PDController):
        q_d = z[:n]
        tau = c.kp * (q_d - obs.qm) + c.kd * (c.clik.velocity(obs, q_d)[0] - obs.dqm)
        return tau, c.clik.velocity(obs, q_d)[0]
    target = c.clik.target(obs, z[:n])
    slow, sigma, _ = c._slow(obs, target, z[n:])
    tau = slow - c.kd * sigma + c.kv * (obs.dq - obs.dqm)
    if not c.adaptive:
        return tau, c.clik.velocity(obs, z[:n])[0]
    target = c.clik.target(obs, z[:n])
    _, sigma, Y = c._slow(obs, target, z[n:])
    return tau, np.concatenate([target.dq, -c.adaptation_gain * (Y.T @ sigma)])


@pytest.mark.parametrize("controller", [FuzzyAdaptiveController(), PDController(),
                                        SpongController(), SpongController(adaptive=True)])
@pytest.mark.parametrize("form", ["standard", "printed"])
@pytest.mark.parametrize("joints", [LinearJoints(500.0, 1.0), NonlinearJoints()])
def test_rhs_equals_the_original_right_hand_side(arm, controller, form, joints):
    plant = FlexibleJointArm(arm, joints)
    run = simulate(plant, controller, square(), duration=3.0, sample_rate=20.0,
                   reference=ReferenceModel(form=form))
    loop = _loop(plant, controller, ReferenceModel(form=form))
    for i in range(0, run.t.size, 7):
        x = np.concatenate([run.q[i], run.dq[i], run.qm[i], run.dqm[i], run.y_ref[i], run.z[i]])
        got, ref = _derivative(loop, float(run.t[i]), x), _reference_rhs(loop, float(run.t[i]), x)
        # [A B] [x; u] sums in another order than A x + B u (a 0 can come out as 1e-14
        # from terms of ~ω_n² |p| = 630 m/s²), and the 2 x 2 solve is not LAPACK's: ~1e-15
        # of the largest term of each sum; 1e-12 of 1e3 is a wide margin
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-9)


def test_divergence_test_is_entry_wise(nominal):
    """A state diverged when some entry is beyond 1e6 in magnitude or not finite, not
    when its norm is: row by row, the others untouched."""
    loop = _loop(nominal, FuzzyAdaptiveController())
    x = np.concatenate([np.zeros(8), [6.3, -6.3, 0.0, 0.0]])
    big = x.copy()
    big[4:8] = 9e5  # every entry < 1e6, the norm 1.8e6: not diverged
    failed = {}
    loop.check(np.zeros(1), big[None], failed)
    assert failed == {}
    for bad in (1.0000001e6, -2e6, np.nan, np.inf, 1e200):
        y = x.copy()
        y[5] = bad
        ClosedLoop(loop.blocks * 2).check(np.zeros(2), np.array([big, y]), failed)
        assert list(failed) == [1] and isinstance(failed[1], SimulationError)
        assert "the run diverged at t = 0 s" in str(failed.pop(1))


def test_sampled_outputs_equal_the_right_hand_sides_functions(nominal):
    """After integration (the stacked sampling): y is Observation.y, and τ is the
    controller's torque there."""
    run = simulate(nominal, FuzzyAdaptiveController(), square(), duration=2.0)
    controller = FuzzyAdaptiveController()
    loop = _loop(nominal, controller)
    for i in range(0, run.t.size, 17):
        x = np.concatenate([run.q[i], run.dq[i], run.qm[i], run.dqm[i]])[None]
        obs = observation_row(loop.observation(run.t[i : i + 1], x, run.y_ref[i : i + 1],
                                               loop.terms(x[:, :2], x[:, 2:4])), 0)
        np.testing.assert_array_equal(run.position[i], obs.arm.position)
        np.testing.assert_array_equal(run.y[i], obs.y)
        np.testing.assert_allclose(run.tau[i], law_at(controller, obs, np.zeros(0))[0], rtol=0,
                                   atol=1e-12)


def test_the_nominal_run_is_the_same_without_numba(nominal, compiled, monkeypatch):
    """The whole nominal run on the numpy fuzzy path against the compiled one."""
    monkeypatch.setattr(tables, "kernel_module", lambda: compiled)
    fast = simulate(nominal, FuzzyAdaptiveController(), square(), duration=20.0)
    monkeypatch.setattr(tables, "kernel_module", lambda: None)
    slow = simulate(nominal, FuzzyAdaptiveController(), square(), duration=20.0)
    # rounding-level differences of the lambdas (1e-14) pass through the adaptive steps;
    # a micrometre is a thousand times below the run's accuracy (0.014 mm) and the target
    gap = np.max(np.linalg.norm(fast.position - slow.position, axis=1))
    assert gap < 1e-6
    np.testing.assert_allclose(fast.logs["lambda1"], slow.logs["lambda1"], atol=1e-6)


def test_import_flexarm_leaves_the_subsystems_for_later():
    """``import flexarm`` (every command's first step) imports no scipy integrator,
    compiler, figure, cluster or tuner; the lazily imported names are the same objects."""
    code = ("import sys, flexarm; print(' '.join(m for m in ('scipy.integrate', 'scipy.linalg',"
            " 'numba', 'matplotlib', 'dask', 'optuna', 'flexarm.tuning')"
            " if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True).stdout.split()
    assert loaded == []
    import flexarm
    import flexarm.batch
    import flexarm.tuning

    assert flexarm.simulate_many is flexarm.batch.simulate_many
    assert flexarm.Run is flexarm.batch.Run and flexarm.tune is flexarm.tuning.tune
    assert set(flexarm.__all__) <= set(dir(flexarm))
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        flexarm.nothing  # noqa: B018
