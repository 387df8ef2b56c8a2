"""What a tune writes: ``best/NAME.toml``, ``trials.csv``, ``report.md`` and two figures.

All files are rewritten from the study after every invocation (also an interrupted one),
each atomically:

* ``best/NAME.toml``: each scenario as run (controller and duration applied) with the
  best feasible trial's parameters written in, ready for ``flexarm simulate --scenario``;
  relative paths of the input are made absolute, so the file works from ``best/``;
* ``trials.csv``: one row per trial: number, status (complete, infeasible, interrupted),
  value, the parameters, the reason of an infeasible trial, and per scenario its
  objective and scalar metrics (``NAME.rms_path_error_m``, ...);
* ``report.md``: best parameters beside the starting point and its origin (the scaling
  rule, docs/tuning.md), the objective and the main metrics per scenario before (the
  scenario as given), at the start and at the best trial, and the infeasible reasons;
* ``history.png``: the objective against the trial number, every feasible trial as a dot,
  the best so far as a line, infeasible trials as crosses on the top edge;
* ``importance.png``: each parameter's importance for the objective
  (:func:`optuna.importance.get_param_importances`, Optuna's default PED-ANOVA
  evaluator, over the complete trials).
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flexarm.output.results import atomic_path
from flexarm.scenario import Scenario
from flexarm.tuning.spec import TuneSpec, scalar_metrics

BEST_FOLDER = "best"
#: The metrics report.md shows per scenario beside the objective.
REPORT_METRICS = ("rms_path_error_m", "max_path_error_m", "overshoot_m",
                  "max_abs_torque_Nm", "path_coverage")


def trial_status(trial: Any) -> str:
    """``complete``, ``infeasible``, ``interrupted``, ``running`` or ``waiting``.

    A trial that ran but broke a constraint (coverage floor, torque limit) is told
    complete with its value, for the sampler to learn the constraint
    (:func:`flexarm.tuning.study.sampler`), and is infeasible here.
    """
    state = trial.state.name
    if state == "COMPLETE":
        return "infeasible" if trial.user_attrs.get("infeasible_reason") else "complete"
    if state == "FAIL":
        return "interrupted" if trial.user_attrs.get("interrupted") else "infeasible"
    return state.lower()


def write_outputs(study: Any, spec: TuneSpec, out: Path) -> list[Path]:
    """Write every output of the tune in ``out`` from its study; returns the files."""
    import matplotlib

    matplotlib.use("Agg")
    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if trial_status(t) == "complete"]
    best = min(complete, key=lambda t: t.value) if complete else None
    files = []
    if best is not None:
        files += write_best(spec, best.params, out / BEST_FOLDER,
                            f"best trial {best.number} of {study.study_name}, "
                            f"{spec.objective.text()} ({spec.aggregate}) = {best.value:.9g}")
    files.append(_write_csv(spec, trials, out / "trials.csv"))
    files.append(_history(spec, trials, study.user_attrs, out / "history.png"))
    files.append(_importance(study, spec, out / "importance.png"))
    files.append(_markdown(spec, trials, best, study.user_attrs, out / "report.md"))
    return files


def portable(scenario: Scenario) -> dict[str, Any]:
    """A scenario's data with every file path absolute (it can then live anywhere)."""
    from flexarm.controllers import CONTROLLERS
    from flexarm.parameters import parameters
    from flexarm.schema import component_class
    from flexarm.sweep.spec import plain_data

    data = plain_data(scenario.data)
    arm = data.get("arm", {})
    if "urdf" in arm:
        arm["urdf"] = str(scenario.resolve(arm["urdf"]).resolve())
    if "package_dirs" in arm:
        arm["package_dirs"] = [str(scenario.resolve(d).resolve()) for d in arm["package_dirs"]]
    for section in ("joints", "controller", "reference"):
        values = data.get(section)
        if not isinstance(values, dict):
            continue
        tables = [(values, component_class(section, values))]
        if section == "controller":
            tables += [(v, CONTROLLERS.get(k)) for k, v in values.items()
                       if k in CONTROLLERS.names() and isinstance(v, dict)]
        for table, cls in tables:
            for name, p in parameters(cls).items():
                if p.kind == "file" and isinstance(table.get(name), str):
                    table[name] = str(scenario.resolve(table[name]).resolve())
    return data


def write_best(spec: TuneSpec, params: Mapping[str, float], folder: Path,
               note: str) -> list[Path]:
    """``folder/NAME.toml`` for every scenario, with ``params`` written in."""
    import tomli_w

    files = []
    for index, base in enumerate(spec.bases):
        scenario = spec.scenario_with(index, params)
        path = folder / f"{base.name}.toml"
        header = [f"# written by flexarm tune: {note}",
                  *(f"#   {p.path} = {scenario_value(scenario, p.path):.12g}"
                    for p in spec.params),
                  "# simulate it: flexarm simulate --scenario THIS_FILE --out DIR", ""]
        text = "\n".join(header) + tomli_w.dumps(portable(scenario))
        with atomic_path(path) as tmp:
            tmp.write_text(text, encoding="utf-8")
        files.append(path)
    return files


