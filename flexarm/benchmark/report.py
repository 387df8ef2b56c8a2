"""What a benchmark writes: ``results.json``, ``report.md``, ``index.html``, ``best/``, figures.

Every number of ``report.md`` and ``index.html`` is formatted from ``results.json`` (the
leaderboards' cells as ``mean ± half-width`` in mm, :func:`flexarm.benchmark.stats.mm`),
and the verdicts are generated from the intervals (:func:`verdicts`), never written by hand.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flexarm.benchmark import plan, stats
from flexarm.output.figures import new_figure
from flexarm.output.results import atomic_path

#: The metrics reported beside the objective (means over the draws that ran).
BESIDE = ("overshoot_m", "path_coverage", "max_abs_torque_Nm")
#: The comparisons the verdicts answer: the note's claim and type-2 against type-1.
QUESTIONS = (("fuzzy", "pd"), ("fuzzy", "spong"), ("fuzzy-type2", "fuzzy"))


def evaluation_folder(out: Path, arm: str, label: str) -> Path:
    """The store of one arm's and one controller's evaluation runs (and their series)."""
    return Path(out) / "evaluation" / arm / label


def cells(spec: Any, index: Mapping[str, tuple[str, str, str, str, int]],
          records: Mapping[str, Any]) -> dict[str, Any]:
    """``{arm: {controller: {variant: {condition: cell data}}}}`` from the stored runs."""
    values: dict[tuple[str, str, str, str], list[Any]] = {}
    beside: dict[tuple[str, str, str, str], list[dict[str, Any]]] = {}
    errors: dict[tuple[str, str, str, str], list[str]] = {}
    for run_id, (arm, label, variant, condition, draw) in index.items():
        key = (arm, label, variant, condition)
        record = records.get(run_id)
        values.setdefault(key, [None] * spec.draws)
        beside.setdefault(key, [])
        if record is not None and record.status == "done" and record.metrics:
            values[key][draw] = record.metrics[plan.OBJECTIVE]
            beside[key].append(record.metrics)
        elif record is not None:
            errors.setdefault(key, []).append(str(record.error)[:200])
    out: dict[str, Any] = {}
    for (arm, label, variant, condition), draws in values.items():
        c = stats.cell(draws)
        data = {
            "values_m": list(draws), "failed": c.failed, "mean_m": c.mean, "low_m": c.low,
            "high_m": c.high,
            "half_width_m": None if c.mean is None else (c.high - c.low) / 2,  # type: ignore[operator]
            "text": stats.interval_text(c),
            "beside": {m: _mean([b.get(m) for b in beside[(arm, label, variant, condition)]])
                       for m in BESIDE},
            "errors": errors.get((arm, label, variant, condition), [])[:3],
        }
        out.setdefault(arm, {}).setdefault(label, {}).setdefault(variant, {})[condition] = data
    return out


def _mean(values: Sequence[Any]) -> float | None:
    finite = [float(v) for v in values if isinstance(v, int | float) and np.isfinite(v)]
    return sum(finite) / len(finite) if finite else None


def as_cell(data: Mapping[str, Any]) -> stats.Cell:
    """A cell of ``results.json`` back as :class:`~flexarm.benchmark.stats.Cell`."""
    return stats.cell(data["values_m"])


def verdicts(table: Mapping[str, Any], conditions: Sequence[str]) -> list[dict[str, Any]]:
    """The answers to :data:`QUESTIONS` (both controllers tuned), per arm.

    Each: every condition's comparison and a summary that says only what the intervals
    support.
    """
    out = []
    for a, b in QUESTIONS:
        for arm, laws in table.items():
            if a not in laws or b not in laws:
                continue
            rows = []
            for condition in conditions:
                ca = laws[a].get("tuned", {}).get(condition)
                cb = laws[b].get("tuned", {}).get(condition)
                if ca is None or cb is None:
                    untuned = " and ".join(x for x, c in ((a, ca), (b, cb)) if c is None)
                    rows.append({"condition": condition, "order": "untuned",
                                 "text": f"{condition}: {untuned} without tuned gains; no "
                                         "comparison."})
                    continue
                x, y = as_cell(ca), as_cell(cb)
                rows.append({"condition": condition, "order": stats.compare(x, y),
                             "text": stats.verdict(a, x, b, y, condition)})
            count = stats.tally([r["order"] for r in rows if r["order"] != "untuned"])
            missing = [x for x in (a, b) if not laws[x].get("tuned")]
            out.append({"arm": arm, "a": a, "b": b, "conditions": rows, "tally": count,
                        "summary": summary(arm, a, b, count, len(rows), missing)})
    return out


def summary(arm: str, a: str, b: str, count: Mapping[str, int], total: int,
            missing: Sequence[str] = ()) -> str:
    """The summary of one question on one arm, from its tally (:func:`stats.tally`).

    ``missing``: the controllers of the two whose tune found no feasible trial.
    """
    lower, higher = count.get("lower", 0), count.get("higher", 0)
    overlap, failed = count.get("overlap", 0), count.get("failed", 0)
    if missing:
        return (f"On {arm}, {' and '.join(missing)} without tuned gains (no feasible trial "
                f"in the tune): no condition compares tuned {a} with tuned {b}.")
    parts = []
    if lower:
        parts.append(f"{a} tracks better than {b} on {lower}")
    if higher:
        parts.append(f"{a} tracks worse than {b} on {higher}")
    if overlap:
        parts.append(f"they cannot be told apart on {overlap}")
    if failed:
        parts.append(f"failed draws decide {failed}")
    return f"On {arm}, both tuned: " + "; ".join(parts) + f" of the {total} conditions."


def write_outputs(spec: Any, out: Path, tunes: Sequence[Any], runs: Sequence[Any],
                  index: Mapping[str, tuple[str, str, str, str, int]], records: Mapping[str, Any],
                  wall_s: float) -> dict[str, Any]:
    """Write every output of the benchmark; return the data of ``results.json``."""
    table = cells(spec, index, records)
    results = {
        "definition": spec.definition(),
        "conditions": {c: plan.CONDITIONS[c][1] for c in spec.conditions},
        "interval": "95 % Student t interval of the mean over the draws",
        "tunes": [dict(vars(t)) for t in tunes],
        "cells": table,
        "verdicts": verdicts(table, spec.conditions),
        "runs": len(runs),
        "wall_s": wall_s,
    }
    with atomic_path(out / "results.json") as tmp:
        tmp.write_text(json.dumps(results, indent=1, allow_nan=False, default=_plain) + "\n",
                       encoding="utf-8")
    _write_best(spec, tunes, out / "best")
    figures = _figures(spec, out, tunes, table, index, records)
    text = markdown(results, figures)
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text(text, encoding="utf-8")
    _write_html(results, figures, out / "index.html")
    return results


def _plain(value: Any) -> Any:
    if isinstance(value, np.floating | np.integer):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def _write_best(spec: Any, tunes: Sequence[Any], folder: Path) -> None:
    """``best/ARM-LAW.toml``: the arm's own plant (the first training plant) tuned."""
    import tomli_w

    from flexarm.tuning.report import portable

    arms = {a.name: a for a in spec.arms}
    entries = {e.label: e for e in spec.entries}
    for t in tunes:
        if not t.gains:
            continue
        entry = entries[t.label]
        plant = plan.training_plants(arms[t.arm], spec.seed)[0]
        scenario = plan.set_gains(plan.with_entry(plant, entry), t.gains)
        value = t.training.get(plant.name, {}).get("value")
        header = [f"# written by flexarm benchmark: {t.label} on {t.arm}, tuned (trial {t.trial})",
                  f"#   {plan.OBJECTIVE} on this plant: {value!r} m",
                  "# simulate it: flexarm simulate --scenario THIS_FILE --out DIR", ""]
        with atomic_path(folder / f"{t.arm}-{t.label}.toml") as tmp:
            tmp.write_text("\n".join(header) + tomli_w.dumps(portable(scenario)),
                           encoding="utf-8")


