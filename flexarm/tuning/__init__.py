"""Robust gain tuning for any arm: ``flexarm tune`` and :func:`flexarm.tune` (docs/tuning.md).

* :mod:`.scaling`: the rule that carries the note's gains to another arm and path;
* :mod:`.spec`: what a tune is (scenarios, parameter ranges, objective, aggregate);
* :mod:`.runner`: the Optuna study in ``DIR/study.journal``, batches of trials on Dask,
  resumable;
* :mod:`.report`: ``best/NAME.toml``, ``trials.csv``, ``report.md``, the figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flexarm.tuning.runner import TuneResult, run_tune
from flexarm.tuning.scaling import Scales, scaled_gains, scales
from flexarm.tuning.spec import Objective, ParamRange, TuneSpec, parse_objective, parse_param


def tune(
    scenarios: Sequence[Any],
    params: Any,
    *,
    out: str | Path,
    objective: str | Objective | None = None,
    trials: int = 50,
    aggregate: str = "worst",
    torque_limit: float | None = None,
    min_coverage: float | None = None,
    duration: float | None = None,
    controller: str | None = None,
    seed: int = 0,
    sampler: str = "tpe",
    workers: int | None = None,
    scheduler: str | None = None,
    batch: int | None = None,
    progress: bool = True,
) -> TuneResult:
    """Tune parameters of one or several scenarios at once (``flexarm tune`` as a call).

    Args:
        scenarios: :class:`~flexarm.scenario.Scenario` objects, built-in names
            (``"nominal"``) or TOML paths; each trial runs on all of them.
        params: the ranges: ``{"controller.kv": (10, 100, "log"), ...}``, or
            ``"PATH=LOW:HIGH[:log]"`` strings, or :class:`ParamRange` objects.
        out: the folder of the study (``study.journal``) and the outputs; running again
            with the same definition resumes.
        objective: a metric of ``metrics.json`` (default ``rms_path_error_m``) or
            ``"target:METRIC=VALUE,..."``.
        trials: finished trials the study should have.
        aggregate: ``"worst"`` or ``"mean"`` over the scenarios.
        torque_limit: peak |τ| [N·m] above which a trial is infeasible.
        min_coverage: ``path_coverage`` [-] below which a trial is infeasible.
        duration: simulated time of every run [s] (default each scenario's).
        controller: run every scenario with this controller kind (default its own).
        seed: the sampler's seed.
        sampler: ``"tpe"`` or ``"random"``.
        workers: local Dask worker processes (default one per core).
        scheduler: an existing Dask scheduler's address instead.
        batch: trials asked and evaluated at once (default 8, whatever the cluster:
            the same tune asks the same points on any number of workers).
        progress: a progress bar (trials done, best so far) and a summary on stderr;
            ``False`` for none.

    Returns:
        The :class:`TuneResult`: the study, the best parameters and value, the best
        scenarios (``result.best_scenarios[i].run()`` reproduces the recorded metrics).
    """
    from flexarm.tuning.spec import make_spec

    spec = make_spec(scenarios, params, objective=objective, aggregate=aggregate,
                     torque_limit=torque_limit, min_coverage=min_coverage, duration=duration,
                     controller=controller, seed=seed, sampler=sampler)
    return run_tune(spec, Path(out), trials, workers=workers, scheduler=scheduler,
                    progress=progress, batch=batch)


__all__ = [
    "Objective",
    "ParamRange",
    "Scales",
    "TuneResult",
    "TuneSpec",
    "parse_objective",
    "parse_param",
    "run_tune",
    "scaled_gains",
    "scales",
    "tune",
]
