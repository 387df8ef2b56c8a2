"""Regenerate pinned_reproduce.json: ``python tests/reproduction/pin_results.py``.

Runs the nine runs of ``flexarm reproduce`` (3 controllers x 3 plants, built as
flexarm/reproduction/reproduce.py builds them) at the default tolerances (rtol 1e-4,
atol 1e-6: the numbers we pin) and at tight ones (rtol 1e-7, atol 1e-9). The difference is
the integration error of each pinned number. One difference is one sample of it: a
perturbation as small as rtol x (1 + 1e-7) changes the step sequence and moves the fuzzy
overshoot on the nonlinear plant by 7e-5 m, three times its default-vs-tight difference of
2.4e-5 m. So the default runs are repeated at rtol x (1 + δ) for the δ of ``ENSEMBLE``
(each another run "at the default tolerances", as another machine's rounding would give)
and the error of a family is the largest |run - tight| over them, the plants and the
family's entries, per controller (each controller has its own method: RK45 for fuzzy and
Spong, LSODA for PD). A family's tolerance is ``MULTIPLE`` times that error, never below the
family's floor. Everything, with the reasons, goes into the JSON that
tests/reproduction/test_pinned_results.py reads. It takes about 90 s.

Run it only when a change of the numbers is intended (a new default, a corrected model) and
say so in the commit; the test then holds the new numbers.
"""

from __future__ import annotations

import json
import math
import platform
import sys
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from flexarm.fuzzy import note_gain_schedule
from flexarm.reproduction.claims import oscillation
from flexarm.reproduction.reproduce import CONTROLLERS, PLANTS
from flexarm.scenario import load_scenario
from flexarm.settings import SimulationSettings

DEFAULT_RTOL, DEFAULT_ATOL = SimulationSettings().rtol, SimulationSettings().atol

PINNED = Path(__file__).with_name("pinned_reproduce.json")
COMMAND = "python tests/reproduction/pin_results.py"
TIGHT = {"rtol": 1e-7, "atol": 1e-9}
MULTIPLE = 3.0
#: relative perturbations of the default rtol: 0 is the pinned run itself
ENSEMBLE = (0.0, 1e-7, -1e-7, 1e-5, -1e-5, 1e-3, -1e-3)

#: family -> (unit, floor, why the floor). The floor covers differences the integrator does
#: not control: another machine's floating-point rounding (BLAS, libm, the numba kernel
#: against the numpy one) moves a run by far less than the integrator's own error, but a
#: number that the tight run leaves unchanged (a value at t = 0, an overshoot of 0) still
#: needs a non-zero tolerance.
FAMILIES: dict[str, tuple[str, float, str]] = {
    "overshoot_per_corner_m": ("m", 1e-6, "atol 1e-6: below it the integrator controls nothing"),
    "rms_path_error_m": ("m", 1e-6, "atol 1e-6: below it the integrator controls nothing"),
    "max_path_error_m": ("m", 1e-6, "atol 1e-6: below it the integrator controls nothing"),
    "max_abs_torque_Nm": ("N·m", 1e-6, "atol 1e-6 on the states, times gains of order 1"),
    "gain_extremes": (
        "N/m (Kp), N·s/m (Kd)",
        1e-6,
        "Kd_min is K_d at t = 0 (λ(0) h3, no integration): rounding only, well below 1e-6",
    ),
    "settling_time_per_side_s": (
        "s",
        0.01,
        "read off the 100 Hz samples: one sample period; None (never settles) must stay None",
    ),
    "oscillation": (
        "(N/m)/s (gains), N·m/s (torques)",
        1e-6,
        "atol 1e-6 on the states: Σ|Δv|/T over the samples",
    ),
}
LAMBDA_ZERO_TOLERANCE = 1e-12  # λ(0): the fuzzy systems at zero error, no integration


def key(controller: str, plant: str) -> str:
    """The JSON key of one run."""
    return f"{controller}/{plant}"


