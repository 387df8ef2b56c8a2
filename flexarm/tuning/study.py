"""A tune's Optuna study: ``DIR/study.journal``, its starting point, a trial's judgement.

:func:`open_study` opens or resumes the study; :func:`starting_point` is the first trial
(the note's gains carried to the arm); :func:`evaluate_trial` judges a trial from its
runs' outcomes.

A folder holds one tune: a different definition (scenarios, ranges, objective,
aggregate, torque limit, duration, controller, seed, sampler) is refused. Trials still
running when a tune stopped are marked failed with ``interrupted`` and their parameters
queued again (:func:`interrupt`, :func:`recover`).

The store is Optuna's journal file (``JournalFileBackend``: one JSON line appended and
fsynced per operation), chosen over its SQLite storage by measurement: ask, a user
attribute and tell cost 5.8 ms a trial against 38.6 ms on SQLite (48 trials of five
parameters, TPE; docs/performance.md). A line torn by ``kill -9`` in the middle of a write
was never acknowledged and is cut off when the study is opened again.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flexarm.errors import ExportError, ScenarioError
from flexarm.scenario import Scenario
from flexarm.tuning.report import trial_status
from flexarm.tuning.spec import TuneSpec

STUDY_FILE = "study.journal"
STUDY_NAME = "flexarm-tune"


def optuna_module() -> Any:
    """Optuna, imported here (it is slow to import), its logging quietened."""
    try:
        import optuna
    except ImportError as exc:  # a core dependency; only a broken install lacks it
        raise ScenarioError(f"flexarm tune needs Optuna: pip install optuna ({exc})") from exc
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def sampler(optuna: Any, spec: TuneSpec, position: int) -> Any:
    """The sampler of the batch asked after ``position`` trials, seeded with seed + position.

    A tune asks its trials in batches and makes a new sampler for each batch
    (:mod:`flexarm.tuning.runner`), so that a batch's points depend only on the seed, its
    position and the trials told before it: a resumed tune asks the points an
    uninterrupted one would have.
    """
    seed = spec.seed + position
    if spec.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    # the constraints a trial was told with (Trial.set_constraint, tuning.runner) rank
    # it: Optuna's TPE puts a trial that breaks one behind every one that does not, and
    # those by their total violation, so a tune whose start is infeasible (an arm that
    # cuts the corners) is led towards the feasible region instead of searching at random
    return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)


def open_study(folder: Path, spec: TuneSpec, create: bool = True) -> Any:
    """The study of ``folder`` (created for ``spec`` if new; refused if it is another tune).

    Raises:
        ExportError: the folder holds another tune, or the store cannot be opened.
    """
    study = load_study(folder, create=create, repair=True)
    definition = json.loads(json.dumps(spec.definition(), sort_keys=True))
    stored = study.user_attrs.get("definition")
    if stored is None:
        study.set_user_attr("definition", definition)
    elif stored != definition:
        differs = sorted(k for k in set(stored) | set(definition)
                         if stored.get(k) != definition.get(k))
        details = "; ".join(
            f"{k}: {_short(stored.get(k))} there, {_short(definition.get(k))} now"
            if k != "scenarios" else "the scenarios (names or content)" for k in differs)
        raise ExportError(f"{folder} holds another tune (differs in {details}); choose "
                          "another --out, or delete the folder to start over")
    return study


def load_study(folder: Path, create: bool = False, repair: bool = False) -> Any:
    """The Optuna study in ``folder`` (``DIR/study.journal``), e.g. to read its trials.

    Reading needs no repair (Optuna skips a torn last line) and may run beside a tune;
    ``repair`` is the writer's (:func:`open_study`, under ``DIR/.lock``): a journal lock
    left by a killed process is removed and a torn last line cut off before appending.

    Raises:
        ExportError: no study in the folder (without ``create``), a folder of an older
            flexarm's store (``study.sqlite``), or a broken store.
    """
    optuna = optuna_module()
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    path = Path(folder) / STUDY_FILE
    if not path.is_file() and (Path(folder) / "study.sqlite").is_file():
        raise ExportError(f"{folder}: study.sqlite is the store of an older flexarm (this one "
                          f"keeps {STUDY_FILE}); run the tune again into a new folder")
    if not create and not path.is_file():
        raise ExportError(f"{folder}: no tune ({STUDY_FILE}) in this folder")
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
        if repair:
            _repair(path)
        storage = JournalStorage(JournalFileBackend(str(path.resolve())))
        return optuna.create_study(storage=storage, study_name=STUDY_NAME,
                                   direction="minimize", load_if_exists=True)
    except Exception as exc:  # a broken journal
        raise ExportError(f"cannot open {path}: {type(exc).__name__}: {exc}") from exc


def _repair(path: Path) -> None:
    """Cut a torn last line off the journal and remove a stale journal lock (kill -9)."""
    Path(f"{path}.lock").unlink(missing_ok=True)
    if not path.is_file():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with path.open("r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def _short(value: Any) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 120 else text[:117] + "..."


def distributions(optuna: Any, spec: TuneSpec) -> dict[str, Any]:
    """The search space of ``spec``: one Optuna float distribution per tuned path."""
    return {p.path: optuna.distributions.FloatDistribution(p.low, p.high, log=p.log)
            for p in spec.params}


def finished_trials(study: Any) -> list[Any]:
    """The study's finished trials (complete or infeasible), by number."""
    return [t for t in study.get_trials(deepcopy=False)
            if trial_status(t) in ("complete", "infeasible")]


