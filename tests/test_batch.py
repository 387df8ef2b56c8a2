"""The batch integrator: each run its own steps, bit for bit what it is alone."""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from flexarm import (
    FlexibleJointArm,
    FuzzyAdaptiveController,
    LinearJoints,
    NonlinearJoints,
    PDController,
    ReferenceModel,
    SpongController,
    load_arm,
    shipped_urdf,
    square,
)
from flexarm.batch import Run, simulate_many
from flexarm.controllers.base import (
    Controller,
    InstantController,
    Observation,
    law_at,
    observation_row,
    stack_observations,
)
from flexarm.drive import alone as scipy_alone
from flexarm.errors import ControllerError, SimulationError
from flexarm.fuzzy import OutputGains
from flexarm.loop import Blocks, ClosedLoop
from flexarm.parameters import parameter
from flexarm.plant import _solve_small
from flexarm.reference import FORMS
from flexarm.settings import SimulationSettings
from flexarm.simulate import prepare, simulate
from flexarm.terms import TermsPass

FIELDS = ("t", "q", "dq", "qm", "dqm", "tau", "y", "y_ref", "p_d", "v_d", "z")


@pytest.fixture(scope="module")
def arm():
    return load_arm()


@pytest.fixture(scope="module")
def path():
    """A small square with corners every 3 s: a 7 s run restarts at two breakpoints."""
    return square(side=4.0, center=(4.0, 0.0), duration=12.0)


def _fuzzy(arm, path, k, duration=7.0, joints=None, **kwargs):
    joints = joints or LinearJoints(k, 1.0)
    return Run(FlexibleJointArm(arm, joints), FuzzyAdaptiveController(**kwargs), path,
               SimulationSettings(duration=duration))


def _scipy_rk45(run, **changes):
    """The run by scipy's RK45 (solve_ivp) on the same loop: the reference algorithm."""
    settings = dataclasses.replace(run.settings, **changes)
    outcome = scipy_alone(prepare(dataclasses.replace(run, settings=settings)), "RK45", "test")
    assert outcome.ok, outcome.error
    return outcome.result


def _same(a, b):
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.logs.keys() == b.logs.keys()
    for name in a.logs:
        np.testing.assert_array_equal(a.logs[name], b.logs[name], err_msg=name)
    assert a.rhs_evaluations == b.rhs_evaluations


def test_a_run_is_bit_for_bit_the_same_alone_and_in_a_batch_of_64(arm, path):
    """64 runs of different stiffness, tolerance and gains, plus nonlinear joints and a
    failing run in the same call: each batched run equals the same run alone, bit for bit."""
    ks = np.linspace(300.0, 1000.0, 60)
    runs = [_fuzzy(arm, path, k) for k in ks]
    runs[7] = Run(runs[7].plant, runs[7].controller, path,
                  SimulationSettings(duration=7.0, rtol=1e-6, atol=1e-8))
    runs[11] = _fuzzy(arm, path, 500.0, kv=20.0, output_gains=OutputGains(80.0, 200.0))
    runs += [_fuzzy(arm, path, 500.0, joints=NonlinearJoints()),
             _fuzzy(arm, path, 500.0, joints=NonlinearJoints(friction=False)),
             _fuzzy(arm, path, 500.0, duration=3.0),
             _fuzzy(arm, path, 500.0, output_gains=OutputGains(1e5, 1e5))]  # diverges
    many = simulate_many(runs)
    assert len(many) == 64
    assert not many[-1].ok and isinstance(many[-1].error, SimulationError)
    assert all(o.ok and o.batched for o in many[:-1])
    for i in (0, 7, 11, 33, 59, 60, 61, 62, 63):
        alone = simulate_many([runs[i]])[0]
        assert (alone.steps, alone.rejected_steps) == (many[i].steps, many[i].rejected_steps)
        if alone.ok:
            _same(alone.result, many[i].result)
        else:
            assert str(alone.error) == str(many[i].error)
    # the runs really took their own steps
    assert len({o.steps for o in many[:60]}) > 20


def _perturbed(arm, path, seed, k=500.0, controller=None, duration=7.0, noise=True,
               limits=True, force=True, pulse=0.0, torque=True):
    from flexarm.disturbances import Actuators, Disturbance, SensorNoise

    return Run(FlexibleJointArm(arm, LinearJoints(k, 1.0)),
               controller or FuzzyAdaptiveController(), path, SimulationSettings(duration=duration),
               noise=SensorNoise(seed=seed, bandwidth=10.0, position_rms=2e-3,
                                 velocity_rms=2e-2) if noise else None,
               disturbance=Disturbance(force=[0.0, -5.0] if force else [0.0, 0.0],
                                       force_time=2.5, force_duration=pulse,
                                       torque_rms=0.5 if torque else 0.0, seed=seed),
               actuators=Actuators(saturate=True, limit=30.0) if limits else None)


