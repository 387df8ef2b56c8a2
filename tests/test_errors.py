"""The error hierarchy, and fuzzing: scenarios, constructors, the command line.

Whatever the input, the result is valid (it satisfies the constraints the constructor
promises: see ``satisfies_constraints``) or the area's FlexarmError, never another
exception; on the command line, exit 0 or one ``error:`` line.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

import flexarm.errors as errors
from flexarm import (
    FuzzyAdaptiveController,
    LinearJoints,
    NonlinearJoints,
    PassiveController,
    PDController,
    ReferenceModel,
    SpongController,
    shipped_urdf,
)
from flexarm.cli import main
from flexarm.controllers import CONTROLLERS
from flexarm.controllers.pd import PD_FORMS
from flexarm.errors import (
    ControllerError,
    FlexarmError,
    JointModelError,
    ScenarioError,
    TrajectoryError,
)
from flexarm.joints import JOINT_MODELS
from flexarm.parameters import parameters
from flexarm.reference import FORMS
from flexarm.scenario import Scenario
from flexarm.schema import SECTIONS as SCENARIO_SECTIONS
from flexarm.trajectory import LIMIT, MIN_DURATION, Circle, Plane, Polyline, square


def test_every_error_is_a_flexarm_error():
    classes = [getattr(errors, name) for name in dir(errors) if name.endswith("Error")]
    assert len(classes) >= 9
    for cls in classes:
        assert issubclass(cls, FlexarmError)


KEYS = sorted(
    {key for section in SCENARIO_SECTIONS.values() for key in section}
    | {key for _, cls in JOINT_MODELS for key in parameters(cls)}
    | {key for _, cls in CONTROLLERS for key in parameters(cls)}
    | set(parameters(ReferenceModel)) | {"model", "kind", "bogus"}
)
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10, 10_000),
    st.booleans(),
    st.sampled_from(["linear", "nonlinear", "fuzzy", "pd", "spong", "passive", "square",
                     "circle", "standard", "printed", "RK45", "LSODA", "x", ""]),
    st.lists(st.floats(-1e3, 1e3), max_size=4),
)
SECTIONS = st.dictionaries(
    st.sampled_from([s for s in SCENARIO_SECTIONS if s] + ["extra"]),
    st.dictionaries(st.sampled_from(KEYS), VALUES, max_size=4),
    max_size=4,
)


@settings(max_examples=150, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(SECTIONS)
def test_scenario_loader_fuzz(data):
    """Any mapping: a ScenarioError, or a scenario whose parts build or raise FlexarmError."""
    data.get("arm", {}).pop("urdf", None)  # no file-system paths in this fuzz
    data.get("controller", {}).pop("schedule", None)
    try:
        scenario = Scenario(data)
    except ScenarioError as exc:
        assert str(exc)
        return
    built_all = True
    for build in (scenario.build_reference, scenario.build_trajectory,
                  scenario.build_controller):
        try:
            built = build()
        except FlexarmError as exc:
            assert str(exc)
            built_all = False
        else:
            satisfies_constraints(built)
    settings_ = scenario.simulation_settings()
    for key in ("rtol", "atol", "sample_rate"):
        assert getattr(settings_, key) > 0 and math.isfinite(getattr(settings_, key))
    if built_all:
        run_briefly(scenario)


#: Simulated time of the fuzz tests' runs [s]: five samples at the default 100 Hz, long
#: enough for a trajectory of a few milliseconds to end inside the run.
FUZZ_RUN_S = 0.05


def run_briefly(scenario: Scenario) -> None:
    """Run what a fuzz test built (at most FUZZ_RUN_S), then evaluate and serialise it.

    It must give finite samples and JSON-ready metrics, or a FlexarmError. The loader
    fuzz only built scenarios before, and a trajectory shorter than the sample interval
    (trajectory.duration = 0.01, simulation.duration = 2) ended in "unexpected
    ValueError: zero-size array to reduction operation maximum" in the metrics.
    """
    duration = scenario.simulation_settings().duration
    if duration is None or duration > FUZZ_RUN_S:
        scenario = scenario.with_values("simulation", duration=FUZZ_RUN_S)
    try:
        result, metrics = scenario.run()
    except FlexarmError as exc:
        event(f"run: {type(exc).__name__}")
        assert str(exc)
        return
    event("run: done")
    assert np.all(np.isfinite(result.y)) and np.all(np.isfinite(result.tau))
    json.dumps(metrics.to_dict(), allow_nan=False)  # what metrics.json gets


CENTER = st.lists(st.floats(-6.0, 6.0), min_size=2, max_size=2)
RUNNABLE = st.fixed_dictionaries({
    "trajectory": st.one_of(
        st.fixed_dictionaries({"kind": st.just("square"), "side": st.floats(0.01, 12.6),
                               "center": CENTER, "duration": st.floats(1e-3, 100.0)}),
        st.fixed_dictionaries({"kind": st.just("circle"), "radius": st.floats(0.01, 9.0),
                               "center": CENTER, "duration": st.floats(1e-3, 100.0)}),
    ),
    "simulation": st.fixed_dictionaries({"duration": st.floats(1e-3, FUZZ_RUN_S),
                                         "sample_rate": st.floats(1.0, 2000.0)}),
    "controller": st.fixed_dictionaries({"kind": st.sampled_from(CONTROLLERS.names())}),
})


@settings(max_examples=40, deadline=None, database=None)
@given(RUNNABLE)
def test_short_runs_fuzz(data):
    """Scenarios that build, run briefly: a result with JSON-ready metrics, or the
    area's error (an unreachable path, a divergence). Most random mappings of
    test_scenario_loader_fuzz do not build; these do, with trajectories from 1 ms to
    100 s against runs of at most FUZZ_RUN_S at sample rates from 1 to 2000 Hz."""
    run_briefly(Scenario(data))


@settings(max_examples=60, deadline=None, database=None)
@given(st.dictionaries(st.sampled_from(list(parameters(NonlinearJoints))), VALUES, max_size=5))
@example({"friction": False, "gear_ratio": 5e-324})  # J_m / r overflowed (found by this test)
def test_joint_section_fuzz(values):
    """Joint parameters of every type: a plant, or a ScenarioError naming [joints]."""
    try:
        scenario = Scenario({"joints": {"model": "nonlinear", **values}})
        plant = scenario.build_plant()
    except ScenarioError as exc:
        assert "joints" in str(exc)
    else:
        satisfies_constraints(plant.joints, joints=2)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"controller": {"kind": "spong", "kd": -2.0}}, "controller.kd must be >= 0"),
        ({"controller": {"kind": "pd", "form": "fancy"}}, "form"),
        ({"joints": {"model": "nonlinear", "stiffness": 0.0}}, "stiffness must be > 0"),
        ({"trajectory": {"kind": "circle", "radius": 3.0, "center": [1.0, 2.0]},
          "simulation": {"sample_rate": -5}}, "simulation.sample_rate must be > 0"),
        ({"reference": {"omega_n": float("inf")}}, "reference.omega_n must be finite"),
    ],
)
def test_more_bad_scenarios(data, message):
    with pytest.raises(ScenarioError, match=message):
        scenario = Scenario(data)
        scenario.build_plant()
        scenario.build_controller()


def test_per_joint_gains_must_fit_the_arm():
    scenario = Scenario({"controller": {"kind": "spong", "lam": [1.0, 1.0, 1.0]}})
    with pytest.raises(ControllerError, match="lam"):
        scenario.build_controller().bind(scenario.build_plant(), None)


# -- the command line: any argument list gives one error line, never a traceback --------------

BAD_TOML = "[joints]\nstiffness = -1.0\n"
NUMBERS = ["0.05", "2", "-1", "0", "nan", "inf", "1e400", "abc", ""]
RUN = {"--controller": ["fuzzy", "pd", "passive", "lqr"], "--plant": ["nominal", "soft", "moon"],
       "--scenario": ["{bad}", "{missing}", "{tmp}", "{good}"], "--duration": NUMBERS,
       "--rtol": NUMBERS, "--atol": NUMBERS}
COMMANDS = {
    "simulate": (["--out", "{tmp}/run"], {**RUN, "--html": ["{tmp}/a.html", "{tmp}"],
                                           "--overwrite": [], "--fps": NUMBERS}),
    "animate": (["--out", "{tmp}/a.html"], {**RUN, "--fps": NUMBERS, "--speed": NUMBERS}),
    "fuzzy-export": (["--out", "{tmp}/fz"], {"--overwrite": []}),
    "urdf show": (["{urdf}"], {"--json": [], "--end-effector": ["link2", "nope"]}),
    "urdf edit": (["{urdf}", "{tmp}/e.urdf"],
                  {"--set": ["link2.mass=2", "link2.mass=-1", "link2.mass", "nope.mass=1",
                             "link1.length=3", "link1.width=1"], "--overwrite": []}),
    "sweep-report": (["{tmp}"], {"--metric": ["overshoot_m", "nope"]}),
}


@settings(max_examples=80, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_cli_fuzz(data):
    """Good and bad options of every command (short runs): exit 0, or one ``error:`` line
    naming no unexpected exception, exit 1 (runtime) or 2 (input)."""
    command = data.draw(st.sampled_from(sorted(COMMANDS)))
    required, options = COMMANDS[command]
    argv = command.split() + list(required)
    for option in data.draw(st.lists(st.sampled_from(sorted(options)), max_size=4)):
        values = options[option]
        argv += [option] + ([data.draw(st.sampled_from(values))] if values else [])
    if command in ("simulate", "animate") and "--duration" not in argv:
        argv += ["--duration", "0.05"]  # keep the runs that do start short
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "bad.toml").write_text(BAD_TOML)
        (Path(tmp) / "good.toml").write_text("[joints]\nstiffness = 300.0\n")
        places = {"{bad}": f"{tmp}/bad.toml", "{missing}": f"{tmp}/no.toml",
                  "{good}": f"{tmp}/good.toml", "{urdf}": str(shipped_urdf())}
        argv = [places.get(a, a).replace("{tmp}", tmp) for a in argv]
        err, out = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            code = main(argv)
    event(f"{command}: exit {code}")
    assert code in (0, 1, 2), argv
    if code:
        lines = err.getvalue().strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (argv, err.getvalue())
        assert "unexpected" not in lines[0], (argv, lines[0])


# -- the constructors: any numbers give an object or the area's error --------------------------

NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5),
                   st.just(0.0))
POINT = st.one_of(st.tuples(NUMBER, NUMBER), st.tuples(NUMBER, NUMBER, NUMBER), st.tuples(NUMBER))
GAINS = st.one_of(NUMBER, st.tuples(NUMBER, NUMBER), st.tuples(NUMBER, NUMBER, NUMBER))


CONSTRUCTORS = [  # (build from numbers a, b, gains c and a point p, the area's error)
    (lambda a, b, c, p: square(a, p, b), TrajectoryError),
    (lambda a, b, c, p: Circle(a, p, b, c), TrajectoryError),
    (lambda a, b, c, p: Polyline([p, (a, b)], c), TrajectoryError),
    (lambda a, b, c, p: Plane(p, (a, b, c)), TrajectoryError),
    (lambda a, b, c, p: LinearJoints(a, b).for_joints(2), JointModelError),
    (lambda a, b, c, p: NonlinearJoints(a, cubic_stiffness=b, coulomb_friction=c)
     .for_joints(2), JointModelError),
    (lambda a, b, c, p: PDController(kp=a, kd=p), ControllerError),
    (lambda a, b, c, p: SpongController(lam=a, kd=b, kv=p), ControllerError),
    (lambda a, b, c, p: FuzzyAdaptiveController(kv=p, null_damping=a),
     ControllerError),
    (lambda a, b, c, p: ReferenceModel(omega_n=a, zeta=b), ScenarioError),
]


@settings(max_examples=300, deadline=None, database=None)
@given(st.sampled_from(CONSTRUCTORS), NUMBER, NUMBER, GAINS, POINT)
def test_constructors_fuzz(constructor, a, b, c, p):
    """Trajectories, joint models, controllers, the reference model with any numbers.

    Hypothesis can draw a tiny positive duration here at any run: 5e-324 s built a square
    whose velocities overflowed with a RuntimeWarning (an error under the suite's
    warnings-as-errors: a flaky failure), and Circle(1e9, ..., 1e-300) built one that
    sampled nan/inf velocities. Durations are now at least MIN_DURATION (1 ms), and the
    constraint checks sample every trajectory's velocities.
    """
    build, error = constructor
    try:
        built = build(a, b, c, p)
    except error as exc:
        assert str(exc)
    else:
        satisfies_constraints(built, joints=2)


# -- what a constructed object promises --------------------------------------------------------


def numbers(value, *, strict=True, size=None):
    """Every entry finite and > 0 (>= 0 unless strict): a scalar, or a 1-D per-joint list."""
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    sign = arr > 0 if strict else arr >= 0
    sized = arr.size > 0 if size is None else arr.size == size
    return arr.ndim == 1 and sized and bool(np.all(np.isfinite(arr) & sign))


def check_polyline(t, joints):
    pts = t.points
    assert pts.ndim == 2 and pts.shape[0] >= 2 and pts.shape[1] >= 1, pts.shape
    assert np.all(np.isfinite(pts)) and np.all(np.abs(pts) <= LIMIT), pts
    assert math.isfinite(t.duration) and MIN_DURATION <= t.duration <= LIMIT, t.duration
    assert np.all(np.linalg.norm(np.diff(pts, axis=0), axis=1) > 0), pts  # no repeated vertex
    times = t.corner_times  # 0, then strictly increasing to the duration
    assert times[0] == 0.0 and np.all(np.diff(times) > 0), times
    assert times[-1] == pytest.approx(t.duration, rel=1e-12), (times, t.duration)
    check_samples(t)


def check_samples(t):
    """Positions and velocities finite over the lap and after it."""
    p, v = t.sample(np.linspace(0.0, 1.5 * t.duration, 13))
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(v)), (t, p, v)


def check_circle(c, joints):
    assert math.isfinite(c.radius) and 0 < c.radius <= LIMIT, c.radius
    assert math.isfinite(c.duration) and MIN_DURATION <= c.duration <= LIMIT, c.duration
    assert math.isfinite(c.start_angle) and abs(c.start_angle) <= LIMIT, c.start_angle
    center = np.asarray(c.center, dtype=float)
    assert center.shape == ((2,) if c.plane is None else (3,)), center
    assert np.all(np.isfinite(center)) and np.all(np.abs(center) <= LIMIT), center
    if c.plane is not None:
        check_plane(c.plane, joints)
    check_samples(c)


def check_plane(plane, joints):
    u, v = np.asarray(plane.u), np.asarray(plane.v)
    assert u.shape == v.shape == (3,) and np.all(np.isfinite(np.r_[u, v])), (u, v)
    # orthonormal axes, whatever two non-parallel directions were given
    np.testing.assert_allclose([u @ u, v @ v, u @ v], [1.0, 1.0, 0.0], atol=1e-12)


def check_linear_joints(j, joints):
    assert numbers(j.stiffness, size=joints), j.stiffness
    assert numbers(j.motor_inertia, size=joints), j.motor_inertia


def check_nonlinear_joints(j, joints):
    for name, p in parameters(NonlinearJoints).items():
        if p.kind == "numbers":
            value = getattr(j, name)
            assert numbers(value, strict=p.bound == "positive", size=joints), (name, value)
    assert np.all(j.windup_stiffness <= j.stiffness), (j.windup_stiffness, j.stiffness)


def check_pd(ctrl, joints):
    assert numbers(ctrl.kp), ctrl.kp
    assert numbers(ctrl.kd, strict=False), ctrl.kd
    assert numbers(ctrl.stiffness), ctrl.stiffness
    assert ctrl.form in PD_FORMS, ctrl.form


def check_spong(ctrl, joints):
    assert numbers(ctrl.lam), ctrl.lam
    assert numbers(ctrl.kd, strict=False), ctrl.kd
    assert numbers(ctrl.kv, strict=False), ctrl.kv
    assert numbers(ctrl.adaptation_gain), ctrl.adaptation_gain
    assert numbers(ctrl.initial_estimate_scale, strict=False), ctrl.initial_estimate_scale
    assert isinstance(ctrl.adaptive, bool), ctrl.adaptive


def check_fuzzy(ctrl, joints):
    assert numbers(ctrl.kv, strict=False), ctrl.kv
    assert numbers(ctrl.null_damping, strict=False, size=1), ctrl.null_damping


def check_reference(ref, joints):
    assert math.isfinite(ref.omega_n) and ref.omega_n > 0, ref.omega_n
    assert math.isfinite(ref.zeta) and ref.zeta > 0, ref.zeta
    assert ref.form in FORMS, ref.form


CHECKS = {
    Polyline: check_polyline,
    Circle: check_circle,
    Plane: check_plane,
    LinearJoints: check_linear_joints,
    NonlinearJoints: check_nonlinear_joints,
    PDController: check_pd,
    SpongController: check_spong,
    FuzzyAdaptiveController: check_fuzzy,
    ReferenceModel: check_reference,
    PassiveController: lambda ctrl, joints: None,  # no parameters
}


def satisfies_constraints(built, joints=None):
    """Assert a constructed object keeps its constructor's promises (joint models: broadcast
    to ``joints`` joints, every parameter of that size)."""
    assert type(built) in CHECKS, f"no constraint check for {type(built).__name__}"
    CHECKS[type(built)](built, joints)


def test_constraint_checks_catch_a_violation():
    """The checks are not vacuous: objects that slipped past validation fail them."""
    bad = [
        (LinearJoints(), "stiffness", np.array([500.0, -1.0])),
        (PDController(), "kd", -1.0),
        (SpongController(), "lam", 0.0),
        (FuzzyAdaptiveController(), "kv", float("nan")),
        (ReferenceModel(), "zeta", 0.0),
        (square(), "duration", -1.0),
        (square(), "duration", 5e-324),  # > 0, but its speeds overflow
        (Circle(1.0), "radius", float("inf")),
        (Plane(), "v", (1.0, 0.0, 0.0)),
    ]
    for built, name, value in bad:
        object.__setattr__(built, name, value)  # frozen dataclasses: bypass validation
        with pytest.raises(AssertionError):
            satisfies_constraints(built, joints=2)
