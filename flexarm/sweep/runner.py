"""Running a sweep: skip what is stored, send the rest to Dask, store results as they arrive.

One Dask task is a chunk of whole runs integrated together
(:func:`flexarm.sweep.worker.execute_runs`, :func:`flexarm.batch.simulate_many`; a run's
numbers do not depend on its chunk). The chunk size is chosen by measurement
(:func:`chunk_size`, docs/performance.md). The client records every result in
``DIR/results.sqlite`` the moment it arrives (one transaction per
run, :mod:`flexarm.sweep.store`); with ``keep_timeseries`` it first writes the run's time
series to ``DIR/timeseries/<id>.csv`` (atomically), so a stored row always has its file.

Resuming is re-running: runs whose id is stored as done are skipped, failed ones too
unless ``retry_failed``. A kill at any moment loses at most the runs in flight (the chunks
being run, at most :data:`MAX_CHUNK` runs per worker thread). One sweep
at a time may write a folder (``DIR/.lock``, released by the OS even on ``kill -9``).
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexarm.errors import ExportError
from flexarm.output.results import write_columns
from flexarm.sweep.cluster import ClusterError, Connection, check_cluster_choice, open_cluster
from flexarm.sweep.spec import Run, SweepSpec
from flexarm.sweep.store import ResultStore, RunRecord
from flexarm.sweep.worker import execute_runs, payload

TIMESERIES_FOLDER = "timeseries"
_POLL_S = 0.05  # how often the client looks for finished runs [s]
_RUNNING_POLL_S = 0.5  # how often it asks the scheduler what is running [s]
_KEY_PREFIX = "flexarm-runs-"
#: The largest chunk of runs one task integrates together: a larger chunk shares the
#: batch's fixed cost per step attempt and per right-hand side, but beyond 128 nothing
#: is gained (measured: docs/performance.md, "Chunk size"), a kill loses more runs and the
#: last chunks balance worse over the workers.
MAX_CHUNK = 128


def chunk_size(runs: int, threads: int, largest: int = MAX_CHUNK) -> int:
    """Runs per task: at most ``largest``, the same number of chunks on every thread.

    ``threads x ceil(runs / (threads x largest))`` chunks of equal size, so that the
    workers finish together (400 runs on 2 threads: 4 chunks of 100).
    """
    threads = max(threads, 1)
    chunks = threads * -(-runs // (threads * largest))
    return max(1, -(-runs // max(chunks, 1)))


@dataclass(frozen=True)
class SweepSummary:
    """What one invocation of a sweep did.

    Attributes:
        total: runs in the sweep's design.
        skipped_done: runs already done in the store, not run again.
        skipped_failed: runs failed in the store, not retried (no ``retry_failed``).
        done: runs that succeeded in this invocation.
        failed: runs that failed in this invocation.
        cluster: the cluster they ran on (empty if nothing ran).
        startup_s: time to start or reach the cluster [s].
        execution_s: time from the first submission to the last stored result [s].
    """

    total: int
    skipped_done: int
    skipped_failed: int
    done: int
    failed: int
    cluster: str
    startup_s: float
    execution_s: float

    @property
    def ran(self) -> int:
        """Runs executed in this invocation."""
        return self.done + self.failed

    @property
    def throughput(self) -> float:
        """Runs per second of execution (0 if nothing ran) [1/s]."""
        return self.ran / self.execution_s if self.execution_s > 0 else 0.0


@contextlib.contextmanager
def folder_lock(folder: Path, what: str = "sweep") -> Iterator[None]:
    """An exclusive lock on ``folder/.lock`` for this process (advisory, POSIX only).

    ``what`` names the holder in the message (``"sweep"``, ``"tune"``).
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: no lock
        yield
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle = open(folder / ".lock", "a+")  # noqa: SIM115 - held for the whole block
    except OSError as exc:
        raise ExportError(f"cannot create the results folder {folder}: {exc}") from exc
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ExportError(
                f"{folder} is in use by another {what}; wait for it or choose another --out"
            ) from None
        yield
    finally:
        handle.close()


def _remove_stale_temporaries(folder: Path) -> None:
    """Temporary time-series files left by a killed sweep (we hold the folder's lock)."""
    for stale in (folder / TIMESERIES_FOLDER).glob(".*.tmp"):
        with contextlib.suppress(OSError):
            stale.unlink()


def timeseries_path(folder: Path, run_id: str) -> Path:
    """Where a run's time series is kept: ``folder/timeseries/<id>.csv``."""
    return Path(folder) / TIMESERIES_FOLDER / f"{run_id}.csv"


