"""Cost of one control step of the note's fuzzy adaptation: all four lambdas (Sec. IV).

Side by side, on the same errors and the same sets and rules (Tables 1 and 2):

* ours -- ``FuzzyGainSchedule.lambdas``, with the compiled kernel (numba) and with the
  numpy fallback;
* the literal rule-by-rule, point-by-point algorithm of ``tests/fuzzy_literal.py``;
* scikit-fuzzy's ``ControlSystemSimulation`` on the same 81-rule and 9-rule bases (it
  aggregates the implied sets by MAX before its centroid, so its lambdas differ from
  Eq. (25): the deviation is reported beside the time);
* pyfuzzylite (the same structure, MAX aggregation and a centroid), if it imports;

and the interval type-2 adaptation (flexarm/fuzzy/type2.py) beside the type-1 step:
ours with Karnik–Mendel and Nie–Tan reduction (compiled), and the same IT2 system run
through pyit2fls's membership functions, t-norm and KM algorithm, if it imports.

Run::

    PYTHONPATH=. python benchmarks/fuzzy_bench.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import timeit
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flexarm.fuzzy import note_gain_schedule, tables
from flexarm.fuzzy.note import INPUT_NAMES, POSITION_OUTPUT_NAMES, TABLE_1, TABLE_2
from flexarm.fuzzy.note import VELOCITY_OUTPUT_NAMES as VEL_NAMES

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fuzzy_literal  # noqa: E402

Lambdas = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def control_steps(n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Errors typical of the note's run on its two task axes: (e_pos [m], e_vel [m/s])."""
    rng = np.random.default_rng(seed)
    return [(rng.normal(0.0, 0.05, 2), rng.normal(0.0, 0.5, 2)) for _ in range(n)]


def time_per_step(lambdas: Lambdas, steps: list, repeat: int, number: int) -> float:
    """Best-of-``repeat`` microseconds per control step (one call: all four lambdas)."""
    return time_side_by_side({"x": lambdas}, steps, repeat, number)["x"]


def time_side_by_side(engines: dict[str, Lambdas], steps: list, repeat: int,
                      number: int) -> dict[str, float]:
    """:func:`time_per_step` of several engines, their timing runs alternating.

    Alternating spreads the load of other jobs over all of them; the best run of each
    is the least disturbed.
    """
    best = dict.fromkeys(engines, float("inf"))
    for _ in range(repeat):
        for name, lambdas in engines.items():
            def run(lambdas: Lambdas = lambdas) -> None:
                for e_pos, e_vel in steps:
                    lambdas(e_pos, e_vel)

            best[name] = min(best[name], timeit.timeit(run, number=number))
    return {name: t / (number * len(steps)) * 1e6 for name, t in best.items()}


