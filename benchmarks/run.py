"""flexarm's benchmarks, measured in one run on this machine, side by side.

1. the fuzzy adaptation, all four lambdas of one control step: ours (compiled and numpy),
   the literal algorithm of the note, scikit-fuzzy and pyfuzzylite (fuzzy_bench.py); and
   the interval type-2 step (KM and Nie–Tan) beside type-1 and pyit2fls;
2. one right-hand-side evaluation of the closed loop, broken into its parts;
3. the note's nominal 60 s fuzzy run (wall time, real-time factor, path accuracy);
4. each of the 9 runs of ``flexarm reproduce`` (and, without --quick, the command itself);
5. a work-precision table of the nominal fuzzy run (integrator and tolerance against
   error to a tight reference), which justifies the default;
6. a batch of robustness runs over the joint stiffness through a process pool;
7. many runs in one vectorised integration (flexarm.batch): one right-hand side per run
   inside a batch of 64 against the Pinocchio-plus-fuzzy floor, the 100-run stiffness
   sweep's runs (20 s each) one at a time and in batches on one core, a run in a batch
   against the same run alone and against a tight run; without --quick, the whole
   ``flexarm simulate`` and a perturbed ``flexarm sweep`` command, back to back with the
   code of their baselines (a ``git archive`` of SIMULATE_BASELINE, PERTURBED_BASELINE);
8. controllers at a rate (docs/sampled.md): one ``ControllerRuntime.step`` of each shipped
   law (what a real 1 kHz loop in Python pays), and the wall time per simulated second of
   the nominal fuzzy run at 1 kHz and 8 kHz on flexarm's engine and on MuJoCo.

Prints ratios and never asserts a time (the machine is shared; the load average is
recorded beside the numbers)::

    PYTHONPATH=. python benchmarks/run.py [--quick] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
import timeit
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from fuzzy_bench import bench_fuzzy, bench_type2, report_type2
from fuzzy_bench import report as fuzzy_report

from flexarm import (
    FlexibleJointArm,
    FuzzyAdaptiveController,
    LinearJoints,
    ReferenceModel,
    load_arm,
    simulate,
    square,
)
from flexarm.fuzzy import tables
from flexarm.metrics import evaluate
from flexarm.reproduction.reproduce import CONTROLLERS, PLANTS
from flexarm.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def nominal_plant(stiffness: float = 500.0) -> FlexibleJointArm:
    """The note's arm with linear joints k [N·m/rad] and J_m = 1 kg·m²."""
    return FlexibleJointArm(load_arm(), LinearJoints(stiffness, 1.0))


def bench_rhs(quick: bool) -> dict[str, Any]:
    """Microseconds of one right-hand side of the nominal fuzzy loop, and of its parts.

    The parts are timed alone at the same state (mid-side, t = 7 s): dynamics (the plant's
    accelerations), kinematics (``Arm.terms``, Pinocchio's pass included; Pinocchio alone
    beside it), fuzzy (the four lambdas), the rest of the controller, reference (the
    trajectory and the reference model) and bookkeeping (the rest: the Observation, the
    divergence test, slicing and concatenation).
    """
    import pinocchio as pin

    from flexarm.controllers.base import observation_row
    from flexarm.loop import Blocks, ClosedLoop

    plant = nominal_plant()
    run = simulate(plant, FuzzyAdaptiveController(), square(), duration=8.0)
    controller = FuzzyAdaptiveController().bind(plant, square())
    loop = ClosedLoop([Blocks(plant, controller, square(), ReferenceModel())])  # N = 1
    i = 700
    x = np.concatenate([run.q[i], run.dq[i], run.qm[i], run.dqm[i], run.y_ref[i]])
    t = float(run.t[i])
    T, X = np.array([t]), x[None]
    x_plant, z = x[:8], np.zeros((1, 0))
    stacked = loop.observation(T, X[:, :8], X[:, 8:12], loop.terms(X[:, :2], X[:, 2:4]))
    obs = observation_row(stacked, 0)
    tau = controller.law(stacked, z)[0][0]
    e_pos, e_vel = obs.y_ref[:2] - obs.arm.position, obs.y_ref[2:] - obs.arm.velocity
    arm, q, dq = plant.arm, x_plant[:2], x_plant[2:4]
    # many short timing runs: the best one is the least disturbed by other jobs
    number, repeat = (1000, 5) if quick else (2000, 30)

    def us(f: Any) -> float:
        return min(timeit.repeat(f, number=number, repeat=repeat)) / number * 1e6

    total = us(lambda: loop.derivative(T, X))
    parts = {
        "dynamics": us(lambda: plant.accelerations(obs.arm, x_plant, tau)),
        "kinematics": us(lambda: arm.terms(q, dq)),
        "fuzzy": us(lambda: controller.schedule.lambdas(e_pos, e_vel)),
        "controller_rest": us(lambda: controller.law(stacked, z)),
        "reference": us(lambda: loop.reference.derivative(X[:, 8:12], *loop.trajectory(T))),
    }
    parts["controller_rest"] -= parts["fuzzy"]
    parts["bookkeeping"] = total - sum(parts.values())
    return {
        "rhs_eval_us": total,
        "rhs_parts_us": parts,
        "pinocchio_all_terms_us": us(lambda: pin.computeAllTerms(arm.model, arm._data, q, dq)),
    }


