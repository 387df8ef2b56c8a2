"""Tests of the fuzzy adaptation (Sec. IV): sets, engine, the note's system, export."""

from __future__ import annotations

import copy
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexarm.errors import ExportError, FuzzyError
from flexarm.fuzzy import (
    FuzzyGainSchedule,
    Gauss,
    GaussLeftShoulder,
    GaussRightShoulder,
    InputGains,
    MamdaniBank,
    MamdaniSystem,
    OutputGains,
    Sigmoid,
    adaptation_curve,
    adaptation_surface,
    build_note_schedule,
    load_fuzzy_export,
    note_gain_schedule,
    schedule_from_dict,
    schedule_to_dict,
    set_from_dict,
    tables,
    write_fuzzy_export,
)
from flexarm.fuzzy.note import INPUT_NAMES, POSITION_OUTPUT_NAMES, TABLE_1, TABLE_2

sys.path.insert(0, str(Path(__file__).parent))
import fuzzy_literal as literal  # noqa: E402

# The fast engine and the literal loops differ only by rounding: the cumulative sums of
# 100 terms and the order of the sums over 81 rules; 1e-12 leaves a margin of ~100x.
EXACT = 1e-12

NOTE = note_gain_schedule()
EDGES = (-1.0, -0.5, -0.25, -0.125, 0.0, 0.125, 0.25, 0.5, 1.0)


def _tiny_system(**overrides):
    fields = dict(
        input_sets=((Gauss("Z", 0.0, 0.2), Gauss("P", 1.0, 0.2)),),
        output_universe=(0.0, 1.0),
        output_points=10,
        output_sets=(Gauss("LO", 0.0, 0.3), Gauss("HI", 1.0, 0.3)),
        rules=(((0,), 0), ((1,), 1)),
    )
    fields.update(overrides)
    return MamdaniSystem(**fields)


# -- membership sets ---------------------------------------------------------------------


def test_gauss_is_eq_16():
    g = Gauss("PL", 0.5, 0.1)
    assert g(0.5) == 1.0
    assert g(np.array([0.4, 0.6])) == pytest.approx(np.exp(-0.5), abs=1e-15)
    assert g(np.zeros((3, 2))).shape == (3, 2)


def test_shoulders_equal_one_beyond_their_centre():
    left = GaussLeftShoulder("NVH", -1.0, 0.1)
    right = GaussRightShoulder("PVH", 1.0, 0.1)
    x = np.array([-np.inf, -5.0, -1.0])
    assert (left(x) == 1.0).all()
    assert (right(-x) == 1.0).all()
    # the Gaussian flank on the other side
    assert left(-0.9) == pytest.approx(np.exp(-0.5), abs=1e-15)
    assert right(0.9) == pytest.approx(np.exp(-0.5), abs=1e-15)
    assert left(np.inf) == 0.0 and right(-np.inf) == 0.0


def test_sigmoid_is_half_at_c_and_saturates():
    s = Sigmoid("PVH", 25.0, 0.75)
    assert s(0.75) == 0.5
    assert s(0.75 + 0.1) == pytest.approx(1 / (1 + np.exp(-2.5)), abs=1e-15)
    assert s(np.inf) == 1.0 and s(-np.inf) == 0.0
    assert Sigmoid("NVH", -25.0, -0.75)(-1.0) > 0.99


@pytest.mark.parametrize("s", [Gauss("A", 0.1, 0.2), GaussLeftShoulder("B", -1.0, 0.3),
                               GaussRightShoulder("C", 1.0, 0.3), Sigmoid("D", -4.0, 0.5)])
def test_set_dict_round_trip(s):
    d = s.to_dict()
    assert d["type"] == s.type
    assert set_from_dict(json.loads(json.dumps(d))) == s


def test_sets_never_warn_on_huge_inputs():
    x = np.array([-1e308, -1e200, 1e200, 1e308, np.inf, -np.inf])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for s in (Gauss("A", 0.0, 1e-3), GaussLeftShoulder("B", 0.0, 1e-3),
                  GaussRightShoulder("C", 0.0, 1e-3), Sigmoid("D", 1e3, 0.0)):
            assert np.isfinite(s(x)).all()