def leaderboard(table: Mapping[str, Any], arm: str, conditions: Sequence[str],
                variant: str = "tuned") -> list[str]:
    """The markdown rows of one arm's leaderboard: a row per law, a column per condition.

    A cell in bold is the best of its column whose interval separates from every other's.
    """
    laws = table[arm]
    best: dict[str, str] = {}
    for condition in conditions:
        ranked = sorted(((as_cell(v[variant][condition]), law) for law, v in laws.items()
                         if condition in v.get(variant, {})
                         and as_cell(v[variant][condition]).ok),
                        key=lambda x: x[0].mean or 0.0)
        if ranked and all(stats.compare(ranked[0][0], c) == "lower" for c, _ in ranked[1:]) \
                and len(ranked) > 1:
            best[condition] = ranked[0][1]
    lines = ["| controller | " + " | ".join(conditions) + " |",
             "|---|" + "---|" * len(conditions)]
    for law, v in laws.items():
        row = []
        for condition in conditions:
            data = v.get(variant, {}).get(condition)
            text = "no tuned gains" if data is None else data["text"]
            row.append(f"**{text}**" if best.get(condition) == law else text)
        lines.append(f"| {law} | " + " | ".join(row) + " |")
    return lines


def markdown(results: Mapping[str, Any], figures: Mapping[str, list[str]]) -> str:
    """``report.md`` from the data of ``results.json``."""
    d = results["definition"]
    conditions = d["conditions"]
    lines = ["# Controller benchmark", "",
             f"{len(d['arms'])} arm(s), {len(d['controllers'])} controllers; each tuned with "
             f"{d['budget']} trials (the same seed {d['seed']}, the same objective: "
             f"`{d['objective']}`, worst over {d['training_draws'] + 1} training plants, "
             f"infeasible below path coverage {d['min_coverage']} or above the URDF's "
             f"largest effort), each gain searched over its start × [1/{d['range_factor']:g}, "
             f"{d['range_factor']:g}], log; then evaluated on {len(conditions)} held-out "
             f"conditions × {d['draws']} draws. Cells: RMS tracking error ‖p − p_d(t)‖ in "
             f"mm, mean ± half-width of the {results['interval']}; bold: the best of its "
             "column where its interval separates from every other. "
             f"{results['runs']} evaluation runs.", "",
             "Conditions: " + "; ".join(f"**{k}**: {v}" for k, v in
                                        results["conditions"].items()) + ".", ""]
    for arm in results["cells"]:
        lines += [f"## {arm}", "", "### Tuned", ""]
        lines += leaderboard(results["cells"], arm, conditions, "tuned")
        lines += ["", "### As given (the law's printed gains)", ""]
        lines += leaderboard(results["cells"], arm, conditions, "given")
        lines += ["", "### The tunes", "", "| controller | trials | feasible | best [mm] | "
                  "gains |", "|---|---|---|---|---|"]
        for t in results["tunes"]:
            if t["arm"] != arm:
                continue
            gains = ", ".join(f"{k.split('.', 1)[1]} = {v:.4g}" for k, v in
                              (t["gains"] or {}).items()) or (t["reason"] or "")
            lines.append(f"| {t['label']} | {t['trials']} | {t['feasible']} | "
                         f"{stats.mm(t['value'])} | {gains} |")
        lines += ["", "### Beside the objective (tuned, nominal draws: means)", "",
                  "| controller | overshoot [mm] | path coverage | peak torque [N·m] |",
                  "|---|---|---|---|"]
        for law, v in results["cells"][arm].items():
            b = v.get("tuned", v["given"]).get("nominal", {}).get("beside", {})
            lines.append(f"| {law} | {stats.mm(b.get('overshoot_m'))} | "
                         f"{_g(b.get('path_coverage'))} | {_g(b.get('max_abs_torque_Nm'))} |")
        lines += [""] + [f"![{name}]({name})" for name in figures.get(arm, [])] + [""]
    lines += ["## Verdicts", "",
              "Generated from the intervals: two controllers are told apart on a condition "
              "only where their 95 % intervals do not overlap.", ""]
    for v in results["verdicts"]:
        lines += [f"**{v['a']} against {v['b']} on {v['arm']}.** {v['summary']}", ""]
        lines += [f"- {row['text']}" for row in v["conditions"]] + [""]
    return "\n".join(lines)