def test_perturbed_runs_batch_and_are_bit_for_bit_the_same_alone_and_in_a_batch_of_64(
        arm, path):
    """Noise, a force that switches on, a random link torque and torque limits: the run is
    batched, and equals itself alone, bit for bit, among 63 others with other seeds and
    stiffnesses (with and without noise, which batch apart)."""
    runs = [_perturbed(arm, path, s, k=300.0 + 10 * s, noise=s % 2 == 0, limits=s % 3 != 1,
                       force=s % 5 != 2, pulse=1.0 if s % 4 == 1 else 0.0, torque=s % 7 != 3)
            for s in range(60)]
    runs += [_fuzzy(arm, path, 300.0 + 10 * s) for s in range(4)]  # none among them
    many = simulate_many(runs, progress=False)
    assert all(o.ok and o.batched and o.reason == "controller" for o in many)
    for i in (0, 1, 2, 3, 4, 5, 10, 31, 59, 62, 63):
        alone = simulate_many([runs[i]], progress=False)[0]
        _same(alone.result, many[i].result)
        assert alone.result.perturbations.keys() == many[i].result.perturbations.keys()
        for key in alone.result.perturbations:
            np.testing.assert_array_equal(alone.result.perturbations[key],
                                          many[i].result.perturbations[key], err_msg=key)
    saturated = many[0].result.perturbations["saturated"]
    assert 0 < saturated.mean() < 1  # the limits act, part of the time
    assert "noise_q1" in many[0].result.perturbations
    assert "noise_q1" not in many[1].result.perturbations
    assert "saturated" not in many[1].result.perturbations  # s = 1: no limits
    assert dict(many[63].result.perturbations) == {}


def test_a_perturbed_batched_run_agrees_with_scipys_rk45_to_the_integration_error(arm, path):
    """The batched Dormand-Prince against scipy's RK45 on the same loop: at rtol 1e-9 the
    two agree to 1e-7 m."""
    run = _perturbed(arm, path, 5, duration=5.0)
    tight = dict(rtol=1e-9, atol=1e-11)
    settings = dataclasses.replace(run.settings, **tight)
    batched = simulate_many([dataclasses.replace(run, settings=settings)],
                            progress=False)[0].result
    alone = _scipy_rk45(run, **tight)
    assert np.abs(batched.position - alone.position).max() < 1e-7
    # the noisy q̇_m differs most between the two step sequences (8e-7 rad/s measured,
    # 1e-8 at rtol 1e-11), and τ carries it times K_v = 35 N·m·s/rad
    assert np.abs(batched.dqm - alone.dqm).max() < 2e-6
    np.testing.assert_allclose(batched.tau, alone.tau, atol=35 * 2e-6)


def test_arms_in_other_planes_batch_apart(arm, path, tmp_path):
    """The note's arm turned to the x-z plane (joints about y) has the same n and m but
    task rows (x, z): its run must not share the x-y arm's Pinocchio pass."""
    text = shipped_urdf().read_text(encoding="utf-8").replace('axis xyz="0 0 1"',
                                                             'axis xyz="0 1 0"')
    (tmp_path / "xz.urdf").write_text(text, encoding="utf-8")
    xz = load_arm(tmp_path / "xz.urdf")
    assert xz.task.rows == (0, 2) and arm.task.rows == (0, 1)
    runs = [_fuzzy(arm, path, 500.0, duration=2.0), Run(
        FlexibleJointArm(xz, LinearJoints(500.0, 1.0)), FuzzyAdaptiveController(), path,
        SimulationSettings(duration=2.0))]
    for run, outcome in zip(runs, simulate_many(runs), strict=True):
        assert outcome.batched
        _same(outcome.result, simulate_many([run])[0].result)
    with pytest.raises(ValueError, match="differ in n or in their task rows"):
        TermsPass([arm, xz])