@pytest.mark.parametrize(("make", "culprit"), [
    (lambda: Gauss("PL", 0.0, 0.0), "sigma must be > 0"),
    (lambda: Gauss("PL", 0.0, -1.0), "sigma must be > 0, got -1.0"),
    (lambda: Gauss("PL", float("nan"), 0.1), "center must be finite"),
    (lambda: Gauss("PL", 0.0, True), "sigma must be a real number"),
    (lambda: Gauss("", 0.0, 0.1), "name must be a non-empty string"),
    (lambda: GaussLeftShoulder("NVH", -1.0, float("inf")), "'NVH': sigma must be finite"),
    (lambda: GaussRightShoulder("PVH", "1", 0.1), "center must be a real number"),
    (lambda: Sigmoid("PVH", 0.0, 0.5), "'PVH': a must be nonzero"),
    (lambda: Sigmoid("PVH", 1.0, float("-inf")), "c must be finite"),
])
def test_bad_sets_raise(make, culprit):
    with pytest.raises(FuzzyError, match=culprit):
        make()


@pytest.mark.parametrize(("data", "culprit"), [
    ([1, 2], r"in\.sets\[3\]: expected a mapping"),
    ({"name": "A", "type": "triangle"}, r"in\.sets\[3\]\.type: must be one of"),
    ({"name": "A", "type": "gauss", "center": 0.0}, r"in\.sets\[3\]\.sigma: missing"),
    ({"name": "A", "type": "gauss", "center": 0.0, "sigma": 1.0, "a": 2},
     r"unknown key\(s\) \['a'\]"),
    ({"name": "A", "type": "sigmoid", "a": "2", "c": 0.0}, r"in\.sets\[3\]\.a: must be a number"),
    ({"name": "A", "type": "gauss", "center": 0.0, "sigma": -1.0},
     r"in\.sets\[3\]: Gauss 'A': sigma must be > 0"),
])
def test_bad_set_dicts_name_the_field(data, culprit):
    with pytest.raises(FuzzyError, match=culprit):
        set_from_dict(data, "in.sets[3]")


# -- engine: validation ----------------------------------------------------------------------


@pytest.mark.parametrize(("overrides", "culprit"), [
    (dict(input_sets=()), "input_sets is empty"),
    (dict(input_sets=((),)), r"input_sets\[0\] is empty"),
    (dict(input_sets=((Gauss("Z", 0.0, 0.2), 3.0),)), r"input_sets\[0\]\[1\] must be a Gauss"),
    (dict(input_sets=5), "input_sets must be a sequence"),
    (dict(output_universe=(1.0, 1.0)), r"output_universe .* lo < hi, got \(1.0, 1.0\)"),
    (dict(output_universe=(0.0, float("nan"))), "output_universe must be finite"),
    (dict(output_universe=(0.0,)), "output_universe must be a pair"),
    (dict(output_points=1), "output_points must be >= 2, got 1"),
    (dict(output_points=2.5), "output_points must be an integer, got 2.5"),
    (dict(output_points=True), "output_points must be an integer, got True"),
    (dict(output_sets=()), "output_sets is empty"),
    (dict(rules=()), "rules is empty"),
    (dict(rules=(((0,), 0), 7)), r"rules\[1\] must be a pair"),
    (dict(rules=(((0, 1), 0),)), r"rules\[0\]: antecedent \(0, 1\) has 2 indices, expected 1"),
    (dict(rules=(((2,), 0),)), r"rules\[0\]: antecedent index 2 for input 0 is out of range 0..1"),
    (dict(rules=(((0,), 2),)), r"rules\[0\]: consequent index 2 is out of range 0..1"),
    (dict(rules=(((0,), -1),)), r"rules\[0\]: consequent index -1"),
    (dict(rules=(((0.5,), 0),)), r"rules\[0\] antecedent for input 0 must be an integer"),
    (dict(rules=(((0,), 0), ((0,), 1))), r"rules\[1\]: antecedent \(0,\) repeats rules\[0\]"),
    (dict(area_rule="simpson"), "area_rule must be one of .* got 'simpson'"),
    (dict(center_rule="mean"), "center_rule must be one of .* got 'mean'"),
    (dict(output_sets=(Gauss("LO", 0.0, 0.3), Gauss("FAR", 100.0, 0.01))),
     r"output_sets\[1\] 'FAR': membership is 0 at every output point"),
])
def test_bad_systems_raise(overrides, culprit):
    with pytest.raises(FuzzyError, match=culprit):
        _tiny_system(**overrides)