def bench_nominal(repeat: int) -> dict[str, Any]:
    """The note's nominal 60 s fuzzy run: best wall time of ``repeat``, and its accuracy.

    The same run on the numpy fuzzy path (as without numba) alternates with it, so that
    the other jobs of the machine weigh on both alike.
    """
    plant = nominal_plant()
    walls, numpy_walls, result = [], [], None
    compiled = tables.kernel_module
    for _ in range(repeat):
        start = time.perf_counter()
        result = simulate(plant, FuzzyAdaptiveController(), square())
        walls.append(time.perf_counter() - start)
        tables.kernel_module = lambda: None  # type: ignore[assignment]
        try:
            start = time.perf_counter()
            simulate(plant, FuzzyAdaptiveController(), square())
            numpy_walls.append(time.perf_counter() - start)
        finally:
            tables.kernel_module = compiled  # type: ignore[assignment]
    assert result is not None
    tight = simulate(
        plant, FuzzyAdaptiveController(), square(), rtol=1e-9, atol=1e-11, method="DOP853"
    )
    wall = min(walls)
    return {
        "nominal_wall_numpy_fuzzy_s": min(numpy_walls),
        "nominal_wall_s": wall,
        "nominal_realtime_factor": 60.0 / wall,
        "nominal_rhs_evaluations": result.rhs_evaluations,
        "nominal_wall_per_evaluation_us": wall / result.rhs_evaluations * 1e6,
        "nominal_path_gap_vs_tight_m": float(
            np.max(np.linalg.norm(result.position - tight.position, axis=1))),
        "tight_rhs_evaluations": tight.rhs_evaluations,
    }


def bench_reproduce_runs(quick: bool) -> dict[str, Any]:
    """Each of the 9 runs of ``flexarm reproduce``: wall, evaluations, real-time factor.

    With ``quick`` the runs last 15 s (one side of the square) instead of 60 s.
    """
    rows = []
    for plant in PLANTS:
        for controller in CONTROLLERS:
            scenario = load_scenario(plant).with_controller(controller)
            if quick:
                scenario = scenario.with_values("simulation", duration=15.0)
            start = time.perf_counter()
            result, metrics = scenario.run()
            wall = time.perf_counter() - start
            rows.append({
                "run": f"{controller}/{plant}",
                "wall_s": wall,
                "simulation_wall_s": result.wall_time_s,
                "rhs_evaluations": result.rhs_evaluations,
                "realtime_factor": float(result.t[-1]) / wall,
                "wall_per_evaluation_us": wall / result.rhs_evaluations * 1e6,
                "overshoot_m": list(metrics.overshoot_per_corner_m),
            })
    return {"reproduce_runs": rows,
            "reproduce_runs_wall_s": sum(r["wall_s"] for r in rows)}


def bench_reproduce_command() -> dict[str, Any]:
    """Wall time of the whole command, figures included (a fresh process)."""
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "flexarm.cli", "reproduce", "--out", str(Path(tmp) / "x"),
             "--overwrite", "--no-sensitivity"],
            check=True, capture_output=True, cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)})
        return {"reproduce_wall_s": time.perf_counter() - start}


