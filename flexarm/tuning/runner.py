"""Running a tune: trials of its study (:mod:`flexarm.tuning.study`) evaluated on Dask.

Each trial is asked from the study (ask-and-tell), run on every scenario as Dask tasks of
the sweeps' worker code (:func:`flexarm.sweep.worker.execute_run`), and told its value
when the last of its runs is back; several trials are in flight at once, enough to keep
every worker busy while the client tells and asks (:func:`default_in_flight`).

Resuming is re-running: the study continues up to ``trials`` finished trials (complete
or infeasible). Optuna writes each tell in one SQLite transaction, so a finished trial
is stored once or not at all. Trials still running when the tune stops (Ctrl-C, or left
``RUNNING`` by ``kill -9``) are marked failed with ``interrupted`` and their parameters
are queued again, so the next run evaluates them first; they do not count as finished.
A folder holds one tune: a different definition (scenarios, ranges, objective,
aggregate, torque limit, duration, controller, seed, sampler) is refused. One process at
a time may write it (``DIR/.lock``, as for sweeps).
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexarm.errors import ClusterError, ScenarioError, Terminated
from flexarm.scenario import Scenario
from flexarm.sweep.cluster import Connection, check_main_guard, open_cluster
from flexarm.sweep.runner import folder_lock, lost_outcome
from flexarm.sweep.worker import execute_run, payload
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
    starting_point,
)

_KEY_PREFIX = "flexarm-tune-"
_POLL_S = 0.02  # how often the client looks for finished runs [s]


@dataclass(frozen=True)
class TuneResult:
    """What a tune found, and what this invocation did.

    Attributes:
        study: the :class:`optuna.Study` (``DIR/study.sqlite``).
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


def default_in_flight(threads: int, scenarios: int) -> int:
    """Trials in flight: enough runs for every worker thread, plus one trial queued.

    With one scenario and two workers that is three trials; with three scenarios and two
    workers two (six runs). The extra trial keeps the workers busy while the client tells
    a result and asks the next point; more would make TPE choose from staler results.
    """
    return math.ceil(max(threads, 1) / max(scenarios, 1)) + 1


def run_tune(
    spec: TuneSpec,
    out: Path,
    trials: int,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    in_flight: int | None = None,
) -> TuneResult:
    """Run (or resume) a tune into ``out``; write its outputs (:mod:`.report`).

    Args:
        spec: the tune.
        out: the output folder (created if needed); it holds one tune.
        trials: finished trials the study should have (a resume runs the rest).
        workers: local worker processes (default one per core); without ``scheduler``.
        scheduler: address of an existing Dask scheduler (``tcp://HOST:PORT``).
        progress: a tqdm bar (trials done, best so far) and a summary on stderr.
        in_flight: trials evaluated at once (default :func:`default_in_flight`).

    Raises:
        ScenarioError: ``trials`` < 1.
        ExportError: ``out`` holds another tune, is in use, or cannot be written.
        ClusterError: the cluster cannot be started or reached, or was lost.
        KeyboardInterrupt: Ctrl-C; finished trials are kept, running ones requeued
            (:class:`~flexarm.errors.Terminated`, a KeyboardInterrupt, for SIGTERM).
    """
    if trials < 1:
        raise ScenarioError(f"--trials must be >= 1, got {trials}")
    if in_flight is not None and in_flight < 1:
        raise ScenarioError(f"in_flight must be >= 1, got {in_flight}")
    if workers is not None and scheduler is not None:
        raise ClusterError("give --workers (a local cluster) or --scheduler, not both")
    if scheduler is None:
        check_main_guard()  # before anything is written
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
                with open_cluster(workers, scheduler) as connection:
                    clock = time.perf_counter()  # throughput: trials, not cluster start
                    description = connection.description
                    if progress:
                        _say(f"tune: running on {description} ({connection.threads} at a time)")
                    ran = _execute(study, spec, connection, trials, need_baseline, progress,
                                   in_flight)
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
    params = None if best is None else {p.path: float(best.params[p.path]) for p in spec.params}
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
    """A trial in flight: its Optuna trial (None for the baseline) and its outcomes."""

    def __init__(self, trial: Any, runs: list[Any]) -> None:
        self.trial = trial
        self.runs = runs
        self.outcomes: list[dict[str, Any] | None] = [None] * len(runs)