def test_evaluate_errors_name_the_input():
    system = _tiny_system()
    with pytest.raises(FuzzyError, match="input 0 is NaN"):
        system.evaluate([float("nan")])
    with pytest.raises(FuzzyError, match=r"row 1, input 0 is NaN"):
        system.evaluate_many([[0.0], [float("nan")]])
    with pytest.raises(FuzzyError, match=r"u must have shape \(1,\), got \(2,\)"):
        system.evaluate([0.0, 1.0])
    with pytest.raises(FuzzyError, match=r"U must have shape \(N, 1\), got \(3,\)"):
        system.evaluate_many([0.0, 1.0, 2.0])
    with pytest.raises(FuzzyError, match="u must be an array of numbers"):
        system.evaluate(["a"])
    # far from every (plain Gaussian) input set, no rule fires: Eq. (25) is 0/0
    with pytest.raises(FuzzyError, match="no rule fires"):
        system.evaluate(50.0)
    assert system.evaluate_many(np.empty((0, 1))).shape == (0,)


def test_bank_validation():
    p, v = NOTE.position_system, NOTE.velocity_system
    with pytest.raises(FuzzyError, match=r"columns\[1\] has 2 entries, expected 1"):
        MamdaniBank((p, v), ((0, 1), (1, 2)))
    with pytest.raises(FuzzyError, match="columns has 1 entries, expected 2"):
        MamdaniBank((p, v), ((0, 1),))
    with pytest.raises(FuzzyError, match=r"columns\[0\] must hold indices >= 0"):
        MamdaniBank((p,), ((-1, 0),))
    with pytest.raises(FuzzyError, match="systems must be a non-empty sequence"):
        MamdaniBank((), ())
    bank = MamdaniBank((p, v), ((0, 1), (1,)))
    with pytest.raises(FuzzyError, match=r"X must have shape \(N, 2\), got \(1, 3\)"):
        bank.evaluate_many(np.zeros((1, 3)))


# -- engine: exact against the literal algorithm -----------------------------------------------


@pytest.fixture(params=["numba", "numpy"])
def kernel(request, monkeypatch):
    """Run a test on the compiled kernel and on the numpy fallback (tables.KERNELS)."""
    if request.param == "numba":
        try:
            from flexarm.fuzzy import kernel as compiled
        except Exception as exc:  # as the engine does: no numba, the numpy path only
            pytest.skip(f"numba does not import: {exc}")
        monkeypatch.setattr(tables, "kernel_module", lambda: compiled)
    else:
        monkeypatch.setattr(tables, "kernel_module", lambda: None)
    assert tables.active_kernel() == request.param
    return request.param


def test_note_systems_equal_the_literal_algorithm_at_the_edges(kernel):
    p, v = NOTE.position_system, NOTE.velocity_system
    U = np.array([(a, b) for a in EDGES for b in EDGES])
    fast = p.evaluate_many(U)
    for u, lam in zip(U, fast, strict=True):
        assert abs(lam - literal.evaluate(p, list(u))) <= EXACT
    for u in EDGES:
        assert abs(v.evaluate(u) - literal.evaluate(v, [u])) <= EXACT


def test_all_four_lambdas_equal_the_literal_algorithm_on_random_errors(kernel):
    rng = np.random.default_rng(20130501)
    for _ in range(40):
        # beyond the universes too (+-2/3 m, +-10 m/s): the schedule clips
        e_pos = rng.uniform(-1.0, 1.0, 2) * rng.choice([0.05, 0.7, 1.0])
        e_vel = rng.uniform(-15.0, 15.0, 2) * rng.choice([0.01, 0.3, 1.0])
        lam_p, lam_d = NOTE.lambdas(e_pos, e_vel)
        ref_p, ref_d = literal.lambdas(NOTE, e_pos, e_vel)
        assert np.abs(lam_p - ref_p).max() <= EXACT
        assert np.abs(lam_d - ref_d).max() <= EXACT


def _random_set(rng, name, lo, hi):
    kind = rng.integers(4)
    c = float(rng.uniform(lo, hi))
    if kind == 3:
        return Sigmoid(name, float(rng.choice([-1, 1]) * rng.uniform(2.0, 60.0)), c)
    return (Gauss, GaussLeftShoulder, GaussRightShoulder)[kind](
        name, c, float(rng.uniform(0.02, 0.5)))