def test_batched_runs_are_scipys_rk45(arm, path):
    """Same tableau, error control and step rule as scipy's RK45: the same number of
    evaluations and paths within 1e-9 m (measured 2.4e-10 m here; the stages' and the
    error norm's sums round differently, BLAS in scipy, a fixed order here, so the step
    sizes differ in their last bits; the run's own integration error is ~1e-5 m)."""
    runs = [_fuzzy(arm, path, k) for k in (300.0, 700.0)] + [
        _fuzzy(arm, path, 500.0, joints=NonlinearJoints())]
    for run, outcome in zip(runs, simulate_many(runs), strict=True):
        ref = _scipy_rk45(run)
        assert abs(outcome.result.rhs_evaluations - ref.rhs_evaluations) <= 12  # the start
        assert outcome.result.method == ref.method == "RK45"
        np.testing.assert_allclose(outcome.result.position, ref.position, rtol=0, atol=1e-9)
        np.testing.assert_allclose(outcome.result.tau, ref.tau, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(outcome.result.t, ref.t)


def test_spong_runs_batch_through_the_loop_default(arm, path):
    run = Run(FlexibleJointArm(arm, LinearJoints(500.0, 1.0)), SpongController(), path,
              SimulationSettings(duration=2.5))
    adaptive = Run(run.plant, SpongController(adaptive=True), path, run.settings)
    both = simulate_many([run, adaptive])
    for r, o in zip((run, adaptive), both, strict=True):
        assert o.batched
        ref = _scipy_rk45(r)
        assert abs(o.result.rhs_evaluations - ref.rhs_evaluations) <= 12
        np.testing.assert_allclose(o.result.position, ref.position, rtol=0, atol=1e-9)


def test_stiff_runs_leave_the_batch(arm, path):
    """PD names LSODA; a small motor under the default K_v (K_v/J_m = 3500 1/s) is found
    stiff by the Hairer-Wanner test; the note's fuzzy loop is not."""
    plant = FlexibleJointArm(arm, LinearJoints(500.0, 1.0))
    two, one = SimulationSettings(duration=2.0), SimulationSettings(duration=1.0)
    runs = [Run(plant, PDController(), path, two),
            Run(FlexibleJointArm(arm, LinearJoints(500.0, 0.01)), FuzzyAdaptiveController(),
                path, one),
            Run(plant, PDController(), path, SimulationSettings(duration=2.0, method="RK45")),
            _fuzzy(arm, path, 500.0)]
    pd, small, forced, fuzzy = simulate_many(runs)
    assert (pd.method, pd.reason, pd.batched) == ("LSODA", "controller", False)
    assert pd.result.method == "LSODA"
    np.testing.assert_array_equal(pd.result.q, simulate(plant, PDController(), path, two).q)
    assert small.method == "LSODA" and small.reason.startswith("stiff at t = ")
    assert small.result.method == "LSODA" and small.result.t[-1] == 1.0
    assert forced.method == "LSODA" and forced.reason.startswith("stiff")
    assert fuzzy.batched and fuzzy.method == "RK45" and fuzzy.reason == "controller"
    # alone, the stiff run is moved the same way
    alone = simulate(runs[1].plant, runs[1].controller, path, one)
    assert (alone.method, alone.method_reason) == ("LSODA", small.reason)
    _same(alone, small.result)


@dataclass(frozen=True)
class _Fragile(InstantController):
    """Zero torque that fails after ``fail_after`` s (a law that breaks for one run)."""

    name: ClassVar[str] = "fragile"
    fail_after: float = 1e9

    def instant(self, obs: Observation, z: np.ndarray) -> tuple:
        if obs.t > self.fail_after:
            raise ControllerError(f"fragile: gave up at t = {obs.t:.3g} s")
        return np.zeros_like(obs.q), (), ()


def test_a_batch_checks_the_path_once_per_arm_model(path, monkeypatch):
    """Runs that each load their own arm share one reachability check when the arms'
    Pinocchio models are equal; an arm with another link length is checked on its own,
    and an unreachable path fails its run alone."""
    import flexarm.batch

    calls = []
    check = flexarm.batch.check_reachable
    monkeypatch.setattr(flexarm.batch, "check_reachable",
                        lambda arm, *a, **k: calls.append(arm) or check(arm, *a, **k))
    two = SimulationSettings(duration=0.5)
    short = load_arm(link_changes={"link2.length": 0.5})  # 4.5 m of reach: the path's
    runs = [Run(FlexibleJointArm(a, LinearJoints(k, 1.0)), PDController(), path, two)
            for a, k in ((load_arm(), 500.0), (load_arm(), 400.0), (short, 500.0),
                         (load_arm(), 300.0))]
    outcomes = simulate_many(runs, progress=False)
    assert [o.ok for o in outcomes] == [True, True, False, True]
    assert "not reachable" in str(outcomes[2].error)
    assert len(calls) == 2 and calls[1] is short


def test_a_run_that_raises_fails_alone(arm, path):
    plant = FlexibleJointArm(arm, LinearJoints(500.0, 1.0))
    two = SimulationSettings(duration=2.0)
    runs = [Run(plant, _Fragile(), path, two),
            Run(plant, _Fragile(fail_after=0.5), path, two),
            Run(plant, _Fragile(), path, two, q0=np.zeros(3))]
    good, broken, bad_input = simulate_many(runs)
    assert good.ok
    _same(good.result, simulate_many(runs[:1])[0].result)
    assert isinstance(broken.error, ControllerError) and "gave up" in str(broken.error)
    with pytest.raises(ControllerError, match="gave up"):
        simulate(plant, _Fragile(fail_after=0.5), path, two)  # alone, the same error
    assert isinstance(bad_input.error, SimulationError) and bad_input.reason == "setup"
    assert "q0 must be 2 finite numbers" in str(bad_input.error)
    with pytest.raises(SimulationError, match="rtol must be > 0"):
        SimulationSettings(rtol=-1.0)  # settings are checked when made


def test_a_perturbed_run_that_raises_fails_alone(arm, path):
    """The row-by-row fallback of a batch evaluation that raised keeps every row's noise,
    force and limits: the other perturbed runs are unchanged, bit for bit."""
    runs = [_perturbed(arm, path, s, controller=_Fragile(fail_after=0.5 if s == 1 else 1e9),
                       duration=2.0) for s in range(3)]
    ok0, broken, ok2 = simulate_many(runs, progress=False)
    assert isinstance(broken.error, ControllerError) and "gave up" in str(broken.error)
    for run, outcome in ((runs[0], ok0), (runs[2], ok2)):
        assert outcome.ok and outcome.batched
        _same(outcome.result, simulate_many([run], progress=False)[0].result)


def test_progress_bar_and_order(arm, path, capsys):
    runs = [_fuzzy(arm, path, k, duration=1.0) for k in (900.0, 400.0)]
    out = simulate_many(runs, progress=True)
    assert [o.result.rhs_evaluations for o in out] == [
        simulate_many([r])[0].result.rhs_evaluations for r in runs]
    assert "simulate_many" in capsys.readouterr().err


# -- the batched pieces against the single-run ones -------------------------------------


def _states(arm, joints=None, count=9, seed=3):
    rng = np.random.default_rng(seed)
    plant = FlexibleJointArm(arm, joints or LinearJoints(500.0, 1.0))
    x = np.hstack([rng.uniform(-2, 2, (count, 2)), rng.uniform(-1, 1, (count, 6))])
    return plant, x


def test_a_terms_pass_is_arm_terms_row_by_row(arm):
    _, x = _states(arm)
    batch = TermsPass([arm] * len(x))(x[:, :2], x[:, 2:4])
    for i, row in enumerate(x):
        one = arm.terms(row[:2], row[2:4])
        for name in ("M", "h", "J", "position"):
            np.testing.assert_array_equal(getattr(batch, name)[i], getattr(one, name))
        # J q̇ summed in a fixed order here, by BLAS there
        np.testing.assert_allclose(batch.velocity[i], one.velocity, rtol=1e-15, atol=1e-15)


def test_a_kept_terms_pass_reads_every_call_afresh(arm):
    """A batch keeps one TermsPass (each row its own Pinocchio data, read through views
    made once): called again at other states, in blocks of more rows than it has, and
    after dropping rows, every row is still Arm.terms at its own state."""
    from flexarm.load import shipped_urdf
    from flexarm.terms import TermsPass

    three = load_arm(shipped_urdf("three_link_planar.urdf"))
    rows = TermsPass([arm] * 4)
    for seed in (3, 4):  # the same pass at two sets of states
        _, x = _states(arm, count=4, seed=seed)
        got = rows(x[:, :2], x[:, 2:4])
        for i in range(4):
            one = arm.terms(x[i, :2], x[i, 2:4])
            for name in ("M", "h", "J", "position"):
                np.testing.assert_array_equal(getattr(got, name)[i], getattr(one, name))
    _, x = _states(arm, count=11, seed=5)
    blocks = rows.blocks(x[:, :2], x[:, 2:4])  # 11 rows through a pass of 4
    kept = rows.subset([True, False, True, False])(x[:2, :2], x[:2, 2:4])
    for i in range(11):
        one = arm.terms(x[i, :2], x[i, 2:4])
        np.testing.assert_array_equal(blocks.M[i], one.M)
        np.testing.assert_array_equal(blocks.position[i], one.position)
    np.testing.assert_array_equal(kept.J[1], arm.terms(x[1, :2], x[1, 2:4]).J)
    # a redundant arm: a 3 x 3 inertia (the mirrored lower triangle), J of 2 x 3
    q = np.random.default_rng(6).uniform(-2, 2, (3, 6))
    got = TermsPass([three] * 3)(q[:, :3], q[:, 3:])
    for i in range(3):
        one = three.terms(q[i, :3], q[i, 3:])
        np.testing.assert_array_equal(got.M[i], one.M)
        np.testing.assert_array_equal(got.J[i], one.J)
        np.testing.assert_array_equal(got.position[i], one.position)


def test_a_kinematic_pass_is_the_full_pass_without_the_dynamics(arm):
    """blocks(kinematics=True): J, position and velocity bit for bit those of the full
    pass (Pinocchio's computeJointJacobians in place of computeAllTerms), M and h NaN;
    on the note's arm, a redundant planar arm and the 6-joint UR5 in gravity (where
    computeFrameJacobian would round otherwise), in blocks of more rows than the pass
    has."""
    from flexarm.load import shipped_urdf
    from flexarm.robots import load_example_arm

    rng = np.random.default_rng(9)
    for each in (arm, load_arm(shipped_urdf("three_link_planar.urdf")), load_example_arm()):
        n = each.model.nv
        q, dq = rng.uniform(-3, 3, (11, n)), rng.uniform(-3, 3, (11, n))
        rows = TermsPass.of_arm(each, 4)
        full, kinematic = rows.blocks(q, dq), rows.blocks(q, dq, kinematics=True)
        for name in ("J", "position", "velocity"):
            np.testing.assert_array_equal(getattr(kinematic, name), getattr(full, name))
        assert kinematic.M.shape == full.M.shape and np.isnan(kinematic.M).all()
        assert kinematic.h.shape == full.h.shape and np.isnan(kinematic.h).all()
    assert TermsPass.of_arm(arm).blocks(np.empty((0, 2)), np.empty((0, 2)),
                                        kinematics=True).M.shape == (0, 2, 2)


def test_gathered_rows_are_np_array_of_the_list():
    """TermsPass's stacking (one bytes join of the rows' memory) is np.array of the list,
    to the bit: on row-order arrays, through the fallback for column-order ones (which
    the join refuses), and for no rows."""
    from flexarm.terms import gather

    rng = np.random.default_rng(8)
    rows = [rng.normal(size=(6, 3)) for _ in range(7)]
    np.testing.assert_array_equal(gather(rows, (6, 3)), np.array(rows))
    columns = [np.asfortranarray(r) for r in rows]  # not in row order: np.array's path
    np.testing.assert_array_equal(gather(columns, (6, 3)), np.array(rows))
    flat = [r[0] for r in rows]  # (3,) views
    np.testing.assert_array_equal(gather(flat, (3,)), np.array(flat))
    assert gather([], (2,)).shape == (0, 2)


def test_blocks_are_the_pass_row_by_row(arm):
    """blocks() (Pinocchio block by block, the rows' arithmetic once for all) gives every
    row what a pass of that row alone gives, to the bit, for fewer rows than a block, a
    whole number of blocks, a remainder, and no rows."""
    _, x = _states(arm, count=13, seed=11)
    rows = TermsPass([arm] * 4)
    for count in (3, 8, 13, 0):
        got = rows.blocks(x[:count, :2], x[:count, 2:4])
        assert got.M.shape == (count, 2, 2) and got.J.shape == (count, 2, 2)
        for i in range(count):
            one = TermsPass([arm])(x[i : i + 1, :2], x[i : i + 1, 2:4])
            for name in ("M", "h", "J", "position", "velocity"):
                np.testing.assert_array_equal(getattr(got, name)[i], getattr(one, name)[0])


def test_a_terms_pass_mirrors_m_either_way(arm):
    """M is read through its transpose (row-order memory) where Pinocchio's is
    column-order, and directly otherwise: both give Arm.terms's M to the bit."""
    _, x = _states(arm, count=5, seed=9)
    through_transpose = TermsPass([arm] * 5)
    direct = TermsPass([arm] * 5)
    object.__setattr__(direct, "_transposed", False)
    direct._M = [data.M for _, data, _ in direct._pins]
    for terms in (through_transpose, direct):
        got = terms(x[:, :2], x[:, 2:4])
        for i in range(5):
            np.testing.assert_array_equal(got.M[i], arm.terms(x[i, :2], x[i, 2:4]).M)


@pytest.mark.parametrize("joints", [LinearJoints(500.0, 1.0), NonlinearJoints()])
def test_batched_accelerations_are_the_plants(arm, joints):
    from flexarm.plant import link_motor_accelerations

    plant, x = _states(arm, joints)
    tau = np.random.default_rng(4).uniform(-30, 30, (len(x), 2))
    terms = TermsPass([arm] * len(x))(x[:, :2], x[:, 2:4])
    blocks = [_blocks(plant)] * len(x)
    stacked = ClosedLoop(blocks)  # the stacked joint models of a batch
    ddq, ddqm = link_motor_accelerations(stacked.joints, stacked.jm, stacked.coupling, terms, x,
                                         tau)
    for i in range(len(x)):
        one = plant.accelerations(arm.terms(x[i, :2], x[i, 2:4]), x[i], tau[i])
        np.testing.assert_allclose(ddq[i], one[0], rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(ddqm[i], one[1], rtol=1e-13, atol=1e-12)
    one = ClosedLoop(blocks[:1])  # a batch of one
    row = [link_motor_accelerations(one.joints, one.jm, one.coupling,
                                    TermsPass([arm])(x[i : i + 1, :2], x[i : i + 1, 2:4]),
                                    x[i : i + 1], tau[i : i + 1]) for i in range(len(x))]
    np.testing.assert_array_equal(ddq, np.vstack([r[0] for r in row]))  # rows independent


def _blocks(plant, controller=None, reference=None):
    return Blocks(plant, (controller or FuzzyAdaptiveController()).bind(plant, square()),
                  square(), reference or ReferenceModel())


def test_batched_solve_is_the_single_solve():
    rng = np.random.default_rng(5)
    for n in (1, 2, 3):
        A = rng.normal(size=(6, n, n)) + 3 * np.eye(n)
        b = rng.normal(size=(6, n))
        x = _solve_small(A, b)
        for i in range(6):
            np.testing.assert_allclose(x[i], _solve_small(A[i], b[i]), rtol=1e-14)
            np.testing.assert_allclose(A[i] @ x[i], b[i], rtol=1e-12, atol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        _solve_small(np.zeros((2, 2, 2)), np.ones((2, 2)))


@pytest.mark.parametrize("form", FORMS)
def test_reference_derivative_is_the_matrices_product(form):
    model = ReferenceModel(form=form)
    A, B = model.matrices(2)
    rng = np.random.default_rng(6)
    x, p, v = rng.normal(size=(5, 4)), rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    got = model.derivative(x, p, v)
    want = x @ A.T + np.hstack([p, v]) @ B.T
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)
    np.testing.assert_array_equal(got[2], model.derivative(x[2], p[2], v[2]))


def test_polyline_sample_is_call_bit_for_bit(path):
    t = np.concatenate([[-1.0, 0.0, 3.0, 12.0, 13.0],
                        np.random.default_rng(7).uniform(0, 12, 50)])
    p, v = path.sample(t)
    for i, ti in enumerate(t):
        pi, vi = path(float(ti))
        np.testing.assert_array_equal(p[i], pi)
        np.testing.assert_array_equal(v[i], vi)


def _observations(arm, count=7):
    plant, x = _states(arm, count=count)
    loop = ClosedLoop([_blocks(plant)])
    rng = np.random.default_rng(8)
    out = []
    for t, xi in zip(rng.uniform(0, 60, count), x, strict=True):
        x_ref = np.r_[6.3, -6.3, 0, 0] + rng.normal(0, .3, 4)
        obs = loop.observation(np.array([t]), xi[None], x_ref[None],
                               loop.terms(xi[None, :2], xi[None, 2:4]))
        out.append(observation_row(obs, 0))
    return plant, out


def test_a_batch_calls_each_kind_of_law_once_and_each_row_is_its_own_law(arm):
    """Fuzzy laws that differ in their quantities only (K_v, K_null) share one call on
    their stacked parameters; K_v per joint against a scalar, other input gains, another
    law class and an instant law are calls of their own; every row is bit for bit its own
    law at its instant alone."""
    from flexarm.controllers import CompositeController
    from flexarm.fuzzy import InputGains
    from flexarm.stacking import law_groups

    plant, observations = _observations(arm)
    laws = [FuzzyAdaptiveController(kv=20.0 + i, null_damping=0.5 * i)
            for i in range(len(observations))]
    laws[1] = FuzzyAdaptiveController(kv=(30.0, 40.0))
    laws[3] = FuzzyAdaptiveController(input_gains=InputGains(2.0, 0.2))
    laws[5] = CompositeController(kp=3.0)
    laws[6] = _Fragile()
    laws = [c.bind(plant, None) for c in laws]
    groups = law_groups(laws)
    assert sorted(np.atleast_1d(np.arange(7)[rows]).tolist() for _, rows in groups) == [
        [0, 2, 4], [1], [3], [5], [6]]
    loop = ClosedLoop([dataclasses.replace(_blocks(plant), controller=c) for c in laws])
    tau, dz = loop.law(stack_observations(observations), np.zeros((len(laws), 0)))
    assert dz.shape == (len(laws), 0)
    for i, (c, obs) in enumerate(zip(laws, observations, strict=True)):
        np.testing.assert_array_equal(tau[i], law_at(c, obs, np.zeros(0))[0])


def test_an_instant_law_on_stacked_rows_is_each_instant(arm):
    plant, observations = _observations(arm)
    stacked = stack_observations(observations)
    controller = PDController().bind(plant, None)
    z = np.array([obs.q + 0.01 for obs in observations])  # q_d near q
    tau, dz, logs = controller.law(stacked, z)
    for i, obs in enumerate(observations):
        for got, want in zip((tau[i], dz[i], logs[i]), controller.instant(obs, z[i]),
                             strict=True):
            np.testing.assert_array_equal(got, want)
    row = observation_row(stacked, 2)
    np.testing.assert_array_equal(row.arm.J, observations[2].arm.J)
    assert row.t == observations[2].t


def test_rows_of_one_controller_object_are_each_their_own_row(arm):
    """One bound object in several rows (an instant law and a stacked one): a call of its
    law on those rows, unstacked, each row the same as alone."""
    plant, observations = _observations(arm, count=3)
    for law in (PDController(), FuzzyAdaptiveController()):
        loop = ClosedLoop([_blocks(plant, law)] * 3)
        controller = loop.blocks[0].controller
        assert len(loop.laws) == 1 and loop.laws[0][0] is controller
        z = np.array([obs.q + 0.01 for obs in observations])[:, :controller.state_size]
        tau, dz = loop.law(stack_observations(observations), z)
        for i, obs in enumerate(observations):
            np.testing.assert_array_equal(tau[i], law_at(controller, obs, z[i])[0])
            np.testing.assert_array_equal(dz[i], law_at(controller, obs, z[i])[1])


@dataclass(frozen=True)
class _Counted(Controller):
    """A stacked-row law with a count (used as a size), weights it sums, and a gain that
    bind derives from the plant outside the dataclass fields."""

    name: ClassVar[str] = "counted"
    gain: float = parameter(1.0, "N·m·s/rad", "damping")
    terms: int = parameter(2, "", "a count")
    weights: tuple[float, ...] = (1.0,)

    def bind(self, plant, trajectory):
        bound = copy.copy(self)
        object.__setattr__(bound, "spring", float(np.max(plant.joints.stiffness)))
        return bound

    def law(self, obs: Observation, z: np.ndarray) -> tuple:
        rows = len(z)
        weight = np.asarray(self.weights).sum(axis=-1, keepdims=True)  # (N, 1) stacked
        scale = np.ones(self.terms).sum() * self.gain * weight
        tau = -np.reshape(scale, (-1, 1)) * obs.dqm * getattr(self, "spring", 1.0) / 500.0
        return tau, np.zeros((rows, 0)), np.zeros((rows, 0))


def test_only_quantities_of_one_shape_stack(arm):
    """A count (a parameter whose default is an int) never stacks; nor do a scalar and k
    values of one field (a law may sum them), nor rows whose bind set other attributes
    outside the fields; a quantity given as an int stacks with floats. Each run in a
    batch of them is bit for bit the run alone."""
    from flexarm.stacking import law_groups, stacked_fields

    assert stacked_fields(_Counted()) == ("gain", "weights")
    assert "kp" in stacked_fields(PDController(kp=3025))  # a quantity given as an int
    stiff, soft = (FlexibleJointArm(arm, LinearJoints(k, 1.0)) for k in (500.0, 200.0))
    laws = [_Counted(gain=1.0), _Counted(gain=2.0), _Counted(terms=3),
            _Counted(weights=(1.0, 2.0)), _Counted(weights=(3.0, 4.0)), _Counted(gain=2)]
    bound = [c.bind(stiff, None) for c in laws] + [_Counted().bind(soft, None)]
    groups = sorted(np.atleast_1d(np.arange(7)[rows]).tolist()
                    for _, rows in law_groups(bound))
    assert groups == [[0, 1, 5], [2], [3, 4], [6]]
    path, one = square(), SimulationSettings(duration=0.3)
    runs = [Run(plant, c, path, one) for plant, c in
            [(stiff, c) for c in laws] + [(soft, _Counted())]]
    for run, outcome in zip(runs, simulate_many(runs, progress=False), strict=True):
        _same(simulate(run.plant, run.controller, path, one), outcome.result)


@dataclass(frozen=True)
class _Mixing(Controller):
    """Task damping on stacked rows, written two wrong ways: ``mix`` couples the rows
    (the gain of row i scales column i), else the gain is made a float (no broadcast)."""

    name: ClassVar[str] = "mixing"
    gain: float = 2.0
    mix: bool = True

    def law(self, obs: Observation, z: np.ndarray) -> tuple:
        rows = len(z)
        gain = np.asarray(self.gain)
        tau = (gain * obs.dqm.T).T if self.mix else -float(self.gain) * obs.dqm
        return tau, np.zeros((rows, 0)), np.zeros((rows, 0))


@dataclass(frozen=True)
class _FirstRowTerms(Controller):
    """Reads row 0's Jacobian for every row (couples the rows through the link terms)."""

    name: ClassVar[str] = "first_row_terms"
    gain: float = 3.0

    def law(self, obs: Observation, z: np.ndarray) -> tuple:
        J = np.broadcast_to(obs.arm.J[:1], obs.arm.J.shape)
        tau = np.einsum("rmn,rm->rn", J, self.gain * obs.error[:, :2])
        return tau, np.zeros((len(z), 0)), np.zeros((len(z), 0))


@dataclass(frozen=True)
class _ZeroMax(Controller):
    """A quantity 0 by default, taken as its largest over the rows (couples them)."""

    name: ClassVar[str] = "zero_max"
    extra: float = 0.0

    def law(self, obs: Observation, z: np.ndarray) -> tuple:
        tau = -(1.0 + np.max(self.extra)) * obs.dqm
        return tau, np.zeros((len(z), 0)), np.zeros((len(z), 0))


class _Plain(Controller):
    """Not a dataclass: every row gets row 0's motor damping."""

    name: ClassVar[str] = "plain"

    def law(self, obs: Observation, z: np.ndarray) -> tuple:
        tau = -np.broadcast_to(obs.dqm[:1], obs.dqm.shape).copy()
        return tau, np.zeros((len(z), 0)), np.zeros((len(z), 0))


@dataclass(frozen=True)
class _Ranged(Controller):
    """Valid for w <= 1 only (sqrt(1 − w)); refuses w > 1 when ``strict``."""

    name: ClassVar[str] = "ranged"
    w: float = 1.0
    strict: bool = False

    def law(self, obs: Observation, z: np.ndarray) -> tuple:
        if self.strict and np.any(np.asarray(self.w) > 1.0):
            raise ValueError("ranged: w must be <= 1")
        tau = -(1.0 + np.sqrt(1.0 - np.asarray(self.w))) * obs.dqm
        return tau, np.zeros((len(z), 0)), np.zeros((len(z), 0))


def test_a_law_whose_rows_are_not_its_own_is_refused_before_integration(arm, path):
    """A law on stacked rows that couples its rows, or whose gain does not broadcast when
    stacked, would give a run other numbers in a batch than alone (or fall back to row by
    row without a word): both are one ControllerError before any integration, alone and
    in a batch alike. The shipped stacked laws pass the same check in every run."""
    plant = FlexibleJointArm(arm, LinearJoints(500.0, 1.0))
    one = SimulationSettings(duration=0.5)
    for law, what in ((_Mixing(), "is not what that row gives alone"),
                      (_Mixing(mix=False), "raised TypeError"),
                      (_FirstRowTerms(), "is not what that row gives alone"),
                      (_ZeroMax(), "is not what that row gives alone"),
                      (_Plain(), "is not what that row gives alone")):
        with pytest.raises(ControllerError, match=f"controller '{law.name}'.*{what}.*A law on "
                                                  "stacked rows"):
            simulate(plant, law, path, one)
        outcome, = simulate_many([Run(plant, law, path, one)], progress=False)
        assert isinstance(outcome.error, ControllerError) and what in str(outcome.error)
    # inputs the law cannot take alone are not judged: no false refusal
    for law in (_Ranged(), _Ranged(strict=True)):
        assert simulate(plant, law, path, one).t[-1] == 0.5


class _Incomparable:
    """A table whose == raises (as an array-valued one would)."""

    def __eq__(self, other: object) -> bool:
        raise RuntimeError("cannot compare")

    __hash__ = object.__hash__


@dataclass(frozen=True)
class _WithTable(Controller):
    name: ClassVar[str] = "with_table"
    table: object = None

    def law(self, obs: Observation, z: np.ndarray) -> tuple:
        return -obs.dqm, np.zeros((len(z), 0)), np.zeros((len(z), 0))


def test_a_field_that_cannot_compare_makes_a_call_of_its_own(arm, path):
    """law_groups cannot tell two tables apart: each run is its own call, and the batch
    runs (a comparison that raises never crashes it)."""
    from flexarm.stacking import law_groups

    laws = [_WithTable(table=_Incomparable()), _WithTable(table=_Incomparable())]
    assert len(law_groups(laws)) == 2
    plant = FlexibleJointArm(arm, LinearJoints(500.0, 1.0))
    one = SimulationSettings(duration=0.3)
    assert all(o.ok for o in simulate_many([Run(plant, c, path, one) for c in laws],
                                           progress=False))


def test_stacked_fields_are_the_broadcasts():
    """stack_fields (a batch's per-run gains) is np.array of each run's value broadcast
    to the common shape, to the bit: scalars, tuples and (n,) arrays; scalars alone
    become a column."""
    from flexarm.stacking import stack_fields

    laws = [FuzzyAdaptiveController(kv=35.0), FuzzyAdaptiveController(kv=(1.5, -0.0)),
            FuzzyAdaptiveController(kv=1e-300)]
    stacked = stack_fields(laws)
    want = np.array([np.broadcast_to(np.asarray(c.kv, float), (2,)) for c in laws])
    np.testing.assert_array_equal(stacked.kv, want)
    assert stacked.kv.shape == (3, 2) and stacked.null_damping.shape == (3, 1)
    assert stacked.schedule is laws[0].schedule and laws[0].kv == 35.0


def test_the_method_and_why_are_named_alike_alone_and_in_a_batch(arm, path):
    """PD declares LSODA: simulate_many runs it as simulate does and says "controller", as
    a batched run does (metrics.json's integration_method and integration_reason)."""
    from flexarm import PDController

    pd = Run(FlexibleJointArm(arm, LinearJoints(500.0, 1.0)), PDController(), path,
             SimulationSettings(duration=2.0))
    alone = simulate(pd.plant, pd.controller, path, pd.settings)
    (batched,) = simulate_many([pd], progress=False)
    assert (alone.method, alone.method_reason) == ("LSODA", "controller")
    assert (batched.result.method, batched.result.method_reason) == ("LSODA", "controller")
    _same(alone, batched.result)
    fuzzy = simulate_many([_fuzzy(arm, path, 500.0, duration=2.0)], progress=False)[0].result
    m = fuzzy.metrics()
    assert (m["integration_method"], m["integration_reason"]) == ("RK45", "controller")


def test_a_single_rows_pass_is_the_stacked_pass(arm):
    """A pass of one row (a single run's right-hand side) skips the stacking: the same
    bits as that row inside a pass of two, on the note's arm, a redundant arm and the UR5
    in gravity."""
    from flexarm.load import shipped_urdf
    from flexarm.robots import load_example_arm

    rng = np.random.default_rng(12)
    for each in (arm, load_arm(shipped_urdf("three_link_planar.urdf")), load_example_arm()):
        n = each.model.nv
        q, dq = rng.uniform(-3, 3, (4, n)), rng.uniform(-3, 3, (4, n))
        one, two = TermsPass([each]), TermsPass([each, each])
        for i in range(4):
            alone = one(q[i : i + 1], dq[i : i + 1])
            pair = two(np.repeat(q[i : i + 1], 2, axis=0), np.repeat(dq[i : i + 1], 2, axis=0))
            for name in ("M", "h", "J", "position", "velocity"):
                np.testing.assert_array_equal(getattr(alone, name), getattr(pair, name)[:1],
                                              err_msg=name)
                # the same memory order too: a law's M @ x rounds by it
                assert getattr(alone, name).flags.c_contiguous, name
            assert not np.shares_memory(alone.position, pair.position)
            kept = alone.position.copy()
            one(q[(i + 1) % 4 : (i + 1) % 4 + 1], dq[(i + 1) % 4 : (i + 1) % 4 + 1])
            np.testing.assert_array_equal(alone.position, kept)  # not Pinocchio's memory


def test_circle_sample_is_call_bit_for_bit():
    """A single run reads its path by the call, a batch by sample: the same bits."""
    from flexarm.trajectory import Circle, Plane

    t = np.concatenate([[-1.0, 0.0, 7.0, 8.0], np.random.default_rng(13).uniform(0, 7, 50)])
    for path in (Circle(2.0, (1.0, 0.5), 7.0, 0.3),
                 Circle(0.2, (0.3, 0.1, 0.4), 7.0, 0.0, Plane.from_normal((0.3, 0.2, 1.0)))):
        p, v = path.sample(t)
        for i, ti in enumerate(t):
            pi, vi = path(float(ti))
            np.testing.assert_array_equal(p[i], pi)
            np.testing.assert_array_equal(v[i], vi)


@dataclass(frozen=True)
class _Sloppy(Controller):
    """Zero torque whose own code raises a plain Python error: in its first evaluation
    (``at_start``) or on the many rows of the samples (one run's right-hand side is one
    row)."""

    name: ClassVar[str] = "sloppy"
    at_start: bool = False

    def law(self, obs: Observation, z: np.ndarray) -> tuple:
        if self.at_start:
            raise ValueError("sloppy: no torque at the start")
        if len(z) > 2:  # the samples' rows (a right-hand side is one, the check two)
            raise ZeroDivisionError("sloppy: a log divided by zero")
        return np.zeros_like(obs.q), np.zeros((len(z), 0)), np.zeros((len(z), 1))

    def log_names(self, plant):
        return ("ratio",)


def test_a_law_that_raises_outside_the_integration_fails_its_run_alone(arm, path):
    """A plain exception of a law's own code at the start or in its logs at the samples
    is that run's failure (a sweep's chunk keeps its other runs), and simulate raises the
    same error."""
    plant = FlexibleJointArm(arm, LinearJoints(500.0, 1.0))
    one = SimulationSettings(duration=1.0)
    runs = [Run(plant, _Sloppy(at_start=True), path, one), Run(plant, _Sloppy(), path, one),
            _fuzzy(arm, path, 500.0, duration=1.0)]
    start, samples, fine = simulate_many(runs, progress=False)
    assert isinstance(start.error, ControllerError) and "ValueError" in str(start.error)
    assert isinstance(samples.error, SimulationError)
    assert "ZeroDivisionError: sloppy" in str(samples.error)
    assert fine.ok
    with pytest.raises(ControllerError, match="raised ValueError in its first evaluation"):
        simulate(plant, _Sloppy(at_start=True), path, one)
    with pytest.raises(SimulationError, match="outputs at the samples raised ZeroDivision"):
        simulate(plant, _Sloppy(), path, one)
    with pytest.raises(TypeError, match="fourth argument is the settings"):
        simulate(plant, _Sloppy(), path, 1.0)
