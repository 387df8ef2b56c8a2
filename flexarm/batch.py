"""Many runs integrated together: :func:`simulate_many`.

A robustness study, a Monte-Carlo sweep or a tuning loop is made of many runs of the same
kind of closed loop. One run's right-hand side costs tens of µs, most of it Python paid
once per evaluation; evaluated together on the rows of one
:class:`~flexarm.loop.ClosedLoop`, that overhead is paid once per batch
(docs/performance.md has the numbers).

Each run keeps its own integration (:mod:`flexarm.integrate`: its own steps, pieces,
tolerances and samples), and every operation on the rows is row by row, so a run gives
the same numbers alone (:func:`~flexarm.simulate.simulate`) and among any others, bit for
bit (tested), with its noise, disturbances and limits too. A run that fails (diverges,
exceeds its budget, its law raises) fails alone: its :class:`Outcome` carries the error.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from flexarm.arm import Arm
from flexarm.drive import STIFF_METHOD, Outcome, Prepared, integrate
from flexarm.errors import FlexarmError, SimulationError
from flexarm.ik import check_reachable
from flexarm.loop import batch_key
from flexarm.simulate import Run, prepare, separately
from flexarm.stacking import same_trajectory
from flexarm.trajectory import Trajectory


def simulate_many(
    runs: Sequence[Run],
    *,
    detect_stiffness: bool = True,
    progress: bool = True,
) -> list[Outcome]:
    """Simulate many runs, integrating the compatible ones together (module docstring).

    Runs are integrated together when their loops are of one kind
    (:func:`flexarm.loop.batch_key`: the controller's class and state size, the joint
    model's kind, the reference form, n, the task rows, the motor coupling, and either
    all have sensor noise or none has; disturbances and limits mix freely) and their
    method is RK45; a run under another method is integrated alone by scipy, as
    :func:`~flexarm.simulate.simulate` integrates it.

    Args:
        runs: the runs.
        detect_stiffness: move a run that the stiffness test finds stiff to LSODA (as
            :func:`~flexarm.simulate.simulate` does; False keeps it under RK45).
        progress: a progress bar (tqdm) of finished runs on stderr; ``False`` for none.

    Returns:
        One :class:`Outcome` per run, in order. Never raises for a run's failure: the
        outcome carries the error.
    """
    outcomes: list[Outcome | None] = [None] * len(runs)
    bar = _progress_bar(len(runs)) if progress else None

    def done(i: int, outcome: Outcome) -> None:
        outcomes[i] = outcome
        if bar is not None:
            bar.update(1)

    checked: list[tuple[Arm, Trajectory, float, np.ndarray]] = []

    def reachable(arm: Arm, trajectory: Trajectory, seed: np.ndarray,
                  singularity_margin: float) -> None:
        # one check per arm, trajectory and start branch of the batch, not per run: each
        # run builds its own arm, equal in its Pinocchio model (200 inverse kinematics,
        # 0.13 s on the note's arm: more than a 20 s run costs in a batch)
        for a, t, s, q in checked:
            if ((a is arm or (a.frame_id == arm.frame_id and a.model == arm.model))
                    and same_trajectory(t, trajectory) and s == singularity_margin
                    and np.array_equal(q, seed)):
                return
        check_reachable(arm, trajectory, seed=seed, singularity_margin=singularity_margin)
        checked.append((arm, trajectory, singularity_margin, np.asarray(seed)))

    groups: dict[tuple[Any, ...], list[tuple[int, Prepared]]] = {}
    for i, run in enumerate(runs):
        try:
            prepared = prepare(run, reachable)
        except Exception as exc:  # noqa: BLE001 - a run's failure is its outcome
            error = exc if isinstance(exc, FlexarmError) else SimulationError(
                f"setting up the run raised {type(exc).__name__}: {exc}")
            method = (getattr(run.settings, "method", None)
                      or getattr(run.controller, "integration_method", "RK45"))
            done(i, Outcome(None, error, str(method), False, "setup"))
            continue
        if prepared.method != "RK45":
            done(i, separately(prepared))
            continue
        key = (*batch_key(prepared.blocks), prepared.problem.y0.size)
        groups.setdefault(key, []).append((i, prepared))
    for members in groups.values():
        positions = [i for i, _ in members]

        def member_done(k: int, outcome: Outcome, positions: list[int] = positions) -> None:
            done(positions[k], outcome)

        integrate([p for _, p in members], member_done, detect_stiffness)
    if bar is not None:
        bar.close()
    assert all(o is not None for o in outcomes), "a run without an outcome"
    return [o for o in outcomes if o is not None]


def _progress_bar(total: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc="simulate_many", file=sys.stderr)


__all__ = ["Outcome", "Run", "STIFF_METHOD", "simulate_many"]