WORK_PRECISION = (("RK45", 1e-3), ("RK45", 1e-4), ("RK45", 1e-5), ("RK45", 1e-6),
                  ("DOP853", 1e-4), ("RK23", 1e-4), ("LSODA", 1e-4), ("LSODA", 1e-5))


def bench_work_precision(quick: bool) -> dict[str, Any]:
    """Integrators and tolerances (atol = rtol / 100) of the nominal fuzzy run.

    Error: the largest distance between the end-effector paths of the run and of a DOP853
    run at rtol 1e-10 (1e-8 with ``quick``), atol = rtol / 100.
    """
    plant = nominal_plant()
    ref_rtol = 1e-8 if quick else 1e-10
    start = time.perf_counter()
    ref = simulate(plant, FuzzyAdaptiveController(), square(), rtol=ref_rtol,
                   atol=ref_rtol / 100, method="DOP853")
    ref_wall = time.perf_counter() - start
    rows = []
    cases = WORK_PRECISION[:3] + WORK_PRECISION[4:5] if quick else WORK_PRECISION
    for method, rtol in cases:
        start = time.perf_counter()
        r = simulate(plant, FuzzyAdaptiveController(), square(), rtol=rtol, atol=rtol / 100,
                     method=method)
        wall = time.perf_counter() - start
        gap = float(np.max(np.linalg.norm(r.position - ref.position, axis=1)))
        rows.append({"method": method, "rtol": rtol, "rhs_evaluations": r.rhs_evaluations,
                     "wall_s": wall, "path_error_mm": gap * 1e3})
    return {"work_precision": rows,
            "work_precision_reference": {"method": "DOP853", "rtol": ref_rtol,
                                         "rhs_evaluations": ref.rhs_evaluations,
                                         "wall_s": ref_wall}}


def robustness_run(stiffness: float) -> dict[str, float]:
    """One run of the batch: the nominal fuzzy run with joint stiffness k [N·m/rad]."""
    result = simulate(nominal_plant(stiffness), FuzzyAdaptiveController(), square())
    metrics = evaluate(result, square())
    return {"stiffness": stiffness, "max_overshoot_m": max(metrics.overshoot_per_corner_m),
            "rms_path_error_m": metrics.rms_path_error_m,
            "rhs_evaluations": result.rhs_evaluations}


def bench_batch(quick: bool, workers: int = 2) -> dict[str, Any]:
    """A batch of robustness runs (k from 200 to 1000 N·m/rad) through a process pool.

    The pool is the fastest path for many independent runs of the same arm: each run
    keeps its own adaptive steps (so it is the same as alone), and the workers share
    nothing. The serial rate is measured on the first few runs for the ratio.
    """
    ks = np.linspace(200.0, 1000.0, 8 if quick else 64).tolist()
    serial = ks[:2] if quick else ks[:6]
    start = time.perf_counter()
    for k in serial:
        robustness_run(k)
    serial_rate = len(serial) / (time.perf_counter() - start)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        list(pool.map(robustness_run, ks[:workers]))  # start the workers
        start = time.perf_counter()
        rows = list(pool.map(robustness_run, ks))
        wall = time.perf_counter() - start
    return {
        "batch_runs": len(ks),
        "batch_workers": workers,
        "batch_wall_s": wall,
        "batch_runs_per_s": len(ks) / wall,
        "batch_serial_runs_per_s": serial_rate,
        "batch_overshoot_range_m": [min(r["max_overshoot_m"] for r in rows),
                                    max(r["max_overshoot_m"] for r in rows)],
    }


def _stiffness_tasks(count: int, duration: float = 20.0) -> list[dict[str, Any]]:
    """The sweep's payloads: nominal fuzzy runs, k = 100..1000 N·m/rad, ``duration`` s."""
    from flexarm.sweep.spec import SweepSpec
    from flexarm.sweep.variation import parse_variation
    from flexarm.sweep.worker import payload

    spec = SweepSpec(scenario=load_scenario("nominal"), controllers=("fuzzy",),
                     variations=(parse_variation(f"joints.stiffness=100:1000:{count}"),),
                     duration=duration)
    return [payload(r, False) for r in spec.runs()]