@pytest.mark.parametrize("seed", range(12))
def test_random_systems_equal_the_literal_algorithm(seed, kernel):
    rng = np.random.default_rng(seed)
    n_inputs = int(rng.integers(1, 4))
    input_sets = tuple(
        (GaussLeftShoulder("L", -1.0, 0.4), GaussRightShoulder("R", 1.0, 0.4),
         *(_random_set(rng, f"S{j}", -1.0, 1.0) for j in range(int(rng.integers(0, 3)))))
        for _ in range(n_inputs))
    lo = float(rng.uniform(-2.0, 0.0))
    hi = lo + float(rng.uniform(0.5, 3.0))
    output_sets = tuple(Gauss(f"O{k}", float(rng.uniform(lo, hi)), float(rng.uniform(0.05, 1.0)))
                        for k in range(int(rng.integers(1, 4))))
    if rng.random() < 0.5:
        output_sets += (Sigmoid("OS", float(rng.uniform(-30.0, 30.0)) or 1.0,
                                float(rng.uniform(lo, hi))),)
    combos = np.array(np.meshgrid(*[range(len(s)) for s in input_sets],
                                  indexing="ij")).reshape(n_inputs, -1).T
    rules = tuple((tuple(int(a) for a in ant), int(rng.integers(len(output_sets))))
                  for ant in combos if rng.random() < 0.8) or ((tuple(combos[0]), 0),)
    system = MamdaniSystem(
        input_sets=input_sets, output_universe=(lo, hi),
        output_points=int(rng.integers(2, 120)), output_sets=output_sets, rules=rules,
        area_rule=str(rng.choice(["trapezoid", "sum"])),
        center_rule=str(rng.choice(["parameter", "centroid"])))
    U = rng.uniform(-1.0, 1.0, (8, n_inputs))
    U[0] = 0.0
    U[1] = 1.0
    U[2] = -1.0
    fast = system.evaluate_many(U)
    for u, lam in zip(U, fast, strict=True):
        assert abs(lam - literal.evaluate(system, list(u))) <= EXACT
        assert abs(system.evaluate(u) - lam) <= EXACT


def test_bank_equals_its_systems(kernel):
    rng = np.random.default_rng(3)
    X = rng.uniform(-1.2, 1.2, (30, 2))
    lam = MamdaniBank((NOTE.position_system, NOTE.velocity_system), ((0, 1), (1,))
                      ).evaluate_many(X)
    # equal to rounding: the velocity sets' breakpoints carry a larger offset in the bank
    # (comparisons exact to ulp(2 * 13) ~ 4e-15) and the matrix product sums differently
    assert np.abs(lam[:, 0] - NOTE.position_system.evaluate_many(X)).max() <= 1e-14
    assert np.abs(lam[:, 1] - NOTE.velocity_system.evaluate_many(X[:, 1:])).max() <= 1e-14


# -- the note's system -------------------------------------------------------------------------


def test_lambda_at_zero_error_is_the_notes_to_three_significant_figures():
    lam_p, lam_d = NOTE.lambdas(np.zeros(2), np.zeros(2))
    # Sec. V: 0.0519 for lambda1, lambda2 and 0.0210 for lambda3, lambda4
    assert ((0.05185 <= lam_p) & (lam_p < 0.05195)).all(), lam_p
    assert ((0.02095 <= lam_d) & (lam_d < 0.02105)).all(), lam_d
    assert f"{lam_p[0]:.3g}" == "0.0519" and f"{lam_d[0]:.3g}" == "0.021"


def test_note_tables_are_transcribed_symmetric():
    table = np.array(TABLE_1)
    assert table.shape == (9, 9)
    assert (table == table.T).all() and (table == table[::-1]).all()
    assert TABLE_2 == TABLE_2[::-1]
    assert table[4, 4] == "ZERO" and table[0, 0] == "PMAX"
    assert "PVVH" in POSITION_OUTPUT_NAMES and "PVVH" not in table
    assert len(INPUT_NAMES) == 9 and len(NOTE.position_system.rules) == 81
    assert len(NOTE.velocity_system.rules) == 9


