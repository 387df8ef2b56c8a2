"""Running a benchmark: tune every controller on every arm, then evaluate on held-out draws.

For each arm and controller a tune (:func:`flexarm.tuning.runner.run_tune`, its study in
``DIR/tunes/ARM/LAW/``) with the same budget, seed and objective (:mod:`.plan`); then
every controller, tuned and as given, on every held-out condition's draws, stored run by
run in ``DIR/evaluation/ARM/LAW/results.sqlite`` (the sweeps' store). The stores resume:
a rerun after ``kill -9`` skips what is stored and writes the same report, and a rerun
with other arms or controllers (the same settings) reuses the parts it shares. Everything
runs on one Dask cluster (``--workers`` or ``--scheduler``).
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexarm.benchmark import plan
from flexarm.benchmark.arms import ARMS, RUNAWAY_FACTOR, arm_scenario, torque_limit
from flexarm.benchmark.report import evaluation_folder, write_outputs
from flexarm.errors import ClusterError, ExportError, ScenarioError
from flexarm.output.results import atomic_path
from flexarm.scenario import Scenario
from flexarm.sweep.cluster import check_cluster_choice, open_cluster
from flexarm.sweep.runner import LOST, chunk_size, folder_lock, store_runs
from flexarm.sweep.spec import Run, plain_data
from flexarm.sweep.store import ResultStore, RunRecord
from flexarm.tuning.report import trial_status
from flexarm.tuning.runner import run_tune
from flexarm.tuning.spec import Objective, TuneSpec

DEFINITION_FILE = "benchmark.json"
#: The default size (the full benchmark of docs/benchmark.md) and ``--quick``'s.
BUDGET, DRAWS = 32, 4
QUICK_BUDGET, QUICK_DRAWS, QUICK_ARMS = 4, 2, ("note",)
#: The most runs in an evaluation chunk: alike runs (one condition, one law) batch well
#: up to here, and smaller chunks show progress and balance the workers.
EVALUATION_CHUNK = 16
#: The held-out conditions whose runs cost the most (a 500 Hz run restarts its integrator
#: every 2 ms: ten to fifty times a continuous run's evaluations), run first.
COSTLY = ("rate",)


@dataclass(frozen=True)
class BenchmarkSpec:
    """A whole benchmark.

    Attributes:
        arms: the arms' scenarios (distinct names).
        entries: the controllers.
        budget: trials of every tune.
        draws: draws of every held-out condition.
        conditions: the held-out conditions (names of :data:`plan.CONDITIONS`).
        seed: the tunes' sampler seed and the draws' seed.
    """

    arms: tuple[Scenario, ...]
    entries: tuple[plan.Entry, ...]
    budget: int
    draws: int
    conditions: tuple[str, ...] = tuple(plan.CONDITIONS)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.budget < 1:
            raise ScenarioError(f"--budget must be >= 1, got {self.budget}")
        if self.draws < 2:
            raise ScenarioError(f"--draws must be >= 2 (an interval needs two), got "
                                f"{self.draws}")
        names = [a.name for a in self.arms]
        if len(set(names)) < len(names):
            raise ScenarioError(f"--arm: two arms are named alike ({', '.join(names)}); give "
                                "their scenarios distinct name keys")

    def definition(self) -> dict[str, Any]:
        """The benchmark as plain data (recorded, and compared on a rerun)."""
        return {
            "version": 1,
            "arms": [{"name": a.name, "content": plain_data(a.data)} for a in self.arms],
            "controllers": [{"label": e.label, "kind": e.kind, "fixed": dict(e.fixed)}
                            for e in self.entries],
            "budget": self.budget, "draws": self.draws,
            "conditions": list(self.conditions), "seed": self.seed,
            "objective": plan.OBJECTIVE, "min_coverage": plan.MIN_COVERAGE,
            "range_factor": plan.RANGE_FACTOR, "training_draws": plan.TRAINING_DRAWS,
            "draw_sigma": plan.DRAW_SIGMA, "runaway_factor": RUNAWAY_FACTOR,
        }


def make_spec(arms: Sequence[Any] | None = None, controllers: Sequence[str] | None = None,
              budget: int | None = None, draws: int | None = None, quick: bool = False,
              seed: int = 0) -> BenchmarkSpec:
    """A :class:`BenchmarkSpec` from the command's options (defaults: module constants).

    Each arm is checked here, before any cluster starts: its URDF's effort limits (the
    torque constraint) and its start pose.

    Raises:
        ScenarioError: a bad option or arm.
    """
    scenarios = tuple(arm_scenario(a) for a in (
        list(arms) if arms else list(QUICK_ARMS if quick else ARMS)))
    for arm in scenarios:
        torque_limit(arm)
        plant = arm.build_plant()
        arm.start(plant, arm.build_trajectory())
    return BenchmarkSpec(
        scenarios, tuple(plan.entries(list(controllers) if controllers else None)),
        (QUICK_BUDGET if quick else BUDGET) if budget is None else budget,
        (QUICK_DRAWS if quick else DRAWS) if draws is None else draws, seed=seed)


@dataclass
class Tuned:
    """The tune of one controller on one arm (what the report reads)."""

    arm: str
    label: str
    ranges: list[dict[str, Any]]
    start: dict[str, float] = field(default_factory=dict)
    gains: dict[str, float] | None = None
    value: float | None = None
    trial: int | None = None
    feasible: int = 0
    trials: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    training: dict[str, Any] = field(default_factory=dict)
    reason: str | None = None


def run_benchmark(spec: BenchmarkSpec, out: Path, workers: int | None = None,
                  scheduler: str | None = None, progress: bool = True) -> dict[str, Any]:
    """Run (or resume) ``spec`` into ``out``; write its outputs; return ``results.json``'s data.

    Raises:
        ExportError: ``out`` holds another benchmark or is in use; ClusterError: no cluster.
    """
    check_cluster_choice(workers, scheduler)
    out = Path(out)
    clock = time.perf_counter()
    with folder_lock(out, "benchmark"):
        _bind(out, spec.definition())
        with open_cluster(workers, scheduler) as connection:
            if progress:
                _say(f"benchmark: {len(spec.arms)} arm(s) x {len(spec.entries)} controllers, "
                     f"{spec.budget} trials each, {len(spec.conditions)} conditions x "
                     f"{spec.draws} draws; on {connection.description}")
            tunes = [_tune(spec, arm, entry, out, connection, progress)
                     for arm in spec.arms for entry in spec.entries]
            runs, index, keep = _evaluation_runs(spec, tunes)
            records = _evaluate(spec, tunes, runs, index, keep, out, connection, progress)
        results = write_outputs(spec, out, tunes, runs, index, records,
                                time.perf_counter() - clock)
    if progress:
        _say(f"benchmark: done in {time.perf_counter() - clock:.0f} s -> {out / 'report.md'}")
    return results


def _evaluate(spec: BenchmarkSpec, tunes: list[Tuned], runs: list[Run],
              index: dict[str, tuple[str, str, str, str, int]], keep: set[str], out: Path,
              connection: Any, progress: bool) -> dict[str, Any]:
    """Run what is not stored of the evaluation; every stored record by id.

    Each (arm, controller) has its own store, bound to the settings, the arm, the
    controller and its tuned gains: a benchmark folder can grow by arms or controllers,
    and a rerun with a subset reuses what is there. The chunks of every pair go to the
    workers as one pool (:func:`evaluation_chunks`), so that no worker waits while
    another runs a pair's last chunk.
    """
    pairs = {(a.name, e.label): (a, e) for a in spec.arms for e in spec.entries}
    gains = {(t.arm, t.label): t.gains for t in tunes}
    records: dict[str, Any] = {}
    with contextlib.ExitStack() as stack:
        places: dict[tuple[str, str], tuple[ResultStore, Path]] = {}
        todo: list[Run] = []
        for pair, (arm, entry) in pairs.items():
            folder = evaluation_folder(out, *pair)
            store = stack.enter_context(ResultStore(folder))
            store.bind({"settings": _settings(spec.definition()), "arm": plain_data(arm.data),
                        "controller": entry.label, "fixed": dict(entry.fixed),
                        "gains": gains[pair]})
            places[pair] = (store, folder)
            # a run lost with its worker is no failure of the law: it runs again
            stored = {r.id for r in store.records() if not _lost(r)}
            todo += [r for r in runs if index[r.id][:2] == pair and r.id not in stored]
        if todo:
            names = ", ".join(a.name for a in spec.arms)
            store_runs(connection, evaluation_chunks(todo, index, connection.threads),
                       lambda run: places[index[run.id][:2]], keep, progress,
                       label=f"evaluate {names}")
        for store, _ in places.values():
            records.update({r.id: r for r in store.records()})
    lost = sum(r.id in records and _lost(records[r.id]) for r in runs)
    if lost:
        raise ClusterError(f"{lost} evaluation run(s) were lost with their workers; run the "
                           "same command again to run them (what finished is kept)")
    return records


def evaluation_chunks(todo: list[Run], index: dict[str, tuple[str, str, str, str, int]],
                      threads: int) -> list[list[Run]]:
    """The evaluation runs in chunks of alike runs, the costliest first.

    A chunk holds one arm's, one controller's and one condition's runs (tuned and as
    given: one kind of loop, whose steps are alike), at most :data:`EVALUATION_CHUNK`
    and at most a share of ``todo`` for each worker thread (a rerun with a few runs
    left); its cost is its longest run's (docs/performance.md, tenth pass). The chunks
    of :data:`COSTLY` conditions go first, so that the last ones to run are short and
    the workers finish together.
    """
    groups: dict[tuple[str, str, str], list[Run]] = {}
    for run in todo:
        arm, label, _, condition, _ = index[run.id]
        groups.setdefault((arm, label, condition), []).append(run)
    chunks: list[tuple[bool, list[Run]]] = []
    largest = chunk_size(len(todo), threads, EVALUATION_CHUNK)
    for (_, _, condition), members in groups.items():
        count = -(-len(members) // largest)
        size = -(-len(members) // count)
        chunks += [(condition not in COSTLY, members[k : k + size])
                   for k in range(0, len(members), size)]
    # a stable sort: the costly first, each part in the order of todo
    return [chunk for _, chunk in sorted(chunks, key=lambda c: c[0])]


def _lost(record: RunRecord) -> bool:
    return record.status == "failed" and str(record.error or "").startswith(LOST)


def _settings(definition: dict[str, Any]) -> dict[str, Any]:
    """The definition without its arms and controllers: what a folder must keep."""
    return {k: v for k, v in definition.items() if k not in ("arms", "controllers")}


def _bind(out: Path, definition: dict[str, Any]) -> None:
    """Record the settings, or refuse a folder that holds a benchmark of other settings.

    Arms and controllers may differ from run to run (each has its own stores).
    """
    path = out / DEFINITION_FILE
    text = json.dumps(_settings(definition), sort_keys=True, indent=1)
    if path.is_file():
        try:
            bound = json.loads(path.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise ExportError(f"{path} is not a benchmark's settings ({exc}); choose another "
                              "--out, or delete the folder to start over") from exc
        if bound != json.loads(text):
            raise ExportError(f"{out} holds a benchmark of other settings (budget, draws, "
                              "seed, conditions, the objective or the runaway factor, or one "
                              "made before a setting existed); choose another --out, or "
                              "delete it to start over")
        return
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:  # a kill leaves the file whole or absent
        tmp.write_text(text + "\n", encoding="utf-8")


def _tune(spec: BenchmarkSpec, arm: Scenario, entry: plan.Entry, out: Path, connection: Any,
          progress: bool) -> Tuned:
    """Tune ``entry`` on ``arm``'s training plants (or nothing, for a law without gains)."""
    base = plan.with_entry(arm, entry)
    ranges = plan.tuned_ranges(entry, base)
    tuned = Tuned(arm.name, entry.label, [{"path": r.path, "low": r.low, "high": r.high}
                                          for r in ranges])
    if not ranges:
        tuned.reason = "no gains to tune"
        return tuned
    plants = tuple(plan.with_entry(p, entry) for p in plan.training_plants(arm, spec.seed))
    tune_spec = TuneSpec(plants, ranges, Objective(plan.OBJECTIVE), "worst",
                         torque_limit=torque_limit(arm), min_coverage=plan.MIN_COVERAGE,
                         seed=spec.seed)
    result = run_tune(tune_spec, out / "tunes" / arm.name / entry.label, spec.budget,
                      connection=connection, progress=progress,
                      label=f"tune {arm.name}/{entry.label}")
    tuned.start = dict(result.start)
    tuned.trials = result.finished
    best = float("inf")
    for trial in sorted(result.study.get_trials(deepcopy=False), key=lambda t: t.number):
        status = trial_status(trial)
        if status not in ("complete", "infeasible"):
            continue
        value = trial.value if status == "complete" else None
        if value is not None:
            best = min(best, value)
        tuned.history.append({"trial": trial.number, "value": value,
                              "best": None if best == float("inf") else best,
                              "reason": trial.user_attrs.get("infeasible_reason")})
    tuned.feasible = sum(h["value"] is not None for h in tuned.history)
    if result.best_params is None:
        tuned.reason = "no feasible trial"
    else:
        tuned.gains, tuned.value, tuned.trial = (dict(result.best_params), result.best_value,
                                                 result.best_trial)
        trial = result.study.trials[result.best_trial]
        tuned.training = trial.user_attrs.get("scenarios", {})
    return tuned