def bench_many(quick: bool) -> dict[str, Any]:
    """Many runs in one integration (flexarm.batch), side by side with one at a time."""
    import pinocchio as pin

    from flexarm.batch import Run, simulate_many
    from flexarm.loop import Blocks, ClosedLoop
    from flexarm.settings import SimulationSettings
    from flexarm.simulate import simulate
    from flexarm.sweep.runner import chunk_size
    from flexarm.sweep.worker import execute_run, execute_runs

    # one right-hand side per run inside a batch of 64, against the floor
    arm = load_arm()
    ks = np.linspace(200.0, 1000.0, 64)
    plants = [FlexibleJointArm(arm, LinearJoints(k, 1.0)) for k in ks]
    batch = ClosedLoop([Blocks(p, FuzzyAdaptiveController().bind(p, square()), square(),
                               ReferenceModel()) for p in plants])
    reference = simulate(nominal_plant(), FuzzyAdaptiveController(), square(), duration=8.0)
    i = 700
    row = np.concatenate([reference.q[i], reference.dq[i], reference.qm[i], reference.dqm[i],
                          reference.y_ref[i]])
    T, X = np.full(64, float(reference.t[i])), np.tile(row, (64, 1))
    X[:, 4:8] += np.linspace(-1e-3, 1e-3, 64)[:, None]  # 64 different states
    number, repeat = (100, 5) if quick else (300, 15)

    def us_per_run(f: Any) -> float:
        return min(timeit.repeat(f, number=number, repeat=repeat)) / number / 64 * 1e6

    terms = batch.derivative(T, X)  # warm
    pins = [(a.model, a._data) for a in batch.arms]
    q, dq = X[:, :2], X[:, 2:4]
    tm = batch.terms(q, dq)
    e_pos, e_vel = X[:, 8:10] - tm.position, X[:, 10:12] - tm.velocity
    schedule = batch.blocks[0].controller.schedule
    numbers: dict[str, Any] = {
        "batch_rhs_us_per_run": us_per_run(lambda: batch.derivative(T, X)),
        "batch_floor_pinocchio_us_per_run": us_per_run(
            lambda: [pin.computeAllTerms(m, d, a, b)
                     for (m, d), a, b in zip(pins, q, dq, strict=True)]),
        "batch_floor_fuzzy_us_per_run": us_per_run(lambda: schedule.lambdas(e_pos, e_vel)),
        "batch_terms_us_per_run": us_per_run(lambda: batch.terms(q, dq)),
    }
    del terms
    numbers["batch_floor_us_per_run"] = (numbers["batch_floor_pinocchio_us_per_run"]
                                         + numbers["batch_floor_fuzzy_us_per_run"])

    # the 100-run sweep's runs, one core: one at a time (execute_run, simulate) and in
    # the sweep's chunks (execute_runs); CPU time beside wall time (the machine is shared:
    # one pass of the single runs measured 133-188 ms of CPU a run from one process to the
    # next, so the two are timed in alternating rounds and the best round of each kept)
    tasks = _stiffness_tasks(100)
    single_tasks = tasks[:: (10 if quick else 4)]
    execute_runs(tasks[:2])  # warm
    chunk = chunk_size(len(tasks), 1)
    rounds = {
        "single": (single_tasks, lambda: [execute_run(t) for t in single_tasks]),
        "batch": (tasks, lambda: [o for k in range(0, len(tasks), chunk)
                                  for o in execute_runs(tasks[k : k + chunk])]),
    }
    best = {name: (math.inf, math.inf) for name in rounds}  # (wall, cpu) per run
    for _ in range(1 if quick else 3):
        for name, (runs_of, work) in rounds.items():
            wall, cpu = time.perf_counter(), time.process_time()
            outcomes = work()
            per_run = ((time.perf_counter() - wall) / len(runs_of),
                       (time.process_time() - cpu) / len(runs_of))
            best[name] = min(best[name], per_run)
            assert all(o["status"] == "done" for o in outcomes)
    numbers.update({
        "single_runs_per_s": 1.0 / best["single"][0],
        "batch_runs_per_s": 1.0 / best["batch"][0],
        "batch_chunk": chunk,
        "single_cpu_s_per_run": best["single"][1],
        "batch_cpu_s_per_run": best["batch"][1],
    })
    numbers["batch_vs_single"] = numbers["batch_runs_per_s"] / numbers["single_runs_per_s"]
    numbers["batch_vs_single_cpu"] = (numbers["single_cpu_s_per_run"]
                                      / numbers["batch_cpu_s_per_run"])

    # a run in a batch against the same run alone, and against a tight single run
    twenty = SimulationSettings(duration=20.0)
    runs = [Run(nominal_plant(k), FuzzyAdaptiveController(), square(), twenty)
            for k in np.linspace(100.0, 1000.0, 64)]
    together = simulate_many(runs, progress=False)
    picks = list(range(0, 64, 16 if quick else 7))
    deviation = 0.0
    for j in picks:
        alone = simulate_many([runs[j]], progress=False)[0].result
        assert alone is not None and together[j].result is not None
        deviation = max(deviation, float(np.max(np.linalg.norm(
            alone.position - together[j].result.position, axis=1))))
    tight_rtol = 1e-8 if quick else 1e-10
    gap = 0.0
    for j in picks[:: (2 if quick else 3)]:
        tight = simulate(runs[j].plant, runs[j].controller, square(), twenty, rtol=tight_rtol,
                         atol=tight_rtol / 100, method="DOP853")
        result = together[j].result
        assert result is not None
        gap = max(gap, float(np.max(np.linalg.norm(result.position - tight.position, axis=1))))
    numbers.update({"batch_max_deviation_m": deviation, "batch_vs_tight_max_m": gap,
                    "batch_vs_tight_rtol": tight_rtol})
    return numbers