def scenario_value(scenario: Scenario, path: str) -> float:
    """The number at a dotted path of a scenario's data."""
    node: Any = scenario.data
    for name in path.split("."):
        node = node[name]
    return float(node)


def _scalars(metrics: Mapping[str, Any] | None) -> dict[str, float]:
    if not metrics:
        return {}
    return {k: float(v) for k, v in metrics.items()
            if isinstance(v, int | float) and not isinstance(v, bool)}


def _write_csv(spec: TuneSpec, trials: list[Any], path: Path) -> Path:
    names = [b.name for b in spec.bases]
    metrics = scalar_metrics()
    header = ["number", "status", "value", *[p.path for p in spec.params], "reason", "origin"]
    for name in names:
        header += [f"{name}.objective", *(f"{name}.{m}" for m in metrics)]
    with atomic_path(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for t in trials:
            status = trial_status(t)
            if status == "waiting":
                continue
            per = t.user_attrs.get("scenarios", {})
            origin = t.user_attrs.get("origin") or (
                f"rerun of {t.user_attrs['rerun_of']}" if "rerun_of" in t.user_attrs else "")
            value = "" if t.value is None or status != "complete" else repr(t.value)
            row: list[Any] = [t.number, status, value,
                              *[repr(t.params[p.path]) if p.path in t.params else ""
                                for p in spec.params],
                              t.user_attrs.get("infeasible_reason", ""), origin]
            for name in names:
                entry = per.get(name, {})
                scalars = _scalars(entry.get("metrics"))
                row.append("" if entry.get("value") is None else repr(entry["value"]))
                row += [repr(scalars[m]) if m in scalars else "" for m in metrics]
            writer.writerow(row)
    return path


def _history(spec: TuneSpec, trials: list[Any], attrs: Mapping[str, Any], path: Path) -> Path:
    import matplotlib.pyplot as plt

    done = [t for t in trials if trial_status(t) in ("complete", "infeasible")]
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ok = [t for t in done if trial_status(t) == "complete"]
    if ok:
        ax.plot([t.number for t in ok], [t.value for t in ok], "o", ms=3.5, color="C0",
                alpha=0.6, label="trial")
        xs, ys, best = [], [], math.inf
        for t in sorted(ok, key=lambda t: t.number):
            best = min(best, t.value)
            xs.append(t.number)
            ys.append(best)
        ax.step(xs, ys, where="post", color="C3", label="best so far")
        if all(v > 0 for v in ys) and max(t.value for t in ok) / min(ys) > 20:
            ax.set_yscale("log")
    baseline = [e.get("value") for e in attrs.get("baseline", {}).values()]
    if baseline and all(isinstance(v, int | float) for v in baseline):
        before = max(baseline) if spec.aggregate == "worst" else sum(baseline) / len(baseline)
        ax.axhline(before, color="0.4", ls="--", lw=1, label="the scenarios as given")
    bad = [t.number for t in done if trial_status(t) == "infeasible"]
    if bad:
        ax.plot(bad, [1.0] * len(bad), "x", color="C1", transform=ax.get_xaxis_transform(),
                clip_on=False, label=f"infeasible ({len(bad)})")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"{spec.objective.text()} ({spec.aggregate} over {len(spec.bases)} "
                  f"scenario{'s' if len(spec.bases) > 1 else ''})")
    ax.grid(alpha=0.3)
    if ok or bad:
        ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


def importances(study: Any) -> dict[str, float] | str:
    """Each parameter's importance over the feasible trials, or why there is none (a str).

    Optuna counts every COMPLETE trial, and an infeasible one is complete with its value
    (:func:`flexarm.tuning.study.evaluate_trial`): the feasible ones are copied into a
    study in memory first, so a stalled arm's low error does not weigh.
    """
    import optuna

    complete = [t for t in study.get_trials(deepcopy=False) if trial_status(t) == "complete"]
    if len(complete) < 2:
        return f"needs at least 2 complete trials, has {len(complete)}"
    feasible = optuna.create_study(direction="minimize")
    feasible.add_trials(complete)
    try:
        return dict(optuna.importance.get_param_importances(feasible))
    except (RuntimeError, ValueError) as exc:
        return f"not available: {exc}"


def _importance(study: Any, spec: TuneSpec, path: Path) -> Path:
    import matplotlib.pyplot as plt

    found = importances(study)
    fig, ax = plt.subplots(figsize=(7.0, 0.5 * len(spec.params) + 1.6))
    if isinstance(found, str):
        ax.text(0.5, 0.5, f"parameter importance {found}", ha="center", va="center",
                transform=ax.transAxes)
        ax.set_axis_off()
    else:
        names = sorted(found, key=found.__getitem__)
        ax.barh(names, [found[n] for n in names], color="C0")
        ax.set_xlabel(f"importance for {spec.objective.text()} (Optuna PED-ANOVA, sums to 1)")
        ax.set_xlim(0, 1)
        ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


