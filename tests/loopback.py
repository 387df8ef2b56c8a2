"""A Dask scheduler and workers on the loopback interface, for the sweep and tune tests."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def subprocess_env() -> dict[str, str]:
    """The environment of subprocesses: this checkout importable."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return env


def dask_command(command: str) -> list[str]:
    """``dask COMMAND`` of this environment (its script, or the module without one)."""
    script = Path(sys.executable).parent / "dask"
    if script.is_file():
        return [str(script), command]
    return [sys.executable, "-m", f"distributed.cli.dask_{command}"]


#: ``python -c CLI ARGV`` runs ``flexarm ARGV`` in a subprocess.
CLI = "import sys; from flexarm.cli import main; sys.exit(main(sys.argv[1:]))"


def kill_9_when(argv: list[str], ready: Callable[[], bool], timeout: float, what: str,
                watch: Callable[[int], None] | None = None) -> None:
    """Run ``flexarm ARGV`` in a subprocess and kill -9 it as soon as ``ready()``.

    ``what`` names what ``ready`` waits for (the message if it does not come within
    ``timeout`` s); ``watch(pid)`` is called at every look (to note its children).
    """
    proc = subprocess.Popen([sys.executable, "-c", CLI, *argv], env=subprocess_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + timeout
        while not ready():
            assert proc.poll() is None, f"flexarm {argv[0]} ended before it could be killed"
            assert time.monotonic() < deadline, f"no {what} within {timeout:g} s"
            if watch is not None:
                watch(proc.pid)
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()


def child_pids(pid: int) -> set[int]:
    """The process ids of ``pid``'s children (Linux /proc)."""
    found = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        text = (task / "children").read_text() if (task / "children").exists() else ""
        found |= {int(c) for c in text.split()}
    return found


@contextlib.contextmanager
def loopback(tmp_path: Path) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """``dask scheduler`` and ``dask worker`` (2 processes) on 127.0.0.1, killed afterwards.

    Yields the scheduler's address and the processes (scheduler first).
    """
    info = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(
            [*dask_command("scheduler"), "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(info)],
            env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not info.is_file() or not info.read_text().strip():
            assert procs[0].poll() is None, "the scheduler exited"
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        procs.append(subprocess.Popen(
            [*dask_command("worker"), address, "--nworkers", "2", "--nthreads", "1",
             "--no-dashboard", "--host", "127.0.0.1"],
            env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        yield address, procs
    finally:
        # dask worker's nanny waits 8 s for a worker process that is slow to close (seen
        # now and then); the test does not need a graceful shutdown: after 3 s, kill
        # the nannies and their worker processes
        workers = {c for p in procs for c in child_pids(p.pid)}
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for pid in workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