def interrupt(study: Any, numbers: list[int], params: Mapping[int, Mapping[str, float]]) -> None:
    """Mark trials interrupted (failed, not finished) and queue their parameters again."""
    optuna = optuna_module()
    storage = study._storage  # the study's JournalStorage (Optuna has no public accessor)
    study_id = storage.get_study_id_from_name(STUDY_NAME)
    for number in numbers:
        trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, number)
        storage.set_trial_user_attr(trial_id, "interrupted", True)
        storage.set_trial_state_values(trial_id, optuna.trial.TrialState.FAIL)
        if params.get(number):
            study.enqueue_trial(dict(params[number]), user_attrs={"rerun_of": number})


def recover(study: Any) -> int:
    """Trials left ``RUNNING`` by a killed tune: interrupted, requeued; returns how many."""
    optuna = optuna_module()
    stale = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
    interrupt(study, [t.number for t in stale], {t.number: t.params for t in stale})
    return len(stale)


def starting_point(spec: TuneSpec) -> dict[str, dict[str, Any]]:
    """The first trial: per path its value and origin (docs/tuning.md).

    A path the scaling rule covers (:func:`flexarm.tuning.scaling.scaled_gains` of the
    first scenario, the nominal plant) starts from the rule (the geometric mean of a
    per-joint value); any other path from the first scenario's own value, else the
    declared default, else the middle of the range (geometric for a log range); each
    moved into its range.
    """
    base = spec.bases[0]
    out: dict[str, dict[str, Any]] = {}
    for p in spec.params:
        value, origin = start_value(base, p.path, (p.low, p.high, p.log))
        clipped = p.clip(value)
        if clipped != value:
            origin += f" ({value:.6g}, moved into the range)"
        out[p.path] = {"value": clipped, "origin": origin}
    return out


def start_value(base: Scenario, path: str,
                fallback: tuple[float, float, bool] | None = None) -> tuple[float, str]:
    """Where a tuned path starts on ``base``, and the origin (:func:`starting_point`).

    ``fallback`` (low, high, log) gives the middle of a range when nothing else does.

    Raises:
        ScenarioError: no rule, scenario value or default, and no fallback.
    """
    from flexarm.tuning.scaling import scaled_gains

    try:
        rule = scaled_gains(base)
    except ScenarioError:
        rule = {}
    origin = "scaling rule"
    value: Any = rule.get(path)
    if value is None:
        value, origin = _current(base, path), "scenario"
    if value is None:
        if fallback is None:
            raise ScenarioError(f"{path}: no scaling rule, scenario value or default")
        low, high, log = fallback
        value = math.sqrt(low * high) if log else (low + high) / 2
        origin = "range middle"
    if isinstance(value, tuple | list):
        value = math.exp(sum(math.log(v) for v in value) / len(value)) \
            if all(v > 0 for v in value) else sum(value) / len(value)
    return float(value), origin