def infeasible_reasons(trials: list[Any]) -> list[tuple[str, int]]:
    """The kinds of reason of the infeasible trials, most frequent first, with their counts.

    One kind per reason with its numbers (times, states) replaced by ``#`` and arrays of
    them by ``[...]``; the reason is whole otherwise (it names the setting to change).
    """
    reasons: dict[str, int] = {}
    for t in trials:
        if trial_status(t) == "infeasible":
            why = re.sub(r"(?<![A-Za-z_])-?\d[\d.]*(e[-+]?\d+)?", "#",
                         str(t.user_attrs.get("infeasible_reason", "?")))
            why = re.sub(r"\[[#\s,]*\]", "[...]", why)
            reasons[why] = reasons.get(why, 0) + 1
    return sorted(reasons.items(), key=lambda kv: -kv[1])


def _fmt(value: Any) -> str:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return f"{value:.4g}"
    return "-" if value is None else str(value)


def _markdown(spec: TuneSpec, trials: list[Any], best: Any, attrs: Mapping[str, Any],
              path: Path) -> Path:
    from flexarm.tuning.scaling import scales

    counts = {s: sum(trial_status(t) == s for t in trials)
              for s in ("complete", "infeasible", "interrupted")}
    start_trial = next((t for t in trials if t.user_attrs.get("origin") == "start"
                        and trial_status(t) in ("complete", "infeasible")), None)
    lines = [
        "# flexarm tune", "",
        f"{counts['complete'] + counts['infeasible']} finished trials ({counts['complete']} "
        f"complete, {counts['infeasible']} infeasible; {counts['interrupted']} interrupted and "
        "run again). Objective: "
        f"`{spec.objective.text()}`, the {spec.aggregate} over "
        f"{', '.join(b.name for b in spec.bases)}"
        + (f"; torque limit {spec.torque_limit:g} N·m" if spec.torque_limit else "")
        + (f"; path coverage at least {spec.min_coverage:g}" if spec.min_coverage else "")
        + (f"; runs of {spec.duration:g} s" if spec.duration else "")
        + f"; sampler {spec.sampler}, seed {spec.seed}.", "",
    ]
    start = attrs.get("start", {})
    lines += ["## Parameters", "",
              "| parameter | range | start | origin of the start | best |", "|---|---|---|---|---|"]
    for p in spec.params:
        s = start.get(p.path, {})
        lines.append(f"| `{p.path}` | {p.low:g} to {p.high:g}{' (log)' if p.log else ''} | "
                     f"{_fmt(s.get('value'))} | {s.get('origin', '-')} | "
                     f"{_fmt(best.params.get(p.path)) if best else '-'} |")
    title = "no feasible trial yet" if best is None else \
        f"best: trial {best.number}, value {best.value:.6g}"
    lines += ["", f"## Per scenario ({title})", "",
              "Before: the scenario as given (its own gains). Start: the first trial (the "
              "scaling rule's point). Best: the best trial.", ""]
    header = "| scenario | metric | before | start | best |"
    lines += [header, "|---|---|---|---|---|"]
    baseline = attrs.get("baseline", {})
    for b in spec.bases:
        columns: list[dict[str, Any]] = [baseline.get(b.name, {}),
                   start_trial.user_attrs.get("scenarios", {}).get(b.name, {}) if start_trial
                   else {},
                   best.user_attrs.get("scenarios", {}).get(b.name, {}) if best else {}]
        lines.append(f"| {b.name} | objective `{spec.objective.text()}` | "
                     + " | ".join(_fmt(c.get("value")) if c.get("metrics") or c.get("value")
                                  is not None else _fmt(c.get("error")) for c in columns) + " |")
        for m in REPORT_METRICS:
            if m in spec.objective.metrics:
                continue
            lines.append(f"| | {m} | " + " | ".join(
                _fmt((c.get("metrics") or {}).get(m)) for c in columns) + " |")
    try:
        sc = scales(spec.bases[0])
        lines += ["", f"## Scales of {spec.bases[0].name} (the scaling rule, docs/tuning.md)", "",
                  f"Task inertia Λ̄ = {sc.task_inertia_kg:.4g} kg, elastic frequency ω_f = "
                  f"{sc.elastic_frequency:.4g} rad/s, path size L = {sc.path_size_m:.4g} m, "
                  f"speed v = {sc.path_speed:.4g} m/s, reach R = {sc.reach_m:.4g} m. Groups the "
                  "rule does not hold (the note's values in docs/tuning.md): "
                  + ", ".join(f"{k} = {v:.3g}" for k, v in sc.groups().items()) + "."]
    except Exception as exc:  # the report never fails for this section
        lines += ["", f"(no scales: {exc})"]
    reasons = infeasible_reasons(trials)
    if reasons:
        lines += ["", "## Infeasible trials", "", "| trials | reason |", "|---|---|"]
        lines += [f"| {n} | {why.replace('|', '/')} |" for why, n in reasons[:15]]
    lines += ["", "Files: `best/*.toml`, `trials.csv`, `history.png`, `importance.png`, "
              "`study.journal` (the Optuna study).", ""]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines), encoding="utf-8")
    return path
