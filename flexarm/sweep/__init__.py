"""Robustness sweeps: grids and Monte-Carlo designs over scenario parameters, on Dask.

The note tests robustness at two stiffnesses (k = 500 and 200 N·m/rad) and one nonlinear
joint model; a sweep maps a metric over any numeric scenario parameter, for every
controller, on a local Dask cluster or an existing one (docs/sweeps.md). The flow:

* :mod:`.spec`: what runs (the variations, the design, stable run ids);
* :mod:`.worker`: the Dask task (one whole run, plain data in and out);
* :mod:`.cluster`: where it runs (a local cluster, or a scheduler's address);
* :mod:`.store`: the results store ``DIR/results.sqlite`` (resumable, never half-written);
* :mod:`.runner`: running or resuming a sweep;
* :mod:`.report`: plots and summaries; :mod:`.results`: the stored runs as one object
  (tables, figures, pandas, a notebook's display); :mod:`flexarm.cli.sweep`:
  ``flexarm sweep`` and ``sweep-report``.

Dask (``dask[distributed]``, a core dependency) is imported only to run a sweep.
"""

from flexarm.sweep.cluster import ClusterError, open_cluster
from flexarm.sweep.report import write_report
from flexarm.sweep.results import SweepResults, load_results
from flexarm.sweep.runner import SweepSummary, run_sweep, timeseries_path
from flexarm.sweep.spec import Run, SweepSpec, check_path, numeric_parameters
from flexarm.sweep.store import ResultStore, RunRecord
from flexarm.sweep.variation import DISTRIBUTIONS, Distribution, Grid, parse_variation

__all__ = [
    "DISTRIBUTIONS",
    "ClusterError",
    "Distribution",
    "Grid",
    "ResultStore",
    "Run",
    "RunRecord",
    "SweepResults",
    "SweepSpec",
    "SweepSummary",
    "check_path",
    "load_results",
    "numeric_parameters",
    "open_cluster",
    "parse_variation",
    "run_sweep",
    "timeseries_path",
    "write_report",
]