def _record(run: Run, outcome: dict[str, Any]) -> RunRecord:
    metrics = outcome.get("metrics")
    return RunRecord(
        id=run.id, seq=run.seq, controller=run.controller, parameters=run.values,
        status=outcome["status"], metrics=None if metrics is None else _json(metrics),
        error=outcome.get("error"), traceback=outcome.get("traceback"),
        worker=outcome.get("worker"), started_at=outcome.get("started_at"),
        finished_at=outcome.get("finished_at"), elapsed_s=outcome.get("elapsed_s"),
    )


def _json(text: str) -> dict[str, Any]:
    return dict(json.loads(text))


#: How the error of a run lost with its worker begins (not the run's own failure).
LOST = "the task was lost"


def lost_outcome(run: Run, future: Any) -> dict[str, Any]:
    """The outcome of a task Dask could not run (its worker died, ...)."""
    try:
        exc = future.exception()
        error = f"{type(exc).__name__}: {exc}"
    except Exception as other:  # cancelled futures raise here
        error = f"{type(other).__name__}: {other}"
    return {"status": "failed", "metrics": None, "error": f"{LOST}: {error}",
            "worker": None}


def run_sweep(
    spec: SweepSpec,
    out: Path,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    keep_timeseries: bool = False,
    progress: bool = True,
) -> SweepSummary:
    """Run (or resume) a sweep on Dask, storing every run in ``out/results.sqlite``.

    Args:
        spec: the sweep.
        out: results folder (created if needed); it holds one sweep.
        workers: local worker processes (default one per core); without ``scheduler``.
        scheduler: address of an existing Dask scheduler (``tcp://HOST:PORT``).
        retry_failed: run again the runs stored as failed.
        keep_timeseries: write each run's time series to ``out/timeseries/<id>.csv``
            (for the runs executed in this invocation).
        progress: a progress bar (and one line of plan and summary) on stderr; ``False``
            for none.

    Returns:
        What this invocation did.

    Raises:
        ExportError: ``out`` holds another sweep, is locked by a running sweep, or
            cannot be written.
        ClusterError: the cluster cannot be started or reached, or was lost.
        KeyboardInterrupt: Ctrl-C; the runs stored so far are kept and the cluster (if
            local) is shut down.
    """
    if workers is not None and scheduler is None and workers < 1:
        raise ClusterError(f"--workers must be >= 1, got {workers}")
    check_cluster_choice(workers, scheduler)
    out = Path(out)
    runs = spec.runs()
    created = not out.exists()
    try:
        with folder_lock(out), ResultStore(out) as store:
            return _run_in(spec, runs, out, store, workers, scheduler, retry_failed,
                           keep_timeseries, progress)
    except ExportError:
        if created:  # a sweep that could not even create its store leaves nothing
            _remove_lock_only_folder(out)
        raise


def _remove_lock_only_folder(folder: Path) -> None:
    """Remove ``folder`` if it holds nothing but the (released) ``.lock``."""
    with contextlib.suppress(OSError):
        if [p.name for p in folder.iterdir()] == [".lock"]:
            (folder / ".lock").unlink()
            folder.rmdir()


def _run_in(
    spec: SweepSpec, runs: list[Run], out: Path, store: ResultStore, workers: int | None,
    scheduler: str | None, retry_failed: bool, keep_timeseries: bool, progress: bool,
) -> SweepSummary:
    """The body of :func:`run_sweep`, with the folder locked and the store open."""
    store.bind(spec.definition())
    _remove_stale_temporaries(out)
    stored = store.statuses()
    skipped_done = sum(stored.get(r.id) == "done" for r in runs)
    skipped_failed = 0 if retry_failed else sum(stored.get(r.id) == "failed" for r in runs)
    todo = [r for r in runs if stored.get(r.id) is None
            or (retry_failed and stored[r.id] == "failed")]
    if progress:
        hint = " (--retry-failed reruns them)" if skipped_failed else ""
        _say(f"sweep: {len(runs)} runs ({spec.design} design); {skipped_done} done, "
             f"{skipped_failed} failed kept{hint}, {len(todo)} to run")
    if not todo:
        return SweepSummary(len(runs), skipped_done, skipped_failed, 0, 0, "", 0.0, 0.0)
    start = time.perf_counter()
    with open_cluster(workers, scheduler) as connection:
        startup = time.perf_counter() - start
        if progress:
            _say(f"sweep: running on {connection.description} ({connection.threads} at a time)")
        done, failed, execution = store_runs(connection, split(todo, connection.threads),
                                             lambda run: (store, out), keep_timeseries,
                                             progress)
    summary = SweepSummary(len(runs), skipped_done, skipped_failed, done, failed,
                           connection.description, startup, execution)
    if progress:
        _say(f"sweep: {done} done, {failed} failed in {execution:.1f} s "
             f"({summary.throughput:.2f} runs/s) -> {out / 'results.sqlite'}")
    return summary


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def split(todo: list[Run], threads: int, largest: int = MAX_CHUNK) -> list[list[Run]]:
    """``todo`` in consecutive chunks of :func:`chunk_size` runs."""
    size = chunk_size(len(todo), threads, largest)
    return [todo[k : k + size] for k in range(0, len(todo), size)]