#: The baselines of the commands' targets: `flexarm simulate` against the code before the
#: closed loop's redesign began (dc7c5b2), the perturbed sweep against the code before
#: perturbed runs were batched (35e0741).
SIMULATE_BASELINE, PERTURBED_BASELINE = "dc7c5b2", "35e0741"
SIMULATE_COMMAND = ["simulate", "--controller", "fuzzy", "--plant", "nominal"]
#: 100 runs of 60 s with a force of 5 N at 7.5 s and torque limits of 40 N·m.
PERTURBED_SCENARIO = ("[disturbance]\nforce = [0.0, -5.0]\nforce_time = 7.5\n"
                      "[actuators]\nsaturate = true\nlimit = 40.0\n")
PERTURBED_SWEEP = ["sweep", "--scenario", "perturbed.toml", "--controllers", "fuzzy", "--vary",
                   "joints.stiffness=300:700:100", "--workers", "2"]


def bench_commands() -> dict[str, Any]:
    """The whole ``flexarm simulate`` (best of 3) and perturbed ``flexarm sweep`` (100 runs)
    processes, this code and each baseline's back to back (fresh processes)."""
    numbers: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"": ROOT}
        for label, commit in (("simulate_baseline_", SIMULATE_BASELINE),
                              ("sweep_baseline_", PERTURBED_BASELINE)):
            trees[label] = Path(tmp) / commit
            trees[label].mkdir()
            archive = subprocess.run(["git", "archive", commit], cwd=ROOT, check=True,
                                     capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(trees[label])], input=archive, check=True)

        def wall(tree: Path, args: list[str]) -> float:
            env = {**os.environ, "PYTHONPATH": str(tree)}
            (Path(tmp) / "perturbed.toml").write_text(PERTURBED_SCENARIO, encoding="utf-8")
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "flexarm.cli", *args], check=True,
                           capture_output=True, cwd=tmp, env=env)
            return time.perf_counter() - start

        for label in ("", "simulate_baseline_"):
            numbers[f"{label}cli_simulate_wall_s"] = min(
                wall(trees[label], [*SIMULATE_COMMAND, "--out", f"{label}sim", "--overwrite"])
                for _ in range(3))
        for label in ("", "sweep_baseline_"):
            numbers[f"{label}perturbed_sweep_wall_s"] = wall(
                trees[label], [*PERTURBED_SWEEP, "--out", f"{label}sweep"])
    numbers["cli_simulate_ratio"] = (numbers["cli_simulate_wall_s"]
                                     / numbers["simulate_baseline_cli_simulate_wall_s"])
    numbers["perturbed_sweep_speedup"] = (numbers["sweep_baseline_perturbed_sweep_wall_s"]
                                          / numbers["perturbed_sweep_wall_s"])
    # the floor under `flexarm simulate`: a fresh process that only imports the libraries
    # the command needs (compiled kernel, figure), best of 3; and those on the command's
    # own path (the figure's are imported by its second process meanwhile,
    # flexarm.output.figure_process)
    for key, libraries in (
            ("cli_import_floor_s", "import numpy, pinocchio, numba, "
                                   "matplotlib.figure, matplotlib.backends.backend_agg"),
            ("cli_path_import_floor_s", "import numpy, pinocchio, numba")):
        floor = []
        for _ in range(3):
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", libraries], check=True)
            floor.append(time.perf_counter() - start)
        numbers[key] = min(floor)
    return numbers