def _evaluation_runs(spec: BenchmarkSpec, tunes: list[Tuned]
                     ) -> tuple[list[Run], dict[str, tuple[str, str, str, str, int]], set[str]]:
    """Every evaluation run, its key (arm, controller, variant, condition, draw) by id.

    And the ids whose time series are kept: draw 0 of every controller, tuned (as given
    where the tune found nothing), for the tracking plots.
    """
    runs: list[Run] = []
    index: dict[str, tuple[str, str, str, str, int]] = {}
    keep: set[str] = set()
    by_key = {(t.arm, t.label): t for t in tunes}
    for arm in spec.arms:
        for entry in spec.entries:
            tuned = by_key[(arm.name, entry.label)]
            given = plan.with_entry(arm, entry)
            variants = {"given": given}
            if tuned.gains:
                variants["tuned"] = plan.set_gains(given, tuned.gains)
            for variant, scenario in variants.items():
                for condition in spec.conditions:
                    for draw in range(spec.draws):
                        run = Run.as_given(plan.condition_scenario(
                            scenario, condition, draw, spec.seed), len(runs))
                        runs.append(run)
                        index[run.id] = (arm.name, entry.label, variant, condition, draw)
                        if draw == 0 and variant == ("tuned" if tuned.gains else "given"):
                            keep.add(run.id)
    return runs, index, keep


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