def nine_runs(**simulation: float) -> dict[str, Any]:
    """The nine runs of ``flexarm reproduce`` as it builds them; ``simulation`` overrides keys
    of the scenarios' ``[simulation]`` section (rtol, atol). Returns key -> (result, metrics).
    """
    runs = {}
    for plant in PLANTS:
        for controller in CONTROLLERS:
            scenario = load_scenario(plant).with_controller(controller)
            if simulation:
                scenario = scenario.with_values("simulation", **simulation)
            runs[key(controller, plant)] = scenario.run()
    return runs


def headline(result: Any, metrics: Any) -> dict[str, Any]:
    """The numbers of one run that README.md, docs/reproduction.md and report.md quote, by family.

    Overshoot per corner, RMS and maximum path error, peak |τ|, settling time per side, the
    gain extremes (runs that log K_p, K_d: the fuzzy controller) and the gains' and torques'
    oscillation Σ|Δv|/T (the soft-vs-nominal claim) for the same runs.
    """
    out: dict[str, Any] = {
        "overshoot_per_corner_m": list(metrics.overshoot_per_corner_m),
        "rms_path_error_m": metrics.rms_path_error_m,
        "max_path_error_m": metrics.max_path_error_m,
        "max_abs_torque_Nm": metrics.max_abs_torque_Nm,
        "settling_time_per_side_s": list(metrics.settling_time_per_side_s),
    }
    if metrics.gain_extremes:
        out["gain_extremes"] = dict(metrics.gain_extremes)
        gains = np.column_stack([result.logs[k] for k in result.logs if k[:2] in ("Kp", "Kd")])
        out["oscillation"] = {
            "gains": oscillation(gains, result.t),
            "torques": oscillation(result.tau, result.t),
        }
    return out


def lambda_zero() -> list[float]:
    """λ1 (= λ2) and λ3 (= λ4) at zero error: the note's 0.0519 and 0.0210."""
    position, velocity = note_gain_schedule().lambdas(np.zeros(1), np.zeros(1))
    return [float(position[0]), float(velocity[0])]


def flatten(value: Any, path: str = "") -> dict[str, Any]:
    """Nested lists and dicts as path -> scalar (``overshoot_per_corner_m[1]``, ``Kp_min``)."""
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(flatten(v, f"{path}.{k}" if path else str(k)))
        return out
    if isinstance(value, list):
        out = {}
        for i, v in enumerate(value):
            out.update(flatten(v, f"{path}[{i}]"))
        return out
    return {path: value}


def difference(a: float | None, b: float | None) -> float:
    """|a - b|; two Nones agree (0), one None is an infinite difference."""
    if a is None or b is None:
        return 0.0 if a is b else math.inf
    return abs(a - b)


