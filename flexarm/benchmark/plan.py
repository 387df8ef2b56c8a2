"""What the benchmark runs: controllers, tuned gains, training plants, held-out conditions.

Each is a change of the arm's scenario (docs/benchmark.md).

Every controller is tuned the same way (:func:`tuned_ranges`): each of its gains starts
where the scaling rule puts it (:func:`flexarm.tuning.study.start_value`: the rule for
the fuzzy law, PD and Spong; the law's own defaults for the others) and is searched
log-uniformly over a factor :data:`RANGE_FACTOR` either side. The training plants are the
arm's joints and :data:`TRAINING_DRAWS` draws of them; the held-out conditions
(:data:`CONDITIONS`) are plants and disturbances the tune never saw, each a Monte-Carlo of
draws with their own seeds.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexarm.controllers import CONTROLLERS
from flexarm.errors import ScenarioError
from flexarm.parameters import flat_parameters
from flexarm.reproduction.beyond import NOISE
from flexarm.scenario import Scenario
from flexarm.sweep.spec import plain_data, set_value
from flexarm.tuning.spec import ParamRange
from flexarm.tuning.study import start_value

#: Each gain is searched over [start / F, start × F], log-uniformly.
RANGE_FACTOR = 10.0
#: The training plants besides the arm's own joints.
TRAINING_DRAWS = 2
#: The spread of a draw: stiffness and motor inertia each times exp(N(0, σ²)), per joint.
DRAW_SIGMA = 0.1
#: The objective and its constraints (issue: "an objective that cannot be gamed").
OBJECTIVE = "rms_tracking_error_m"
MIN_COVERAGE = 0.98
#: The gains each shipped law is tuned over (controller keys); a plugin law is tuned over
#: every positive number it declares. PD's ``stiffness`` is the plant's k it assumes and
#: Spong's adaptation settings are off by default: neither is a gain.
GAINS: dict[str, tuple[str, ...]] = {
    "fuzzy": ("input_gains.position", "input_gains.velocity", "output_gains.position",
              "output_gains.velocity", "kv"),
    "composite": ("kp", "kd", "kv"),
    "msac": ("ke", "gamma_e", "gamma_ff", "proportional", "sigma", "kv"),
    "pd": ("kp", "kd"),
    "spong": ("lam", "kd", "kv"),
    "passive": (),
}
#: The footprint of the type-2 entry (docs/fuzzy.md: 0.3 is the middle of the three the
#: reproduction tried); its gains are tuned like the type-1 law's.
TYPE2_FOOTPRINT = 0.3


@dataclass(frozen=True)
class Entry:
    """One controller of the benchmark: a label, its kind and fixed controller keys."""

    label: str
    kind: str
    fixed: Mapping[str, Any] = field(default_factory=dict)


def entries(names: list[str] | None = None) -> list[Entry]:
    """The controllers: every registered kind and ``fuzzy-type2``, or those named.

    Raises:
        ScenarioError: an unknown name.
    """
    known = [Entry(kind, kind) for kind in CONTROLLERS.names()]
    known.insert([e.label for e in known].index("fuzzy") + 1, Entry(
        "fuzzy-type2", "fuzzy", {"adaptation": "type2", "footprint": TYPE2_FOOTPRINT}))
    if names is None:
        return known
    by_label = {e.label: e for e in known}
    unknown = [n for n in names if n not in by_label]
    if unknown:
        raise ScenarioError(f"--controllers: unknown {', '.join(unknown)}; choose from "
                            f"{', '.join(by_label)}")
    return [by_label[n] for n in dict.fromkeys(names)]


def with_entry(scenario: Scenario, entry: Entry) -> Scenario:
    """The arm's scenario run by ``entry``'s law at its own (printed) gains."""
    base = scenario.with_controller(entry.kind)
    return base.with_values("controller", **dict(entry.fixed)) if entry.fixed else base


def gain_paths(entry: Entry, base: Scenario) -> list[str]:
    """The tuned paths of ``entry`` on ``base`` (:data:`GAINS`).

    With null-space damping for the fuzzy law on a redundant arm (the rule's value).
    """
    if entry.kind in GAINS:
        names = list(GAINS[entry.kind])
    else:
        cls = CONTROLLERS.get(entry.kind)
        names = [n for n, p in flat_parameters(cls).items()
                 if p.kind == "number" and isinstance(p.default, int | float)
                 and not isinstance(p.default, bool) and p.default > 0]
    paths = [f"controller.{n}" for n in names]
    if entry.kind == "fuzzy" and base.build_plant().arm.nq > len(base.build_trajectory()(0.0)[0]):
        paths.append("controller.null_damping")
    return paths


def tuned_ranges(entry: Entry, base: Scenario) -> tuple[ParamRange, ...]:
    """The search ranges of ``entry``: each gain's start × [1/F, F], log (module docstring)."""
    ranges = []
    for path in gain_paths(entry, base):
        value, _ = start_value(base, path)
        if not (math.isfinite(value) and value > 0):
            continue  # a gain that starts at 0 (off) has no log range; it stays as given
        ranges.append(ParamRange(path, value / RANGE_FACTOR, value * RANGE_FACTOR, log=True))
    return tuple(ranges)


def drawn(data: dict[str, Any], rng: np.random.Generator, n: int) -> dict[str, Any]:
    """``data`` with its joints' stiffness and motor inertia drawn around their values."""
    out = copy.deepcopy(data)
    joints = out["joints"]
    for key in ("stiffness", "motor_inertia"):
        value = np.broadcast_to(np.asarray(joints[key], dtype=float), (n,))
        joints[key] = [float(v) for v in value * np.exp(rng.normal(0.0, DRAW_SIGMA, n))]
    return out


def training_plants(base: Scenario, seed: int) -> list[Scenario]:
    """The arm's joints and :data:`TRAINING_DRAWS` draws of them (seeded)."""
    n = base.build_plant().arm.nq
    data = plain_data(base.data)
    rng = np.random.default_rng([seed, 0])
    plants = [Scenario(dict(data, name=f"{base.name}-train-0"), base.source)]
    for k in range(1, TRAINING_DRAWS + 1):
        plants.append(Scenario(dict(drawn(data, rng, n), name=f"{base.name}-train-{k}"),
                               base.source))
    return plants


def _soft(data: dict[str, Any], scenario: Scenario) -> None:
    joints = data["joints"]
    joints["stiffness"] = [0.4 * k for k in joints["stiffness"]]


def _nonlinear(data: dict[str, Any], scenario: Scenario) -> None:
    data["joints"]["model"] = "nonlinear"


def _noise(data: dict[str, Any], scenario: Scenario, draw: int) -> None:
    data["noise"] = dict(NOISE, seed=float(draw))


def _payload(data: dict[str, Any], scenario: Scenario) -> None:
    trajectory = scenario.build_trajectory()
    dim = len(trajectory(0.0)[0])
    force = [0.0, -PAYLOAD_N] if dim == 2 else [0.0, 0.0, -PAYLOAD_N]
    data["disturbance"] = {"force": force, "force_time": 0.375 * trajectory.duration}


def _limits(data: dict[str, Any], scenario: Scenario) -> None:
    data["actuators"] = {"saturate": True}


def _rate(data: dict[str, Any], scenario: Scenario) -> None:
    data["control"] = {"rate": 500.0, "delay": 1e-3}


#: The payload grab: 5 N (a 0.5 kg payload's weight) on the end effector, along −y on a
#: planar arm (the note's comparison, docs/beyond.md) and −z (down) on a spatial one, from
#: 3/8 of the lap on (the middle of the note's second side).
PAYLOAD_N = 5.0
#: The held-out conditions: name -> (change of the drawn scenario, what it is).
CONDITIONS: dict[str, tuple[Any, str]] = {
    "nominal": (None, "the arm's joints, drawn"),
    "soft": (_soft, "stiffness × 0.4"),
    "nonlinear": (_nonlinear, "the nonlinear harmonic-drive joints around k (docs/joints.md)"),
    "noise": (_noise, "sensor noise: 2 mrad and 0.02 rad/s RMS, flat to 10 Hz"),
    "payload": (_payload, f"a {PAYLOAD_N:g} N payload grab at 3/8 of the lap"),
    "limits": (_limits, "motor torques saturated at the URDF's effort limits"),
    "rate": (_rate, "the law at 500 Hz with a 1 ms delay (zero-order hold)"),
}


def condition_scenario(base: Scenario, condition: str, draw: int, seed: int) -> Scenario:
    """Draw ``draw`` of ``condition`` on ``base`` (the law and its gains as in ``base``).

    The draws of a condition are the same for every controller (seeded by the benchmark
    seed, the condition and the draw, never by the controller), so that the controllers
    are compared on the same plants.
    """
    if condition not in CONDITIONS:
        raise ScenarioError(f"unknown condition {condition!r}; choose from "
                            f"{', '.join(CONDITIONS)}")
    n = base.build_plant().arm.nq
    index = list(CONDITIONS).index(condition)
    data = drawn(plain_data(base.data), np.random.default_rng([seed, 1, index, draw]), n)
    change = CONDITIONS[condition][0]
    if change is _noise:
        change(data, base, draw)
    elif change is not None:
        change(data, base)
    data["name"] = f"{base.name}-{condition}-{draw}"
    return Scenario(data, base.source)


def set_gains(base: Scenario, gains: Mapping[str, float]) -> Scenario:
    """``base`` with the tuned gains written in."""
    data = plain_data(base.data)
    for path, value in gains.items():
        set_value(data, path, value)
    return Scenario(data, base.source)
