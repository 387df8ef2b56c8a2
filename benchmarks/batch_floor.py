"""The floor of a batched run of the 100-run stiffness sweep, measured in one process.

With Pinocchio called once per row (``computeAllTerms`` and ``getFrameJacobian`` at the
right-hand sides; ``computeJointJacobians`` and ``getFrameJacobian`` at the output samples,
since the fuzzy law reads no M, h there: ``Controller.reads_dynamics``) and the compiled
fuzzy kernel once per row, a batched run of the benchmark's workload (nominal fuzzy runs
of 20 s, k = 100..1000 N·m/rad, one chunk of 100 on one core) cannot cost less than

    evaluations per run x (Pinocchio + kernel per row)
    + output samples per run x (Pinocchio's kinematics + kernel per row)
    + the fixed per-run costs (the scenario rebuilt from its payload, the run's setup
    (``simulate.prepare``), its metrics and the outcome's JSON),

whatever Python does around those calls. This script measures each term (CPU time,
``time.process_time``, best of several repeats), the batched and single runs back to back
(:func:`flexarm.sweep.worker.execute_runs` and ``execute_run`` on the sweep's payloads),
and prints the bound and the largest ``batch_vs_single`` it allows against the single run
measured here. Never asserts a time::

    PYTHONPATH=. python benchmarks/batch_floor.py [--json FILE]
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
import timeit
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))

from run import _stiffness_tasks, nominal_plant  # noqa: E402 - the benchmark's workload

from flexarm import FuzzyAdaptiveController, load_arm, simulate, square  # noqa: E402
from flexarm.fuzzy.tables import kernel_module  # noqa: E402


def _best(f: Any, number: int, repeat: int = 7) -> float:
    f()
    return min(timeit.repeat(f, number=number, repeat=repeat, timer=time.process_time)) / number


def floors() -> dict[str, float]:
    """Pinocchio's pass and the fuzzy kernel per row, with nothing around them."""
    arm = load_arm()
    model, frame_id = arm.model, arm.frame_id
    result = simulate(nominal_plant(), FuzzyAdaptiveController(), square(), duration=20.0)
    rows = 64  # a TermsPass block: one Data per row, reused call after call
    datas = [model.createData() for _ in range(rows)]
    qs = list(np.ascontiguousarray(result.q[:rows]))
    dqs = list(np.ascontiguousarray(result.dq[:rows]))
    compute, jacobian = pin.computeAllTerms, pin.getFrameJacobian
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def pinocchio() -> None:
        for data, q, dq in zip(datas, qs, dqs, strict=True):
            compute(model, data, q, dq)
            jacobian(model, data, frame_id, frame)

    def kinematics() -> None:
        for data, q in zip(datas, qs, strict=True):
            pin.computeJointJacobians(model, data, q)
            jacobian(model, data, frame_id, frame)

    schedule = FuzzyAdaptiveController().schedule
    kernel = kernel_module()
    if kernel is None:
        raise SystemExit("the compiled fuzzy kernel (numba) is not available")
    runs = 100  # one run-row: the m = 2 axes' errors, two kernel rows
    e_pos = np.ascontiguousarray(result.y_ref[:runs, :2] - result.y[:runs, :2]).ravel()
    e_vel = np.ascontiguousarray(result.y_ref[:runs, 2:] - result.y[:runs, 2:]).ravel()
    args = schedule._bank.tables.kernel_args  # type: ignore[attr-defined]

    def fuzzy() -> None:
        kernel.run_scaled(e_pos, e_vel, schedule.scaling, *args)  # type: ignore[attr-defined]

    return {"pinocchio_us_per_row": _best(pinocchio, 500) / rows * 1e6,
            "pinocchio_kinematics_us_per_row": _best(kinematics, 500) / rows * 1e6,
            "fuzzy_kernel_us_per_row": _best(fuzzy, 500) / runs * 1e6,
            "samples_per_run": float(result.t.size)}


def measure(repeats: int) -> dict[str, Any]:
    """The floor, the fixed costs and the batched and single runs, in one process."""
    worker = importlib.import_module("flexarm.sweep.worker")
    batch = importlib.import_module("flexarm.batch")
    numbers: dict[str, Any] = floors()
    tasks = _stiffness_tasks(100)
    worker.execute_runs(tasks[:2])
    worker.execute_run(tasks[0])
    # the fixed per-run costs, inside one chunk: all of execute_runs but simulate_many,
    # and the runs' setup inside it
    spent = {"simulate_many": 0.0, "prepare": 0.0}

    def timed(module: Any, name: str) -> Any:
        original = getattr(module, name)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            clock = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                spent[name] += time.process_time() - clock

        setattr(module, name, wrapper)
        return original

    originals = {name: timed(batch, name) for name in spent}
    clock = time.process_time()
    outcomes = worker.execute_runs(tasks)
    whole = time.process_time() - clock
    for name, original in originals.items():
        setattr(batch, name, original)
    evaluations = float(np.mean([json.loads(o["metrics"])["rhs_evaluations"]
                                 for o in outcomes]))
    fixed = (whole - spent["simulate_many"] + spent["prepare"]) / len(tasks)
    batched, single = [], []
    for _ in range(repeats):  # back to back
        clock = time.process_time()
        worker.execute_runs(tasks)
        batched.append((time.process_time() - clock) / len(tasks))
        some = tasks[::4]
        clock = time.process_time()
        for task in some:
            worker.execute_run(task)
        single.append((time.process_time() - clock) / len(some))
    kernel = numbers["fuzzy_kernel_us_per_row"]
    rows = (evaluations * (numbers["pinocchio_us_per_row"] + kernel)
            + numbers["samples_per_run"] * (numbers["pinocchio_kinematics_us_per_row"]
                                            + kernel)) * 1e-6
    numbers.update({
        "evaluations_per_run": evaluations,
        "fixed_ms_per_run": fixed * 1e3,
        "floor_rows_ms_per_run": rows * 1e3,
        "floor_ms_per_run": (rows + fixed) * 1e3,
        "batch_cpu_ms_per_run": min(batched) * 1e3,
        "single_cpu_ms_per_run": min(single) * 1e3,
        "batch_vs_single_cpu": min(single) / min(batched),
        "batch_over_floor": min(batched) / (rows + fixed),
        "max_batch_vs_single": min(single) / (rows + fixed),
        "max_batch_vs_single_no_fixed": min(single) / rows,
        "load_average": os.getloadavg(),
    })
    return numbers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, help="write the numbers to this file")
    args = parser.parse_args()
    numbers = measure(args.repeats)
    for key, value in numbers.items():
        print(f"{key:34s} {value:.4g}" if isinstance(value, float) else f"{key:34s} {value}")
    if args.json:
        args.json.write_text(json.dumps(numbers, indent=1))


if __name__ == "__main__":
    main()
