"""Running a tune: trials of its study (:mod:`flexarm.tuning.study`) evaluated on Dask.

Trials are asked in batches (:data:`DEFAULT_BATCH`): every run of a batch (its trials ×
the scenarios) goes to the workers in one chunk per worker thread, each chunk integrated
as one batch (:func:`flexarm.sweep.worker.execute_runs`, :func:`flexarm.batch.simulate_many`:
a run's numbers do not depend on its chunk), and the trials are told in order when the
last chunk is back. A batch's points come from a sampler seeded with the seed plus the
batch's position (:func:`flexarm.tuning.study.sampler`), and a batch ends on a multiple of
the batch size, so that a resumed tune asks the points an uninterrupted one would have.

Resuming is re-running: the study continues up to ``trials`` finished trials (complete
or infeasible). The journal store appends each tell as one fsynced line, so a finished
trial is stored once or not at all. Trials still running when the tune stops (Ctrl-C, or
left ``RUNNING`` by ``kill -9``) are marked failed with ``interrupted`` and their
parameters are queued again, so the next run evaluates them first; they do not count as
finished. A folder holds one tune: a different definition (scenarios, ranges, objective,
aggregate, torque limit, duration, controller, seed, sampler) is refused. One process at
a time may write it (``DIR/.lock``, as for sweeps).
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexarm.errors import ClusterError, ScenarioError, Terminated
from flexarm.scenario import Scenario
from flexarm.sweep.cluster import Connection, check_cluster_choice, open_cluster
from flexarm.sweep.runner import chunk_size, folder_lock, lost_outcome
from flexarm.sweep.variation import rounded
from flexarm.sweep.worker import execute_runs, payload
from flexarm.tuning.report import trial_status, write_outputs
from flexarm.tuning.spec import TuneSpec
from flexarm.tuning.study import (
    best_value,
    distributions,
    evaluate_trial,
    finished_trials,
    interrupt,
    open_study,
    optuna_module,
    recover,
    sampler,
    starting_point,
)

_KEY_PREFIX = "flexarm-tune-"
_POLL_S = 0.02  # how often the client looks for finished chunks [s]
#: Trials asked and evaluated at once, whatever the cluster (so that the same tune asks the
#: same points on one worker or ten): 8 trials of 3 scenarios are two chunks of 12 runs
#: on two threads, each run costing a sixth to a seventh of what it costs alone when the
#: runs are alike (docs/performance.md, "Tenth pass"); larger batches make TPE choose from
#: fewer results.
DEFAULT_BATCH = 8
_DEPTH = 2  # batches in flight (_execute)


@dataclass(frozen=True)
class TuneResult:
    """What a tune found, and what this invocation did.

    Attributes:
        study: the :class:`optuna.Study` (``DIR/study.journal``).
        spec: the tune.
        folder: the output folder.
        best_params: the best feasible trial's parameters (rounded as run), or None.
        best_value: its value, or None.
        best_trial: its number, or None.
        best_scenarios: every scenario with the best parameters written in (as run:
            controller and duration applied); empty without a feasible trial.
        baseline: per scenario name, the scenario as given (before tuning):
            ``{"value": ..., "metrics": {...}, "error": ...}``.
        start: the first trial's parameters (the scaling rule's, docs/tuning.md).
        finished: finished trials in the study (complete or infeasible).
        ran: trials finished in this invocation.
        execution_s: wall time of this invocation's trials [s] (from the cluster's start
            to the last tell; the cluster's start-up is not included).
        cluster: where they ran.
        files: the output files written.
    """

    study: Any
    spec: TuneSpec
    folder: Path
    best_params: dict[str, float] | None
    best_value: float | None
    best_trial: int | None
    best_scenarios: tuple[Scenario, ...]
    baseline: dict[str, Any]
    start: dict[str, float]
    finished: int
    ran: int
    execution_s: float
    cluster: str
    files: list[Path] = field(default_factory=list)

    @property
    def throughput(self) -> float:
        """Trials finished per second in this invocation (0 if none) [1/s]."""
        return self.ran / self.execution_s if self.execution_s > 0 else 0.0


def run_tune(
    spec: TuneSpec,
    out: Path,
    trials: int,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    batch: int | None = None,
    connection: Connection | None = None,
    label: str = "tune",
) -> TuneResult:
    """Run (or resume) a tune into ``out``; write its outputs (:mod:`.report`).

    Args:
        spec: the tune.
        out: the output folder (created if needed); it holds one tune.
        trials: finished trials the study should have (a resume runs the rest).
        workers: local worker processes (default one per core); without ``scheduler``.
        scheduler: address of an existing Dask scheduler (``tcp://HOST:PORT``).
        progress: a tqdm bar (trials done, best so far) and a summary on stderr.
        batch: trials asked and evaluated at once (default :data:`DEFAULT_BATCH`).
        connection: a cluster already connected (``flexarm benchmark`` runs its tunes on
            one), instead of ``workers`` or ``scheduler``.
        label: the progress bar's name (the benchmark's phase).

    Raises:
        ScenarioError: ``trials`` < 1.
        ExportError: ``out`` holds another tune, is in use, or cannot be written.
        ClusterError: the cluster cannot be started or reached, or was lost.
        KeyboardInterrupt: Ctrl-C; finished trials are kept, running ones requeued
            (:class:`~flexarm.errors.Terminated`, a KeyboardInterrupt, for SIGTERM).
    """
    if trials < 1:
        raise ScenarioError(f"--trials must be >= 1, got {trials}")
    if batch is not None and batch < 1:
        raise ScenarioError(f"batch must be >= 1, got {batch}")
    check_cluster_choice(workers, scheduler)
    out = Path(out)
    ran, execution, description = 0, 0.0, ""
    with folder_lock(out, "tune"):
        study = open_study(out, spec)
        recovered = recover(study)
        if "start" not in study.user_attrs:
            start = starting_point(spec)
            study.set_user_attr("start", start)
            study.enqueue_trial({k: v["value"] for k, v in start.items()},
                                user_attrs={"origin": "start"})
        done_before = len(finished_trials(study))
        need_baseline = "baseline" not in study.user_attrs
        if progress:
            again = f", {recovered} interrupted trials queued again" if recovered else ""
            _say(f"tune: {trials} trials over {len(spec.bases)} scenario(s); {done_before} "
                 f"finished{again}, {max(trials - done_before, 0)} to run")
        try:
            if done_before < trials or need_baseline:
                with _cluster(connection, workers, scheduler) as connected:
                    clock = time.perf_counter()  # throughput: trials, not cluster start
                    description = connected.description
                    if progress and connection is None:
                        _say(f"tune: running on {description} ({connected.threads} at a time)")
                    ran = _execute(study, spec, connected, trials, need_baseline, progress,
                                   batch, label)
                    execution = time.perf_counter() - clock
        finally:
            files = _write_quietly(write_outputs, study, spec, out)
    result = _result(study, spec, out, ran, execution, description, files)
    if progress:
        best = "no feasible trial" if result.best_value is None else \
            f"best {result.best_value:.6g} (trial {result.best_trial})"
        _say(f"tune: {ran} trials in {execution:.1f} s ({result.throughput:.3f} trials/s); "
             f"{best} -> {out}")
    return result


@contextlib.contextmanager
def _cluster(connection: Connection | None, workers: int | None,
             scheduler: str | None) -> Iterator[Connection]:
    """The given connection, or a cluster opened (and closed) here."""
    if connection is not None:
        yield connection
        return
    with open_cluster(workers, scheduler) as opened:
        yield opened


def _write_quietly(write: Any, study: Any, spec: TuneSpec, out: Path) -> list[Path]:
    """Write the outputs; after an exception in the tune, a failure here must not hide it."""
    if sys.exc_info()[0] is None:
        return list(write(study, spec, out))
    with contextlib.suppress(Exception):
        return list(write(study, spec, out))
    return []


def _result(study: Any, spec: TuneSpec, out: Path, ran: int, execution: float,
            description: str, files: list[Path]) -> TuneResult:
    complete = [t for t in study.get_trials(deepcopy=False) if trial_status(t) == "complete"]
    best = min(complete, key=lambda t: t.value) if complete else None
    params = None if best is None else {p.path: rounded(best.params[p.path]) for p in spec.params}
    scenarios = () if params is None else tuple(
        spec.scenario_with(i, params) for i in range(len(spec.bases)))
    start = {k: v["value"] for k, v in study.user_attrs.get("start", {}).items()}
    return TuneResult(
        study=study, spec=spec, folder=out, best_params=params,
        best_value=None if best is None else float(best.value),
        best_trial=None if best is None else best.number, best_scenarios=scenarios,
        baseline=dict(study.user_attrs.get("baseline", {})), start=start,
        finished=len(finished_trials(study)), ran=ran, execution_s=execution,
        cluster=description, files=files,
    )


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class _Open:
    """A trial being evaluated: its Optuna trial (None for the baseline) and its outcomes."""

    def __init__(self, trial: Any, runs: list[Any]) -> None:
        self.trial = trial
        self.runs = runs
        self.outcomes: list[dict[str, Any] | None] = [None] * len(runs)


def _execute(study: Any, spec: TuneSpec, connection: Connection, trials: int,
             need_baseline: bool, progress: bool, batch: int | None, label: str) -> int:
    """Ask, run and tell batches of trials until the study has ``trials`` finished ones.

    Two batches are in flight: batch b + 2 is asked when batch b has been told, while
    b + 1 runs, so its points depend on the results of batches up to b and on b + 1's
    points only (TPE's constant liar), never on which run came back first; the workers
    meanwhile have b + 1's chunks to run.
    """
    from tqdm import tqdm

    optuna = optuna_module()
    space = distributions(optuna, spec)
    size = batch or DEFAULT_BATCH
    finished = position = len(finished_trials(study))
    best = best_value(study)
    infeasible = sum(trial_status(t) == "infeasible" for t in finished_trials(study))
    bar = tqdm(total=trials, initial=min(finished, trials), unit="trial", desc=label,
               file=sys.stderr, disable=not progress, dynamic_ncols=True)
    ran = 0
    flight: deque[_Batch] = deque()
    received: list[int] = []
    baseline = [_Open(None, spec.baseline_runs())] if need_baseline else []
    try:
        with _deferred_signals(received):
            while True:
                while len(flight) < _DEPTH and (position < trials or baseline):
                    # a batch ends on a multiple of its size: the same batches after a resume
                    count = min(size - position % size, trials - position) if position < trials \
                        else 0
                    study.sampler = sampler(optuna, spec, position)
                    items = []
                    for _ in range(count):
                        trial = study.ask(space)
                        items.append(_Open(trial, spec.runs(trial.params, tag=f"-{trial.number}")))
                    position += count
                    flight.append(_Batch(connection, baseline + items))
                    baseline = []
                if not flight:
                    break
                current = flight[0]
                current.wait(connection, received)
                for item in current.items:
                    judged = evaluate_trial(spec, _done(item))
                    trial = item.trial
                    if trial is None:
                        study.set_user_attr("baseline", judged["scenarios"])
                        continue
                    trial.set_user_attr("scenarios", judged["scenarios"])
                    for key, value in judged["constraints"].items():
                        trial.set_constraint(key, value)  # > 0: violated (study.sampler)
                    if judged["reason"] is None:
                        study.tell(trial, judged["value"])
                        best = judged["value"] if best is None else min(best, judged["value"])
                    else:
                        trial.set_user_attr("infeasible_reason", judged["reason"])
                        infeasible += 1
                        if judged["constrained_value"] is not None:  # ran: TPE learns from it
                            study.tell(trial, judged["constrained_value"])
                        else:
                            study.tell(trial, state=optuna.trial.TrialState.FAIL)
                    item.trial = None  # told: no longer to be marked interrupted
                    finished += 1
                    ran += 1
                bar.set_postfix_str(  # before update, which redraws: the last line is final
                    f"best {'-' if best is None else f'{best:.4g}'}, infeasible "
                    f"{infeasible}", refresh=False)
                bar.update(finished - bar.n)  # once a batch: it is told at once
                flight.popleft()
        return ran
    except BaseException:
        stopped = [i.trial for b in flight for i in b.items if i.trial is not None]
        interrupt(study, [t.number for t in stopped], {t.number: t.params for t in stopped})
        raise
    finally:
        for pending in flight:
            pending.cancel(connection)
        bar.close()


def _done(item: _Open) -> list[dict[str, Any]]:
    return [o for o in item.outcomes if o is not None]


class _Batch:
    """The runs of a batch of trials on the cluster, one chunk per worker thread.

    Each chunk is integrated as one batch (:func:`flexarm.sweep.worker.execute_runs`);
    the slots are dealt round-robin, so every chunk gets a share of each scenario (their
    costs differ).
    """

    def __init__(self, connection: Connection, items: list[_Open]) -> None:
        self.items = items
        slots = [(item, index) for item in items for index in range(len(item.runs))]
        self.futures: dict[Any, list[tuple[_Open, int]]] = {}
        if not slots:
            return
        count = -(-len(slots) // chunk_size(len(slots), connection.threads))
        token = uuid.uuid4().hex[:12]
        for j in range(count):
            chunk = slots[j::count]
            future = connection.client.submit(
                execute_runs, [payload(item.runs[i], False) for item, i in chunk],
                key=f"{_KEY_PREFIX}{token}-{j}", pure=False)
            self.futures[future] = chunk

    def wait(self, connection: Connection, received: list[int]) -> None:
        """Wait for every chunk and fill the outcomes.

        Raises:
            KeyboardInterrupt, Terminated: a signal arrived meanwhile.
            ClusterError: an external cluster cancelled a chunk (it was lost).
        """
        from distributed import as_completed

        arrived = as_completed(list(self.futures), loop=connection.client.loop)
        left = len(self.futures)
        while left:
            if received:  # Ctrl-C or SIGTERM arrived: stop between two tells
                raise Terminated if signal.SIGTERM in received else KeyboardInterrupt
            done = arrived.next_batch(block=False)
            if not done:
                time.sleep(_POLL_S)
            for future in done:
                left -= 1
                chunk = self.futures[future]
                if future.status == "finished":
                    outcomes = future.result()
                elif future.status == "cancelled" and connection.external:
                    raise ClusterError(f"lost {connection.description} (a chunk of the tune "
                                       "was cancelled); the finished trials are kept: run "
                                       "the same command again to resume")
                else:
                    outcomes = [lost_outcome(item.runs[i], future) for item, i in chunk]
                future.release()
                for (item, i), outcome in zip(chunk, outcomes, strict=True):
                    item.outcomes[i] = outcome

    def cancel(self, connection: Connection) -> None:
        """Cancel the chunks still pending (the tune stopped)."""
        rest = [f for f in self.futures if f.status == "pending"]
        if rest:
            with contextlib.suppress(Exception):
                connection.client.cancel(rest, force=True)


@contextlib.contextmanager
def _deferred_signals(received: list[int]) -> Iterator[None]:
    """SIGINT and SIGTERM only noted while trials are told, acted on between two tells.

    A KeyboardInterrupt in the middle of Optuna's storage calls could leave its session
    unusable, so that the interrupted trials could not be marked; the loop raises it
    itself at a safe point. Off outside the main thread (no signal handlers there).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def note(signum: int, frame: object) -> None:
        received.append(signum)

    previous = {sig: signal.signal(sig, note) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