def numpy_fallback(schedule: Any) -> Lambdas:
    """``schedule.lambdas`` forced onto the numpy path (as without numba)."""

    def lambdas(e_pos: np.ndarray, e_vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        saved = tables.kernel_module
        tables.kernel_module = lambda: None  # type: ignore[assignment]
        try:
            return schedule.lambdas(e_pos, e_vel)
        finally:
            tables.kernel_module = saved  # type: ignore[assignment]

    return lambdas


def skfuzzy_lambdas(schedule: Any) -> Lambdas | None:
    """The schedule rebuilt as two scikit-fuzzy control systems, or None if not installed.

    Inputs are sampled on 2001 points of [-1, 1] (scikit-fuzzy interpolates memberships
    linearly between them), outputs on the note's 100 points of [0, 1]; rules are MIN
    (AND), implication MIN, aggregation MAX, defuzzification centroid.
    """
    try:
        from skfuzzy import control as ctrl
    except ImportError:
        return None
    pos, vel = schedule.position_system, schedule.velocity_system
    u = np.linspace(-1.0, 1.0, 2001)
    y = pos.output_grid

    def antecedent(name: str) -> Any:
        a = ctrl.Antecedent(u, name)
        for s in pos.input_sets[0]:
            a[s.name] = s(u)
        return a

    def consequent(name: str, sets: tuple) -> Any:
        c = ctrl.Consequent(y, name, defuzzify_method="centroid")
        for s in sets:
            c[s.name] = s(y)
        return c

    u_pos, u_vel, u_d = antecedent("u_pos"), antecedent("u_vel"), antecedent("u_d")
    lam_p = consequent("lam_p", pos.output_sets)
    lam_d = consequent("lam_d", vel.output_sets)
    rules_p = [ctrl.Rule(u_pos[INPUT_NAMES[i]] & u_vel[INPUT_NAMES[j]], lam_p[name])
               for i, row in enumerate(TABLE_1) for j, name in enumerate(row)]
    rules_d = [ctrl.Rule(u_d[INPUT_NAMES[i]], lam_d[name]) for i, name in enumerate(TABLE_2)]
    sim_p = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules_p), cache=False)
    sim_d = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules_d), cache=False)
    g_pos, g_vel = schedule.input_gains.position, schedule.input_gains.velocity
    g_d = schedule.input_gains.velocity

    def lambdas(e_pos: np.ndarray, e_vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out_p, out_d = [], []
        for ep, ev in zip(e_pos, e_vel, strict=True):
            sim_p.input["u_pos"] = float(np.clip(g_pos * ep, -1, 1))
            sim_p.input["u_vel"] = float(np.clip(g_vel * ev, -1, 1))
            sim_p.compute()
            out_p.append(sim_p.output["lam_p"])
            sim_d.input["u_d"] = float(np.clip(g_d * ev, -1, 1))
            sim_d.compute()
            out_d.append(sim_d.output["lam_d"])
        return np.array(out_p), np.array(out_d)

    return lambdas


def pyfuzzylite_lambdas(schedule: Any) -> Lambdas | None:
    """The schedule in pyfuzzylite (MIN/MIN, MAX aggregation, centroid on 100 points).

    Gaussian shoulders are ``GaussianProduct`` terms with a flat side; None if pyfuzzylite
    does not import.
    """
    try:
        import fuzzylite as fl
    except ImportError:
        return None
    pos, vel = schedule.position_system, schedule.velocity_system

    def term(s: Any) -> Any:
        if s.type == "gauss":
            return fl.Gaussian(s.name, s.center, s.sigma)
        if s.type == "gauss-left-shoulder":
            return fl.GaussianProduct(s.name, s.center - 10.0, s.sigma, s.center, s.sigma)
        return fl.GaussianProduct(s.name, s.center, s.sigma, s.center + 10.0, s.sigma)

    def inputs(*names: str) -> list:
        return [fl.InputVariable(n, minimum=-1.0, maximum=1.0,
                                 terms=[term(s) for s in pos.input_sets[0]]) for n in names]

    def output(sets: tuple) -> Any:
        return fl.OutputVariable("lam", minimum=0.0, maximum=1.0, aggregation=fl.Maximum(),
                                 defuzzifier=fl.Centroid(100), terms=[term(s) for s in sets])

    def block(rules: list[str]) -> Any:
        return fl.RuleBlock(conjunction=fl.Minimum(), implication=fl.Minimum(),
                            activation=fl.General(), rules=[fl.Rule.create(r) for r in rules])

    engine_p = fl.Engine(
        input_variables=inputs("u_pos", "u_vel"), output_variables=[output(pos.output_sets)],
        rule_blocks=[block([f"if u_pos is {INPUT_NAMES[i]} and u_vel is {INPUT_NAMES[j]} "
                            f"then lam is {name}"
                            for i, row in enumerate(TABLE_1) for j, name in enumerate(row)])])
    engine_d = fl.Engine(
        input_variables=inputs("u_d"), output_variables=[output(vel.output_sets)],
        rule_blocks=[block([f"if u_d is {INPUT_NAMES[i]} then lam is {name}"
                            for i, name in enumerate(TABLE_2)])])
    assert {t.name for t in engine_p.output_variables[0].terms} == set(POSITION_OUTPUT_NAMES)
    assert {t.name for t in engine_d.output_variables[0].terms} == set(VEL_NAMES)
    g_pos, g_vel = schedule.input_gains.position, schedule.input_gains.velocity
    g_d = schedule.input_gains.velocity
    p_in = engine_p.input_variables
    d_in = engine_d.input_variables[0]
    p_out, d_out = engine_p.output_variables[0], engine_d.output_variables[0]

    def lambdas(e_pos: np.ndarray, e_vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out_p, out_d = [], []
        for ep, ev in zip(e_pos, e_vel, strict=True):
            p_in[0].value = float(np.clip(g_pos * ep, -1, 1))
            p_in[1].value = float(np.clip(g_vel * ev, -1, 1))
            engine_p.process()
            out_p.append(np.asarray(p_out.value).item())
            d_in.value = float(np.clip(g_d * ev, -1, 1))
            engine_d.process()
            out_d.append(np.asarray(d_out.value).item())
        return np.array(out_p), np.array(out_d)

    return lambdas


def deviation(lambdas: Lambdas, reference: Lambdas, steps: list) -> float:
    """Largest |lambda - lambda_reference| over the steps and the four lambdas."""
    worst = 0.0
    for e_pos, e_vel in steps:
        got, ref = lambdas(e_pos, e_vel), reference(e_pos, e_vel)
        worst = max(worst, float(np.max(np.abs(np.concatenate(got) - np.concatenate(ref)))))
    return worst


def bench_fuzzy(quick: bool = False) -> dict[str, Any]:
    """Microseconds per control step (lambda1..lambda4) of every engine, and deviations.

    Each time is the best of several timing runs over errors typical of a run.
    """
    schedule = note_gain_schedule()
    steps = control_steps(64)
    few = steps[:4] if quick else steps[:8]
    repeat = 3 if quick else 7
    ours = schedule.lambdas
    result: dict[str, Any] = {"fuzzy_kernel": tables.active_kernel()}
    both = time_side_by_side({"ours": ours, "numpy": numpy_fallback(schedule)}, steps,
                             repeat * 3, 5 if quick else 20)
    result["fuzzy_eval_us"], result["fuzzy_numpy_us"] = both["ours"], both["numpy"]
    result["fuzzy_numpy_deviation"] = deviation(numpy_fallback(schedule), ours, steps)

    def literal(e_pos: np.ndarray, e_vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lam_p, lam_d = fuzzy_literal.lambdas(schedule, e_pos, e_vel)
        return np.array(lam_p), np.array(lam_d)

    result["fuzzy_literal_us"] = time_per_step(literal, few, max(1, repeat // 2), 1)
    result["fuzzy_literal_deviation"] = deviation(literal, ours, few)
    for name, build in (("skfuzzy", skfuzzy_lambdas), ("pyfuzzylite", pyfuzzylite_lambdas)):
        result[f"fuzzy_{name}_us"] = None
        try:
            other = build(schedule)
            if other is None:
                continue
            result[f"fuzzy_{name}_deviation"] = deviation(other, ours, steps[:16])
            result[f"fuzzy_{name}_us"] = time_per_step(other, few, max(1, repeat // 2), 1)
        except Exception as exc:  # a broken install is a result, not a crash
            result[f"fuzzy_{name}_error"] = f"{type(exc).__name__}: {exc}"
    for name in ("literal", "numpy", "skfuzzy", "pyfuzzylite"):
        other_us = result.get(f"fuzzy_{name}_us")
        result[f"fuzzy_speedup_vs_{name}"] = (
            None if other_us is None else other_us / result["fuzzy_eval_us"])
    return result


#: The footprint of the type-2 benchmark (the one the comparison uses, docs/beyond.md).
TYPE2_FOOTPRINT = 0.3


def pyit2fls_lambdas(schedule: Any, footprint: float) -> Lambdas | None:
    """The interval type-2 schedule in pyit2fls: its IT2 Gaussian (shoulder) membership
    functions with uncertain width, its min t-norm and its KM_algorithm over the rules'
    (b, b, lower area, upper area); the areas on the note's grid by numpy (pyit2fls has
    no area-weighted reduction). None if pyit2fls does not import."""
    try:
        import pyit2fls as it2
    except ImportError:
        return None
    kinds = {"gauss": "gauss_uncert_std", "gauss-left-shoulder": "rgauss_uncert_std",
             "gauss-right-shoulder": "lgauss_uncert_std"}

    def bounds(s: Any, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        params = [s.center, s.sigma * (1 - footprint), s.sigma * (1 + footprint), 1.0]
        kind = kinds[s.type]
        return getattr(it2, f"{kind}_lmf")(x, params), getattr(it2, f"{kind}_umf")(x, params)

    def evaluate(system: Any, u: list[float]) -> float:
        grid = np.linspace(0.0, 1.0, system.output_points)
        w = np.full(grid.size, 1.0 / (grid.size - 1))
        w[[0, -1]] *= 0.5
        sampled = [bounds(s, grid) for s in system.output_sets]
        inputs = [[bounds(s, np.array([x])) for s in sets]
                  for x, sets in zip(u, system.input_sets, strict=True)]
        rows = []
        for antecedent, k in system.rules:
            lo = it2.min_t_norm(*[inputs[i][j][0] for i, j in enumerate(antecedent)]) \
                if len(antecedent) > 1 else inputs[0][antecedent[0]][0]
            hi = it2.min_t_norm(*[inputs[i][j][1] for i, j in enumerate(antecedent)]) \
                if len(antecedent) > 1 else inputs[0][antecedent[0]][1]
            b = system.output_sets[k].center
            rows.append([b, b, w @ np.minimum(lo[0], sampled[k][0]),
                         w @ np.minimum(hi[0], sampled[k][1])])
        return float(np.mean(it2.KM_algorithm(np.array(rows))))

    g = schedule.input_gains

    def lambdas(e_pos: np.ndarray, e_vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lam_p, lam_d = [], []
        for ep, ev in zip(e_pos, e_vel, strict=True):
            up, uv = float(np.clip(g.position * ep, -1, 1)), float(np.clip(g.velocity * ev, -1, 1))
            lam_p.append(evaluate(schedule.position_system, [up, uv]))
            lam_d.append(evaluate(schedule.velocity_system, [uv]))
        return np.array(lam_p), np.array(lam_d)

    return lambdas


def bench_type2(quick: bool = False) -> dict[str, Any]:
    """Microseconds per control step of the type-2 adaptation beside type-1, in one run."""
    from flexarm.fuzzy import IntervalType2Schedule

    schedule = note_gain_schedule()
    steps = control_steps(64, seed=1)
    repeat = 3 if quick else 7
    km = IntervalType2Schedule(schedule, TYPE2_FOOTPRINT, "km")
    nt = IntervalType2Schedule(schedule, TYPE2_FOOTPRINT, "nie-tan")
    times = time_side_by_side({"type1": schedule.lambdas, "km": km.lambdas,
                               "nt": nt.lambdas}, steps, repeat * 3, 5 if quick else 20)
    result: dict[str, Any] = {
        "type2_footprint": TYPE2_FOOTPRINT,
        "type1_step_us": times["type1"],
        "type2_km_step_us": times["km"],
        "type2_nie_tan_step_us": times["nt"],
        "type2_km_over_type1": times["km"] / times["type1"],
        "type2_nie_tan_over_type1": times["nt"] / times["type1"],
        "type2_pyit2fls_step_us": None,
    }
    other = pyit2fls_lambdas(schedule, TYPE2_FOOTPRINT)
    if other is not None:
        few = steps[:2] if quick else steps[:6]
        result["type2_pyit2fls_step_us"] = time_per_step(other, few, max(1, repeat // 3), 1)
        result["type2_pyit2fls_deviation"] = deviation(other, km.lambdas, few)
        result["type2_speedup_vs_pyit2fls"] = result["type2_pyit2fls_step_us"] / times["km"]
    return result


def report_type2(result: dict[str, Any]) -> list[str]:
    """Lines of text for the type-2 table."""
    one = result["type1_step_us"]
    lines = [f"interval type-2 step, all four lambdas (footprint {result['type2_footprint']:g})",
             f"  {'engine':<28} {'us/step':>10} {'x type-1':>9} {'max |dlambda|':>14}",
             f"  {'type-1 (ours)':<28} {one:10.2f} {1.0:9.2f}"]
    for key, label in (("type2_km_step_us", "type-2 KM (ours)"),
                       ("type2_nie_tan_step_us", "type-2 Nie-Tan (ours)")):
        lines.append(f"  {label:<28} {result[key]:10.2f} {result[key] / one:9.2f}")
    us = result.get("type2_pyit2fls_step_us")
    if us is None:
        lines.append(f"  {'pyit2fls (KM)':<28} {'-':>10}  (not installed)")
    else:
        lines.append(f"  {'pyit2fls (KM)':<28} {us:10.0f} {us / one:9.0f} "
                     f"{result['type2_pyit2fls_deviation']:14.1e}")
    return lines


def report(result: dict[str, Any]) -> list[str]:
    """Lines of text for the printed table."""
    ours = result["fuzzy_eval_us"]
    lines = [f"fuzzy step, all four lambdas (ours: {result['fuzzy_kernel']} kernel)",
             f"  {'engine':<28} {'us/step':>10} {'x ours':>9} {'max |dlambda|':>14}",
             f"  {'ours':<28} {ours:10.2f} {1.0:9.0f} {0.0:14.1e}"]
    for name, label in (("numpy", "ours, numpy fallback"), ("literal", "literal (tests)"),
                        ("skfuzzy", "scikit-fuzzy ControlSystem"),
                        ("pyfuzzylite", "pyfuzzylite")):
        us = result.get(f"fuzzy_{name}_us")
        if us is None:
            why = result.get(f"fuzzy_{name}_error", "not installed")
            lines.append(f"  {label:<28} {'-':>10}  ({why})")
            continue
        dev = result.get(f"fuzzy_{name}_deviation", float("nan"))
        lines.append(f"  {label:<28} {us:10.1f} {us / ours:9.0f} {dev:14.1e}")
    return lines


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    quick = parser.parse_args().quick
    print("\n".join(report(bench_fuzzy(quick))))
    print("\n".join(report_type2(bench_type2(quick))))