#: Where a run is stored: its store and the folder of its time series.
Place = Callable[[Run], tuple[ResultStore, Path]]


def store_runs(
    connection: Connection, chunks: list[list[Run]], place: Place,
    keep_timeseries: bool | set[str], progress: bool, label: str = "sweep",
) -> tuple[int, int, float]:
    """Submit the chunks in order, store results as they come; returns (done, failed, s).

    ``place``: each run's store and time-series folder (a sweep has one; a benchmark one
    per arm and controller, all its chunks in one pool so that no worker waits for
    another's last chunk); ``keep_timeseries``: for every run, or for the runs whose ids
    are in the set (the benchmark keeps one draw's); ``label``: the progress bar's name.
    """
    from distributed import as_completed
    from tqdm import tqdm

    client = connection.client
    clock = time.perf_counter()
    pending: dict[Any, list[Run]] = {}
    total = sum(len(chunk) for chunk in chunks)
    bar = tqdm(total=total, unit="run", desc=label, file=sys.stderr, disable=not progress,
               dynamic_ncols=True)
    done = failed = 0
    try:
        for chunk in chunks:
            keep = [keep_timeseries if isinstance(keep_timeseries, bool)
                    else run.id in keep_timeseries for run in chunk]
            tasks = [payload(run, k) for run, k in zip(chunk, keep, strict=True)]
            future = client.submit(execute_runs, tasks,
                                   key=f"{_KEY_PREFIX}{chunk[0].id}-{len(chunk)}", pure=False)
            pending[future] = chunk
        finished = as_completed(list(pending), loop=client.loop)
        sizes = {f.key: len(chunk) for f, chunk in pending.items()}
        widest = max(sizes.values(), default=0)
        last_poll, running, left = 0.0, 0, total
        while pending:
            batch = finished.next_batch(block=False)
            stored = 0
            for future in batch:
                chunk = pending.pop(future)
                if future.status == "finished":
                    try:
                        outcomes = future.result()
                    except OSError as exc:  # CommClosedError: the scheduler went away
                        raise ClusterError(
                            f"lost {connection.description} while fetching runs "
                            f"{chunk[0].id}.. ({type(exc).__name__}); the runs stored so far "
                            "are kept: run the same command again to resume"
                        ) from exc
                elif future.status == "cancelled" and connection.external:
                    raise ClusterError(
                        f"lost {connection.description} (run {chunk[0].id} was cancelled); the "
                        "runs stored so far are kept: run the same command again to resume"
                    )
                else:
                    outcomes = [lost_outcome(run, future) for run in chunk]
                for run, outcome in zip(chunk, outcomes, strict=True):
                    store, out = place(run)
                    series = outcome.get("timeseries")
                    if series is not None:
                        write_columns(
                            series["columns"], series["table"], timeseries_path(out, run.id)
                        )
                    store.record(_record(run, outcome))
                    if outcome["status"] == "done":
                        done += 1
                    else:
                        failed += 1
                stored += len(chunk)
                future.release()
            left -= stored
            now = time.perf_counter()
            if progress and (batch or now - last_poll > _RUNNING_POLL_S):
                if now - last_poll > _RUNNING_POLL_S:
                    running = _running(client, sizes)
                    last_poll = now
                bar.set_postfix_str(  # a worker holds more tasks than it runs at once
                    f"done {done}, failed {failed}, running "
                    f"{min(running, left, connection.threads * widest)}",
                    refresh=False,
                )
                bar.update(stored)
            if not batch:
                time.sleep(_POLL_S)
        return done, failed, time.perf_counter() - clock
    finally:
        bar.close()
        if pending and connection.external:
            with contextlib.suppress(Exception):
                client.cancel(list(pending), force=True)


def _running(client: Any, sizes: dict[str, int]) -> int:
    """How many of our runs the scheduler has assigned to workers right now.

    ``sizes``: the runs of each of our tasks, by key.
    """
    try:
        processing = client.processing()
    except Exception:  # the count is informative only
        return 0
    return sum(sizes.get(key, 0) for tasks in processing.values() for key in tasks)