def _g(value: Any) -> str:
    return "-" if value is None else f"{value:.3g}"


def _figures(spec: Any, out: Path, tunes: Sequence[Any], table: Mapping[str, Any],
             index: Mapping[str, tuple[str, str, str, str, int]],
             records: Mapping[str, Any]) -> dict[str, list[str]]:
    """Per arm: the heatmap, the tuning histories and each law's tracking on every condition."""
    figures: dict[str, list[str]] = {}
    for arm in spec.arms:
        names = [_heatmap(table, arm.name, spec.conditions, out),
                 _histories(tunes, arm.name, out)]
        for entry in spec.entries:
            name = _tracking(arm.name, entry.label, spec.conditions, index, records, out)
            if name:
                names.append(name)
        figures[arm.name] = names
    return figures


def _save(fig: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")


def _heatmap(table: Mapping[str, Any], arm: str, conditions: Sequence[str], out: Path) -> str:
    laws = list(table[arm])
    grid = np.full((len(laws), len(conditions)), np.nan)
    for i, law in enumerate(laws):
        variant = table[arm][law].get("tuned") or table[arm][law]["given"]
        for j, c in enumerate(conditions):
            cell = as_cell(variant[c])
            if cell.ok and cell.mean is not None:
                grid[i, j] = cell.mean * 1e3
    fig = new_figure(figsize=(1.3 * len(conditions) + 2, 0.5 * len(laws) + 1.5))
    ax = fig.add_subplot()
    shown = np.log10(np.where(grid > 0, grid, np.nan))
    image = ax.imshow(shown, cmap="viridis_r", aspect="auto")
    for i in range(len(laws)):
        for j in range(len(conditions)):
            ax.text(j, i, "failed" if np.isnan(grid[i, j]) else f"{grid[i, j]:.3g}",
                    ha="center", va="center", fontsize=8,
                    color="red" if np.isnan(grid[i, j]) else "white")
    ax.set_xticks(range(len(conditions)), conditions)
    ax.set_yticks(range(len(laws)), laws)
    ax.set_title(f"{arm}: mean RMS tracking error [mm], tuned (as given without a tune)")
    fig.colorbar(image, ax=ax, label="log10 mm")
    name = f"{arm}-heatmap.png"
    _save(fig, out / name)
    return name


def _histories(tunes: Sequence[Any], arm: str, out: Path) -> str:
    fig = new_figure(figsize=(7, 4))
    ax = fig.add_subplot()
    for t in tunes:
        if t.arm != arm or not t.history:
            continue
        best = [(h["trial"], h["best"] * 1e3) for h in t.history if h["best"] is not None]
        if best:
            ax.step(*zip(*best, strict=True), where="post", label=t.label)
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("best worst-case RMS tracking error [mm]")
    ax.set_title(f"{arm}: tuning histories (feasible trials)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    name = f"{arm}-tuning.png"
    _save(fig, out / name)
    return name


def _tracking(arm: str, label: str, conditions: Sequence[str],
              index: Mapping[str, tuple[str, str, str, str, int]], records: Mapping[str, Any],
              out: Path) -> str | None:
    from flexarm.sweep.runner import timeseries_path

    folder = evaluation_folder(out, arm, label)
    kept = {key[3]: run_id for run_id, key in index.items()
            if key[0] == arm and key[1] == label and key[4] == 0
            and timeseries_path(folder, run_id).is_file()}
    if not kept:
        return None
    cols = min(len(conditions), 4)
    rows = -(-len(conditions) // cols)
    fig = new_figure(figsize=(3.2 * cols, 3.0 * rows + 0.4))
    for j, condition in enumerate(conditions):
        ax = fig.add_subplot(rows, cols, j + 1)
        ax.set_title(condition, fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        run_id = kept.get(condition)
        if run_id is None:
            ax.text(0.5, 0.5, "failed", transform=ax.transAxes, ha="center", color="red")
            continue
        columns = _read_series(timeseries_path(folder, run_id))
        ax.plot(columns["x_d"], columns["y_d"], "k--", lw=0.8)
        ax.plot(columns["x"], columns["y"], lw=1.0)
    fig.suptitle(f"{arm}: {label} (tuned where a tune found gains), draw 0; dashed: p_d")
    name = f"{arm}-{label}-tracking.png"
    _save(fig, out / name)
    return name


def _read_series(path: Path) -> dict[str, np.ndarray]:
    """A stored time series (``write_columns``' CSV: a header row, then numbers) by column."""
    with path.open(encoding="utf-8") as f:
        names = f.readline().strip().split(",")
        table = np.loadtxt(f, delimiter=",", ndmin=2)
    return {name: table[:, j] for j, name in enumerate(names)}


def _write_html(results: Mapping[str, Any], figures: Mapping[str, list[str]], path: Path) -> None:
    """``index.html``: the report's tables and figures in one offline page."""
    out = path.parent
    d = results["definition"]
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>flexarm benchmark"
             "</title><style>body{font-family:sans-serif;max-width:1200px;margin:auto}"
             "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 6px}"
             "img{max-width:100%}</style></head><body><h1>Controller benchmark</h1>",
             f"<p>{len(d['arms'])} arm(s), {len(d['controllers'])} controllers, budget "
             f"{d['budget']} trials, {d['draws']} draws per condition; RMS tracking error in "
             f"mm, mean ± half-width of the {html.escape(results['interval'])}.</p>"]
    for arm in results["cells"]:
        parts.append(f"<h2>{html.escape(arm)}</h2>")
        for variant in ("tuned", "given"):
            rows = leaderboard(results["cells"], arm, d["conditions"], variant)
            parts.append(f"<h3>{variant}</h3>" + _html_table(rows))
        for name in figures.get(arm, []):
            data = base64.b64encode((out / name).read_bytes()).decode("ascii")
            parts.append(f"<p><img alt='{html.escape(name)}' "
                         f"src='data:image/png;base64,{data}'></p>")
    parts.append("<h2>Verdicts</h2>")
    for v in results["verdicts"]:
        parts.append(f"<p><b>{html.escape(v['a'])} against {html.escape(v['b'])} on "
                     f"{html.escape(v['arm'])}.</b> {html.escape(v['summary'])}</p><ul>"
                     + "".join(f"<li>{html.escape(r['text'])}</li>" for r in v["conditions"])
                     + "</ul>")
    parts.append("</body></html>")
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(parts), encoding="utf-8")


def _html_table(rows: Sequence[str]) -> str:
    def cells_of(line: str) -> list[str]:
        return [c.strip() for c in line.strip().strip("|").split("|")]

    head, body = cells_of(rows[0]), [cells_of(r) for r in rows[2:]]

    def td(text: str, tag: str = "td") -> str:
        bold = text.startswith("**")
        inner = html.escape(text.strip("*"))
        return f"<{tag}>{'<b>' + inner + '</b>' if bold else inner}</{tag}>"

    return ("<table><tr>" + "".join(td(h, "th") for h in head) + "</tr>"
            + "".join("<tr>" + "".join(td(c) for c in r) + "</tr>" for r in body) + "</table>")
