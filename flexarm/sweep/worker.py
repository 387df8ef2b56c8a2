"""The tasks a Dask worker runs: whole runs, from plain data to plain data.

:func:`execute_runs` takes a chunk of runs and integrates them together
(:func:`flexarm.batch.simulate_many`: each run keeps its own steps, and its numbers do not
depend on the chunk); :func:`execute_run` takes one run through
:func:`flexarm.simulate.simulate`.

The worker receives a :class:`~flexarm.sweep.spec.Run`'s content as plain data (the run's
scenario mapping, its source label and id), never a pickled live object; it rebuilds the
scenario, simulates and evaluates it (:meth:`flexarm.scenario.Scenario.run`) and returns
the status, the metrics as JSON text and, on request, the time series as an array. It
never raises: a :class:`~flexarm.errors.FlexarmError` (an invalid value, a divergence) and
any unexpected exception become a failed outcome carrying the message (and, for the
unexpected ones, the traceback).
"""

from __future__ import annotations

import json
import os
import socket
import time
import traceback
from collections.abc import Mapping, Sequence
from typing import Any

from flexarm.errors import FlexarmError


def payload(run: Any, keep_timeseries: bool) -> dict[str, Any]:
    """The plain data a worker needs for ``run`` (a :class:`~flexarm.sweep.spec.Run`)."""
    return {
        "id": run.id,
        "scenario": run.scenario,
        "source": run.source,
        "keep_timeseries": keep_timeseries,
    }


def where() -> str:
    """This process as ``host pid dask-address`` (the address when inside a Dask worker)."""
    label = f"{socket.gethostname()} pid {os.getpid()}"
    try:
        from distributed import get_worker

        return f"{label} {get_worker().address}"
    except (ImportError, ValueError):
        return label


def execute_run(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one simulation of a sweep; never raises.

    Args:
        task: :func:`payload` of the run.

    Returns:
        ``id``, ``status`` (``"done"``/``"failed"``), ``metrics`` (JSON text or None),
        ``error`` (``"ErrorClass: message"`` or None), ``traceback`` (unexpected
        exceptions only), ``worker``, ``started_at`` and ``finished_at`` [Unix s],
        ``elapsed_s`` [s], and ``timeseries`` (``{"columns": [...], "table": array}`` when
        requested and done, else None).
    """
    started, clock = time.time(), time.perf_counter()
    out: dict[str, Any] = {"id": task.get("id"), "status": "failed", "metrics": None,
                           "error": None, "traceback": None, "timeseries": None}
    try:
        from flexarm.output.results import timeseries_columns
        from flexarm.scenario import Scenario
        from flexarm.sweep.spec import source_path

        scenario = Scenario(task["scenario"], source_path(task["source"]))
        result, metrics = scenario.run()
        text = json.dumps(metrics.to_dict(), allow_nan=False)
        if task.get("keep_timeseries"):
            import numpy as np

            columns = timeseries_columns(result)
            out["timeseries"] = {"columns": list(columns),
                                 "table": np.column_stack(list(columns.values()))}
        out.update(status="done", metrics=text)
    except FlexarmError as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # any failure of one run is recorded, never raised
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc()
    out.update(worker=where(), started_at=started, finished_at=time.time(),
               elapsed_s=time.perf_counter() - clock)
    return out


def execute_runs(tasks: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Run a chunk of a sweep's runs as one batch; never raises.

    The runs are rebuilt from their scenarios as in :func:`execute_run`; runs whose
    ``[arm]`` sections (and sources) are equal share one arm, and equal ``[trajectory]``
    sections one trajectory, so that the arm is loaded and the trajectory's reachability
    checked once per chunk. They are simulated together by
    :func:`flexarm.batch.simulate_many` and evaluated one by one.

    Args:
        tasks: :func:`payload` of each run.

    Returns:
        One outcome per task, in order, as :func:`execute_run` returns it; ``elapsed_s``
        is the run's share of the chunk's time.
    """
    started, clock = time.time(), time.perf_counter()
    outs: list[dict[str, Any]] = [
        {"id": task.get("id"), "status": "failed", "metrics": None, "error": None,
         "traceback": None, "timeseries": None} for task in tasks]
    try:
        from flexarm.batch import simulate_many
        from flexarm.metrics import evaluate
        from flexarm.scenario import Scenario
        from flexarm.sweep.spec import source_path

        arms: dict[str, Any] = {}
        trajectories: dict[str, Any] = {}
        runs: list[tuple[int, Any, Any]] = []
        for i, task in enumerate(tasks):
            try:
                scenario = Scenario(task["scenario"], source_path(task["source"]))
                arm_key = json.dumps([task["source"], scenario.section("arm")],
                                     sort_keys=True, default=str)
                plant = scenario.build_plant(arms.get(arm_key))
                arms.setdefault(arm_key, plant.arm)
                path_key = json.dumps(scenario.section("trajectory"), sort_keys=True,
                                      default=str)
                if path_key not in trajectories:
                    trajectories[path_key] = scenario.build_trajectory()
                trajectory = trajectories[path_key]
                run = scenario.to_run(plant, trajectory)
                runs.append((i, run, trajectory))
            except FlexarmError as exc:
                outs[i]["error"] = f"{type(exc).__name__}: {exc}"
        outcomes = simulate_many([run for _, run, _ in runs], progress=False)
        for (i, _, trajectory), outcome in zip(runs, outcomes, strict=True):
            try:
                if outcome.error is not None:
                    raise outcome.error
                assert outcome.result is not None
                _finish(outs[i], outcome.result, evaluate(outcome.result, trajectory),
                        bool(tasks[i].get("keep_timeseries")))
            except FlexarmError as exc:
                outs[i]["error"] = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # any failure is recorded, never raised
        for out in outs:
            if out["status"] != "done" and out["error"] is None:
                out["error"] = f"{type(exc).__name__}: {exc}"
                out["traceback"] = traceback.format_exc()
    share = (time.perf_counter() - clock) / max(len(tasks), 1)
    worker = where()
    for out in outs:
        out.update(worker=worker, started_at=started, finished_at=time.time(), elapsed_s=share)
    return outs


def _finish(out: dict[str, Any], result: Any, metrics: Any, keep_timeseries: bool) -> None:
    """Fill a done outcome: the metrics as JSON text and, if asked, the time series."""
    from flexarm.output.results import timeseries_columns

    text = json.dumps(metrics.to_dict(), allow_nan=False)
    if keep_timeseries:
        import numpy as np

        columns = timeseries_columns(result)
        out["timeseries"] = {"columns": list(columns),
                             "table": np.column_stack(list(columns.values()))}
    out.update(status="done", metrics=text)
