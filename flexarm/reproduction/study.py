"""The note's open readings: a full factorial study, and what constant gains can do.

The note leaves details open that move its headline number, the overshoot at each
direction change (docs/reproduction.md lists them with the sentence each interprets).
:data:`READINGS` holds the defensible readings of each; :func:`factorial` runs the fuzzy
controller on the nominal and soft plants under **every** combination and reports every
definition of the overshoot (:data:`DEFINITIONS`, flexarm.metrics), with main effects and
a ranking by the distance to the note's two numbers together. :func:`gain_map` runs the
constant-gain composite law of Eq. (11) (``controller.kind = "composite"``) over a K_p ×
K_d grid covering the ranges the output gains h allow (K_p <= h_p = 100 N/m, K_d <=
h_d = 270 N·s/m), to show what Eq. (11) itself can do, apart from the fuzzy schedule.

Both run on the sweep engine (a local Dask cluster, :mod:`flexarm.sweep`): the runs are
scenario mappings, sent in chunks that :func:`flexarm.sweep.worker.execute_runs`
integrates together (:func:`flexarm.batch.simulate_many`).
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from flexarm.load import shipped_urdf
from flexarm.reproduction.note import NOTE_FUZZY_OVERSHOOT
from flexarm.scenario import load_scenario
from flexarm.sweep.runner import chunk_size
from flexarm.sweep.spec import canonical_json, source_label
from flexarm.sweep.worker import execute_runs

Progress = Callable[[Sequence[Any], str], Iterable[Any]]
PLANTS = ("nominal", "soft")
_ROD = str(shipped_urdf("two_link_planar_rod.urdf"))
#: The note's overshoot per plant [m] (Figs. 7 and 10).
NOTE_OVERSHOOT = {"nominal": NOTE_FUZZY_OVERSHOOT[500.0], "soft": NOTE_FUZZY_OVERSHOOT[200.0]}

#: reading -> (level -> the scenario keys it sets, by section); the first level is ours.
READINGS: dict[str, dict[str, dict[str, dict[str, Any]]]] = {
    "reference": {form: {"reference": {"form": form}}
                  for form in ("standard", "printed", "tracking")},
    "elbow": {elbow: {"simulation": {"elbow": elbow}} for elbow in ("positive", "negative")},
    "masses": {"point": {}, "rod": {"arm": {"urdf": _ROD}}},
    "sets": {sets: {"controller": {"sets": sets}}
             for sets in ("calibrated", "sigmoid", "sigma12")},
    "areas": {rule: {"controller": {"area_rule": rule}} for rule in ("trapezoid", "sum")},
}

#: Every reading of "the overshoot at each direction change" (flexarm.metrics): the
#: metrics.json key of its largest value over the corners -> its short label.
DEFINITIONS = {
    "overshoot_m": "beyond the new edge",
    "corner_distance_m": "distance from the path",
    "corner_travel_m": "travel past the corner",
    "corner_model_error_m": "peak of ‖p_m − p‖",
    "reference_overshoot_m": "beyond the reference model",
}

#: The K_p [N/m] and K_d [N·s/m] values of the constant-gain map: from below the fuzzy
#: law's floor to the largest gains h allows (h_p = 100, h_d = 270), denser near the
#: stability limit of K_d. A first scan (7 × 11 values, both plants) found it between 55
#: and 60 N·s/m for K_p <= 50 N/m (a finer one: between 55 and 56); at 60 every run
#: swings out to 2.7 m and grinds (up to 244 000 evaluations, 44 s), above it every run
#: diverges; the scan's best cells are the ones kept here (docs/reproduction.md).
MAP_KP = (1.0, 2.0, 5.0, 20.0, 100.0)
MAP_KD = (5.0, 10.0, 20.0, 40.0, 50.0, 55.0, 270.0)


@dataclass(frozen=True)
class Row:
    """One run of a study.

    Attributes:
        levels: the reading -> level of this run (or ``{"kp": .., "kd": ..}`` on the map).
        plant: ``"nominal"`` or ``"soft"``.
        metrics: the run's metrics.json, or None if it failed.
        error: the failure, or None.
    """

    levels: dict[str, Any]
    plant: str
    metrics: dict[str, Any] | None
    error: str | None


def _scenario(plant: str, changes: Iterable[dict[str, dict[str, Any]]]) -> Any:
    scenario = load_scenario(plant)
    for change in changes:
        for section, values in change.items():
            scenario = scenario.with_values(section, **values)
    return scenario


def combinations() -> list[dict[str, str]]:
    """Every combination of the readings' levels, ours (the first levels) first."""
    names = list(READINGS)
    return [dict(zip(names, levels, strict=True))
            for levels in itertools.product(*(READINGS[n] for n in names))]


Job = tuple[dict[str, Any], str, Any]  # (levels, plant, scenario)