#: The tune of the tuning-throughput target (docs/performance.md): the fuzzy law on the
#: note's arm over its three plants, 20 s runs, 24 trials, 2 workers.
TUNE_BASELINE = "35e0741"
TUNE_COMMAND = ["tune", "--scenario", "nominal", "--scenario", "soft", "--scenario",
                "nonlinear", "--param", "controller.output_gains.position=50:2000:log",
                "--param", "controller.kv=10:100:log", "--duration", "20", "--trials", "24",
                "--workers", "2"]


def bench_tune() -> dict[str, Any]:
    """``tune_trials_per_s``: the tune above, this code and TUNE_BASELINE's back to back.

    Trials per second as each command reports it (its trials over the time from the
    cluster's start-up to the last tell, start-up excluded).
    """
    numbers: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        baseline = Path(tmp) / TUNE_BASELINE
        baseline.mkdir()
        archive = subprocess.run(["git", "archive", TUNE_BASELINE], cwd=ROOT, check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(baseline)], input=archive, check=True)
        for label, tree in (("", ROOT), ("baseline_", baseline)):
            env = {**os.environ, "PYTHONPATH": str(tree)}
            done = subprocess.run([sys.executable, "-m", "flexarm.cli", *TUNE_COMMAND, "--out",
                                   f"{label}tune"], check=True, capture_output=True, text=True,
                                  cwd=tmp, env=env)
            found = re.search(r"(\d+) trials in ([\d.]+) s \(([\d.]+) trials/s\)", done.stderr)
            assert found, done.stderr[-2000:]
            numbers[f"{label}tune_trials_per_s"] = float(found[3])
            numbers[f"{label}tune_execution_s"] = float(found[2])
    numbers["tune_speedup"] = numbers["tune_trials_per_s"] / numbers["baseline_tune_trials_per_s"]
    return numbers


def bench_runtime(quick: bool) -> dict[str, Any]:
    """µs per ``ControllerRuntime.step`` of each shipped law; s per simulated s at a rate."""
    from flexarm.runtime import ControllerRuntime
    from flexarm.scenario import Scenario

    base = load_scenario("nominal")
    states, _ = base.with_values("simulation", duration=2.0, sample_rate=1000.0).run()
    x = np.hstack([states.q, states.dq, states.qm, states.dqm])
    out: dict[str, Any] = {"runtime_step_us": {}}
    for kind in ("fuzzy", "composite", "msac", "pd", "spong", "passive"):
        runtime = ControllerRuntime.from_scenario(base.with_controller(kind))
        best = math.inf
        for _ in range(2 if quick else 5):
            runtime.reset(x[0, :2], x[0, 4:6])
            clock = time.perf_counter()
            for k in range(x.shape[0]):
                runtime.step(k * 1e-3, x[k])
            best = min(best, (time.perf_counter() - clock) / x.shape[0])
        out["runtime_step_us"][kind] = best * 1e6
    duration = 0.25 if quick else 1.0
    for rate in (1000.0, 8000.0):
        for engine in ("flexarm", "mujoco"):
            scenario = Scenario({**base.data, "control": {"rate": rate},
                                 "simulation": {"duration": duration, "engine": engine}},
                                base.source)
            scenario.run()  # compiled and warm
            clock = time.perf_counter()
            scenario.run()
            out[f"sampled_{engine}_{rate:.0f}hz_s_per_s"] = (time.perf_counter() - clock) / duration
    # with a delay the samples fall inside the pieces (flexarm.sampled): 1 kHz, 0.5 ms
    scenario = Scenario({**base.data, "control": {"rate": 1000.0, "delay": 5e-4},
                         "simulation": {"duration": duration}}, base.source)
    clock = time.perf_counter()
    scenario.run()
    out["sampled_flexarm_1000hz_delay_s_per_s"] = (time.perf_counter() - clock) / duration
    return out