def test_lambdas_are_symmetric_in_each_input():
    rng = np.random.default_rng(7)
    U = rng.uniform(-1.0, 1.0, (200, 2))
    p = NOTE.position_system.evaluate_many
    lam = p(U)
    for mirrored in (U * [-1, 1], U * [1, -1], -U, U[:, ::-1]):
        assert np.abs(p(mirrored) - lam).max() <= 1e-14
    v = NOTE.velocity_system.evaluate_many
    assert np.abs(v(U[:, :1]) - v(-U[:, :1])).max() <= 1e-14


def test_lambdas_grow_with_the_errors():
    lam0_p, lam0_d = (x[0] for x in NOTE.lambdas([0.0], [0.0]))
    u, curve = adaptation_curve(NOTE, 401)
    # the adaptation curve (Fig. 6) has its minimum at zero error and rises with |u|
    assert curve.min() == curve[200] == lam0_d
    assert (np.diff(curve[200:]) >= 0).all()
    assert np.allclose(curve, curve[::-1], rtol=0, atol=1e-14)
    # the surface (Fig. 5): larger wherever either error reaches the next set's centre
    u_pos, u_vel, surface = adaptation_surface(NOTE, 41)
    far = np.maximum(np.abs(u_pos), np.abs(u_vel)) >= 0.25
    assert surface[far].min() > 2 * lam0_p
    assert surface[0, 0] > 0.99 and curve[0] > 0.98  # PMAX at the corners
    lam_p, lam_d = NOTE.lambdas([10.0, -0.3], [0.0, -50.0])
    assert lam_p.min() > lam0_p and lam_d[1] > 0.98


def test_schedule_saturates_beyond_the_universes():
    # +-2/3 m and +-10 m/s are the edges of the universes (g = 1.5, 0.1)
    at_edge = NOTE.lambdas([2 / 3, -2 / 3], [10.0, -10.0])
    beyond = NOTE.lambdas([5.0, -1e300], [1e3, -1e308])
    assert np.array_equal(at_edge[0], beyond[0]) and np.array_equal(at_edge[1], beyond[1])