def _rows(jobs: list[Job], outcomes: list[dict[str, Any]]) -> list[Row]:
    return [Row(levels, plant,
                json.loads(outcome["metrics"]) if outcome["status"] == "done" else None,
                outcome["error"])
            for (levels, plant, _), outcome in zip(jobs, outcomes, strict=True)]


def _run_all(parts: Sequence[list[Job]], show: Progress, desc: str,
             workers: int | None) -> list[list[Row]]:
    """Run lists of (levels, plant, scenario) jobs on one local Dask cluster, in order.

    All the jobs are submitted at once, in chunks that each worker integrates together
    (:func:`flexarm.sweep.worker.execute_runs`), so that one cluster start serves them.
    """
    from flexarm.sweep.cluster import open_cluster  # Dask: imported when a study runs

    jobs = [job for part in parts for job in part]
    tasks = [{"id": str(k), "scenario": json.loads(canonical_json(scenario.data)),
              "source": source_label(scenario), "keep_timeseries": False}
             for k, (_, _, scenario) in enumerate(jobs)]
    with open_cluster(workers) as connection:
        size = chunk_size(len(tasks), connection.threads)
        chunks = [tasks[k : k + size] for k in range(0, len(tasks), size)]
        futures = connection.client.map(execute_runs, chunks, pure=False)
        outcomes = [o for future in show(futures, desc) for o in future.result()]
    rows, start = [], 0
    for part in parts:
        rows.append(_rows(part, outcomes[start : start + len(part)]))
        start += len(part)
    return rows


def _factorial_jobs() -> list[Job]:
    return [(levels, plant, _scenario(plant, (READINGS[r][v] for r, v in levels.items())))
            for levels in combinations() for plant in PLANTS]


def _map_jobs() -> list[Job]:
    return [({"kp": kp, "kd": kd}, plant,
             _scenario(plant, [{"controller": {"kind": "composite", "kp": kp, "kd": kd}}]))
            for plant in PLANTS for kp in MAP_KP for kd in MAP_KD]


def factorial(show: Progress, workers: int | None = None) -> list[Row]:
    """The fuzzy controller on both linear plants under every combination of readings."""
    return _run_all([_factorial_jobs()], show, "factorial study", workers)[0]


def gain_map(show: Progress, workers: int | None = None) -> list[Row]:
    """The constant-gain composite law over the K_p × K_d grid on both linear plants."""
    return _run_all([_map_jobs()], show, "constant-gain map", workers)[0]


def run(show: Progress, workers: int | None = None) -> tuple[list[Row], list[Row]]:
    """:func:`factorial` and :func:`gain_map` together, on one cluster."""
    fact, grid = _run_all([_factorial_jobs(), _map_jobs()], show, "study of the open readings",
                          workers)
    return fact, grid


def distance_to_note(nominal: float, soft: float) -> float:
    """The relative distance of two overshoots [m] to the note's two, together [-].

    sqrt(((o_n − 0.089)/0.089)² + ((o_s − 0.108)/0.108)²).
    """
    return math.hypot((nominal - NOTE_OVERSHOOT["nominal"]) / NOTE_OVERSHOOT["nominal"],
                      (soft - NOTE_OVERSHOOT["soft"]) / NOTE_OVERSHOOT["soft"])


def by_combination(rows: Sequence[Row]) -> list[dict[str, Any]]:
    """One record per combination: its levels, both plants' metrics, the distance."""
    table: dict[tuple[tuple[str, Any], ...], dict[str, Any]] = {}
    for row in rows:
        key = tuple(row.levels.items())
        record = table.setdefault(key, {"levels": dict(row.levels)})
        record[row.plant] = row.metrics
        if row.error is not None:
            record.setdefault("errors", {})[row.plant] = row.error
    for record in table.values():
        nominal, soft = record.get("nominal"), record.get("soft")
        record["distance"] = (distance_to_note(nominal["overshoot_m"], soft["overshoot_m"])
                              if nominal and soft else None)
    return list(table.values())


def main_effects(records: Sequence[dict[str, Any]], plant: str,
                 key: str = "overshoot_m") -> dict[str, dict[str, float]]:
    """Per reading and level: the mean of ``key`` minus the mean over all combinations.

    The first mean is over every combination of the other readings [m]; runs that failed
    are left out of both means.
    """
    values = [(r["levels"], r[plant][key]) for r in records if r.get(plant)]
    if not values:  # every run of this plant failed: no effect to measure
        return {reading: dict.fromkeys(levels, math.nan) for reading, levels in READINGS.items()}
    grand = sum(v for _, v in values) / len(values)
    effects: dict[str, dict[str, float]] = {}
    for reading, levels in READINGS.items():
        effects[reading] = {}
        for level in levels:
            chosen = [v for lv, v in values if lv[reading] == level]
            effects[reading][level] = sum(chosen) / len(chosen) - grand if chosen else math.nan
    return effects
