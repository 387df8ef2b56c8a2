"""``flexarm rates``: how much control rate and delay each shipped law tolerates.

The note calls its law "simple to implement"; on a real arm it runs at a rate, with a
delay. This study runs every shipped law (the note's gains) on the nominal and soft
plants (a) at control rates from 250 Hz to 8 kHz without delay and (b) at 1 kHz with a
delay of 0 to 5 ms, each with the zero-order hold of :mod:`flexarm.sampled`, and beside
them the continuous law. A law *fails* at a setting where its run diverges or its RMS
tracking error ‖p − p_d(t)‖ exceeds :data:`FAIL_FACTOR` times its continuous run's;
the table gives, per law and plant, the lowest rate and the longest delay it survives.
That error is mostly the reference model's lag behind p_d(t), the same at every rate, so
the study also gives, and draws, how far each run's path moves from the same law's
continuous run (the RMS of ‖p − p_continuous‖ over the samples).

The runs go through :func:`flexarm.batch.simulate_many`, on flexarm's engine or, with
``engine="mujoco"``, the sampled runs on MuJoCo (4 to 7 times faster at these rates; the
two agree to 1e-12 relative in RMS tracking error at 1 kHz, tests/test_mujoco.py).
docs/sampled.md shows the figure and the table of a full study.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flexarm.batch import simulate_many
from flexarm.metrics import evaluate
from flexarm.scenario import Scenario, load_scenario

LAWS = ("fuzzy", "composite", "msac", "pd", "spong", "passive")
PLANTS = ("nominal", "soft")
RATES = (250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0)
"""Control rates of part (a) [Hz], without delay."""
DELAY_RATE = 1000.0
DELAYS = (0.0, 5e-4, 1e-3, 2e-3, 5e-3)
"""Delays of part (b) [s], at :data:`DELAY_RATE`."""
FAIL_FACTOR = 1.5
"""A run whose RMS tracking error exceeds this multiple of its continuous run's fails."""
DURATION = 18.0
"""Simulated time of every run [s]: the first side, its corner (15 s) and 3 s after it."""


def settings(quick: bool) -> dict[str, Any]:
    """The grid of the study (``quick``: two rates, one delay, the nominal plant, 1 s runs)."""
    if quick:
        return {"laws": LAWS, "plants": ("nominal",), "rates": (250.0, 1000.0),
                "delays": (0.0, 2e-3), "duration": 1.0}
    return {"laws": LAWS, "plants": PLANTS, "rates": RATES, "delays": DELAYS,
            "duration": DURATION}


def _cases(grid: dict[str, Any]) -> list[dict[str, Any]]:
    cases: list[dict[str, Any]] = []
    for plant in grid["plants"]:
        for law in grid["laws"]:
            cases.append({"plant": plant, "law": law, "rate": None, "delay": 0.0})
            cases += [{"plant": plant, "law": law, "rate": r, "delay": 0.0}
                      for r in grid["rates"]]
            cases += [{"plant": plant, "law": law, "rate": DELAY_RATE, "delay": d}
                      for d in grid["delays"] if d > 0 or DELAY_RATE not in grid["rates"]]
    return cases


def _scenario(case: dict[str, Any], duration: float, engine: str) -> Scenario:
    base = load_scenario(case["plant"]).with_controller(case["law"])
    data = {**base.data, "simulation": {"duration": duration}}
    if case["rate"] is not None:  # the continuous law runs on flexarm's engine
        data["control"] = {"rate": case["rate"], "delay": case["delay"]}
        data["simulation"]["engine"] = engine
    return Scenario(data, base.source)