def _current(scenario: Scenario, path: str) -> Any:
    """The value of a path in the scenario, else its declared default, else None."""
    from flexarm.parameters import flat_parameters
    from flexarm.schema import component_class

    node: Any = scenario.data
    for name in path.split("."):
        node = node.get(name) if isinstance(node, Mapping) else None
    if node is not None:
        return node
    section, _, rest = path.partition(".")
    if section in ("joints", "controller", "reference"):
        cls = component_class(section, scenario.section(section))
        p = flat_parameters(cls).get(rest)
        return None if p is None else p.default
    return None


def evaluate_trial(spec: TuneSpec, outcomes: list[dict[str, Any]]) -> dict[str, Any]:
    """A trial's value, or why it is infeasible, from its runs' outcomes (one per scenario).

    Returns:
        ``{"value": float | None, "reason": str | None, "scenarios": {name: {"value",
        "metrics", "error"}}, "constrained_value": float | None, "constraints": {...}}``:
        ``value`` only for a feasible trial; ``constrained_value`` also for one that ran
        but broke the coverage floor or the torque limit; ``constraints`` by name the
        largest coverage shortfall (floor − coverage) and relative torque excess
        (peak / limit − 1) over the scenarios, > 0 where violated.
    """
    per: dict[str, Any] = {}
    reasons: list[str] = []
    broken = False  # a run failed or its objective is undefined: no value at all
    values: list[float] = []
    coverage_gap, torque_excess = -math.inf, -math.inf
    for base, outcome in zip(spec.bases, outcomes, strict=True):
        name = base.name
        metrics = json.loads(outcome["metrics"]) if outcome.get("metrics") else None
        entry: dict[str, Any] = {"value": None, "metrics": metrics, "error": outcome.get("error")}
        if outcome.get("status") != "done" or metrics is None:
            reasons.append(f"{name}: {outcome.get('error') or 'the run failed'}")
            broken = True
        else:
            value = spec.objective.value(metrics)
            torque = metrics.get("max_abs_torque_Nm")
            if isinstance(value, str):
                reasons.append(f"{name}: {value}")
                broken = True
            else:
                entry["value"] = value
                values.append(value)
            if spec.torque_limit is not None and isinstance(torque, int | float):
                torque_excess = max(torque_excess, torque / spec.torque_limit - 1.0)
                if torque > spec.torque_limit:
                    reasons.append(f"{name}: peak torque {torque:.4g} N·m > --torque-limit "
                                   f"{spec.torque_limit:g} N·m")
            coverage = metrics.get("path_coverage")
            if spec.min_coverage is not None and isinstance(coverage, int | float):
                coverage_gap = max(coverage_gap, spec.min_coverage - coverage)
                if coverage < spec.min_coverage:
                    reasons.append(f"{name}: path coverage {coverage:.4g} < --min-coverage "
                                   f"{spec.min_coverage:g}")
        per[name] = entry
    total: float | None = None
    if not broken:
        total = max(values) if spec.aggregate == "worst" else sum(values) / len(values)
    return {"value": None if reasons else total, "reason": "; ".join(reasons) or None,
            "scenarios": per,
            # the objective of a trial that ran but broke a constraint, and the violations
            "constrained_value": None if broken else total,
            "constraints": {k: g for k, g in (("coverage", coverage_gap),
                                              ("torque", torque_excess)) if g != -math.inf}}


def best_value(study: Any) -> float | None:
    """The lowest value of the study's complete trials, or None."""
    values = [t.value for t in study.get_trials(deepcopy=False) if trial_status(t) == "complete"]
    return min(values) if values else None
