"""Interval type-2 adaptation (flexarm/fuzzy/type2.py): exact against type-1, a literal
implementation and the published pyit2fls library."""

from __future__ import annotations

import json

import fuzzy_literal_type2 as literal2
import numpy as np
import pytest

from flexarm import FuzzyAdaptiveController, simulate, square
from flexarm.errors import ControllerError, FuzzyError
from flexarm.fuzzy import (
    IntervalType2Bank,
    IntervalType2Schedule,
    build_note_schedule,
    load_fuzzy_export,
    note_gain_schedule,
    schedule_from_dict,
    tables,
    write_fuzzy_export,
)
from flexarm.fuzzy.type2 import interval_set

NOTE = note_gain_schedule()
#: Measured agreement of two exact evaluations: ~1e-14 (summation order); 1e-12 leaves room.
EXACT = 1e-12


@pytest.fixture(params=["numba", "numpy"])
def kernel(request, monkeypatch):
    """Run a test on the compiled kernel and on the numpy path."""
    if request.param == "numba":
        try:
            from flexarm.fuzzy import kernel as compiled
        except Exception as exc:
            pytest.skip(f"numba does not import: {exc}")
        monkeypatch.setattr(tables, "kernel_module", lambda: compiled)
    else:
        monkeypatch.setattr(tables, "kernel_module", lambda: None)
    return request.param


def random_errors(rng, n=60):
    e_pos = rng.uniform(-1.0, 1.0, (n, 2)) * rng.choice([0.02, 0.3, 1.0], (n, 1))
    e_vel = rng.uniform(-15.0, 15.0, (n, 2)) * rng.choice([0.01, 0.3, 1.0], (n, 1))
    return e_pos, e_vel


@pytest.mark.parametrize("reduction", ["km", "nie-tan"])
def test_zero_footprint_is_the_type1_engine(kernel, reduction):
    e_pos, e_vel = random_errors(np.random.default_rng(1))
    type2 = IntervalType2Schedule(NOTE, 0.0, reduction)
    for got, want in zip(type2.lambdas(e_pos, e_vel), NOTE.lambdas(e_pos, e_vel), strict=True):
        assert np.abs(got - want).max() <= EXACT
    u = np.linspace(-1, 1, 41)
    for got, want in zip(type2.evaluate(u, u[::-1]), NOTE.evaluate(u, u[::-1]), strict=True):
        assert np.abs(got - want).max() <= EXACT


@pytest.mark.parametrize("footprint", [0.05, 0.3, 0.7])
@pytest.mark.parametrize("reduction", ["km", "nie-tan"])
def test_type2_equals_the_literal_implementation(kernel, footprint, reduction):
    """The literal reference tries every switch point of all 81 (9) rules."""
    e_pos, e_vel = random_errors(np.random.default_rng(int(footprint * 100)), n=8)
    type2 = IntervalType2Schedule(NOTE, footprint, reduction)
    lam_p, lam_d = type2.lambdas(e_pos.ravel(), e_vel.ravel())
    ref_p, ref_d = literal2.lambdas(NOTE, e_pos.ravel(), e_vel.ravel(), footprint, reduction)
    assert np.abs(lam_p - ref_p).max() <= EXACT
    assert np.abs(lam_d - ref_d).max() <= EXACT