def run_study(quick: bool = False, engine: str = "flexarm", progress: bool = True
              ) -> dict[str, Any]:
    """Every case of the grid, its RMS tracking error and whether it failed."""
    grid = settings(quick)
    cases = _cases(grid)
    scenarios = [_scenario(c, grid["duration"], engine) for c in cases]
    outcomes = simulate_many([s.to_run() for s in scenarios], progress=progress)
    paths = {(c["plant"], c["law"]): o.result.y[:, : o.result.y.shape[1] // 2]
             for c, o in zip(cases, outcomes, strict=True)
             if c["rate"] is None and o.result is not None}
    rows = []
    for case, scenario, outcome in zip(cases, scenarios, outcomes, strict=True):
        row = dict(case)
        if outcome.result is None:
            row.update(error=None, deviation=None, diverged=True, message=str(outcome.error))
        else:
            metrics = evaluate(outcome.result, scenario.build_trajectory())
            reference = paths.get((case["plant"], case["law"]))
            p = outcome.result.y[:, : outcome.result.y.shape[1] // 2]
            deviation = (None if reference is None else
                         float(np.sqrt(np.mean(np.sum((p - reference) ** 2, axis=1)))))
            row.update(error=metrics.rms_tracking_error_m, deviation=deviation,
                       diverged=False, message="")
        rows.append(row)
    continuous = {(r["plant"], r["law"]): r["error"] for r in rows if r["rate"] is None}
    for r in rows:
        ref = continuous[(r["plant"], r["law"])]
        r["failed"] = r["diverged"] or (ref is not None and r["error"] > FAIL_FACTOR * ref)
    return {"grid": {k: list(v) if isinstance(v, tuple) else v for k, v in grid.items()},
            "engine": engine, "fail_factor": FAIL_FACTOR, "delay_rate": DELAY_RATE, "runs": rows,
            "limits": _limits(rows, grid)}


def _limits(rows: Sequence[dict[str, Any]], grid: dict[str, Any]) -> list[dict[str, Any]]:
    """Per plant and law: the lowest rate and the longest delay from which it works."""
    out = []
    for plant in grid["plants"]:
        for law in grid["laws"]:
            mine = [r for r in rows if r["plant"] == plant and r["law"] == law]
            rates = sorted((r for r in mine if r["rate"] is not None and r["delay"] == 0),
                           key=lambda r: -r["rate"])
            lowest = None
            for r in rates:  # down from the fastest: the last rate before the first failure
                if r["failed"]:
                    break
                lowest = r["rate"]
            delays = sorted((r for r in mine if r["rate"] == DELAY_RATE),
                            key=lambda r: r["delay"])
            longest = None
            for r in delays:
                if r["failed"]:
                    break
                longest = r["delay"]
            out.append({"plant": plant, "law": law, "lowest_rate_hz": lowest,
                        "longest_delay_s": longest})
    return out


def table(study: dict[str, Any], quantity: str = "error") -> str:
    """The markdown table of the study in mm, failures marked.

    ``quantity``: the RMS tracking error (``"error"``), or the RMS deviation from the
    continuous run's path (``"deviation"``).
    """
    grid = study["grid"]
    rates = grid["rates"]
    delays = [d for d in grid["delays"] if d > 0]
    head = (["plant", "law", "continuous"] + [f"{r:g} Hz" for r in rates]
            + [f"{d * 1e3:g} ms" for d in delays] + ["works from", "tolerates"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    runs = study["runs"]
    for limit in study["limits"]:
        plant, law = limit["plant"], limit["law"]

        def cell(rate: float | None, delay: float = 0.0, plant: str = plant,
                 law: str = law) -> str:
            for r in runs:
                if (r["plant"], r["law"], r["rate"], r["delay"]) == (plant, law, rate, delay):
                    if r["diverged"]:
                        return "diverged"
                    value = r[quantity] * 1e3
                    text = f"{value:.1f}" if quantity == "error" else f"{value:.2g}"
                    return f"**{text}** ✗" if r["failed"] else text
            return "-"

        works = limit["lowest_rate_hz"]
        tolerates = limit["longest_delay_s"]
        lines.append("| " + " | ".join(
            [plant, law, cell(None)] + [cell(r) for r in rates]
            + [cell(study["delay_rate"], d) for d in delays]
            + ["none" if works is None else f"{works:g} Hz",
               "none" if tolerates is None else "no delay" if tolerates == 0
               else f"{tolerates * 1e3:g} ms"]) + " |")
    return "\n".join(lines) + "\n"


def figure(study: dict[str, Any], path: Path) -> None:
    """Tracking error against rate and against delay, per plant: one line per law."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = study["grid"]
    plants = grid["plants"]
    fig, axes = plt.subplots(len(plants), 2, figsize=(11, 3.6 * len(plants)), squeeze=False)
    for row, plant in enumerate(plants):
        for law in grid["laws"]:
            mine = [r for r in study["runs"] if r["plant"] == plant and r["law"] == law]
            for col, (x_of, pick) in enumerate((
                    (lambda r: r["rate"], lambda r: r["rate"] is not None and r["delay"] == 0),
                    (lambda r: r["delay"] * 1e3, lambda r: r["rate"] == study["delay_rate"]))):
                points = sorted((x_of(r), r) for r in mine if pick(r))
                # a zero deviation (a law without torque) has no place on a log axis
                ok = [(x, r["deviation"] * 1e3) for x, r in points
                      if not r["diverged"] and r["deviation"]]
                if not ok:
                    continue
                line, = axes[row][col].plot([x for x, _ in ok], [e for _, e in ok], "o-",
                                            label=law, ms=4)
                lost = [x for x, r in points if r["diverged"]]
                if lost:  # where it diverged: a cross on the panel's floor
                    axes[row][col].plot(lost, [min(e for _, e in ok)] * len(lost), "x",
                                        color=line.get_color(), ms=11, mew=2)
        axes[row][0].set_xscale("log")
        axes[row][0].set_xticks(grid["rates"], [f"{r:g}" for r in grid["rates"]])
        axes[row][0].minorticks_off()
        axes[row][0].set_xlabel("control rate [Hz] (no delay)")
        axes[row][1].set_xlabel(f"delay [ms] (at {study['delay_rate']:g} Hz)")
        for col in range(2):
            axes[row][col].set_yscale("log")
            axes[row][col].set_ylabel(f"{plant}: RMS ‖p − p_continuous‖ [mm]")
            axes[row][col].grid(True, which="both", alpha=0.3)
    axes[0][1].legend(fontsize=8)
    fig.suptitle("each law at a rate: how far its path moves from the continuous law's "
                 "(x: the run diverged)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_study(study: dict[str, Any], out: Path) -> None:
    """rates.json (every number), rates.md (the table) and rates.png (the figure)."""
    out.mkdir(parents=True, exist_ok=True)
    clean = json.loads(json.dumps(study, default=float),
                       parse_constant=lambda c: None)
    (out / "rates.json").write_text(json.dumps(clean, indent=2) + "\n", encoding="utf-8")
    head = (f"({study['grid']['duration']:g} s runs on the {study['engine']} engine; ✗: "
            f"diverged, or a tracking error above {study['fail_factor']:g} x the continuous "
            f"run's)")
    (out / "rates.md").write_text(
        f"RMS tracking error ‖p − p_d(t)‖ [mm] of every shipped law at a control rate and "
        f"delay {head}.\n\n" + table(study) + "\nRMS deviation ‖p − p_continuous‖ [mm] "
        "from the same law's continuous run.\n\n" + table(study, "deviation"),
        encoding="utf-8")
    figure(study, out / "rates.png")