def _execute(study: Any, spec: TuneSpec, connection: Connection, trials: int,
             need_baseline: bool, progress: bool, in_flight: int | None) -> int:
    """Ask, run and tell trials until the study has ``trials`` finished ones."""
    from distributed import as_completed
    from tqdm import tqdm

    optuna = optuna_module()
    client = connection.client
    space = distributions(optuna, spec)
    target = in_flight or default_in_flight(connection.threads, len(spec.bases))
    finished = len(finished_trials(study))
    best = best_value(study)
    infeasible = sum(trial_status(t) == "infeasible" for t in finished_trials(study))
    pending: dict[Any, tuple[_Open, int]] = {}
    open_trials: dict[int, _Open] = {}
    bar = tqdm(total=trials, initial=min(finished, trials), unit="trial", desc="tune",
               file=sys.stderr, disable=not progress, dynamic_ncols=True)
    ran = 0
    arrived = as_completed([], loop=client.loop)
    stack = contextlib.ExitStack()

    def submit(item: _Open, tag: str) -> None:
        for index, run in enumerate(item.runs):
            future = client.submit(execute_run, payload(run, False),
                                   key=f"{_KEY_PREFIX}{tag}-{index}-{run.id}", pure=False)
            pending[future] = (item, index)
            arrived.add(future)

    received: list[int] = []
    try:
        stack.enter_context(_deferred_signals(received))
        if need_baseline:
            submit(_Open(None, spec.baseline_runs()), "baseline")
        while True:
            if received:  # Ctrl-C or SIGTERM arrived: stop here, between two tells
                raise Terminated if signal.SIGTERM in received else KeyboardInterrupt
            while len(open_trials) < target and finished + len(open_trials) < trials:
                trial = study.ask(space)
                item = _Open(trial, spec.runs(trial.params, tag=f"-{trial.number}"))
                open_trials[trial.number] = item
                submit(item, str(trial.number))
            if not pending:
                break
            done = arrived.next_batch(block=False)
            if not done:
                time.sleep(_POLL_S)
            for future in done:
                if future not in pending:  # a run cancelled by _skip_rest
                    continue
                item, index = pending.pop(future)
                run = item.runs[index]
                if future.status == "finished":
                    outcome = future.result()
                elif future.status == "cancelled" and connection.external:
                    raise ClusterError(f"lost {connection.description} (a run of the tune was "
                                       "cancelled); the finished trials are kept: run the "
                                       "same command again to resume")
                else:
                    outcome = lost_outcome(run, future)
                future.release()
                item.outcomes[index] = outcome
                if outcome["status"] != "done" and item.trial is not None:
                    _skip_rest(client, pending, item)  # the trial is infeasible already
                if any(o is None for o in item.outcomes):
                    continue
                judged = evaluate_trial(spec, [o for o in item.outcomes if o is not None])
                if item.trial is None:
                    study.set_user_attr("baseline", judged["scenarios"])
                    continue
                trial = item.trial
                del open_trials[trial.number]
                trial.set_user_attr("scenarios", judged["scenarios"])
                if judged["reason"] is None:
                    study.tell(trial, judged["value"])
                    best = judged["value"] if best is None else min(best, judged["value"])
                else:
                    trial.set_user_attr("infeasible_reason", judged["reason"])
                    study.tell(trial, state=optuna.trial.TrialState.FAIL)
                    infeasible += 1
                finished += 1
                ran += 1
                bar.set_postfix_str(  # before update, which redraws: the last line is final
                    f"best {'-' if best is None else f'{best:.4g}'}, infeasible {infeasible}, "
                    f"in flight {len(open_trials)}", refresh=False)
                bar.update(1)
        return ran
    except BaseException:
        interrupt(study, list(open_trials), {n: o.trial.params for n, o in open_trials.items()})
        raise
    finally:
        stack.close()
        bar.close()
        if pending and connection.external:
            with contextlib.suppress(Exception):
                client.cancel(list(pending), force=True)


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


def _skip_rest(client: Any, pending: dict[Any, tuple[_Open, int]], item: _Open) -> None:
    """Cancel the runs of a trial that one failed run has made infeasible."""
    rest = [f for f, (other, _) in pending.items() if other is item]
    for future in rest:
        _, index = pending.pop(future)
        item.outcomes[index] = {"status": "skipped", "metrics": None, "error": None}
    if rest:
        with contextlib.suppress(Exception):
            client.cancel(rest)