def test_kernel_equals_numpy_path_and_bounds_hold_the_type1_value(monkeypatch):
    pytest.importorskip("numba")
    from flexarm.fuzzy import kernel as compiled

    rng = np.random.default_rng(5)
    X = np.column_stack([rng.uniform(-1, 1, 300)] * 2 + [rng.uniform(-1, 1, 300)])
    X[:, 2] = X[:, 1]  # the velocity error feeds both systems
    for footprint in (0.1, 0.4):
        for reduction in ("km", "nie-tan"):
            bank = IntervalType2Bank((NOTE.position_system, NOTE.velocity_system),
                                     ((0, 1), (2,)), footprint, reduction)
            monkeypatch.setattr(tables, "kernel_module", lambda: compiled)
            fast = bank.evaluate_many(X)
            monkeypatch.setattr(tables, "kernel_module", lambda: None)
            assert np.abs(fast - bank.evaluate_many(X)).max() <= EXACT
        # the type-1 set of width σ lies inside the footprint, so its output lies in the
        # type-reduced interval [y_l, y_r] (the areas of its rules lie in theirs)
        y_l, y_r = bank.bounds(X)
        one = np.column_stack([NOTE.position_system.evaluate_many(X[:, :2]),
                               NOTE.velocity_system.evaluate_many(X[:, 2:])])
        assert np.all(y_l <= one + EXACT) and np.all(one <= y_r + EXACT)
        assert np.all(y_r - y_l > 0)


def test_pyit2fls_agrees():
    """Cross-check against pyit2fls (Haghrah & Ghaemi), the published IT2 library.

    pyit2fls builds the lower and upper membership functions (its Gaussians with uncertain
    standard deviation, and its left and right Gaussian shoulders), the firing intervals
    (its min t-norm) and the type reduction (its KM_algorithm and NT_algorithm on the
    rules' (b, b, lower area, upper area)); only the areas of the clipped consequents on
    the note's 100-point trapezoid grid are computed here, since pyit2fls has no
    per-rule area-weighted reduction (the note's Eq. 25).
    """
    it2 = pytest.importorskip("pyit2fls")
    rng = np.random.default_rng(11)
    footprint = 0.25
    grid = np.linspace(0.0, 1.0, 100)
    weights = np.full(100, 1 / 99)
    weights[[0, -1]] *= 0.5

    def bounds(s, x):
        c, lo, hi = s.center, s.sigma * (1 - footprint), s.sigma * (1 + footprint)
        x = np.atleast_1d(np.asarray(x, dtype=float))
        kind = {"gauss": "gauss_uncert_std", "gauss-left-shoulder": "rgauss_uncert_std",
                "gauss-right-shoulder": "lgauss_uncert_std"}[s.type]
        params = [c, lo, hi, 1.0]
        return getattr(it2, f"{kind}_lmf")(x, params), getattr(it2, f"{kind}_umf")(x, params)

    # pyit2fls's right/left names: rgauss is 1 left of the centre (our left shoulder)
    left = NOTE.position_system.input_sets[0][0]
    assert bounds(left, -2.0)[0][0] == 1.0 and bounds(left, 0.0)[0][0] < 1.0

    for system, reduction in [(s, r) for s in (NOTE.position_system, NOTE.velocity_system)
                              for r in ("km", "nie-tan")]:
        bank = IntervalType2Bank((system,), (tuple(range(system.n_inputs)),), footprint,
                                 reduction)
        for _ in range(25):
            u = rng.uniform(-1, 1, system.n_inputs) * rng.choice([0.05, 0.5, 1.0])
            intervals = []
            for antecedent, consequent in system.rules:
                premises = [bounds(system.input_sets[i][j], u[i])
                            for i, j in enumerate(antecedent)]
                f_lo = it2.min_t_norm(*[p[0] for p in premises]) if len(premises) > 1 \
                    else premises[0][0]
                f_hi = it2.min_t_norm(*[p[1] for p in premises]) if len(premises) > 1 \
                    else premises[0][1]
                out_lo, out_hi = bounds(system.output_sets[consequent], grid)
                b = system.output_sets[consequent].center
                intervals.append([b, b, weights @ np.minimum(f_lo[0], out_lo),
                                  weights @ np.minimum(f_hi[0], out_hi)])
            intervals = np.array(intervals)
            ours = bank.evaluate_many(u.reshape(1, -1))[0, 0]
            if reduction == "km":
                # pyit2fls stops iterating once y moves by less than 1e-6 (isclose abs_tol)
                theirs = np.mean(it2.KM_algorithm(intervals))
                assert ours == pytest.approx(theirs, abs=1e-6)
                y_l, y_r = bank.bounds(u.reshape(1, -1))
                assert y_l[0, 0] <= theirs + 1e-12 <= y_r[0, 0] + 2e-12
            else:
                assert ours == pytest.approx(it2.NT_algorithm(intervals), abs=EXACT)