def machine() -> dict[str, Any]:
    """What the numbers were measured on, and how loaded it was."""
    import pinocchio
    import scipy

    try:
        import numba

        numba_version = numba.__version__
    except ImportError:
        numba_version = None
    return {"cpus": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__,
            "pinocchio": pinocchio.__version__, "numba": numba_version,
            "load_average_start": list(os.getloadavg())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="CI-sized: fewer repetitions, 15 s reproduce runs, 8 batch runs")
    parser.add_argument("--json", type=Path, help="also write the numbers to this file")
    args = parser.parse_args()
    quick = args.quick
    numbers: dict[str, Any] = {"quick": quick, "machine": machine()}
    numbers.update(bench_fuzzy(quick))
    print("\n".join(fuzzy_report(numbers)))
    numbers.update(bench_type2(quick))
    print("\n".join(report_type2(numbers)))

    numbers.update(bench_rhs(quick))
    print(f"\none right-hand side of the nominal fuzzy loop: {numbers['rhs_eval_us']:.1f} us "
          f"(Pinocchio's computeAllTerms alone: {numbers['pinocchio_all_terms_us']:.2f} us)")
    for part, us in numbers["rhs_parts_us"].items():
        print(f"  {part:<16} {us:6.2f} us  {us / numbers['rhs_eval_us']:5.0%}")

    numbers.update(bench_nominal(2 if quick else 9))
    print(f"\nnominal 60 s fuzzy run: {numbers['nominal_wall_s']:.3f} s wall, real-time factor "
          f"{numbers['nominal_realtime_factor']:.0f}, {numbers['nominal_rhs_evaluations']} "
          f"evaluations ({numbers['nominal_wall_per_evaluation_us']:.0f} us of wall each, "
          f"sampling included); path within {numbers['nominal_path_gap_vs_tight_m'] * 1e3:.3f}"
          " mm of a rtol 1e-9 DOP853 run")
    print(f"  the same run on the numpy fuzzy fallback (no numba): "
          f"{numbers['nominal_wall_numpy_fuzzy_s']:.3f} s")

    numbers.update(bench_reproduce_runs(quick))
    print(f"\nthe 9 runs of flexarm reproduce{' (15 s each)' if quick else ''}:")
    print(f"  {'run':<18} {'wall [s]':>9} {'evals':>7} {'x real time':>12} {'us/eval':>8}")
    for r in numbers["reproduce_runs"]:
        print(f"  {r['run']:<18} {r['wall_s']:9.2f} {r['rhs_evaluations']:7d} "
              f"{r['realtime_factor']:12.0f} {r['wall_per_evaluation_us']:8.0f}")
    print(f"  {'all 9':<18} {numbers['reproduce_runs_wall_s']:9.2f}")
    if not quick:
        numbers.update(bench_reproduce_command())
        print(f"  flexarm reproduce --no-sensitivity (figures included, fresh process): "
              f"{numbers['reproduce_wall_s']:.1f} s")

    numbers.update(bench_work_precision(quick))
    ref = numbers["work_precision_reference"]
    print(f"\nwork-precision, nominal fuzzy run (reference {ref['method']} rtol {ref['rtol']:g}, "
          f"{ref['rhs_evaluations']} evaluations, {ref['wall_s']:.1f} s):")
    print(f"  {'method':<7} {'rtol':>6} {'evals':>7} {'wall [s]':>9} {'path error [mm]':>16}")
    for r in numbers["work_precision"]:
        print(f"  {r['method']:<7} {r['rtol']:6.0e} {r['rhs_evaluations']:7d} {r['wall_s']:9.3f} "
              f"{r['path_error_mm']:16.4f}")

    numbers.update(bench_batch(quick))
    print(f"\nbatch: {numbers['batch_runs']} robustness runs (k = 200..1000 N·m/rad) over "
          f"{numbers['batch_workers']} processes: {numbers['batch_runs_per_s']:.2f} runs/s "
          f"({numbers['batch_serial_runs_per_s']:.2f} runs/s in one process)")

    numbers.update(bench_many(quick))
    print(f"\nmany runs in one integration (flexarm.batch):\n"
          f"  one right-hand side per run in a batch of 64: "
          f"{numbers['batch_rhs_us_per_run']:.2f} us (single run: {numbers['rhs_eval_us']:.1f}"
          f" us); floor {numbers['batch_floor_us_per_run']:.2f} us = Pinocchio "
          f"{numbers['batch_floor_pinocchio_us_per_run']:.2f} + fuzzy "
          f"{numbers['batch_floor_fuzzy_us_per_run']:.2f} (Arm terms in the loop "
          f"{numbers['batch_terms_us_per_run']:.2f}); "
          f"{numbers['batch_rhs_us_per_run'] / numbers['batch_floor_us_per_run']:.2f}x the floor")
    print(f"  the 100-run stiffness sweep's runs (20 s), one core: one at a time "
          f"{numbers['single_runs_per_s']:.2f} runs/s, in chunks of {numbers['batch_chunk']} "
          f"{numbers['batch_runs_per_s']:.2f} runs/s: batch_vs_single "
          f"{numbers['batch_vs_single']:.2f} (CPU time "
          f"{numbers['batch_vs_single_cpu']:.2f})")
    print(f"  a run in a batch of 64 against the same run alone: "
          f"{numbers['batch_max_deviation_m']:.3g} m (target <= 1e-9); against a tight "
          f"(rtol {numbers['batch_vs_tight_rtol']:g}) run: "
          f"{numbers['batch_vs_tight_max_m'] * 1e3:.4f} mm (target < 1 mm)")
    if not quick:
        numbers.update(bench_commands())
        print(f"  flexarm {' '.join(SIMULATE_COMMAND)}: {numbers['cli_simulate_wall_s']:.2f} s, "
              f"{SIMULATE_BASELINE} {numbers['simulate_baseline_cli_simulate_wall_s']:.2f} s: "
              f"{numbers['cli_simulate_ratio']:.2f}x (target <= 0.6; importing its libraries "
              f"alone: {numbers['cli_import_floor_s']:.2f} s)")
        print(f"  the perturbed 100-run sweep: {numbers['perturbed_sweep_wall_s']:.1f} s, "
              f"{PERTURBED_BASELINE} {numbers['sweep_baseline_perturbed_sweep_wall_s']:.1f} s: "
              f"{numbers['perturbed_sweep_speedup']:.2f}x (target >= 5)")
    if not quick:
        numbers.update(bench_tune())
        print(f"\nthe 24-trial, three-plant tune (20 s runs, 2 workers): "
              f"{numbers['tune_trials_per_s']:.2f} trials/s, {TUNE_BASELINE} "
              f"{numbers['baseline_tune_trials_per_s']:.2f} trials/s: "
              f"{numbers['tune_speedup']:.2f}x (target >= 4)")
    numbers.update(bench_runtime(quick))
    print("\ncontrollers at a rate: one ControllerRuntime.step [us] (a 1 kHz loop has 1000):")
    for kind, us in numbers["runtime_step_us"].items():
        print(f"  {kind:<10} {us:7.1f}")
    for engine in ("flexarm", "mujoco"):
        print(f"  the nominal fuzzy run on {engine:<7}: "
              f"{numbers[f'sampled_{engine}_1000hz_s_per_s']:.2f} s per simulated s at 1 kHz, "
              f"{numbers[f'sampled_{engine}_8000hz_s_per_s']:.2f} at 8 kHz")
    print(f"  on flexarm at 1 kHz with 0.5 ms of delay: "
          f"{numbers['sampled_flexarm_1000hz_delay_s_per_s']:.2f} s per simulated s")
    numbers["machine"]["load_average_end"] = list(os.getloadavg())
    print(f"\nload average (1, 5, 15 min): start {numbers['machine']['load_average_start']}, "
          f"end {numbers['machine']['load_average_end']} on {os.cpu_count()} cores")
    if args.json:
        args.json.write_text(json.dumps(numbers, indent=2) + "\n")


if __name__ == "__main__":
    main()
