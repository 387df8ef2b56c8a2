"""A fair controller benchmark: ``flexarm benchmark`` and :func:`flexarm.benchmark.benchmark`.

Every controller is tuned with the same budget, seed, objective and search ranges on
training plants, then judged, beside its printed gains, on held-out conditions with 95 %
intervals (docs/benchmark.md).

* :mod:`.arms`: the four arms and their default paths;
* :mod:`.plan`: the controllers, their tuned gains, training plants, held-out conditions;
* :mod:`.stats`: a cell's mean and interval, comparisons and their wording;
* :mod:`.runner`: the tunes and the evaluation on one Dask cluster, resumable;
* :mod:`.report`: ``results.json``, ``report.md``, ``index.html``, ``best/``, figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any


def benchmark(
    out: str | Path,
    arms: Sequence[Any] | None = None,
    controllers: Sequence[str] | None = None,
    budget: int | None = None,
    draws: int | None = None,
    quick: bool = False,
    seed: int = 0,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) a benchmark into ``out`` (``flexarm benchmark`` as a call).

    Args:
        out: the folder (its stores, outputs and figures); running again resumes.
        arms: names of :data:`~flexarm.benchmark.arms.ARMS`, scenario files or Scenario
            objects (default all four; ``quick``: the note's arm).
        controllers: labels of :func:`~flexarm.benchmark.plan.entries` (default every
            registered law and ``fuzzy-type2``).
        budget: trials of every tune (default 32; ``quick``: 4).
        draws: draws of every held-out condition (default 4; ``quick``: 2).
        quick: the small defaults above, for CI and a first look.
        seed: the tunes' sampler seed and the joints' draws' (the noise seed is the
            draw's number).
        workers: local Dask worker processes (default one per core).
        scheduler: an existing Dask scheduler's address instead.
        progress: progress bars with the phase on stderr.

    Returns:
        The data of ``results.json``.
    """
    from flexarm.benchmark.runner import make_spec, run_benchmark

    spec = make_spec(arms, controllers, budget, draws, quick, seed)
    return run_benchmark(spec, Path(out), workers=workers, scheduler=scheduler,
                         progress=progress)


__all__ = ["benchmark"]