def family_changes(
    members: Mapping[float, Mapping[str, Any]], tight: Mapping[str, Any]
) -> dict[str, Any]:
    """family -> controller -> the largest |run - tight| over the ensemble and the plants.

    ``members`` maps δ to the nine runs' headline numbers at rtol x (1 + δ). Gives the
    largest change (``change``), where it is (``where``) and the pinned run's own largest
    change (``default_change``, δ = 0).
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for family in FAMILIES:
        for controller in CONTROLLERS:
            found = {}
            for delta, runs in members.items():
                worst, where = 0.0, None
                for plant in PLANTS:
                    run = key(controller, plant)
                    if family not in runs[run]:
                        continue
                    a, b = flatten(runs[run][family]), flatten(tight[run][family])
                    for entry in a:
                        change = difference(a[entry], b[entry])
                        if where is None or change > worst:
                            worst, where = change, f"{run} {family}{_suffix(entry)}"
                if math.isinf(worst):
                    raise SystemExit(f"{where}: None at one tolerance, a number at the other")
                if where is not None:
                    found[delta] = (worst, f"{where}, rtol x (1 + {delta:g})")
            if found:
                worst, where = max(found.values())
                out.setdefault(family, {})[controller] = {
                    "change": worst,
                    "where": where,
                    "default_change": found[0.0][0],
                }
    return out


def _suffix(entry: str) -> str:
    return "" if not entry else entry if entry.startswith("[") else f".{entry}"


def tolerances(changes: Mapping[str, Any]) -> dict[str, Any]:
    """The tolerances section: per family and controller, MULTIPLE x the change, floored."""
    families = {}
    for family, per_controller in changes.items():
        unit, floor, why = FAMILIES[family]
        families[family] = {
            "unit": unit,
            "floor": floor,
            "floor_reason": why,
            "measured_change": {c: v["change"] for c, v in per_controller.items()},
            "default_change": {c: v["default_change"] for c, v in per_controller.items()},
            "largest_change_at": {c: v["where"] for c, v in per_controller.items()},
            "tolerance": {
                c: _round_up(max(MULTIPLE * v["change"], floor)) for c, v in per_controller.items()
            },
        }
    return {
        "reason": (
            f"The integrator's error of each pinned number, measured as |run - tight| between "
            f"runs at the default tolerances (rtol {DEFAULT_RTOL:g}, atol {DEFAULT_ATOL:g}; "
            f"also at rtol x (1 + δ), δ in {list(ENSEMBLE)}: tiny changes of the step "
            f"sequence, like another machine's rounding, move a number by up to 4x the pinned "
            f"run's own error) and a run at rtol {TIGHT['rtol']:g}, atol {TIGHT['atol']:g} "
            f"(each controller's own method: RK45 for fuzzy and Spong, LSODA for PD); "
            f"measured_change is the largest over those runs, a controller's three plants and "
            f"the entries of the family; default_change is the pinned run's alone. Any run at "
            f"the default settings is within measured_change of the tight run, so two such runs "
            f"are within 2x of each other; the tolerance is {MULTIPLE:g}x. The floor keeps "
            f"numbers no run changes (a value at t = 0, an overshoot of 0) from needing "
            f"bit-for-bit equality. A changed definition (e.g. the mean path error for the "
            f"RMS) moves a number by far more and fails."
        ),
        "multiple": MULTIPLE,
        "compare": "|now - pinned| <= tolerance[family][controller], in the family's unit",
        "lambda_zero": LAMBDA_ZERO_TOLERANCE,
        "families": families,
    }


def _round_up(value: float) -> float:
    """Two significant figures, rounded up (a tolerance never shrinks by rounding)."""
    exponent = math.floor(math.log10(value)) - 1
    return float(f"{math.ceil(value / 10**exponent - 1e-9)}e{exponent}")


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def main() -> None:
    """Run the nine runs at both tolerances and write PINNED."""
    members = {}
    for delta in ENSEMBLE:  # δ = 0: exactly the test's runs
        runs = nine_runs(rtol=DEFAULT_RTOL * (1 + delta)) if delta else nine_runs()
        members[delta] = {k: headline(*v) for k, v in runs.items()}
    tight = {k: headline(*v) for k, v in nine_runs(**TIGHT).items()}
    changes = family_changes(members, tight)
    default = members[0.0]
    document = {
        "about": (
            "Headline numbers of the nine `flexarm reproduce` runs at the default tolerances, "
            "held by tests/reproduction/test_pinned_results.py. Regenerate with: " + COMMAND
        ),
        "generated_with": {
            "python": platform.python_version(),
            **{name: _version(name) for name in ("numpy", "scipy", "pin", "numba")},
            "machine": platform.machine(),
        },
        "settings": {
            "default": {"rtol": DEFAULT_RTOL, "atol": DEFAULT_ATOL},
            "tight": dict(TIGHT),
            "rtol_perturbations": list(ENSEMBLE),
        },
        "runs": default,
        "lambda_zero": lambda_zero(),
        "tolerances": tolerances(changes),
    }
    PINNED.write_text(json.dumps(document, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    print(f"wrote {PINNED}")
    for family, entry in document["tolerances"]["families"].items():
        for controller, tol in entry["tolerance"].items():
            change = entry["measured_change"][controller]
            own = entry["default_change"][controller]
            print(f"  {family:24s} {controller:6s} default {own:.3g}, ensemble {change:.3g} "
                  f"-> tolerance {tol:.3g}")


if __name__ == "__main__":
    sys.exit(main())
