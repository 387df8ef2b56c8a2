"""Where a sweep runs: a local Dask cluster (the default) or an existing one.

The local cluster is a :class:`distributed.LocalCluster` of worker processes (one per
core unless told otherwise), one thread each, bound to 127.0.0.1, without dashboards
(:data:`NO_DASHBOARD`), every port chosen by the operating system, and without Dask's
statistical profiler (:data:`WORKER_CONFIG`), whose history made the workers' memory grow.
Its worker processes ignore SIGINT, so that Ctrl-C reaches only the sweep's client, which
then shuts them down in order; they also exit by themselves when the client process dies
(even by ``kill -9``), through Dask's parent-alive pipe.

An existing cluster is reached through its scheduler's address (``tcp://HOST:PORT``); its
workers need flexarm importable (the same version as the client) and, for scenarios with
relative file paths, the same files at the same paths. Start one with::

    dask scheduler --host 0.0.0.0 --port 8786          # prints tcp://HOST:8786
    dask worker tcp://HOST:8786 --nworkers 8 --nthreads 1   # on every machine
"""

from __future__ import annotations

import ast
import contextlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from flexarm.errors import ClusterError, missing_dependency

#: The scheduler options of a local cluster without a dashboard. A Dask scheduler always
#: starts an HTTP server (its /health and /metrics routes cannot be turned off), on
#: ``dashboard_address or 8787``: ``LocalCluster(dashboard_address=None)`` still asks for
#: port 8787, and when another cluster (a second sweep, a Jupyter session) holds it,
#: distributed warns "Port 8787 is already in use" and takes another (read in
#: distributed 2026.11, ``Scheduler.__init__`` and ``ServerNode.start_http_server``).
#: Port 0 on the loopback interface lets the OS pick a free port, and
#: ``dashboard=False`` leaves the Bokeh dashboard's routes out. The workers' HTTP servers
#: already use port 0 (``worker_dashboard_address=None``).
NO_DASHBOARD = {"dashboard": False, "dashboard_address": "127.0.0.1:0"}
#: Dask configuration of a local cluster's workers. The statistical profiler samples every
#: worker thread each 10 ms and keeps one profile per second for the last 1000 s
#: (``distributed.admin.low-level-log-length``): each worker's resident memory grows
#: through a sweep until that history is full (docs/performance.md). Nothing of flexarm
#: reads the profiles (they feed the dashboard, which it does not start), so it is off.
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}
#: How long to wait for a scheduler to answer, and for its first worker [s].
CONNECT_TIMEOUT_S = 20.0
WORKER_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class Connection:
    """A client connected to a cluster.

    Attributes:
        client: the :class:`distributed.Client`.
        description: the cluster, for messages (``a local cluster of 2 worker processes``).
        threads: worker threads of the cluster when connected (runs at a time).
        external: True for a cluster this sweep did not start (its tasks are cancelled,
            the cluster is left running, on exit).
    """

    client: Any
    description: str
    threads: int
    external: bool


def _distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise ClusterError(
            f"flexarm sweep: {missing_dependency('dask[distributed]', exc)}") from exc
    return distributed


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT while worker processes are spawned (the disposition is inherited)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _environment_restored() -> Iterator[None]:
    """Undo what a LocalCluster writes into this process's environment.

    distributed's nannies apply their ``pre-spawn-environ`` (OMP_NUM_THREADS,
    MKL_NUM_THREADS and OPENBLAS_NUM_THREADS = 1, MALLOC_TRIM_THRESHOLD_, a
    PYTHONHASHSEED) to the client's ``os.environ`` and leave it there (distributed
    2026.11), so every process the caller starts afterwards would inherit
    single-threaded BLAS. The workers get them either way.
    """
    saved = dict(os.environ)
    try:
        yield
    finally:
        for key in set(os.environ) - set(saved):
            del os.environ[key]
        for key, value in saved.items():
            if os.environ.get(key) != value:
                os.environ[key] = value


def _check_workers(client: Any, where: str) -> int:
    """Threads of the cluster's workers; ClusterError if a worker cannot import flexarm."""
    try:
        files = client.run(_flexarm_location)
    except Exception as exc:  # a worker without flexarm fails to unpickle the probe
        raise ClusterError(
            f"the workers of {where} cannot run flexarm ({type(exc).__name__}: {exc}); "
            "install flexarm in the workers' environment"
        ) from exc
    if not files:
        raise ClusterError(f"{where} has no workers")
    return int(sum(client.nthreads().values()))


def _flexarm_location() -> str:
    import flexarm.sweep.worker

    return str(flexarm.sweep.worker.__file__)


@contextlib.contextmanager
def open_cluster(
    workers: int | None = None, scheduler: str | None = None
) -> Iterator[Connection]:
    """A connected Dask client; everything it started is shut down on exit.

    Args:
        workers: number of local worker processes (default: one per core); only
            without ``scheduler``.
        scheduler: address of an existing scheduler (``tcp://HOST:PORT``); the cluster
            is left running on exit, only this client disconnects.

    Yields:
        The :class:`Connection`.

    Raises:
        ClusterError: Dask is missing, the scheduler cannot be reached or has no
            workers, or the workers cannot import flexarm.
    """
    distributed = _distributed()
    if scheduler is not None and workers is not None:
        raise ClusterError("give --workers (a local cluster) or --scheduler, not both")
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S,
                                        set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ClusterError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") \
                from exc
        try:
            try:
                client.wait_for_workers(1, timeout=WORKER_TIMEOUT_S)
            except TimeoutError as exc:
                raise ClusterError(
                    f"no worker joined the scheduler at {scheduler} within "
                    f"{WORKER_TIMEOUT_S:.0f} s; start some with: dask worker {scheduler}"
                ) from exc
            threads = _check_workers(client, scheduler)
            yield Connection(client, f"the scheduler at {scheduler}", threads, external=True)
        finally:
            client.close()
        return
    count = (os.cpu_count() or 1) if workers is None else workers
    if count < 1:
        raise ClusterError(f"--workers must be >= 1, got {count}")
    with _environment_restored():
        yield from _local_cluster(distributed, count)


