"""The nine `flexarm reproduce` runs hold their pinned headline numbers.

pinned_reproduce.json holds, for each of the 3 controllers x 3 plants at the default
tolerances: the overshoot per corner, the RMS and maximum path error, the peak |τ|, the
settling time per side and, for the fuzzy controller, the K_p / K_d extremes and the gains'
and torques' oscillation; and λ at zero error. Its "tolerances" section gives, per metric
family and controller, the integrator's measured error of those numbers (default against
rtol 1e-7, atol 1e-9), the multiple of it we allow and the floor, with the reasons. The test
reads both from there; it hard-codes no number.

Regenerate the file, only for an intended change of the numbers (say so in the commit), with

    python tests/reproduction/pin_results.py
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from pin_results import (
    COMMAND,
    FAMILIES,
    PINNED,
    difference,
    flatten,
    headline,
    key,
    lambda_zero,
    nine_runs,
)

from flexarm.reproduction.reproduce import CONTROLLERS, PLANTS
from flexarm.settings import SimulationSettings

DEFAULT_RTOL, DEFAULT_ATOL = SimulationSettings().rtol, SimulationSettings().atol

PIN = json.loads(PINNED.read_text(encoding="utf-8"))
TOLERANCES = PIN["tolerances"]
RUNS = [key(c, p) for p in PLANTS for c in CONTROLLERS]
README = Path(__file__).resolve().parents[2] / "README.md"


@pytest.fixture(scope="module")
def now():
    """The nine runs at the default tolerances, once (about 10 s)."""
    return {k: headline(*v) for k, v in nine_runs().items()}


def mismatches(run, numbers):
    """Every number of one run outside its family's tolerance, as readable lines."""
    controller = run.split("/")[0]
    pinned = PIN["runs"][run]
    out = []
    assert sorted(numbers) == sorted(pinned), f"{run}: families differ from the pinned ones"
    for family, values in pinned.items():
        tolerance = TOLERANCES["families"][family]["tolerance"][controller]
        now_, then = flatten(numbers[family]), flatten(values)
        assert sorted(now_) == sorted(then), f"{run} {family}: entries differ (corners, gains)"
        for entry, value in then.items():
            if not difference(now_[entry], value) <= tolerance:
                out.append(f"{run} {family}{entry}: {now_[entry]} against pinned {value} "
                           f"(tolerance {tolerance:g})")
    return out


def test_the_pin_covers_the_nine_runs_at_the_default_tolerances():
    assert sorted(PIN["runs"]) == sorted(RUNS)
    # a new default changes every number: re-pin (and re-measure the tolerances) with it
    assert PIN["settings"]["default"] == {"rtol": DEFAULT_RTOL, "atol": DEFAULT_ATOL}
    assert set(TOLERANCES["families"]) == set(FAMILIES)
    for family, entry in TOLERANCES["families"].items():
        for controller, tolerance in entry["tolerance"].items():
            change = entry["measured_change"][controller]
            # the stated rule: MULTIPLE x the measured change, never below the floor
            assert tolerance >= max(TOLERANCES["multiple"] * change, entry["floor"]), family
            assert tolerance <= 1.1 * max(TOLERANCES["multiple"] * change, entry["floor"])
    assert COMMAND in PIN["about"]


@pytest.mark.slow
@pytest.mark.parametrize("run", RUNS)
def test_run_holds_its_pinned_numbers(now, run):
    bad = mismatches(run, now[run])
    assert not bad, "\n".join(bad) + f"\nif intended, regenerate: {COMMAND}"


def test_lambda_at_zero_error_is_pinned():
    for value, pinned in zip(lambda_zero(), PIN["lambda_zero"], strict=True):
        assert abs(value - pinned) <= TOLERANCES["lambda_zero"]


def test_readme_quotes_the_pinned_numbers():
    """README.md's numbers are the pinned ones, rounded as printed."""
    text = re.sub(r"\s+", " ", README.read_text(encoding="utf-8"))
    runs = PIN["runs"]
    cm = {p: 100 * runs[key("spong", p)]["rms_path_error_m"] for p in PLANTS}
    assert (f"(RMS path error {cm['nominal']:.1f} cm and {cm['soft']:.1f} cm) and fails on "
            f"the nonlinear one ({cm['nonlinear']:.0f} cm)") in text
    overshoot = {p: max(runs[key("fuzzy", p)]["overshoot_per_corner_m"]) for p in PLANTS}
    assert (f"{overshoot['nominal']:.2f} m (nominal) and {overshoot['soft']:.2f} m (soft)"
            in text)
    lam = PIN["lambda_zero"]
    assert f"λ at zero error is the note's {lam[0]:.4f} and {lam[1]:.4f}" in text
