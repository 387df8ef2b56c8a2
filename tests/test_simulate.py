"""The closed-loop simulator: the note's nominal run, accuracy, start, failure reports."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from flexarm import (
    FuzzyAdaptiveController,
    InstantController,
    PassiveController,
    ReferenceModel,
    simulate,
    square,
)
from flexarm.errors import SimulationError, TrajectoryError
from flexarm.ik import solve_ik
from flexarm.metrics import evaluate
from flexarm.settings import SimulationSettings

# the nominal run below is the pinned fuzzy/nominal run of `flexarm reproduce` (bit for bit)
PIN = json.loads((Path(__file__).parent / "reproduction" / "pinned_reproduce.json").read_text())


@pytest.fixture(scope="module")
def nominal_run(nominal):
    return simulate(nominal, FuzzyAdaptiveController(), square())


def test_default_start_is_at_rest_on_the_first_corner(nominal, nominal_run):
    np.testing.assert_allclose(nominal_run.position[0], [6.3, -6.3], atol=1e-9)
    np.testing.assert_array_equal(nominal_run.dq[0], 0.0)
    np.testing.assert_array_equal(nominal_run.qm[0], nominal_run.q[0])
    assert nominal_run.q[0, 1] > 0  # positive elbow branch
    np.testing.assert_array_equal(nominal_run.y_ref[0], [6.3, -6.3, 0.0, 0.0])


def test_nominal_fuzzy_run_tracks_the_square(nominal_run):
    r = nominal_run
    assert r.t[0] == 0.0 and r.t[-1] == 60.0 and r.t.size == 6001
    metrics = evaluate(r, square())
    assert len(metrics.overshoot_per_corner_m) == 3
    # the end effector stays near the square (the note's Fig. 7): no farther off than
    # measured (max 0.408 m, RMS 0.094 m) plus 3x the integrator's error of these numbers
    # (tests/reproduction/pinned_reproduce.json, fuzzy: 2.8e-4 m and 5.9e-5 m)
    pinned, tolerance = PIN["runs"]["fuzzy/nominal"], PIN["tolerances"]["families"]
    assert metrics.max_path_error_m <= (pinned["max_path_error_m"]
                                        + tolerance["max_path_error_m"]["tolerance"]["fuzzy"])
    assert metrics.rms_path_error_m <= (pinned["rms_path_error_m"]
                                        + tolerance["rms_path_error_m"]["tolerance"]["fuzzy"])
    # λ are logged, and K_p, K_d are λ h with h = 100 and 270
    np.testing.assert_allclose(r.logs["Kp1"], 100 * r.logs["lambda1"])
    np.testing.assert_allclose(r.logs["Kd2"], 270 * r.logs["lambda4"])
    # at rest on the trajectory the error is zero, so λ starts at the calibrated λ(0)
    assert r.logs["lambda1"][0] == pytest.approx(0.0519, abs=5e-5)
    assert r.logs["lambda3"][0] == pytest.approx(0.0210, abs=5e-5)


def test_logged_torque_reproduces_eq_11(nominal, nominal_run):
    r, i = nominal_run, 1500
    J = nominal.arm.jacobian(r.q[i])
    e = r.y_ref[i] - r.y[i]
    kp = np.array([r.logs["Kp1"][i], r.logs["Kp2"][i]])
    kd = np.array([r.logs["Kd1"][i], r.logs["Kd2"][i]])
    tau = J.T @ (kp * e[:2] + kd * e[2:]) + 35.0 * (r.dq[i] - r.dqm[i])
    np.testing.assert_allclose(r.tau[i], tau, atol=1e-10)


def test_default_tolerances_are_within_1_mm_of_a_tight_run(nominal, nominal_run):
    tight = simulate(
        nominal, FuzzyAdaptiveController(), square(), rtol=1e-9, atol=1e-11, method="DOP853"
    )
    gap = np.max(np.linalg.norm(nominal_run.position - tight.position, axis=1))
    assert gap < 1e-3
    assert nominal_run.rhs_evaluations < tight.rhs_evaluations / 5


def test_both_reference_forms_run(nominal):
    r = simulate(
        nominal,
        FuzzyAdaptiveController(),
        square(),
        duration=20.0,
        reference=ReferenceModel(form="printed"),
    )
    # the printed model's position states integrate the desired velocity: p_m = p_d, up to
    # the integrator's error at the default rtol 1e-4 on 6 m coordinates (< 1 mm)
    np.testing.assert_allclose(r.y_ref[:, :2], r.p_d, atol=1e-3)
    # and v_m decays towards zero: it settles at ω_n/(2ζ) (p_d − p_m) ≈ 5.6 × that error
    assert np.max(np.abs(r.y_ref[-500:, 2:])) < 6e-3


class Exploding(InstantController):
    def instant(self, obs, z):
        return 1e9 * np.exp(obs.t * 50) * np.ones(2), (), ()


class _GivesUp(InstantController):
    """A finite torque until 0.3 s, NaN after."""

    def instant(self, obs, z):
        return np.full(2, np.nan if obs.t > 0.3 else 1.0), (), ()


def test_a_non_finite_torque_names_the_controller(nominal):
    with pytest.raises(SimulationError, match=r"controller 'controller' \(_GivesUp\) returned "
                                              r"a non-finite torque \[nan, nan\] N·m at t = 0\.3"):
        simulate(nominal, _GivesUp(), square(), duration=1.0)


def test_divergence_reports_time_and_state(nominal):
    with pytest.raises(SimulationError, match=r"diverged at t = .* s: q = \[.*\] rad"):
        simulate(nominal, Exploding(), square(), duration=2.0)


@pytest.mark.parametrize("method", ["LSODA", "RK45", "batch"])
def test_a_corner_ulps_before_the_end_runs(nominal, method):
    """A corner 1 ulp before the run's end (square(duration=4.0)'s first corner is at
    0.9999999999999999 s): LSODA rejected the 1-ulp last piece ("Illegal input"), and
    the failure's report then raised IndexError; `flexarm simulate --controller pd
    --duration 45` did so on the default square (third corner 44.99999999999999 s).
    The corner merged into the end, the last piece must still not read the next side's
    v_d (the printed reference model integrates it: p_m stays p_d)."""
    trajectory = square(duration=4.0)
    corner = trajectory.breakpoints[0]
    assert 0 < 1.0 - corner <= np.spacing(1.0)
    result = _printed_reference_run(nominal, trajectory, 1.0, method)
    assert result.t[-1] == 1.0
    assert np.abs(result.y_ref[:, :2] - result.p_d).max() < 1e-13
    pd = simulate(nominal, FuzzyAdaptiveController(), trajectory, duration=1.0,
                  method="RK45" if method == "batch" else method)
    assert np.all(np.isfinite(pd.y))


def test_close_switches_make_one_cut():
    """Switches within 16 ulps of the duration of a cut or of the end make no cut; each
    piece reads its inputs in a window on its own side of every switch."""
    from flexarm.simulate import _pieces

    def before(b):
        return float(np.nextafter(b, -np.inf))

    b, u = 0.75, float(np.spacing(1.0))
    cuts, inputs = _pieces((b, b + u, 0.5, 0.0, 3.0), 1.0)
    assert cuts == [0.0, 0.5, b, 1.0]
    assert inputs == [(0.0, before(0.5)), (0.5, before(b)), (b + u, before(1.0))]
    assert _pieces((b, b + 64 * u), 1.0)[0] == [0.0, b, b + 64 * u, 1.0]
    cuts, inputs = _pieces((1.0 - 3 * u, 1e-310), 1.0)  # one at the end, one at the start
    assert cuts == [0.0, 1.0] and inputs == [(1e-310, before(1.0 - 3 * u))]


def test_an_integrator_failure_before_the_first_output_is_reported(nominal, monkeypatch):
    """A failure of scipy's solve_ivp (the methods other than RK45) before any output time
    (sol.t empty) names the piece's start."""
    import scipy.integrate
    from scipy.integrate._ivp.ivp import OdeResult

    def failing(fun, t_span, y0, **kwargs):
        return OdeResult(t=np.empty(0), y=np.empty((len(y0), 0)), status=-1,
                         message="a failure")

    monkeypatch.setattr(scipy.integrate, "solve_ivp", failing)
    with pytest.raises(SimulationError, match=r"the integrator failed \(a failure\) at t = "
                                              r"0 s: q = \["):
        simulate(nominal, FuzzyAdaptiveController(), square(), duration=1.0, method="LSODA")


def test_a_piece_that_ends_beyond_bounds_stops_the_run(nominal, monkeypatch):
    """A piece whose last state is not finite (an integrator that stepped over the
    divergence test) stops the run there, instead of a ValueError from the next piece."""
    import scipy.integrate
    from scipy.integrate._ivp.ivp import OdeResult

    def overflowing(fun, t_span, y0, t_eval, **kwargs):
        y = np.repeat(np.asarray(y0)[:, None], t_eval.size, axis=1)
        y[0, -1] = np.inf
        return OdeResult(t=t_eval, y=y, status=0, message="")

    monkeypatch.setattr(scipy.integrate, "solve_ivp", overflowing)
    with pytest.raises(SimulationError, match=r"the run diverged at t = 15 s: q = \[ *inf"):
        simulate(nominal, FuzzyAdaptiveController(), square(), duration=20.0, method="LSODA")


class Relay(InstantController):
    """τ = −50 sign(q̇_m) (+5 N·m on joint 1): slides on q̇_m = 0, a discontinuous RHS."""

    def instant(self, obs, z):
        return -50.0 * np.sign(obs.dqm) + np.array([5.0, 0.0]), (), ()


def test_step_size_collapse_stops_the_run(nominal):
    # unchecked, RK45 grinds through ~5 million evaluations for these 0.5 s (measured)
    with pytest.raises(SimulationError) as info:
        simulate(nominal, Relay(), square(), duration=0.5)
    message = str(info.value)
    assert "step size collapsed (10000 evaluations advanced" in message
    # RK45's step collapses first; integrated again with LSODA, it collapses as well
    assert "below min_step = 1e-06 s" in message and "for LSODA" in message
    assert "(integrated with LSODA after RK45: step collapse at t = " in message
    assert re.search(r"at t = [0-9.e-]+ s: q = \[.*\] rad, dq = .* dqm = \[.*\] rad/s", message)


def test_min_step_is_the_collapse_threshold(nominal):
    """The relay advances ~1.1e-7 s per evaluation: min_step = 1e-8 lets it run."""
    r = simulate(nominal, Relay(), square(), duration=0.002, min_step=1e-8)
    assert r.rhs_evaluations > 10_000  # it passed at least one progress check
    assert r.t[-1] == pytest.approx(0.002)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"duration": 0.0}, "duration must be > 0 s, got 0"),
        ({"min_step": -1e-6}, "min_step must be > 0 s, got -1e-06"),
        ({"rtol": -1e-6}, "rtol must be > 0"),
        ({"rtol": 1e-300}, r"rtol must be >= 2.22e-14 \(100 x machine epsilon"),
        ({"duration": 1e5}, "duration 100000 s at sample_rate 100 Hz is 10000001 output "
                            "samples; at most 1000000"),
        ({"atol": float("nan")}, "atol must be > 0"),
        ({"q0": [0.0, 1.0, 2.0]}, r"q0 must be 2 finite numbers, got \[0.0, 1.0, 2.0\]"),
        ({"dqm0": [0.0, float("inf")]}, "dqm0 must be 2 finite numbers"),
        # before: a raw ValueError from scipy (an unknown method; Radau on a subnormal span)
        ({"method": "foo"}, r"method must be one of RK45, RK23, DOP853, Radau, BDF, LSODA"
                            r", got 'foo'"),
        ({"duration": 1e-310, "method": "Radau"}, r"duration must be >= 2.23e-308 s"),
    ],
)
def test_bad_simulation_settings(nominal, kwargs, message):
    with pytest.raises(SimulationError, match=message):
        simulate(nominal, PassiveController(), square(), **kwargs)


def test_unreachable_start_is_named(nominal):
    with pytest.raises(TrajectoryError, match=r"point \[9.5, -9.5\] m is not reachable"):
        simulate(nominal, PassiveController(), square(side=19.0))


def test_ik_solves_the_positive_elbow_branch(arm):
    q = solve_ik(arm, np.array([6.3, -6.3]))
    np.testing.assert_allclose(arm.forward_kinematics(q), [6.3, -6.3], atol=1e-12)
    assert q[1] == pytest.approx(np.arccos((6.3**2 * 2 - 2 * 4.5**2) / (2 * 4.5**2)), abs=1e-9)


def test_the_law_on_stacked_samples_is_the_law_instant_by_instant(nominal_run, nominal):
    """The fuzzy law on the stacked observation of many samples against the same law at
    each instant alone (a row depends on its own row only), and against the run's τ."""
    from flexarm.controllers.base import Observation as Obs
    from flexarm.controllers.base import law_at, stack_observations

    ctrl = FuzzyAdaptiveController()
    arm = nominal.arm
    r = nominal_run
    idx = np.arange(0, r.t.size, 37)
    observations = [
        Obs(t=r.t[i], q=r.q[i], dq=r.dq[i], qm=r.qm[i], dqm=r.dqm[i],
            arm=arm.terms(r.q[i], r.dq[i]), y_ref=r.y_ref[i], dy_ref=np.zeros(4),
            p_d=r.p_d[i], v_d=r.v_d[i])
        for i in idx
    ]
    tau, _, logs = ctrl.law(stack_observations(observations), np.zeros((idx.size, 0)))
    alone = [law_at(ctrl, obs, np.zeros(0)) for obs in observations]
    np.testing.assert_array_equal(tau, [a[0] for a in alone])
    np.testing.assert_array_equal(logs, [a[2] for a in alone])
    np.testing.assert_allclose(tau, r.tau[idx], atol=1e-12)


@pytest.mark.parametrize("arm_kind", ["note", "three-link in vertical gravity"])
def test_laws_that_read_no_dynamics_give_the_same_outputs_without_them(nominal, arm_kind):
    """Every registered law that says ``reads_dynamics = False`` gives the same torques and
    logs, bit for bit, on observations whose M and h are NaN (what the output samples
    get): on the note's arm, and on a redundant arm in gravity with null-space damping
    (the gravity feed-forward and null-space branches). Spong's law, which reads M, is
    told apart (NaN torques), so the check can fail."""
    from flexarm.controllers import CONTROLLERS
    from flexarm.controllers.base import Observation
    from flexarm.joints import LinearJoints
    from flexarm.load import load_arm, shipped_urdf
    from flexarm.plant import FlexibleJointArm
    from flexarm.terms import TermsPass

    plant = nominal if arm_kind == "note" else FlexibleJointArm(
        load_arm(shipped_urdf("three_link_planar.urdf"), gravity=[0.0, -9.81, 0.0]),
        LinearJoints(500.0, 1.0))
    rows = TermsPass.of_arm(plant.arm, 64)
    checked = []
    for name, cls in CONTROLLERS:
        try:
            law = cls(null_damping=20.0)  # the task-space laws' null-space term
        except TypeError:
            law = cls()
        run = simulate(plant, law, square(), duration=1.0)  # its own states and z
        controller = law.bind(plant, square())

        def outputs(kinematics, controller=controller, run=run):
            terms = rows.blocks(run.q, run.dq, kinematics=kinematics)
            obs = Observation(run.t, run.q, run.dq, run.qm, run.dqm, terms, run.y_ref,
                              np.zeros_like(run.y_ref), run.p_d, run.v_d)
            tau, _, logs = controller.law(obs, run.z)
            return tau, logs

        full, kinematic = outputs(False), outputs(True)
        if cls.reads_dynamics:
            if name == "spong":
                assert np.isnan(kinematic[0]).all()
            continue
        checked.append(name)
        for a, b in zip(full, kinematic, strict=True):
            np.testing.assert_array_equal(a, b)
    assert {"fuzzy", "composite", "pd", "msac", "passive"} <= set(checked)


def test_a_law_that_reads_dynamics_wrongly_is_evaluated_again_at_the_samples(nominal):
    """A law that says it reads no M, h but does, with NaN outputs or an error at the
    samples, gets them evaluated again with every term (the same as the right-hand
    sides', not NaN nor a ValueError)."""
    from flexarm.controllers import PDController

    class WithH(PDController):  # PD says False; this law adds a share of h
        reads_dynamics = True

        def instant(self, obs, z):
            tau, dz, logs = super().instant(obs, z)
            return tau + 1e-3 * obs.arm.h, dz, logs

    class Wrong(WithH):
        reads_dynamics = False

    class Raises(PDController):  # reads M through a solver that refuses NaN
        def instant(self, obs, z):
            import scipy.linalg

            tau, dz, logs = super().instant(obs, z)
            return tau + 1e-6 * scipy.linalg.solve(obs.arm.M, obs.arm.h), dz, logs

    class RaisesRight(Raises):
        reads_dynamics = True

    assert not PDController.reads_dynamics and not Raises.reads_dynamics
    for wrong_law, right_law in ((Wrong, WithH), (Raises, RaisesRight)):
        right, wrong = (simulate(nominal, law(), square(), duration=1.0)
                        for law in (right_law, wrong_law))
        assert np.all(np.isfinite(right.tau))
        np.testing.assert_array_equal(wrong.tau, right.tau)


@pytest.mark.parametrize("method", ["RK45", "LSODA", "batch"])
def test_a_piece_ends_on_its_own_inputs(nominal, method):
    """The last step of a piece evaluates t = the breakpoint, where the inputs have
    switched: it must see the piece's own (the left limit). The reference model's
    printed form integrates v_d (ṗ_m = v_d), so from p_m(0) = p_d(0) it is p_d to
    rounding through every corner; evaluated at the corner itself, the next side's v_d
    leaked in: 5.9e-4 m by t = 3 s (RK45, 364 evaluations against 76 now)."""
    trajectory = square(side=6.3, center=(2.0, 0.0), duration=6.0)  # corners every 1.5 s
    result = _printed_reference_run(nominal, trajectory, 3.0, method)
    assert np.abs(result.y_ref[:, :2] - result.p_d).max() < 1e-13


def _printed_reference_run(plant, trajectory, duration, method):
    """The unforced plant with the reference model's printed form (ṗ_m = v_d, so p_m is
    p_d to rounding), by ``method`` or through ``simulate_many`` ("batch")."""
    from flexarm import simulate_many
    from flexarm.batch import Run

    kwargs = dict(duration=duration, reference=ReferenceModel(form="printed"))
    if method == "batch":
        return simulate_many([Run(plant, PassiveController(), trajectory,
                                  SimulationSettings(duration=duration),
                                  reference=ReferenceModel(form="printed"))])[0].result
    return simulate(plant, PassiveController(), trajectory, method=method, **kwargs)


def test_a_force_switched_on_does_not_act_before(nominal):
    """A disturbance force that starts at 0.25 s (a breakpoint) leaves the run before
    0.25 s as it is without it: before, the piece's last step saw the force."""
    from flexarm.disturbances import Disturbance

    def run(force):
        return simulate(nominal, FuzzyAdaptiveController(), square(), duration=0.5,
                        disturbance=Disturbance(force=force, force_time=0.25))

    weak, strong = run(1e-300), run(5000.0)  # the same breakpoints, a negligible force
    before = weak.t <= 0.25
    np.testing.assert_array_equal(strong.q[before], weak.q[before])
    assert not np.array_equal(strong.q[~before], weak.q[~before])


def test_a_force_timed_ulps_after_a_corner_acts_from_the_corner(nominal):
    """A force 2 ulps after a corner makes no cut of its own (merged into the corner's):
    the corner's piece reads it from its first stage on, as a force at the corner itself
    (before, the first stage missed it: 3e-3 rad on q by 0.5 s, against 1.1e-12 now, the
    trajectory read 2 ulps later)."""
    from flexarm.disturbances import Disturbance

    trajectory = square(side=6.3, center=(2.0, 0.0), duration=1.2)  # a corner each 0.3 s
    corner = trajectory.breakpoints[0]

    def run(at):
        return simulate(nominal, FuzzyAdaptiveController(), trajectory, duration=0.5,
                        disturbance=Disturbance(force=5000.0, force_time=float(at)))

    merged, exact = run(corner + 2 * np.spacing(0.5)), run(corner)
    np.testing.assert_allclose(merged.q, exact.q, rtol=0, atol=1e-9)


def test_a_switch_a_subnormal_time_after_the_start_runs(nominal):
    """A force at 1e-310 s merges into the start (before: a piece of 1e-310 s, on which
    scipy's Radau raised ValueError)."""
    from flexarm.disturbances import Disturbance

    result = simulate(nominal, FuzzyAdaptiveController(), square(), duration=0.2,
                      method="Radau", disturbance=Disturbance(force=5.0, force_time=1e-310))
    assert result.t[-1] == 0.2 and np.all(np.isfinite(result.y))


def test_a_run_of_the_wrong_kinds_is_one_line_naming_what_was_given(nominal):
    """The mistakes the settings' place invites, and other kinds, as one error each,
    alone and in a batch (where the outcome carries it)."""
    from flexarm import Run, simulate_many
    from flexarm.errors import ControllerError, SimulationSettingsError

    settings = SimulationSettings(duration=1.0)
    with pytest.raises(SimulationSettingsError, match="the settings come fourth"):
        simulate(nominal, FuzzyAdaptiveController(), settings)
    with pytest.raises(TypeError, match="unexpected keyword argument 'duraton'; the settings "
                                        "are duration, rtol"):
        simulate(nominal, FuzzyAdaptiveController(), square(), duraton=1.0)
    with pytest.raises(TypeError, match=r"progress is a function progress\(phase, t, "
                                        r"duration\) or None, got True"):
        simulate(nominal, FuzzyAdaptiveController(), square(), duration=0.1, progress=True)
    quiet = simulate(nominal, FuzzyAdaptiveController(), square(), duration=0.1, progress=False)
    assert quiet.t[-1] == 0.1  # False, simulate_many's "no progress", is None here
    with pytest.raises(SimulationSettingsError, match="singularity_margin must be a finite "
                                                      "number >= 0, got -1"):
        SimulationSettings(singularity_margin=-1)
    with pytest.raises(SimulationSettingsError, match=r"duration must be > 0 s, got '2'"):
        SimulationSettings(duration="2")
    bad = [Run(nominal, FuzzyAdaptiveController(), square(), None),
           Run(nominal, "fuzzy", square(), settings),
           Run(nominal.arm, FuzzyAdaptiveController(), square(), settings)]
    outcomes = simulate_many(bad + [Run(nominal, FuzzyAdaptiveController(), square(), settings)],
                             progress=False)
    assert [type(o.error) for o in outcomes[:3]] == [SimulationSettingsError, ControllerError,
                                                     SimulationSettingsError]
    assert "the run's settings must be a SimulationSettings, got NoneType" in str(
        outcomes[0].error)
    assert all(o.reason == "setup" for o in outcomes[:3]) and outcomes[3].ok