def _guarded_lines(tree: ast.Module) -> list[tuple[int, int]]:
    """Line ranges of a script that run only when it is ``__main__``.

    The body of ``if __name__ == "__main__":`` (either way round), the ``else`` of ``!=``.
    """
    main = {ast.dump(ast.Name("__name__", ast.Load())), ast.dump(ast.Constant("__main__"))}

    def is_main(test: ast.expr, op: type) -> bool:
        """``test`` is ``__name__ op "__main__"``, alone or as a term of an ``and``."""
        if isinstance(test, ast.BoolOp) and isinstance(test.op, ast.And) and op is ast.Eq:
            return any(is_main(value, op) for value in test.values)
        return (isinstance(test, ast.Compare) and len(test.ops) == 1
                and isinstance(test.ops[0], op)
                and {ast.dump(test.left), ast.dump(test.comparators[0])} == main)

    ranges = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.If):
            continue
        branch = node.body if is_main(node.test, ast.Eq) else \
            node.orelse if is_main(node.test, ast.NotEq) else []
        if branch:
            ranges.append((branch[0].lineno, branch[-1].end_lineno or branch[-1].lineno))
    return ranges


def check_cluster_choice(workers: int | None, scheduler: str | None) -> None:
    """Before anything is written: one cluster asked for, and a local one from a guarded script.

    Raises:
        ClusterError: both ``--workers`` and ``--scheduler``.
        SystemExit: a local cluster from an unguarded script (:func:`check_main_guard`).
    """
    if workers is not None and scheduler is not None:
        raise ClusterError("give --workers (a local cluster) or --scheduler, not both")
    if scheduler is None:
        check_main_guard()


def check_main_guard() -> None:
    """Stop a script that would start worker processes from its unguarded top level.

    Dask starts its workers with multiprocessing's "spawn" method, which runs the main
    script again in every worker; a script whose code is not under
    ``if __name__ == "__main__":`` then starts clusters from its workers, and the user sees
    Dask's "Nanny failed to start" (and a folder "in use"), neither naming the cause. Read
    from the script's source (its syntax tree) and the caller's line in it; anything else
    (a notebook, ``python -c``, ``python -m PACKAGE`` whose ``__main__`` spawn does not
    run again, a line typed at ``python -i``'s prompt, a guarded script, the "fork"
    method) passes.

    Raises:
        SystemExit: (2) after one ``error:`` line on stderr that names the guard.
    """
    import dask

    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    spec = getattr(getattr(main, "__spec__", None), "name", "") or ""
    if main is None or not path or \
            dask.config.get("distributed.worker.multiprocessing-method", "spawn") == "fork":
        return
    if spec == "__main__" or spec.endswith(".__main__"):  # python -m pkg: spawn skips it
        return
    frame: FrameType | None = sys._getframe(1)
    while frame is not None and not (frame.f_globals is vars(main)
                                     and frame.f_code.co_name == "<module>"
                                     and Path(frame.f_code.co_filename) == Path(path)):
        frame = frame.f_back
    if frame is None:  # called from another thread, or not from the script's top level
        return
    try:
        tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, ValueError, UnicodeDecodeError):
        return
    line = frame.f_lineno
    if any(first <= line <= last for first, last in _guarded_lines(tree)):
        return
    print(f"error: {Path(path).name} starts Dask worker processes, which run the script "
          "again: put its code under 'if __name__ == \"__main__\":' (multiprocessing's "
          "spawn method needs it)", file=sys.stderr, flush=True)
    raise SystemExit(2)


def _local_cluster(distributed: Any, count: int) -> Iterator[Connection]:
    """The body of :func:`open_cluster` for a local cluster of ``count`` workers."""
    import dask

    check_main_guard()
    try:
        # the nannies copy the configuration when created: their workers, restarts
        # included, run without the profiler
        with _sigint_ignored(), dask.config.set(WORKER_CONFIG):
            cluster = distributed.LocalCluster(
                n_workers=count, threads_per_worker=1, processes=True, host="127.0.0.1",
                scheduler_port=0, worker_dashboard_address=None, silence_logs=logging.ERROR,
                scheduler_kwargs=NO_DASHBOARD,
            )
    except (OSError, TimeoutError, RuntimeError) as exc:
        raise ClusterError(f"cannot start a local Dask cluster of {count} workers: {exc}") \
            from exc
    try:
        client = distributed.Client(cluster, set_as_default=False)
        try:
            threads = _check_workers(client, "the local cluster")
            yield Connection(client, f"a local cluster of {count} worker processes", threads,
                             external=False)
        finally:
            client.close()
    finally:
        cluster.close()