def test_schedule_validation():
    p, v = NOTE.position_system, NOTE.velocity_system
    good = dict(position_system=p, velocity_system=v, input_gains=InputGains(1.5, 0.1),
                output_gains=OutputGains(100.0, 270.0))
    for change, culprit in [
        (dict(position_system=v), "position_system must have 2 input"),
        (dict(velocity_system=p), "velocity_system must have 1 input"),
        (dict(velocity_system="fuzzy"), "velocity_system must be a MamdaniSystem"),
        (dict(input_gains=(1.5, 0.1)), "input_gains must be InputGains"),
    ]:
        with pytest.raises(FuzzyError, match=culprit):
            FuzzyGainSchedule(**{**good, **change})
    for build, culprit in [
        (lambda: InputGains(1.5, -0.1), r"input_gains.velocity must be > 0 s/m, got -0.1"),
        (lambda: InputGains(float("nan"), 0.1), "input_gains.position must be finite"),
        (lambda: OutputGains(0.0, 270.0), "output_gains.position must be > 0 N/m, got 0"),
        (lambda: OutputGains(100.0, "270"), "output_gains.velocity must be a number"),
        (lambda: OutputGains((100.0, -1.0), 270.0),
         r"output_gains.position \(axis 2\) must be > 0 N/m, got -1"),
    ]:
        with pytest.raises(FuzzyError, match=culprit):
            build()
    assert FuzzyGainSchedule(**good) == NOTE
    with pytest.raises(FuzzyError, match=r"e_vel\[1\] must be finite, got nan"):
        NOTE.lambdas([0.0, 0.0], [0.0, float("nan")])
    with pytest.raises(FuzzyError, match=r"e_pos\[0\] must be finite, got inf"):
        NOTE.lambdas([np.inf, 0.0], [0.0, 0.0])
    with pytest.raises(FuzzyError,
                       match=r"must both have shape \(m,\) or \(N, m\), got \(2,\) and \(3,\)"):
        NOTE.lambdas([0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(FuzzyError, match="end sets must be 'shoulder' or 'sigmoid'"):
        build_note_schedule(input_end_sets="triangle")


def test_builder_variants_and_the_calibration_facts():
    def zero(**kw):
        lam_p, lam_d = build_note_schedule(**kw).lambdas([0.0], [0.0])
        return round(float(lam_p[0]), 4), round(float(lam_d[0]), 4)

    # the laboratory code's sigma = 1/12 everywhere, plain sums: about 0.054 and 0.024
    assert zero(input_sigma=1 / 12, position_output_sigma=1 / 12, area_rule="sum") == (
        0.0539, 0.0243)
    # end sets do not fire at zero error; the input sigmoids change nothing there
    assert zero(input_end_sets="sigmoid") == zero()
    sig = build_note_schedule(input_end_sets="sigmoid", output_end_sets="sigmoid")
    assert isinstance(sig.position_system.input_sets[0][0], Sigmoid)
    assert sig.position_system.output_sets[-1] == Sigmoid("PMAX", 100.0, 1 - 1 / 16)


def test_note_schedule_is_cached_and_pure():
    assert note_gain_schedule() is NOTE
    assert build_note_schedule() == NOTE


# -- export ---------------------------------------------------------------------------------------


def test_export_round_trip(tmp_path):
    paths = write_fuzzy_export(NOTE, tmp_path / "out")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "curve.csv", "fuzzy.json", "surface.csv"]
    loaded = load_fuzzy_export(paths["json"])
    assert loaded == NOTE
    rng = np.random.default_rng(11)
    e_pos, e_vel = rng.uniform(-1, 1, (2, 50))
    for a, b in zip(loaded.lambdas(e_pos, e_vel), NOTE.lambdas(e_pos, e_vel), strict=True):
        assert np.array_equal(a, b)
    doc = json.loads(paths["json"].read_text())
    assert doc["lambda1"]["inputs"] == ["u1", "u3"] and doc["lambda4"]["inputs"] == ["u4"]
    assert doc["lambda3"]["output_gain"] == 270.0 and doc["lambda2"]["input_gains"] == [1.5, 0.1]
    assert doc["lambda1"]["rules"][0] == {"if": [0, 0], "then": 8}
    assert len(doc["lambda3"]["rules"]) == 9

    surface = np.loadtxt(paths["surface"], delimiter=",", skiprows=1)
    assert paths["surface"].read_text().splitlines()[0] == "u_pos,u_vel,lambda"
    u_pos, u_vel, lam = adaptation_surface(NOTE, 41)
    assert surface.shape == (41 * 41, 3)
    assert np.array_equal(surface, np.column_stack([u_pos.ravel(), u_vel.ravel(), lam.ravel()]))
    curve = np.loadtxt(paths["curve"], delimiter=",", skiprows=1)
    assert paths["curve"].read_text().splitlines()[0] == "u_vel,lambda"
    assert np.array_equal(curve, np.column_stack(adaptation_curve(NOTE, 201)))
    # overwriting works and leaves no temporary files
    write_fuzzy_export(build_note_schedule(area_rule="sum"), tmp_path / "out")
    assert len(list((tmp_path / "out").iterdir())) == 3
    assert load_fuzzy_export(paths["json"]).position_system.area_rule == "sum"


def _mutate(path, value):
    def apply(doc):
        node = doc
        for key in path[:-1]:
            node = node[key]
        if value is KeyError:
            del node[path[-1]]
        else:
            node[path[-1]] = value
        return doc
    return apply


@pytest.mark.parametrize(("change", "culprit"), [
    (_mutate(("format",), "v0"), "format: must be 'flexarm-fuzzy/1'"),
    (_mutate(("lambda3",), KeyError), "lambda3: missing"),
    (_mutate(("lambda5",), {}), r"unknown top-level key\(s\) \['lambda5'\]"),
    (_mutate(("lambda1", "input_sets", 0, 2, "sigma"), -1.0),
     r"lambda1\.input_sets\[0\]\[2\]: Gauss 'NL': sigma must be > 0"),
    (_mutate(("lambda1", "input_sets", 1, 0, "type"), "trapezoid"),
     r"lambda1\.input_sets\[1\]\[0\]\.type: must be one of"),
    (_mutate(("lambda2", "output_sets", 3, "center"), None),
     r"lambda2\.output_sets\[3\]\.center: must be a number"),
    (_mutate(("lambda1", "rules", 5, "then"), 12),
     r"lambda1: rules\[5\]: consequent index 12 is out of range 0..8"),
    (_mutate(("lambda1", "rules", 5, "if"), [0]), r"lambda1\.rules\[5\]\.if: expected 2 entries"),
    (_mutate(("lambda3", "rules", 0, "if", 0), "NVH"),
     r"lambda3\.rules\[0\]\.if\[0\]: must be an integer"),
    (_mutate(("lambda1", "rules", 0), [0, 0]), r"lambda1\.rules\[0\]: must be an object"),
    (_mutate(("lambda4", "output_points"), 1.5), r"lambda4\.output_points: must be an integer"),
    (_mutate(("lambda3", "output_universe"), [0.0]),
     r"lambda3\.output_universe: expected 2 entries"),
    (_mutate(("lambda3", "area_rule"), "simpson"), r"lambda3\.area_rule: must be one of"),
    (_mutate(("lambda1", "input_gains"), [1.5, "x"]), r"lambda1\.input_gains\[1\]: must be a n"),
    (_mutate(("lambda1", "output_gain"), -100.0), r"lambda1\.output_gain: must be > 0, got -100"),
    (_mutate(("lambda3", "input_gains", 0), 0), r"lambda3\.input_gains\[0\]: must be > 0, got 0"),
    (_mutate(("lambda2", "output_gain"), 99.0), "lambda2: must describe the same system"),
    (_mutate(("lambda1", "inputs"), ["u3", "u1"]), r"lambda1\.inputs: must be \['u1', 'u3'\]"),
    (_mutate(("lambda1", "colour"), "red"), r"lambda1: unknown key\(s\) \['colour'\]"),
    (_mutate(("lambda1", "rules"), KeyError), r"lambda1\.rules: missing"),
])
def test_bad_exports_name_the_field(tmp_path, change, culprit):
    doc = change(copy.deepcopy(schedule_to_dict(NOTE)))
    path = tmp_path / "fuzzy.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(FuzzyError, match=culprit):
        load_fuzzy_export(path)


def test_unreadable_exports_and_bad_targets(tmp_path):
    with pytest.raises(FuzzyError, match="cannot read fuzzy export"):
        load_fuzzy_export(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(FuzzyError, match="cannot read fuzzy export"):
        load_fuzzy_export(tmp_path / "bad.json")
    with pytest.raises(FuzzyError, match="expected a JSON object"):
        schedule_from_dict([1, 2])
    (tmp_path / "file").write_text("")
    with pytest.raises(ExportError, match="cannot create export directory"):
        write_fuzzy_export(NOTE, tmp_path / "file")
    with pytest.raises(FuzzyError, match="grid size must be an integer >= 2, got 1"):
        adaptation_surface(NOTE, 1)


def test_hostile_exports_are_fuzzy_errors(tmp_path):
    """Deep nesting made json's decoder raise RecursionError; a huge file is not read."""
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 200_000)
    with pytest.raises(FuzzyError, match="deep.json': it nests too deeply"):
        load_fuzzy_export(deep)
    huge = tmp_path / "huge.json"
    huge.write_text(" " * (1 << 20) + "{}")
    with pytest.raises(FuzzyError, match=r"huge.json': 1048578 bytes; the limit is 1048576"):
        load_fuzzy_export(huge)


# -- no input breaks it ----------------------------------------------------------------------------

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=300, deadline=None, database=None)
@given(st.integers(1, 3).flatmap(lambda m: st.tuples(st.lists(ANY_FLOAT, min_size=m, max_size=m),
                                                     st.lists(ANY_FLOAT, min_size=m, max_size=m))))
def test_any_error_gives_a_lambda_in_0_1_or_a_fuzzy_error(errors):
    e_pos, e_vel = errors
    try:
        lam_p, lam_d = NOTE.lambdas(e_pos, e_vel)
    except FuzzyError:
        assert not np.isfinite(e_pos + e_vel).all()
        return
    for lam in (lam_p, lam_d):
        assert lam.shape == (len(e_pos),)
        assert ((lam >= 0.0) & (lam <= 1.0)).all()


@settings(max_examples=300, deadline=None, database=None)
@given(st.lists(ANY_FLOAT, min_size=2, max_size=2))
def test_engine_on_any_input_gives_a_value_in_the_universe_or_a_fuzzy_error(u):
    for system in (NOTE.position_system, _tiny_system(input_sets=(
            (Gauss("Z", 0.0, 0.2), Sigmoid("P", 30.0, 1.0)),))):
        try:
            lam = system.evaluate(u[: system.n_inputs])
        except FuzzyError:
            continue
        lo, hi = system.output_universe
        assert lo <= lam <= hi