def test_interval_sets():
    lower, upper = interval_set(NOTE.position_system.input_sets[0][4], 0.2)
    assert lower.sigma == pytest.approx(0.8 * 0.08148)
    assert upper.sigma == pytest.approx(1.2 * 0.08148)
    x = np.linspace(-1, 1, 201)
    assert np.all(lower(x) <= upper(x))
    lab = build_note_schedule(input_end_sets="sigmoid")
    with pytest.raises(FuzzyError, match="sigmoid end sets have none"):
        IntervalType2Schedule(lab, 0.1)
    with pytest.raises(FuzzyError, match=r"footprint must be in \[0, 1\)"):
        IntervalType2Schedule(NOTE, 1.0)
    with pytest.raises(FuzzyError, match="type_reduction must be one of km, nie-tan"):
        IntervalType2Schedule(NOTE, 0.1, "centroid")
    with pytest.raises(FuzzyError, match="base must be a type-1 FuzzyGainSchedule"):
        IntervalType2Schedule("note", 0.1)


def test_type2_export_round_trip(tmp_path):
    schedule = IntervalType2Schedule(NOTE, 0.3, "nie-tan")
    paths = write_fuzzy_export(schedule, tmp_path)
    back = load_fuzzy_export(paths["json"])
    assert back == schedule and isinstance(back, IntervalType2Schedule)
    doc = json.loads(paths["json"].read_text())
    assert doc["type2"]["footprint"] == 0.3
    for change, culprit in ((("footprint", 2.0), "type2: footprint must be in"),
                            (("type_reduction", "x"), "type2.type_reduction: must be one of"),
                            (("colour", 1), r"type2: unknown key\(s\) \['colour'\]")):
        bad = json.loads(json.dumps(doc))
        bad["type2"][change[0]] = change[1]
        with pytest.raises(FuzzyError, match=culprit):
            schedule_from_dict(bad)
    del doc["type2"]["footprint"]
    with pytest.raises(FuzzyError, match="type2.footprint: missing"):
        schedule_from_dict(doc)


def test_controller_selects_the_adaptation(tmp_path):
    c = FuzzyAdaptiveController(adaptation="type2", footprint=0.2, type_reduction="nie-tan")
    assert isinstance(c.schedule, IntervalType2Schedule) and c.schedule.footprint == 0.2
    assert c.schedule.input_gains == NOTE.input_gains
    # a type-2 fuzzy.json is type-2 with its own footprint
    path = write_fuzzy_export(IntervalType2Schedule(NOTE, 0.4), tmp_path)["json"]
    loaded = FuzzyAdaptiveController(schedule=load_fuzzy_export(path))
    assert (loaded.adaptation, loaded.footprint, loaded.type_reduction) == ("type2", 0.4, "km")
    with pytest.raises(ControllerError, match="apply to adaptation = type2 only"):
        FuzzyAdaptiveController(footprint=0.2)
    with pytest.raises(ControllerError, match="fuzzy.footprint: footprint must be in"):
        FuzzyAdaptiveController(adaptation="type2", footprint=1.5)
    with pytest.raises(ControllerError, match="fuzzy.adaptation must be one of type1, type2"):
        FuzzyAdaptiveController(adaptation="type3")


@pytest.mark.slow
@pytest.mark.parametrize("reduction", ["km", "nie-tan"])
def test_zero_footprint_reproduces_the_type1_run(nominal, reduction):
    """The whole 60 s path of the note's nominal run, type-2 with f = 0 against type-1."""
    one = simulate(nominal, FuzzyAdaptiveController(), square())
    two = simulate(nominal, FuzzyAdaptiveController(adaptation="type2", type_reduction=reduction),
                   square())
    assert np.abs(two.position - one.position).max() <= 1e-9
    assert np.abs(two.tau - one.tau).max() <= 1e-9
